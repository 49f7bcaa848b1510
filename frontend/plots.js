// Line charts on uPlot (vendored, no build step). Every x axis here is a number, not a time:
// uPlot's default time scale would print episodes as dates (ecosystem.md §4.3).

import uPlot from './vendor/uplot/uPlot.esm.js';

const COLOURS = ['#1d4f91', '#c2410c', '#15803d', '#7e22ce', '#b91c1c', '#0e7490'];

/** TensorBoard's debiased exponential moving average, weight w in [0, 1). */
export function ema(values, w) {
  const out = new Array(values.length);
  let last = 0, n = 0;
  for (let i = 0; i < values.length; i++) {
    const v = values[i];
    if (v === null || !Number.isFinite(v)) { out[i] = null; continue; }
    last = last * w + (1 - w) * v;
    n += 1;
    out[i] = w === 0 ? v : last / (1 - w ** n);
  }
  return out;
}

function widthOf(el) {
  return Math.max(240, Math.floor(el.clientWidth || el.getBoundingClientRect().width || 600));
}

/** Keep a plot as wide as its container. Returns a function that stops watching. */
function autoResize(plot, container, height) {
  const ro = new ResizeObserver(() => {
    const w = widthOf(container);
    if (Math.abs(w - plot.width) > 1) plot.setSize({ width: w, height });
  });
  ro.observe(container);
  return () => ro.disconnect();
}

/**
 * The reward curve: raw episode returns as points, their EMA as a line, evaluation returns
 * as squares. `update(reports, smoothing)` redraws from the full list.
 */
export function rewardChart(container, { height = 260 } = {}) {
  const opts = {
    width: widthOf(container),
    height,
    scales: { x: { time: false } },
    legend: { live: true },
    cursor: { drag: { x: true, y: false } },
    axes: [
      // Whole episodes only: uPlot would otherwise tick 1.1, 1.2, ... on a short run.
      { label: 'episode', stroke: '#444', incrs: [1, 2, 5, 10, 20, 25, 50, 100, 200, 250, 500, 1000, 2000, 2500, 5000, 10000, 20000, 50000, 100000] },
      { label: 'return (mm²)', stroke: '#444', size: 64 },
    ],
    series: [
      { label: 'episode' },
      { label: 'return (raw)', stroke: '#9db4d6', width: 1, points: { show: true, size: 4, fill: '#9db4d6' } },
      { label: 'smoothed', stroke: COLOURS[0], width: 2, points: { show: false } },
      { label: 'evaluation', stroke: COLOURS[1], width: 0, points: { show: true, size: 7, fill: COLOURS[1] }, paths: () => null },
    ],
  };
  const plot = new uPlot(opts, [[], [], [], []], container);
  const stop = autoResize(plot, container, height);
  return {
    plot,
    update(reports, smoothing) {
      const xs = reports.map((r) => r.episode);
      // Returns are in m² (−∫|Δx| dS); mm² reads better.
      const mm2 = (v) => (v === null || v === undefined || !Number.isFinite(v) ? null : v * 1e6);
      const raw = reports.map((r) => mm2(r.episode_return ?? r.return ?? r.reward));
      const ev = reports.map((r) => mm2(r.eval_return));
      plot.setData([xs, raw, ema(raw, smoothing), ev]);
    },
    destroy() { stop(); plot.destroy(); },
  };
}

/**
 * Several curves with their own x samples on one chart: series [{label, x, y, dash?}].
 * `xLabel`/`yLabel` name the axes.
 */
export function multiChart(container, series, { xLabel, yLabel, height = 240, yRange } = {}) {
  const tables = series.map((s) => [s.x, s.y]);
  const data = tables.length ? uPlot.join(tables) : [[]];
  const opts = {
    width: widthOf(container),
    height,
    scales: { x: { time: false }, ...(yRange ? { y: { range: yRange } } : {}) },
    axes: [
      { label: xLabel, stroke: '#444' },
      { label: yLabel, stroke: '#444', size: 64 },
    ],
    series: [
      { label: xLabel },
      ...series.map((s, i) => ({
        label: s.label,
        stroke: s.colour ?? COLOURS[i % COLOURS.length],
        width: s.width ?? 1.5,
        dash: s.dash,
        spanGaps: true,
        points: { show: false },
      })),
    ],
  };
  const plot = new uPlot(opts, data, container);
  const stop = autoResize(plot, container, height);
  return { plot, destroy() { stop(); plot.destroy(); } };
}

export { COLOURS };
