// Patterns as inline SVG with its user unit = 1 mm (ecosystem.md §4.3): y points up as on the
// printer bed, strokes are hairlines whatever the zoom, bridges between strokes are dashed.

const NS = 'http://www.w3.org/2000/svg';

export function svgEl(name, attrs = {}, children = []) {
  const el = document.createElementNS(NS, name);
  for (const [k, v] of Object.entries(attrs)) if (v !== undefined && v !== null) el.setAttribute(k, String(v));
  for (const c of children) el.append(c);
  return el;
}

const fmt = (v) => (Math.round(v * 1000) / 1000).toString();
const pointsAttr = (pts) => pts.map(([x, y]) => `${fmt(x * 1e3)},${fmt(-y * 1e3)}`).join(' ');

/**
 * Split a polyline into runs of drawn segments and of bridge segments: [{bridge, points}].
 * bridge[i] belongs to the segment from point i to point i+1.
 */
export function runs(points, bridge = []) {
  const out = [];
  for (let i = 0; i + 1 < points.length; i++) {
    const isBridge = Boolean(bridge[i]);
    const last = out[out.length - 1];
    if (last && last.bridge === isBridge) last.points.push(points[i + 1]);
    else out.push({ bridge: isBridge, points: [points[i], points[i + 1]] });
  }
  if (out.length === 0 && points.length === 1) out.push({ bridge: false, points: [points[0], points[0]] });
  return out;
}

/** A "nice" scale-bar length (1, 2 or 5 × 10^k mm) of about a fifth of the width. */
function scaleBarMm(widthMm) {
  const target = Math.max(widthMm / 5, 0.1);
  const k = 10 ** Math.floor(Math.log10(target));
  for (const m of [5, 2, 1]) if (m * k <= target) return m * k;
  return k;
}

/**
 * Draw layers [{points, bridge?, className, title?, hidden?}] into one SVG (metres in, mm out).
 * The extent covers every layer; `physical` sets width/height in mm so that 1 mm on screen is
 * 1 mm of bed on a 96-dpi display (CSS keeps it within its container).
 */
export function drawPattern(layers, { physical = true, label = 'Pattern', marginFraction = 0.06, scaleBar = true } = {}) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const layer of layers) {
    for (const [x, y] of layer.points) {
      x0 = Math.min(x0, x); x1 = Math.max(x1, x);
      y0 = Math.min(y0, y); y1 = Math.max(y1, y);
    }
  }
  if (!Number.isFinite(x0)) { x0 = 0; y0 = 0; x1 = 0.01; y1 = 0.01; }
  let wMm = (x1 - x0) * 1e3, hMm = (y1 - y0) * 1e3;
  const maxDim = Math.max(wMm, hMm, 1);
  const margin = maxDim * marginFraction;
  const barRoom = scaleBar ? maxDim * 0.1 : 0;
  const vx = x0 * 1e3 - margin, vy = -y1 * 1e3 - margin;
  const vw = wMm + 2 * margin, vh = hMm + 2 * margin + barRoom;
  const svg = svgEl('svg', {
    viewBox: `${fmt(vx)} ${fmt(vy)} ${fmt(vw)} ${fmt(vh)}`,
    role: 'img',
    'aria-label': label,
    class: 'pattern',
    preserveAspectRatio: 'xMidYMid meet',
  });
  if (physical) {
    svg.setAttribute('width', `${fmt(vw)}mm`);
    svg.setAttribute('height', `${fmt(vh)}mm`);
    svg.style.setProperty('--physical-width', `${fmt(vw)}mm`);
  }
  svg.append(svgEl('title', {}, [document.createTextNode(label)]));
  svg.append(svgEl('rect', { x: fmt(vx), y: fmt(vy), width: fmt(vw), height: fmt(vh), class: 'bed' }));
  for (const layer of layers) {
    const g = svgEl('g', { class: `layer ${layer.className}`, 'data-layer': layer.className });
    if (layer.hidden) g.setAttribute('hidden', '');
    if (layer.title) g.append(svgEl('title', {}, [document.createTextNode(layer.title)]));
    for (const run of runs(layer.points, layer.bridge)) {
      g.append(svgEl('polyline', {
        points: pointsAttr(run.points),
        class: run.bridge ? 'bridge' : 'stroke',
        'vector-effect': 'non-scaling-stroke',
      }));
    }
    if (layer.startMarker && layer.points.length) {
      const [sx, sy] = layer.points[0];
      g.append(svgEl('circle', { cx: fmt(sx * 1e3), cy: fmt(-sy * 1e3), r: fmt(Math.max(vw, vh) * 0.008), class: 'start' }));
    }
    svg.append(g);
  }
  if (scaleBar) {
    const bar = scaleBarMm(wMm || vw);
    const by = vy + vh - barRoom * 0.45;
    const bx = vx + margin;
    // At real size 3.5 % of the drawing is about 11 px for 80 mm; drawn to fit a wide panel it
    // would be several times that, so the label is smaller there.
    const fontFraction = physical ? 0.035 : 0.022;
    const text = svgEl('text', { x: fmt(bx + bar + margin * 0.4), y: fmt(by), class: 'scale-label', 'font-size': fmt(Math.max(vw, vh) * fontFraction), 'dominant-baseline': 'middle' });
    text.textContent = `${bar} mm`;
    svg.append(svgEl('g', { class: 'scale-bar' }, [
      svgEl('line', { x1: fmt(bx), y1: fmt(by), x2: fmt(bx + bar), y2: fmt(by), 'vector-effect': 'non-scaling-stroke' }),
      text,
    ]));
  }
  return svg;
}

/** A small thumbnail (no scale bar, not at physical size) of one polyline. */
export function thumbnail(points, bridge, label) {
  const svg = drawPattern([{ points, bridge, className: 'target' }], { physical: false, label, scaleBar: false, marginFraction: 0.1 });
  svg.classList.add('thumb');
  return svg;
}
