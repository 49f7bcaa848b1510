// Studies: the list (#/studies) and one study (#/studies/<id>): one target printed with one
// field varied (the seed paper's Fig. 3). The study page shows each child's state and numbers,
// the deposits side by side at one scale (Fig. 3A), the curvature error ε against the printing
// speed v* with the print time (Fig. 3F), and the curvatures along arc length as printed and
// after alignment (Fig. 3D/E). It polls until every child has finished.

import { ApiError, cancelStudy, getStudy, listStudies } from '../api.js';
import { h, badge } from '../dom.js';
import { drawPattern, svgEl } from '../svgview.js';
import { multiChart, COLOURS } from '../plots.js';
import { SECTIONS, ADVANCED } from '../settings.js';
import { UNITS, age, fromSI, number, timestamp } from '../units.js';

const POLL_MS = 3000;
const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);

/** The unit a field is shown in on the New-job page (SI otherwise). */
const FIELD_UNITS = new Map([...SECTIONS.flatMap((s) => s.fields), ...ADVANCED].map(([field, , unit]) => [field, unit]));

/** A varied value as people read it: 0.04 of nozzle.height_m is "4 cm". */
export function valueText(field, value) {
  const unit = FIELD_UNITS.get(field);
  if (typeof value === 'number' && unit && UNITS[unit]) {
    const label = UNITS[unit].label;
    return `${fromSI(value, unit)}${label ? ` ${label}` : ''}`;
  }
  return typeof value === 'string' ? value : JSON.stringify(value);
}

const mmText = (m) => (m === null || m === undefined ? '—' : `${number(m * 1e3, 3)} mm`);
const plain = (x, d = 3) => (x === null || x === undefined ? '—' : number(x, d));

// --- list -------------------------------------------------------------------------------------

export async function renderStudies(main) {
  document.title = 'Studies — ropetrick';
  const body = h('tbody');
  const status = h('p', { class: 'muted', 'aria-live': 'polite' });
  main.append(
    h('div', { class: 'page-head' }, h('h1', {}, 'Studies'), h('a', { class: 'button', href: '#/new?study=1' }, 'New study')),
    h('p', { class: 'help' }, 'A study prints one target with one setting varied (a height, a speed bound, a viscosity): one job per value, run by the workers like any job.'),
    h('div', { class: 'table-wrap' },
      h('table', { class: 'studies-table' },
        h('thead', {}, h('tr', {}, ['Study', 'Varied', 'Values', 'State', 'Done', 'Created'].map((c) => h('th', { scope: 'col' }, c)))),
        body)),
    status);
  let timer = null;
  let stopped = false;
  const refresh = async () => {
    try {
      const { items } = await listStudies({ limit: 100 });
      if (stopped) return;
      status.textContent = items.length ? '' : 'No studies yet. Start one from the New-job page ("Vary one setting").';
      body.replaceChildren(...items.map((s) => {
        const done = s.counts.succeeded + s.counts.failed + s.counts.cancelled;
        return h('tr', { 'data-study-id': s.id },
          h('th', { scope: 'row' }, h('a', { href: `#/studies/${s.id}` }, `#${s.id}`), s.name ? h('span', { class: 'muted small' }, ` ${s.name}`) : null),
          h('td', {}, h('code', {}, s.field)),
          h('td', {}, s.values.map((v) => valueText(s.field, v)).join(', ')),
          h('td', {}, badge(s.state)),
          h('td', { class: 'num' }, `${done} / ${s.values.length}`),
          h('td', {}, h('time', { datetime: s.created_at, title: timestamp(s.created_at) }, age(s.created_at))));
      }));
    } catch (e) {
      status.textContent = `Could not load the studies: ${e.message}`;
    }
    if (!stopped) timer = setTimeout(refresh, POLL_MS);
  };
  await refresh();
  return () => { stopped = true; clearTimeout(timer); };
}

// --- one study --------------------------------------------------------------------------------

/** Rounded axis ticks covering [lo, hi]. */
function ticks(lo, hi, count = 5) {
  if (!(hi > lo)) { hi = lo + (Math.abs(lo) || 1); }
  const raw = (hi - lo) / count;
  const k = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * k).find((s) => s >= raw) ?? 10 * k;
  // From the tick at or below lo to the tick at or above hi, so every point lies inside.
  const first = Math.floor(lo / step + 1e-9), last = Math.ceil(hi / step - 1e-9);
  const out = [];
  for (let i = first; i <= last; i++) out.push(Number((i * step).toPrecision(12)));
  return out;
}

/**
 * A small scatter plot as SVG: points [{x, y, label, colour}], axes from their range (with
 * zero included when `fromZero`), each point labelled.
 */
function scatter(points, { xLabel, yLabel, width = 520, height = 320, fromZero = true, label }) {
  const pad = { l: 64, r: 110, t: 16, b: 48 };
  const xs = points.map((p) => p.x), ys = points.map((p) => p.y);
  const span = (vals) => {
    let lo = Math.min(...vals), hi = Math.max(...vals);
    if (fromZero) lo = Math.min(lo, 0);
    if (hi === lo) hi = lo + (Math.abs(lo) || 1);
    return ticks(lo, hi);
  };
  const xt = span(xs), yt = span(ys);
  const [x0, x1] = [xt[0], xt[xt.length - 1]];
  const [y0, y1] = [yt[0], yt[yt.length - 1]];
  const px = (x) => pad.l + ((x - x0) / (x1 - x0)) * (width - pad.l - pad.r);
  const py = (y) => height - pad.b - ((y - y0) / (y1 - y0)) * (height - pad.t - pad.b);
  const svg = svgEl('svg', { viewBox: `0 0 ${width} ${height}`, class: 'scatter', role: 'img', 'aria-label': label });
  svg.append(svgEl('title', {}, [document.createTextNode(label)]));
  const axis = svgEl('g', { class: 'axis' });
  axis.append(svgEl('line', { x1: pad.l, y1: py(y0), x2: width - pad.r, y2: py(y0) }));
  axis.append(svgEl('line', { x1: pad.l, y1: py(y0), x2: pad.l, y2: pad.t }));
  for (const t of xt) {
    axis.append(svgEl('line', { x1: px(t), y1: py(y0), x2: px(t), y2: py(y0) + 4 }));
    const text = svgEl('text', { x: px(t), y: py(y0) + 18, 'text-anchor': 'middle' });
    text.textContent = String(t);
    axis.append(text);
  }
  for (const t of yt) {
    axis.append(svgEl('line', { x1: pad.l - 4, y1: py(t), x2: pad.l, y2: py(t) }));
    const text = svgEl('text', { x: pad.l - 8, y: py(t) + 4, 'text-anchor': 'end' });
    text.textContent = String(t);
    axis.append(text);
  }
  const xl = svgEl('text', { x: (pad.l + width - pad.r) / 2, y: height - 8, 'text-anchor': 'middle', class: 'axis-label' });
  xl.textContent = xLabel;
  const yl = svgEl('text', { x: 14, y: (pad.t + height - pad.b) / 2, 'text-anchor': 'middle', class: 'axis-label', transform: `rotate(-90 14 ${(pad.t + height - pad.b) / 2})` });
  yl.textContent = yLabel;
  axis.append(xl, yl);
  svg.append(axis);
  const sorted = [...points].sort((a, b) => a.x - b.x);
  if (sorted.length > 1) {
    svg.append(svgEl('polyline', { class: 'trend', points: sorted.map((p) => `${px(p.x)},${py(p.y)}`).join(' ') }));
  }
  // Labels go beside their point, on the first side where they overlap no label placed yet
  // (at 12 px, about 7 px per character).
  const placed = [];
  const overlaps = (b) => placed.some((o) => b.x < o.x + o.w && o.x < b.x + b.w && b.y < o.y + o.h && o.y < b.y + b.h);
  for (const p of points) {
    const g = svgEl('g', { class: 'point', 'data-label': p.label });
    g.append(svgEl('circle', { cx: px(p.x), cy: py(p.y), r: 5, fill: p.colour }));
    const w = 7 * p.label.length, hgt = 14;
    const sides = [[8, -6, 'start'], [8, 16, 'start'], [-8, -6, 'end'], [-8, 16, 'end']];
    const box = ([dx, dy, anchor]) => ({ x: anchor === 'start' ? px(p.x) + dx : px(p.x) + dx - w, y: py(p.y) + dy - 11, w, h: hgt });
    const side = sides.find((sd) => !overlaps(box(sd))) ?? sides[0];
    placed.push(box(side));
    const text = svgEl('text', { x: px(p.x) + side[0], y: py(p.y) + side[1], 'text-anchor': side[2] });
    text.textContent = p.label;
    g.append(svgEl('title', {}, [document.createTextNode(`${p.label}: ${xLabel} ${number(p.x, 4)}, ${yLabel} ${number(p.y, 4)}`)]), text);
    svg.append(g);
  }
  return svg;
}

/**
 * Every finished child's target and deposit in one drawing, side by side: one SVG, so one scale
 * (the scale bar gives it; width and height are in mm). Each child is moved to its own column.
 */
function sideBySide(children, field) {
  const layers = [];
  const captions = [];
  let cursor = 0;
  for (const [i, c] of children.entries()) {
    const r = c.result;
    const all = [...r.target_m, ...r.deposit_m];
    const x0 = Math.min(...all.map((p) => p[0])), x1 = Math.max(...all.map((p) => p[0]));
    const y0 = Math.min(...all.map((p) => p[1]));
    const shift = (pts) => pts.map(([x, y]) => [x - x0 + cursor, y - y0]);
    layers.push({ points: shift(r.target_m), bridge: r.target_bridge, className: 'target', title: `target (${valueText(field, c.value)})` });
    layers.push({ points: shift(r.deposit_m), className: `deposited series-${i % COLOURS.length}`, title: `deposit at ${valueText(field, c.value)}` });
    captions.push({ x: cursor + (x1 - x0) / 2, text: `${valueText(field, c.value)} · ε ${plain(r.curvature_error)}` });
    cursor += (x1 - x0) * 1.15 + 0.003;
  }
  const svg = drawPattern(layers, { physical: true, label: 'Deposits side by side at one scale', marginFraction: 0.08 });
  // Each deposit in its child's colour (the same as in the plots below).
  for (const [i, g] of [...svg.querySelectorAll('g.layer.deposited')].entries()) g.style.setProperty('--deposited', COLOURS[i % COLOURS.length]);
  // Captions just under the drawings, whose lowest points are at y = 0 (user unit = 1 mm, y
  // down in the document), above the scale bar.
  const box = svg.viewBox.baseVal;
  const size = Math.max(box.width, box.height);
  for (const c of captions) {
    const t = svgEl('text', { x: (c.x * 1e3).toFixed(3), y: (size * 0.04).toFixed(3), 'text-anchor': 'middle', class: 'panel-caption', 'font-size': (size * 0.016).toFixed(3) });
    t.textContent = c.text;
    svg.append(t);
  }
  return svg;
}

export async function renderStudy(main, { id }) {
  document.title = `Study ${id} — ropetrick`;
  let study;
  try {
    study = await getStudy(id);
  } catch (e) {
    main.append(h('h1', {}, `Study ${id}`),
      h('p', { class: 'form-error', role: 'alert' }, e instanceof ApiError && e.status === 404 ? 'No such study.' : `Could not load the study: ${e.message}`),
      h('p', {}, h('a', { href: '#/studies' }, 'Back to the studies')));
    return () => {};
  }
  const stateSlot = h('span', { class: 'state-slot', 'aria-live': 'polite' });
  const cancelBtn = h('button', { type: 'button', class: 'danger', id: 'cancel-study' }, 'Cancel study');
  const cancelMsg = h('span', { class: 'muted small', 'aria-live': 'polite' });
  const csvLink = h('a', { class: 'button secondary', id: 'study-csv', download: `ropetrick-study-${study.id}.csv`, href: '#' }, 'Download table (CSV)');
  const facts = h('dl', { class: 'facts meta' });
  const tbody = h('tbody');
  const depositsBox = h('div', { class: 'overlay-box', id: 'study-deposits' }, h('p', { class: 'muted' }, 'Appears as the children finish.'));
  const tradeBox = h('div', { class: 'scatter-box', id: 'study-tradeoff' }, h('p', { class: 'muted' }, 'Appears as the children finish.'));
  const timeBox = h('div', { class: 'scatter-box inset', id: 'study-print-time' });
  const printedBox = h('div', { class: 'chart', id: 'study-curvature-printed' });
  const alignedBox = h('div', { class: 'chart', id: 'study-curvature-aligned' });
  main.append(
    h('div', { class: 'page-head' },
      h('h1', {}, `Study #${study.id}${study.name ? ` — ${study.name}` : ''} `, stateSlot),
      h('div', { class: 'head-actions' }, cancelBtn, cancelMsg)),
    h('div', { class: 'job-grid' },
      h('section', { class: 'panel summary', 'aria-labelledby': 'h-study' }, h('h2', { id: 'h-study' }, 'Study'), facts),
      h('section', { class: 'panel wide', 'aria-labelledby': 'h-children' },
        h('h2', { id: 'h-children' }, 'Jobs'), csvLink,
        h('p', { class: 'help' }, 'One job per value, each delivering its best controller (lowest composite score); the numbers are that controller\'s.'),
        h('div', { class: 'table-wrap' }, h('table', { class: 'study-children' },
          h('thead', {}, h('tr', {}, ['Value', 'Job', 'State', 'Delivered', 'Mean dev.', 'Hausdorff', 'ε', 'Composite', 'v*', 'Print time'].map((c) => h('th', { scope: 'col' }, c)))),
          tbody))),
      h('section', { class: 'panel wide', 'aria-labelledby': 'h-deposits' },
        h('h2', { id: 'h-deposits' }, 'Deposits side by side'),
        h('p', { class: 'help' }, 'Each finished job\'s target (grey) and delivered deposit (in its colour below), all in one drawing at one scale (the scale bar gives it).'),
        depositsBox),
      h('section', { class: 'panel wide', 'aria-labelledby': 'h-tradeoff' },
        h('h2', { id: 'h-tradeoff' }, 'Speed against accuracy'),
        h('p', { class: 'help' }, 'Curvature error ε of each delivered print against its printing speed v* = (S / t_p) / √(g h), labelled with the value and the print time; beside it, the print time against the value.'),
        h('div', { class: 'scatter-row' }, tradeBox, timeBox)),
      h('section', { class: 'panel wide', 'aria-labelledby': 'h-study-curvature' },
        h('h2', { id: 'h-study-curvature' }, 'Curvature along arc length'),
        h('p', { class: 'help' }, 'The target\'s curvature (dashed) and each print\'s: as laid, where the peaks of the letters drift apart, and after the elastic (SRVF) alignment that separates their phase from their amplitude.'),
        h('h3', {}, 'As printed'), printedBox,
        h('h3', {}, 'Aligned'), alignedBox)));

  let stopped = false;
  let timer = null;
  let drawnKey = null;
  const plots = [];

  const renderHead = () => {
    stateSlot.replaceChildren(badge(study.state));
    const n = study.counts;
    facts.replaceChildren(...[
      ['Varied field', h('code', {}, study.field)],
      ['Values', study.values.map((v) => valueText(study.field, v)).join(', ')],
      ['Jobs', `${n.succeeded} succeeded, ${n.running} running, ${n.queued} queued${n.failed ? `, ${n.failed} failed` : ''}${n.cancelled ? `, ${n.cancelled} cancelled` : ''}`],
      ['Created', timestamp(study.created_at)],
    ].flatMap(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]));
    cancelBtn.hidden = TERMINAL.has(study.state);
    tbody.replaceChildren(...study.children.map((c) => {
      const r = c.result;
      const job = c.job;
      const progress = job.progress.episodes ? ` ${job.progress.episode}/${job.progress.episodes}` : '';
      return h('tr', { 'data-position': c.position },
        h('th', { scope: 'row' }, valueText(study.field, c.value)),
        h('td', {}, h('a', { href: `#/jobs/${job.id}` }, `#${job.id}`)),
        h('td', {}, badge(job.state), job.state === 'running' ? h('span', { class: 'muted small' }, progress) : null),
        h('td', { title: job.error ?? '' }, r ? r.delivered : (c.result_error ?? (job.state === 'failed' && job.error ? `failed: ${job.error.slice(0, 80)}` : '—'))),
        h('td', { class: 'num' }, mmText(r?.mean_deviation_m)),
        h('td', { class: 'num' }, mmText(r?.hausdorff_m)),
        h('td', { class: 'num' }, plain(r?.curvature_error)),
        h('td', { class: 'num' }, mmText(r?.composite_score_m)),
        h('td', { class: 'num' }, plain(r?.v_star, 4)),
        h('td', { class: 'num' }, r?.print_time_s === null || r?.print_time_s === undefined ? '—' : `${number(r.print_time_s, 3)} s`));
    }));
  };

  /** The table as CSV, SI units in the header as `ropetrick study` writes study.csv. */
  const tableCsv = () => {
    const cell = (v) => (v === null || v === undefined ? '' : String(v));
    const quote = (t) => (/[",\n]/.test(t) ? `"${t.replaceAll('"', '""')}"` : t);
    const rows = [['position', study.field, 'state', 'job', 'delivered', 'mean_deviation_m', 'hausdorff_m', 'curvature_error', 'composite_score_m', 'v_star', 'print_time_s', 'printed_length_m']];
    for (const c of study.children) {
      const r = c.result ?? {};
      rows.push([c.position, typeof c.value === 'string' ? c.value : JSON.stringify(c.value), c.job.state, c.job.id, r.delivered,
        r.mean_deviation_m, r.hausdorff_m, r.curvature_error, r.composite_score_m, r.v_star, r.print_time_s, r.printed_length_m].map(cell));
    }
    return `${rows.map((row) => row.map(quote).join(',')).join('\n')}\n`;
  };
  let csvUrl = null;
  const renderCsv = () => {
    if (csvUrl) URL.revokeObjectURL(csvUrl);
    csvUrl = URL.createObjectURL(new Blob([tableCsv()], { type: 'text/csv' }));
    csvLink.href = csvUrl;
  };

  const renderPlots = () => {
    const done = study.children.filter((c) => c.result);
    const key = done.map((c) => c.job.id).join(',');
    if (key === drawnKey) return;
    drawnKey = key;
    for (const p of plots.splice(0)) p.destroy();
    if (done.length === 0) return;
    const colour = (c) => COLOURS[study.children.indexOf(c) % COLOURS.length];
    depositsBox.replaceChildren(sideBySide(done, study.field));
    const scored = done.filter((c) => Number.isFinite(c.result.v_star) && Number.isFinite(c.result.curvature_error));
    tradeBox.replaceChildren(scored.length
      ? scatter(scored.map((c) => ({
        x: c.result.v_star,
        y: c.result.curvature_error,
        label: `${valueText(study.field, c.value)} · ${number(c.result.print_time_s, 3)} s`,
        colour: colour(c),
      })), { xLabel: 'printing speed v*', yLabel: 'curvature error ε', label: 'Curvature error against printing speed' })
      : h('p', { class: 'muted' }, 'No finished job has both ε and v*.'));
    const timed = done.filter((c) => typeof c.value === 'number' && Number.isFinite(c.result.print_time_s));
    const unit = FIELD_UNITS.get(study.field);
    timeBox.replaceChildren(timed.length
      ? scatter(timed.map((c) => ({ x: unit ? fromSI(c.value, unit) : c.value, y: c.result.print_time_s, label: `${number(c.result.print_time_s, 3)} s`, colour: colour(c) })),
        { xLabel: `${study.field}${unit && UNITS[unit].label ? ` (${UNITS[unit].label})` : ''}`, yLabel: 'print time (s)', width: 360, height: 320, label: 'Print time against the varied value' })
      : h('p', { class: 'muted' }, 'The print time against the value needs numeric values.'));
    // Curvatures in 1/mm against arc length in mm: the target once (dashed), each child in its colour.
    const curves = (key2) => {
      const series = [];
      const first = done.find((c) => c.result.curvature);
      if (first) {
        const k = first.result.curvature;
        series.push({ label: 'target κ0', x: k.arc_length_m.map((s) => s * 1e3), y: k.target_per_m.map((v) => (v === null ? null : v * 1e-3)), colour: '#111', dash: [6, 4] });
      }
      for (const c of done) {
        const k = c.result.curvature;
        if (!k) continue;
        series.push({ label: valueText(study.field, c.value), x: k.arc_length_m.map((s) => s * 1e3), y: k[key2].map((v) => (v === null ? null : v * 1e-3)), colour: colour(c) });
      }
      return series;
    };
    for (const [box, key2] of [[printedBox, 'printed_per_m'], [alignedBox, 'aligned_per_m']]) {
      box.replaceChildren();
      const series = curves(key2);
      if (series.length > 1) plots.push(multiChart(box, series, { xLabel: 'arc length S (mm)', yLabel: 'curvature (1/mm)' }));
      else box.append(h('p', { class: 'muted' }, 'No curvature data yet.'));
    }
  };

  const refresh = async () => {
    try {
      study = await getStudy(id);
    } catch (e) {
      cancelMsg.textContent = `Could not refresh: ${e.message}`;
    }
    if (stopped) return;
    renderHead();
    renderCsv();
    renderPlots();
    if (!TERMINAL.has(study.state)) timer = setTimeout(refresh, POLL_MS);
  };

  cancelBtn.addEventListener('click', async () => {
    cancelBtn.disabled = true;
    try {
      study = await cancelStudy(id);
      study = await getStudy(id);
      cancelMsg.textContent = study.counts.running ? 'Cancel requested: running jobs stop after their current step.' : 'Cancelled.';
      renderHead();
    } catch (e) {
      cancelMsg.textContent = e.message;
    } finally {
      cancelBtn.disabled = false;
    }
  });

  renderHead();
  renderCsv();
  renderPlots();
  if (!TERMINAL.has(study.state)) timer = setTimeout(refresh, POLL_MS);
  return () => { stopped = true; clearTimeout(timer); for (const p of plots) p.destroy(); if (csvUrl) URL.revokeObjectURL(csvUrl); };
}
