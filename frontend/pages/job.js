// One job: state, attempt and timestamps; progress with ETA; the live reward curve; target,
// deposited pattern and nozzle path overlaid; policy against baselines; coherence and aligned
// curvature; the delivered controller (lowest composite score) and each controller's G-code;
// downloads; Cancel. Live through the job's SSE stream, with a slow poll as backstop.

import { ApiError, cancelJob, followEvents, getJob, getResult, isTerminal, listPrints, normaliseTarget, previewTarget, toXY, uploadPrint } from '../api.js';
import { h, badge } from '../dom.js';
import { drawPattern } from '../svgview.js';
import { rewardChart, multiChart, COLOURS } from '../plots.js';
import { duration, length, number, parseTime, timestamp } from '../units.js';

const POLL_MS = 5000;

/** A length in metres, always in mm (the composite score: "1.23 mm"). */
const inMm = (m) => `${number(m * 1e3, 3)} mm`;

/** How each known metric is shown: [key, label, format, better]. Unknown scalars follow as they are. */
const METRIC_ROWS = [
  ['composite_score_m', 'Composite score (mean dev. + Hausdorff + 10 mm × ε)', inMm, 'low'],
  ['reward', 'Reward −∫|Δx| dS', (v) => `${number(v * 1e6, 4)} mm²`, 'high'],
  ['mean_deviation_m', 'Mean deviation', length, 'low'],
  ['rms_deviation_m', 'RMS deviation', length, 'low'],
  ['frechet_m', 'Fréchet distance', length, 'low'],
  ['hausdorff_m', 'Hausdorff distance', length, 'low'],
  ['curvature_error', 'Aligned curvature error ε', (v) => number(v, 3), 'low'],
  ['curvature_error_rel', 'Aligned curvature error (relative)', (v) => number(v, 3), 'low'],
  ['printed_length_m', 'Printed length', length, null],
  ['print_time_s', 'Print time', (v) => `${number(v, 3)} s`, null],
  ['v_star', 'Printing speed v*', (v) => number(v, 3), null],
  ['srvf.amplitude_distance', 'SRVF amplitude distance', (v) => number(v, 3), 'low'],
  ['srvf.phase_distance', 'SRVF phase distance', (v) => `${number(v, 3)} rad`, 'low'],
  ['target_length_m', 'Target length', length, null],
  ['common_length_m', 'Compared length', length, null],
  ['curvature_step_m', 'Curvature sampling step', length, null],
];

/** metrics['srvf.phase_distance'] reads metrics.srvf.phase_distance. */
const metricValue = (m, key) => key.split('.').reduce((o, k) => (o && typeof o === 'object' ? o[k] : undefined), m);

/** Numeric arrays of an object, by key: {frequency_per_m: [...], coherence: [...]}. */
function numericArrays(obj) {
  const out = {};
  if (!obj || typeof obj !== 'object') return out;
  for (const [k, v] of Object.entries(obj)) {
    if (Array.isArray(v) && v.length && v.every((x) => typeof x === 'number' || x === null)) out[k] = v;
  }
  return out;
}

function pick(arrays, ...patterns) {
  for (const re of patterns) {
    const key = Object.keys(arrays).find((k) => re.test(k));
    if (key) return { key, values: arrays[key] };
  }
  return null;
}

/** x in 1/m or m to 1/mm or mm, as the key's unit says. */
function scaleFor(key) {
  if (/per_m$|_inv_m$|1_m$/.test(key)) return 1e-3;
  if (/_m$/.test(key)) return 1e3;
  return 1;
}

/** Every controller of a result: the policy, then the baselines, as many as there are. */
function rolloutsOf(result) {
  if (!result) return [];
  const list = [];
  if (result.policy) list.push({ ...result.policy, name: result.policy.name ?? 'policy' });
  for (const b of result.baselines ?? []) list.push(b);
  if (list.length === 0 && Array.isArray(result.rollouts)) list.push(...result.rollouts);
  return list.filter((r) => typeof r.name === 'string' && r.name !== '');
}

/** Human names of the controllers the worker knows; any other is shown by its name. */
const CONTROLLER_LABELS = {
  policy: 'Learned policy',
  follow: 'Follow baseline',
  'follow-lagged': 'Lagged follow baseline',
  'follow-tangent': 'Tangent-lag follow baseline',
  refine: 'Refined plan (ILC + CMA-ES)',
  pretrained: 'Pretrained writer, zero-shot',
};
const controllerLabel = (name) => CONTROLLER_LABELS[name] ?? name;

const ALGORITHM_LABELS = {
  vracer: 'V-RACER',
  refine: 'refine (ILC + CMA-ES over the nozzle path, no network)',
};

/** {controller, composite_score_m} of a result that names one, else null (an older result). */
function deliveredOf(result) {
  const d = result?.delivered;
  return d && typeof d === 'object' && typeof d.controller === 'string' && d.controller !== '' ? d : null;
}

export async function renderJob(main, { id }) {
  document.title = `Job ${id} — ropetrick`;
  let job;
  try {
    job = await getJob(id);
  } catch (e) {
    main.append(h('h1', {}, `Job ${id}`),
      h('p', { class: 'form-error', role: 'alert' }, e instanceof ApiError && e.status === 404 ? 'No such job.' : `Could not load the job: ${e.message}`),
      h('p', {}, h('a', { href: '#/jobs' }, 'Back to the jobs')));
    return () => {};
  }

  // --- skeleton --------------------------------------------------------------------------------
  const stateSlot = h('span', { class: 'state-slot', 'aria-live': 'polite' });
  const meta = h('dl', { class: 'facts meta' });
  // The set-up's printability warnings, kept in result.json (a job sent by curl saw no preview).
  const printabilityWarn = h('ul', { class: 'warnings', hidden: true, 'aria-label': 'Printability warnings', 'data-testid': 'printability-warnings' });
  const errorBox = h('p', { class: 'form-error', role: 'alert', hidden: true });
  const cancelBtn = h('button', { type: 'button', class: 'danger', id: 'cancel-job' }, 'Cancel job');
  const cancelMsg = h('span', { class: 'muted small', 'aria-live': 'polite' });
  const downloads = h('ul', { class: 'downloads', 'aria-label': 'Downloads' });
  const controllerDownloads = h('div', { class: 'controller-downloads', hidden: true });

  const progressBar = h('progress', { id: 'job-progress', max: 1, value: 0 });
  const progressText = h('p', { class: 'progress-text', 'aria-live': 'off' });
  const rewardBox = h('div', { class: 'chart', id: 'reward-chart' });
  const smoothing = h('input', { type: 'range', id: 'smoothing', min: 0, max: 0.99, step: 0.01, value: 0.6 });
  const smoothingOut = h('output', { for: 'smoothing' }, '0.60');
  const rewardEmpty = h('p', { class: 'muted' }, 'No episodes yet.');
  const rewardSummary = h('p', { class: 'visually-hidden', id: 'reward-summary' });

  const overlayBox = h('div', { class: 'overlay-box', id: 'overlay' }, h('p', { class: 'muted' }, 'Loading target…'));
  const layerToggles = h('div', { class: 'checks layer-toggles' });
  const rolloutSelect = h('select', { id: 'rollout-select', disabled: true }, h('option', { value: '' }, 'no result yet'));
  const overlayNote = h('p', { class: 'help', id: 'overlay-note' });

  const deliveredBox = h('p', { class: 'delivered-line', id: 'delivered', hidden: true });
  const metricsBox = h('div', { class: 'table-wrap' }, h('p', { class: 'muted' }, 'Metrics appear when the job has succeeded.'));
  const coherenceBox = h('div', { class: 'chart', id: 'coherence-chart' }, h('p', { class: 'muted' }, 'Appears with the result.'));
  const curvatureBox = h('div', { class: 'chart', id: 'curvature-chart' }, h('p', { class: 'muted' }, 'Appears with the result.'));
  const specBox = h('pre', { class: 'spec' });
  const noiseBox = h('div', { class: 'overlay-box', id: 'noise-overlay' }, h('p', { class: 'muted' }, 'Appears with the result.'));
  const noiseFacts = h('dl', { class: 'facts', id: 'noise-facts', hidden: true });
  const directionBox = h('div', { class: 'chart', id: 'direction-chart' }, h('p', { class: 'muted' }, 'Appears with the result.'));
  const densityBox = h('div', { class: 'density-grid', id: 'action-density' }, h('p', { class: 'muted' }, 'Appears with the result.'));
  // The real print: upload a trace, see it over the target and the simulated deposit.
  const printFile = h('input', { type: 'file', id: 'print-file', accept: '.svg,.csv,.json,image/svg+xml,text/csv,application/json' });
  const printWidth = h('input', { type: 'number', id: 'print-width', min: 0, step: 'any', placeholder: 'as traced' });
  const printLabel = h('input', { type: 'text', id: 'print-label', maxlength: 200, placeholder: 'optional' });
  const printSubmit = h('button', { type: 'submit', id: 'print-upload' }, 'Compare');
  const printError = h('p', { class: 'form-error', role: 'alert', id: 'print-error', hidden: true });
  const printForm = h('form', { class: 'print-form', id: 'print-form' },
    h('div', { class: 'field' }, h('label', { for: 'print-file' }, 'Trace of the print (SVG in mm, CSV x,y in m, or points JSON)'), printFile),
    h('div', { class: 'field' }, h('label', { for: 'print-width' }, 'Fit to width (mm)'), printWidth),
    h('div', { class: 'field' }, h('label', { for: 'print-label' }, 'Label'), printLabel),
    h('div', { class: 'actions' }, printSubmit), printError);
  const printSelect = h('select', { id: 'print-select', hidden: true, 'aria-label': 'Stored print' });
  const printBox = h('div', { class: 'overlay-box', id: 'print-overlay' }, h('p', { class: 'muted' }, 'No print uploaded yet.'));
  const printFacts = h('dl', { class: 'facts', id: 'print-facts', hidden: true });
  const printMetrics = h('div', { class: 'table-wrap', id: 'print-metrics' });
  const printCurvature = h('div', { class: 'chart', id: 'print-curvature' });
  const printPanel = h('section', { class: 'panel wide', 'aria-labelledby': 'h-print', hidden: true },
    h('h2', { id: 'h-print' }, 'The real print'),
    h('p', { class: 'help' }, 'Upload a trace of the physical print: it is laid over the target by a rigid fit (rotation and translation, no scaling, either direction) and compared with the target and with the simulated deposit of the delivered controller.'),
    printForm, printSelect, printFacts, printBox, printMetrics, printCurvature);

  // The pretrained writer's zero-shot path: the first progress event of a pretrained job.
  const zeroShotFacts = h('dl', { class: 'facts', id: 'zero-shot-facts' });
  const zeroShotDownload = h('p', { id: 'zero-shot-download' });
  const zeroShotPanel = h('section', { class: 'panel', 'aria-labelledby': 'h-zero-shot', id: 'zero-shot', hidden: true },
    h('h2', { id: 'h-zero-shot' }, 'Zero-shot path'),
    h('p', { class: 'help' }, 'The pretrained writer for this height (one policy trained across many curves: ropetrick ships one for 2–5 cm and one for 6.5–10 cm) printing this target before any training on it. Usable at once; the job then trains on this target and delivers the best path it finds, this one included.'),
    zeroShotFacts, zeroShotDownload);
  let zeroShotUrl = null;
  const showZeroShot = (r) => {
    const mm = (v) => (Number.isFinite(v) ? `${number(v * 1e3, 3)} mm` : '—');
    const rows = [
      ['Composite score', mm(r.eval_composite_score_m)],
      ['Mean deviation', mm(r.eval_mean_deviation_m)],
      ['Hausdorff', mm(r.hausdorff_m)],
      ['Curvature error ε', Number.isFinite(r.curvature_error) ? number(r.curvature_error, 3) : '—'],
      ['Print time', Number.isFinite(r.print_time_s) ? `${number(r.print_time_s, 3)} s` : '—'],
    ];
    // A first look comes seconds before the best of all the writer's prints, which replaces it.
    if (r.zero_shot_search === 'first' && Number.isFinite(r.zero_shot_prints) && Number.isFinite(r.zero_shot_prints_of)) {
      rows.push(['Search', `first look: the best of ${r.zero_shot_prints} of the ${r.zero_shot_prints_of} prints tried on this target; the best of all follows`]);
    } else if (r.zero_shot_search === 'complete') {
      rows.push(['Search', 'the best of all the prints tried on this target']);
    }
    if (Number.isFinite(r.init?.deadband)) {
      rows.push(['Dead band', r.init.deadband > 0
        ? `${number(r.init.deadband * 100, 2)} % of each correction's bound (chosen among those tried on this target)`
        : 'none (chosen among those tried on this target)']);
    }
    if (Number.isFinite(r.init?.smoothing)) {
      rows.push(['Smoothing', r.init.smoothing > 0
        ? `${number(r.init.smoothing * 100, 2)} % of the last correction kept at each decision (chosen among those tried on this target)`
        : 'none (chosen among those tried on this target)']);
    }
    if (Number.isFinite(r.init?.lag_turn)) {
      rows.push(['Base', r.init.lag_turn >= 1
        ? 'follow-tangent: the whole lag turned with the target (chosen among the bases tried on this target)'
        : `${number(r.init.lag_turn * 100, 2)} % of the lag turned with the target, the rest following it ahead (chosen among the bases tried on this target)`]);
    }
    if (r.init?.steady_lag === true) {
      rows.push(['Lag', 'the steady lag, along the lead-in only: the thread lays on the nozzle\'s own line, and the lateral part measured at the snapshot is not kept (chosen among both tried on this target)']);
    }
    if (typeof r.init?.mirror_averaged === 'boolean') {
      rows.push(['Writer', r.init.mirror_averaged
        ? 'averaged with its mirror image, so that it has no handedness (chosen among both ways tried on this target)'
        : 'as trained (chosen among both ways tried on this target: as trained, and averaged with its mirror image)']);
    }
    if (r.init?.reason) rows.push(['Fine-tuning', r.init.reason]);
    zeroShotFacts.replaceChildren(...rows.flatMap(([k, v]) => [h('dt', {}, k), h('dd', {}, v)]));
    if (typeof r.gcode === 'string' && r.gcode.length > 0) {
      if (zeroShotUrl) URL.revokeObjectURL(zeroShotUrl);
      zeroShotUrl = URL.createObjectURL(new Blob([r.gcode], { type: 'text/x-gcode' }));
      zeroShotDownload.replaceChildren(h('a', { href: zeroShotUrl, download: `job-${job.id}-zero-shot.gcode`, id: 'zero-shot-gcode' }, 'Download the zero-shot G-code'));
    } else {
      zeroShotDownload.replaceChildren(h('span', { class: 'muted' }, 'No G-code for this path (it does not fit the machine profile).'));
    }
    zeroShotPanel.hidden = false;
  };

  main.append(
    h('div', { class: 'page-head' },
      h('h1', {}, `Job #${job.id} `, stateSlot),
      h('div', { class: 'head-actions' }, cancelBtn, cancelMsg)),
    errorBox,
    h('div', { class: 'job-grid' },
      h('section', { class: 'panel summary', 'aria-labelledby': 'h-summary' },
        h('h2', { id: 'h-summary' }, 'Status'), meta, printabilityWarn,
        h('div', { class: 'progress-block' }, h('label', { for: 'job-progress' }, 'Progress'), progressBar, progressText),
        h('h3', {}, 'Downloads'), downloads, controllerDownloads),
      h('section', { class: 'panel reward', 'aria-labelledby': 'h-reward' },
        h('h2', { id: 'h-reward' }, 'Reward per step'),
        h('p', { class: 'help' }, 'Refine\'s iterations (ILC, then CMA-ES generations: their best roll-out), then V-RACER\'s episodes.'),
        h('div', { class: 'control-row' }, h('label', { for: 'smoothing' }, 'Smoothing'), smoothing, smoothingOut),
        rewardEmpty, rewardBox, rewardSummary),
      h('section', { class: 'panel pattern-panel', 'aria-labelledby': 'h-pattern' },
        h('h2', { id: 'h-pattern' }, 'Pattern'),
        h('div', { class: 'control-row' }, h('label', { for: 'rollout-select' }, 'Rollout'), rolloutSelect),
        layerToggles, overlayBox, overlayNote),
      zeroShotPanel,
      h('section', { class: 'panel metrics', 'aria-labelledby': 'h-metrics' },
        h('h2', { id: 'h-metrics' }, 'Policy against baselines'),
        h('p', { class: 'help', id: 'controllers-help' },
          'follow: the target traced at 0.5 cm/s, no control. follow-lagged: the target shifted ahead by the steady nozzle-to-contact lag. '
          + 'follow-tangent: the lag rotated with the target\'s tangent, so the thread lands on the target instead of cutting corners. '
          + 'refine: follow-tangent improved for this target by iterative learning control and CMA-ES. '
          + 'policy: the learned controller (V-RACER, by default a residual on the refined plan; or refine itself). '
          + 'The job delivers the one with the lowest composite score; its G-code is the main download.'),
        deliveredBox, metricsBox),
      h('section', { class: 'panel', 'aria-labelledby': 'h-coherence' },
        h('h2', { id: 'h-coherence' }, 'Curvature coherence'),
        h('p', { class: 'help' }, 'Magnitude-squared coherence of printed and target curvature against spatial frequency: 1 = the scale is reproduced.'),
        coherenceBox),
      h('section', { class: 'panel', 'aria-labelledby': 'h-curvature' },
        h('h2', { id: 'h-curvature' }, 'Aligned curvature'),
        h('p', { class: 'help' }, 'Curvature along the target\'s arc length, after SRVF (Fisher–Rao) alignment of each print to the target.'),
        curvatureBox),
      h('section', { class: 'panel', 'aria-labelledby': 'h-noise' },
        h('h2', { id: 'h-noise' }, 'Robustness to speed noise'),
        h('p', { class: 'help' }, 'The delivered path replayed open loop, as a printer runs its G-code, with every velocity command multiplied by (1 + 5 % noise): the deposits overlaid on the target, and the spread of their scores.'),
        noiseFacts, noiseBox),
      h('section', { class: 'panel', 'aria-labelledby': 'h-direction' },
        h('h2', { id: 'h-direction' }, 'Nozzle and print direction'),
        h('p', { class: 'help' }, 'The direction the nozzle moves and the direction the thread is laid in, along the print (the delivered controller): the thread follows the nozzle\'s turns with a lag.'),
        directionBox),
      h('section', { class: 'panel wide', 'aria-labelledby': 'h-density' },
        h('h2', { id: 'h-density' }, 'Action density over training'),
        h('p', { class: 'help' }, 'The nozzle\'s velocity (vx right, vy up, each within ± the speed bound) in every control step of sampled V-RACER training episodes: darker = more often. A straight line is learned as a single spot at vx ≈ the laying speed, vy ≈ 0.'),
        densityBox),
      printPanel,
      h('details', { class: 'panel spec-panel' }, h('summary', {}, 'Job spec (normalised)'), specBox)));

  // --- state -----------------------------------------------------------------------------------
  const reports = new Map(); // episode -> report
  let chart = null;
  let target = null; // {points, bridge}
  let latestDeposit = null; // from progress events: the worker sends the latest deposit now and then
  let latestDepositInfo = null; // {episode (1-based count done), from: 'evaluation' | 'training', phase}
  let result = null;
  let closeEvents = null;
  let pollTimer = null;
  let stopped = false;
  const plots = [];
  const directionPlots = [];
  const layerState = { target: true, deposited: true, nozzle: true };

  const renderMeta = () => {
    stateSlot.replaceChildren(badge(job.state));
    const rows = [
      ['State', job.state],
      ['Attempt', job.max_attempts ? `${job.attempt} of ${job.max_attempts}` : String(job.attempt)],
      ['Created', timestamp(job.created_at)],
      ['Started', timestamp(job.started_at)],
      ['Finished', timestamp(job.finished_at)],
      ['Best reward', job.progress.best_reward === null ? '—' : `${number(job.progress.best_reward * 1e6, 4)} mm²`],
    ];
    if (job.worker_id || job.worker) rows.push(['Worker', String(job.worker_id ?? job.worker)]);
    if (job.study_id !== null && job.study_id !== undefined) rows.push(['Study', h('a', { href: `#/studies/${job.study_id}` }, `study #${job.study_id}`)]);
    meta.replaceChildren(...rows.flatMap(([k, v]) => [h('dt', {}, k), h('dd', { 'data-meta': k.toLowerCase() }, v)]));
    // A failure's reason is an error; on other states (a cancel, a lost attempt that was
    // retried) the same field is only a note.
    errorBox.hidden = !job.error;
    errorBox.className = job.state === 'failed' ? 'form-error' : 'note';
    errorBox.setAttribute('role', job.state === 'failed' ? 'alert' : 'status');
    errorBox.textContent = job.error ? (job.state === 'failed' ? `Failed: ${job.error}` : `Note: ${job.error}`) : '';
    const cancellable = !isTerminal(job.state);
    cancelBtn.disabled = !cancellable;
    cancelBtn.hidden = !cancellable;
    specBox.textContent = JSON.stringify(job.spec, (k, v) => (k === 'svg' && typeof v === 'string' && v.length > 400 ? `${v.slice(0, 400)}… (${v.length} characters)` : v), 2);
    renderDownloads();
    renderProgress();
  };

  const renderDownloads = () => {
    const ok = job.state === 'succeeded';
    const base = `api/jobs/${encodeURIComponent(job.id)}`;
    const delivered = deliveredOf(result);
    const items = [
      [delivered ? `G-code (delivered: ${delivered.controller})` : 'G-code', `${base}/gcode`, `ropetrick-${job.id}.gcode`, 'gcode',
        'The G-code of the delivered controller: the one with the lowest composite score'],
      ['Pattern SVG', `${base}/pattern.svg`, `ropetrick-${job.id}-pattern.svg`, 'pattern-svg'],
      ['Result JSON', `${base}/result`, `ropetrick-${job.id}-result.json`, 'result'],
      ['Policy checkpoint', `${base}/policy`, `ropetrick-${job.id}-policy`, 'policy'],
    ];
    downloads.replaceChildren(...items.map(([label, href, file, key, title]) => h('li', {},
      ok ? h('a', { class: 'button secondary', href, download: file, 'data-download': key, title }, label)
        : h('span', { class: 'button secondary disabled', 'aria-disabled': 'true', title: 'Available when the job has succeeded' }, label))));
    // Each controller's own G-code: only a result that names the delivered one comes with them.
    const perController = ok && delivered ? rolloutsOf(result) : [];
    controllerDownloads.hidden = perController.length === 0;
    controllerDownloads.replaceChildren(...(perController.length ? [
      h('h3', { id: 'h-controller-gcode' }, 'G-code per controller'),
      h('ul', { class: 'downloads', 'aria-labelledby': 'h-controller-gcode' }, perController.map((r) => h('li', {},
        h('a', {
          class: `button secondary${r.name === delivered.controller ? ' delivered' : ''}`,
          href: `${base}/gcode?controller=${encodeURIComponent(r.name)}`,
          download: `ropetrick-${job.id}-${r.name}.gcode`,
          'data-download': `gcode-${r.name}`,
          'data-controller': r.name,
          title: `G-code of ${controllerLabel(r.name)}${r.name === delivered.controller ? ' (delivered)' : ''}`,
        }, r.name)))),
    ] : []));
  };

  const sortedReports = () => [...reports.values()].sort((a, b) => a.episode - b.episode);

  const renderProgress = () => {
    const episodes = job.progress.episodes ?? job.spec?.training?.episodes ?? 0;
    const lastEpisode = Math.max(job.progress.episode ?? 0, ...reports.keys());
    const done = job.state === 'succeeded' ? episodes : Math.min(lastEpisode, episodes || lastEpisode);
    progressBar.max = Math.max(1, episodes);
    progressBar.value = done;
    let text = episodes ? `${done} / ${episodes} steps` : `${done} steps`;
    if (job.state === 'running' && done > 0 && episodes > done) {
      const started = parseTime(job.started_at);
      if (started !== null) {
        const elapsed = (Date.now() - started) / 1000;
        text += ` · about ${duration((elapsed / done) * (episodes - done))} left`;
      }
    } else if (job.state === 'queued') {
      text += ' · waiting for a worker';
    }
    progressText.textContent = text;
  };

  const renderReward = () => {
    const list = sortedReports();
    rewardEmpty.hidden = list.length > 0;
    if (list.length === 0) return;
    if (!chart) chart = rewardChart(rewardBox);
    chart.update(list, Number(smoothing.value));
    // The canvas says nothing to a screen reader: say it in words.
    const returns = list.map((r) => r.episode_return).filter(Number.isFinite);
    rewardSummary.textContent = returns.length
      ? `${list.length} episodes plotted; last return ${number(returns[returns.length - 1] * 1e6, 4)} mm², best ${number(Math.max(...returns) * 1e6, 4)} mm².`
      : `${list.length} episodes plotted.`;
  };
  smoothing.addEventListener('input', () => {
    smoothingOut.textContent = Number(smoothing.value).toFixed(2);
    renderReward();
  });

  // Episodes are numbered from 1 on the x axis. A progress event's `episode` is the count of
  // episodes done (1-based); the result's reward_curve keeps the trainer's 0-based index.
  const addReport = (r, { zeroBased = false } = {}) => {
    if (!r || typeof r !== 'object') return;
    const raw = r.episode ?? r.episodes_done;
    if (!Number.isFinite(raw)) return;
    const episode = zeroBased ? raw + 1 : raw;
    reports.set(episode, { ...r, episode });
  };

  // --- pattern overlay -------------------------------------------------------------------------
  // result.json is in the simulator's frame, where the target leaves its start along +x; the
  // G-code and pattern.svg turn it back by `target_heading_rad`, and so does this drawing, so the
  // overlay shows the drawing as it was given (and as the live deposits showed it).
  const heading = () => (Number.isFinite(result?.target_heading_rad) ? result.target_heading_rad : 0);
  const turned = (points) => {
    const a = heading();
    if (a === 0) return points;
    const c = Math.cos(a), s = Math.sin(a);
    return points.map(([x, y]) => [c * x - s * y, s * x + c * y]);
  };
  // The fit turns the trace onto result.json's target (the simulator's frame); against the
  // drawing as given, which the printer now lays, that is the fit's angle plus the heading
  // (the API's `rotation_from_drawing_rad`; prints stored before it lack the field).
  const turnFromDrawingDeg = (fit) => {
    const rad = fit.rotation_from_drawing_rad ?? fit.rotation_rad + heading();
    const deg = (rad * 180) / Math.PI;
    return deg - 360 * Math.round(deg / 360);
  };
  const selectedRollout = () => rolloutsOf(result).find((r) => r.name === rolloutSelect.value) ?? rolloutsOf(result)[0] ?? null;

  const renderOverlay = () => {
    if (!target) return;
    const ro = selectedRollout();
    const deposited = ro ? turned(toXY(ro.deposited ?? ro.deposited_m ?? ro.pattern ?? [])) : latestDeposit;
    // Nozzle samples are [t, x, y, z, phi, theta]; objects carry x_m, y_m.
    const nozzle = ro ? turned(toXY(ro.nozzle ?? ro.nozzle_path ?? [], { xIndex: Array.isArray(ro.nozzle?.[0]) ? 1 : 0 })) : null;
    const layers = [
      { key: 'target', points: target.points, bridge: target.bridge, className: 'target', title: 'target' },
      { key: 'deposited', points: deposited ?? [], className: 'deposited', title: 'deposited thread' },
      { key: 'nozzle', points: nozzle ?? [], className: 'nozzle', title: 'nozzle path' },
    ].filter((l) => l.points.length > 0);
    const svg = drawPattern(layers.map((l) => ({ ...l, hidden: !layerState[l.key] })), {
      physical: false,
      label: `Job ${job.id}: ${layers.map((l) => l.title).join(', ')}`,
    });
    overlayBox.replaceChildren(svg);
    layerToggles.replaceChildren(...layers.map((l) => {
      const cid = `layer-${l.key}`;
      const box = h('input', { type: 'checkbox', id: cid, checked: layerState[l.key], 'data-layer-toggle': l.key });
      box.addEventListener('change', () => {
        layerState[l.key] = box.checked;
        svg.querySelector(`[data-layer="${l.className}"]`)?.toggleAttribute('hidden', !box.checked);
      });
      return h('span', { class: `check legend-${l.className}` }, box, h('label', { for: cid }, h('span', { class: 'swatch', 'aria-hidden': 'true' }), l.title));
    }));
    const kept = ro?.name === 'policy' && result && 'best_episode' in result
      ? (result.best_episode === null ? ' The kept policy is the untrained one (no evaluation beat it).' : ` The kept policy was evaluated after episode ${result.best_episode + 1}.`)
        + (result.policy_mirror_averaged === true ? ' This path is the kept policy averaged with its mirror image, which printed better than the policy as it is.' : '')
      : '';
    const isDelivered = ro && deliveredOf(result)?.controller === ro.name ? ' The delivered controller.' : '';
    overlayNote.textContent = ro
      ? `${controllerLabel(ro.name)} (${ro.name}): ${toXY(ro.deposited ?? []).length} deposited points${ro.print_time_s ? `, printed in ${number(ro.print_time_s, 3)} s` : ''}.${isDelivered}${kept}`
      : latestDeposit
        ? `Latest deposit, live: ${latestDepositInfo?.phase === 'ilc' || latestDepositInfo?.phase === 'cma-es'
          ? (latestDepositInfo.from === 'evaluation' ? `refine's best plan so far, after step ${latestDepositInfo.episode}` : `refine's roll-out at step ${latestDepositInfo.episode}`)
          : latestDepositInfo?.from === 'zero-shot' ? 'the pretrained writer\'s zero-shot path, before any training on this target'
            : latestDepositInfo?.from === 'evaluation' ? `the policy's evaluation after step ${latestDepositInfo.episode}` : `training step ${latestDepositInfo?.episode}`} (${latestDeposit.length} points). The nozzle path appears with the result.`
        : 'The deposited thread appears after the first episodes; the nozzle path with the result.';
  };
  rolloutSelect.addEventListener('change', renderOverlay);

  const loadTarget = async () => {
    if (result?.target) {
      const placed = normaliseTarget(result.target);
      target = { ...placed, points: turned(placed.points) };
    } else if (!target && job.spec?.target) {
      try {
        target = await previewTarget({ target: job.spec.target, fit: job.spec.fit ?? null });
      } catch (e) {
        overlayBox.replaceChildren(h('p', { class: 'muted' }, `Could not draw the target: ${e.message}`));
        return;
      }
    }
    renderOverlay();
  };

  // --- result: metrics and plots ---------------------------------------------------------------
  const renderDelivered = () => {
    const d = deliveredOf(result);
    if (!d) {
      deliveredBox.hidden = true;
      return;
    }
    const algorithm = typeof result.algorithm === 'string' ? ` Learner: ${ALGORITHM_LABELS[result.algorithm] ?? result.algorithm}.` : '';
    const score = Number.isFinite(d.composite_score_m) ? ` — composite ${inMm(d.composite_score_m)}` : '';
    const share = result.init?.base_lag_turn;
    const base = Number.isFinite(share) && share < 1
      ? ` The learned paths act on a base that turns ${number(share * 100, 2)} % of the lag with the target and follows it ahead by the rest (follow-tangent turns it all): the best of the bases printed on this target.`
      : '';
    deliveredBox.replaceChildren(
      h('strong', {}, 'Delivered: '),
      h('span', { 'data-controller': d.controller }, controllerLabel(d.controller)),
      controllerLabel(d.controller) === d.controller ? '' : h('span', { class: 'muted' }, ` (${d.controller})`),
      score,
      h('span', { class: 'muted small' }, `. The G-code download is this controller's path: the lowest composite score of those compared.${algorithm}${base}`));
    deliveredBox.hidden = false;
  };

  const renderMetrics = () => {
    const rollouts = rolloutsOf(result);
    if (rollouts.length === 0) return;
    const deliveredName = deliveredOf(result)?.controller ?? null;
    const mark = (r) => (r.name === deliveredName ? ' delivered' : '');
    const metricsOf = (r) => r.metrics ?? {};
    const known = new Set(METRIC_ROWS.map((m) => m[0]));
    const extra = [...new Set(rollouts.flatMap((r) => Object.entries(metricsOf(r)).filter(([k, v]) => typeof v === 'number' && !known.has(k)).map(([k]) => k)))];
    const rows = [...METRIC_ROWS, ...extra.map((k) => [k, k.replaceAll('_', ' '), (v) => (k.endsWith('_m') ? length(v) : number(v, 4)), null])];
    const headCells = rollouts.map((r) => h('th', { scope: 'col', class: `num${mark(r)}`, 'data-controller': r.name, title: controllerLabel(r.name) },
      r.name, r.name === deliveredName ? h('span', { class: 'delivered-tag' }, 'delivered') : null));
    const body = rows.filter(([k]) => rollouts.some((r) => typeof metricValue(metricsOf(r), k) === 'number')).map(([k, label, fmt, better]) => {
      const vals = rollouts.map((r) => metricValue(metricsOf(r), k));
      const finite = vals.filter((v) => Number.isFinite(v));
      const best = better === 'high' ? Math.max(...finite) : better === 'low' ? Math.min(...finite) : null;
      return h('tr', {}, h('th', { scope: 'row' }, label),
        ...vals.map((v, i) => h('td', { class: `num${best !== null && v === best && finite.length > 1 ? ' best' : ''}${mark(rollouts[i])}` }, Number.isFinite(v) ? fmt(v) : '—')));
    });
    metricsBox.replaceChildren(h('table', { class: 'metrics-table', id: 'metrics-table' },
      h('caption', {}, `Bold: the best of each row where lower or higher is better.${deliveredName ? ' Shaded: the delivered controller.' : ''}`),
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Metric'), ...headCells)),
      h('tbody', {}, body)));
  };

  const renderCurvePlots = () => {
    const rollouts = rolloutsOf(result);
    for (const p of plots.splice(0)) p.destroy();
    // Coherence: one series per rollout, x = spatial frequency.
    const coh = [];
    for (const r of rollouts) {
      const arrays = numericArrays(r.metrics?.coherence);
      const x = pick(arrays, /freq/i, /^f/i);
      const y = pick(arrays, /coherence|^c$|msc/i, /value/i);
      if (x && y && x.key !== y.key) coh.push({ label: r.name, x: x.values.map((v) => v * scaleFor(x.key)), y: y.values });
    }
    coherenceBox.replaceChildren();
    if (coh.length) plots.push(multiChart(coherenceBox, coh, { xLabel: 'spatial frequency (1/mm)', yLabel: 'coherence', yRange: [0, 1] }));
    else coherenceBox.append(h('p', { class: 'muted' }, 'No coherence data in the result.'));

    // Aligned curvature: the target once (dashed), then each rollout's aligned curvature.
    const curv = [];
    let targetDone = false;
    rollouts.forEach((r, i) => {
      const arrays = numericArrays(r.metrics?.srvf);
      const s = pick(arrays, /^s(_m)?$|arc|^s_/i);
      const tk = pick(arrays, /target/i, /kappa0|reference/i);
      const ak = pick(arrays, /aligned/i, /printed|warped/i);
      if (!s) return;
      const ks = scaleFor(s.key);
      // Curvature in 1/m shown in 1/mm.
      if (tk && !targetDone) {
        curv.push({ label: 'target', x: s.values.map((v) => v * ks), y: tk.values.map((v) => v * 1e-3), colour: '#555', dash: [6, 4], width: 2 });
        targetDone = true;
      }
      if (ak) curv.push({ label: r.name, x: s.values.map((v) => v * ks), y: ak.values.map((v) => v * 1e-3), colour: COLOURS[i % COLOURS.length] });
    });
    curvatureBox.replaceChildren();
    if (curv.length) plots.push(multiChart(curvatureBox, curv, { xLabel: 'arc length S (mm)', yLabel: 'curvature (1/mm)' }));
    else curvatureBox.append(h('p', { class: 'muted' }, 'No aligned-curvature data in the result.'));
  };

  // Noise robustness: target and every noisy deposit to scale, and the spread of the scores.
  const renderNoise = () => {
    const study = result?.noise_robustness;
    if (!study || !target) {
      noiseBox.replaceChildren(h('p', { class: 'muted' }, 'No noise study in this result.'));
      noiseFacts.hidden = true;
      return;
    }
    const layers = [
      { points: target.points, bridge: target.bridge, className: 'target', title: 'target' },
      ...study.deposits.map((d) => ({ points: toXY(d), className: 'noisy', title: 'noisy replay' })),
    ].filter((l) => l.points.length > 0);
    noiseBox.replaceChildren(drawPattern(layers, { physical: false, label: `Job ${job.id}: the target and ${study.deposits.length} noisy replays of the delivered path` }));
    const delivered = rolloutsOf(result).find((r) => r.name === deliveredOf(result)?.controller)?.metrics ?? {};
    const spread = (s) => (s ? `${inMm(s.mean)} ± ${inMm(s.sd)} (${inMm(s.min)} – ${inMm(s.max)})` : '—');
    noiseFacts.hidden = false;
    noiseFacts.replaceChildren(
      h('dt', {}, 'Replays'), h('dd', { 'data-testid': 'noise-runs' }, `${study.runs} scored${study.failed?.length ? `, ${study.failed.length} stopped by the simulator` : ''}, σ = ${Math.round(study.relative_noise * 100)} %, seed ${study.seed}`),
      h('dt', {}, 'Mean deviation'), h('dd', { 'data-testid': 'noise-deviation' }, `${spread(study.mean_deviation_m)}; without noise ${Number.isFinite(delivered.mean_deviation_m) ? inMm(delivered.mean_deviation_m) : '—'}`),
      h('dt', {}, 'Hausdorff'), h('dd', {}, `${spread(study.hausdorff_m)}; without noise ${Number.isFinite(delivered.hausdorff_m) ? inMm(delivered.hausdorff_m) : '—'}`));
  };

  // Direction of the nozzle's motion and of the laid thread against the print's arc length.
  const renderDirection = () => {
    const ro = rolloutsOf(result).find((r) => r.name === deliveredOf(result)?.controller) ?? rolloutsOf(result)[0];
    const dep = Array.isArray(ro?.deposited) ? ro.deposited : [];
    const noz = Array.isArray(ro?.nozzle) ? ro.nozzle : [];
    for (const p of directionPlots.splice(0)) p.destroy();
    directionBox.replaceChildren();
    if (dep.length < 3 || noz.length < 3 || !Array.isArray(dep[0]) || dep[0].length < 3) {
      directionBox.append(h('p', { class: 'muted' }, 'No deposit with times in the result.'));
      return;
    }
    const unwrap = (angles) => {
      const out = [];
      let offset = 0;
      angles.forEach((a, i) => {
        if (i > 0) {
          const d = a + offset - out[i - 1];
          if (d > Math.PI) offset -= 2 * Math.PI;
          else if (d < -Math.PI) offset += 2 * Math.PI;
        }
        out.push(a + offset);
      });
      return out;
    };
    // The print's direction between consecutive laid points; the nozzle's between the control
    // steps around the time each point was laid.
    const s = [0];
    const printDir = [];
    const nozzleDir = [];
    let j = 1;
    for (let i = 1; i < dep.length; i++) {
      const [x0, y0] = dep[i - 1];
      const [x1, y1, t1] = dep[i];
      s.push(s[i - 1] + Math.hypot(x1 - x0, y1 - y0));
      printDir.push(Math.atan2(y1 - y0, x1 - x0));
      while (j < noz.length - 1 && noz[j][0] < t1) j++;
      nozzleDir.push(Math.atan2(noz[j][2] - noz[j - 1][2], noz[j][1] - noz[j - 1][1]));
    }
    const x = s.slice(1).map((v) => v * 1e3);
    const deg = (a) => unwrap(a).map((v) => (v * 180) / Math.PI);
    directionPlots.push(multiChart(directionBox, [
      { label: 'nozzle', x, y: deg(nozzleDir), colour: '#c2410c', dash: [4, 3] },
      { label: 'print', x, y: deg(printDir), colour: '#1d4ed8' },
    ], { xLabel: 'printed arc length (mm)', yLabel: 'direction (°)' }));
  };

  // Action density: one small heat map per sampled episode, to the same scale.
  const renderDensity = () => {
    const d = result?.action_density;
    if (!d || !Array.isArray(d.episodes) || d.episodes.length === 0) {
      densityBox.replaceChildren(h('p', { class: 'muted' }, 'No V-RACER training episodes in this result.'));
      return;
    }
    const ns = 'http://www.w3.org/2000/svg';
    const n = d.bins;
    const cell = 6;
    const maps = d.episodes.map((e) => {
      const max = Math.max(1, ...e.counts);
      const svg = document.createElementNS(ns, 'svg');
      svg.setAttribute('viewBox', `0 0 ${n * cell} ${n * cell}`);
      svg.setAttribute('width', String(n * cell));
      svg.setAttribute('height', String(n * cell));
      svg.setAttribute('role', 'img');
      svg.setAttribute('aria-label', `Episode ${e.episode + 1}: nozzle velocity density`);
      svg.classList.add('density');
      const frame = document.createElementNS(ns, 'rect');
      frame.setAttribute('width', String(n * cell)); frame.setAttribute('height', String(n * cell)); frame.setAttribute('class', 'frame');
      svg.append(frame);
      e.counts.forEach((c, k) => {
        if (c === 0) return;
        const row = Math.floor(k / n);
        const col = k % n;
        const r = document.createElementNS(ns, 'rect');
        r.setAttribute('x', String(col * cell));
        r.setAttribute('y', String((n - 1 - row) * cell)); // vy up
        r.setAttribute('width', String(cell)); r.setAttribute('height', String(cell));
        r.setAttribute('fill-opacity', (0.15 + 0.85 * (c / max)).toFixed(3));
        r.setAttribute('class', 'cell');
        svg.append(r);
      });
      for (const [x1, y1, x2, y2] of [[n * cell / 2, 0, n * cell / 2, n * cell], [0, n * cell / 2, n * cell, n * cell / 2]]) {
        const l = document.createElementNS(ns, 'line');
        l.setAttribute('x1', x1); l.setAttribute('y1', y1); l.setAttribute('x2', x2); l.setAttribute('y2', y2); l.setAttribute('class', 'axis');
        svg.append(l);
      }
      return h('figure', { class: 'density-map' }, svg, h('figcaption', {}, `episode ${e.episode + 1}`));
    });
    densityBox.replaceChildren(...maps,
      h('p', { class: 'help' }, `Each map spans ± ${(d.max_speed_m_s * 100).toFixed(1)} cm/s on both axes; ${n} × ${n} bins.`));
  };

  // --- the real print ---------------------------------------------------------------------------
  let printsStored = [];
  const printPlots = [];
  const renderPrint = () => {
    for (const p of printPlots.splice(0)) p.destroy();
    const pr = printsStored.find((p) => String(p.id) === printSelect.value) ?? printsStored[printsStored.length - 1];
    printSelect.hidden = printsStored.length === 0;
    if (!pr || !target) {
      printBox.replaceChildren(h('p', { class: 'muted' }, 'No print uploaded yet.'));
      printFacts.hidden = true;
      printMetrics.replaceChildren();
      printCurvature.replaceChildren();
      return;
    }
    const c = pr.comparison;
    const sim = rolloutsOf(result).find((r) => r.name === c.simulated_controller);
    const layers = [
      { points: target.points, bridge: target.bridge, className: 'target', title: 'target' },
      { points: sim ? turned(toXY(sim.deposited ?? [])) : [], className: 'deposited', title: 'simulated deposit' },
      { points: turned(toXY(c.points_m ?? [])), className: 'print', title: 'real print' },
    ].filter((l) => l.points.length > 0);
    printBox.replaceChildren(drawPattern(layers, { physical: false, label: `Job ${job.id}: the target, the simulated deposit and the real print ${pr.label ?? pr.id}` }));
    printFacts.hidden = false;
    printFacts.replaceChildren(
      h('dt', {}, 'Rigid fit'), h('dd', { 'data-testid': 'print-fit' }, `turned ${number(turnFromDrawingDeg(c.fit), 3)}° from the drawing's orientation, moved ${inMm(Math.hypot(...c.fit.translation_m))}${c.fit.reversed ? ', traced from the other end' : ''}; RMS ${inMm(c.fit.rms_m)} to the target`),
      h('dt', {}, 'Trace length'), h('dd', {}, inMm(c.trace_length_m)));
    const rows = [
      ['mean_deviation_m', 'Mean deviation', inMm], ['hausdorff_m', 'Hausdorff distance', inMm], ['frechet_m', 'Fréchet distance', inMm],
      ['curvature_error', 'Aligned curvature error ε', (v) => number(v, 3)], ['composite_score_m', 'Composite score', inMm],
    ];
    const cols = [['print vs target', c.vs_target], ['print vs simulation', c.vs_simulation], ['simulation vs target', sim?.metrics]];
    printMetrics.replaceChildren(h('table', { class: 'metrics-table', id: 'print-metrics-table' },
      h('thead', {}, h('tr', {}, h('th', { scope: 'col' }, 'Metric'), ...cols.map(([name]) => h('th', { scope: 'col', class: 'num' }, name)))),
      h('tbody', {}, rows.map(([k, label, fmt]) => h('tr', {}, h('th', { scope: 'row' }, label),
        ...cols.map(([, m]) => h('td', { class: 'num' }, Number.isFinite(m?.[k]) ? fmt(m[k]) : '—')))))));
    // Curvature along the target's arc length (SRVF-aligned): target, print and simulation;
    // the gap between the print's and the target's curves is the curvature error (Fig. 5D).
    const series = [];
    const add = (metrics, label, colour, withTarget) => {
      const arrays = numericArrays(metrics?.srvf);
      const s = pick(arrays, /^s(_m)?$|arc|^s_/i);
      const tk = pick(arrays, /target/i, /kappa0|reference/i);
      const ak = pick(arrays, /aligned/i, /printed|warped/i);
      if (!s) return;
      const ks = scaleFor(s.key);
      if (withTarget && tk) series.push({ label: 'target', x: s.values.map((v) => v * ks), y: tk.values.map((v) => v * 1e-3), colour: '#555', dash: [6, 4], width: 2 });
      if (ak) series.push({ label, x: s.values.map((v) => v * ks), y: ak.values.map((v) => v * 1e-3), colour });
    };
    add(c.vs_target, 'real print', '#7c3aed', true);
    add(sim?.metrics, 'simulation', '#c2410c', false);
    printCurvature.replaceChildren();
    if (series.length) printPlots.push(multiChart(printCurvature, series, { xLabel: 'arc length S (mm)', yLabel: 'curvature (1/mm)' }));
  };
  const loadPrints = async () => {
    try {
      printsStored = await listPrints(job.id);
    } catch {
      printsStored = [];
    }
    printSelect.replaceChildren(...printsStored.map((p) => h('option', { value: String(p.id) }, `${p.label ?? `print ${p.id}`} (${p.created_at})`)));
    if (printsStored.length) printSelect.value = String(printsStored[printsStored.length - 1].id);
    renderPrint();
  };
  printSelect.addEventListener('change', renderPrint);
  printForm.addEventListener('submit', async (e) => {
    e.preventDefault();
    printError.hidden = true;
    const file = printFile.files[0];
    if (!file) {
      printError.hidden = false;
      printError.textContent = 'Choose the trace file first.';
      return;
    }
    printSubmit.disabled = true;
    try {
      const mm = printWidth.value === '' ? null : Number(printWidth.value) / 1000;
      await uploadPrint(job.id, { file, fitWidthM: mm, label: printLabel.value.trim() || null });
      await loadPrints();
    } catch (err) {
      printError.hidden = false;
      const fields = err instanceof ApiError ? err.fieldErrors() : [];
      printError.textContent = fields.length ? fields.map((f) => `${f.field}: ${f.reason}`).join(' ') : (err.message ?? String(err));
    } finally {
      printSubmit.disabled = false;
    }
  });

  const loadResult = async () => {
    try {
      result = await getResult(job.id);
    } catch (e) {
      metricsBox.replaceChildren(h('p', { class: 'muted' }, `Could not load the result: ${e.message}`));
      return false;
    }
    if (Array.isArray(result.reward_curve) && result.reward_curve.length) {
      // The result's curve is complete: it replaces what the stream delivered.
      reports.clear();
      for (const r of result.reward_curve) addReport(r, { zeroBased: true });
    }
    renderReward();
    renderProgress();
    const rollouts = rolloutsOf(result);
    const deliveredName = deliveredOf(result)?.controller;
    rolloutSelect.replaceChildren(...rollouts.map((r) => h('option', { value: r.name, selected: r.name === deliveredName },
      `${r.name}${r.name === deliveredName ? ' (delivered)' : ''}`)));
    rolloutSelect.disabled = rollouts.length === 0;
    renderDownloads();
    renderDelivered();
    const warnings = result.printability?.warnings ?? [];
    printabilityWarn.replaceChildren(...warnings.map((w) => h('li', {}, w.message)));
    printabilityWarn.hidden = warnings.length === 0;
    await loadTarget();
    renderMetrics();
    renderCurvePlots();
    renderNoise();
    renderDirection();
    renderDensity();
    printPanel.hidden = false;
    await loadPrints();
  };

  // --- live updates ----------------------------------------------------------------------------
  // The result is loaded once, whichever of the stream's state event, the poll or the first
  // render sees 'succeeded' first. (Keying this on a state change lost the result when the
  // stream's event had already set job.state before the refresh compared it.)
  let resultRequested = false;
  const loadResultOnce = async () => {
    if (resultRequested) return;
    resultRequested = true;
    // A failed load may be tried again by the next refresh.
    if ((await loadResult()) === false) resultRequested = false;
  };

  const refreshJob = async () => {
    try {
      job = await getJob(job.id);
    } catch {
      return;
    }
    renderMeta();
    if (job.state === 'succeeded') await loadResultOnce();
    if (isTerminal(job.state)) stopLive();
  };

  const stopLive = () => {
    closeEvents?.();
    closeEvents = null;
    clearTimeout(pollTimer);
  };

  const poll = async () => {
    if (stopped) return;
    await refreshJob();
    if (!stopped && !isTerminal(job.state)) pollTimer = setTimeout(poll, POLL_MS);
  };

  renderMeta();
  loadTarget();
  // The stream replays the history from the start, then follows.
  closeEvents = followEvents(job.id, {
    onEvent: (type, data) => {
      if (type === 'progress' || type === 'episode' || type === 'metric' || type === 'message') {
        // The server wraps each event: {id, job_id, attempt, kind, created_at, payload}.
        const r = data?.payload ?? data?.report ?? data;
        if (r?.phase === 'zero-shot') {
          showZeroShot(r);
        } else {
          addReport(r);
        }
        if (r?.best_return !== undefined || r?.best_reward !== undefined) job.progress.best_reward = r.best_reward ?? r.best_return;
        if (Number.isFinite(r?.episodes)) job.progress.episodes = r.episodes;
        const live = r?.deposited_m ?? r?.deposited;
        if (Array.isArray(live) && live.length > 1 && !result) {
          latestDeposit = toXY(live);
          latestDepositInfo = { episode: r.episode, from: r.deposited_from, phase: r.phase };
          renderOverlay();
        }
        renderReward();
        renderProgress();
      } else if (type === 'state' || type === 'done') {
        const st = data?.payload?.state ?? data?.state;
        if (typeof st === 'string') job.state = st;
        refreshJob();
      }
    },
  });
  if (isTerminal(job.state)) {
    if (job.state === 'succeeded') await loadResultOnce();
  } else {
    pollTimer = setTimeout(poll, POLL_MS);
  }

  cancelBtn.addEventListener('click', async () => {
    cancelBtn.disabled = true;
    cancelMsg.textContent = 'Cancelling…';
    try {
      const j = await cancelJob(job.id);
      if (j?.state) job = j;
      cancelMsg.textContent = 'Cancel requested.';
      await refreshJob();
      clearTimeout(pollTimer);
      if (!isTerminal(job.state)) pollTimer = setTimeout(poll, 1000);
    } catch (e) {
      cancelMsg.textContent = `Could not cancel: ${e.message}`;
      cancelBtn.disabled = false;
    }
  });

  return () => {
    stopped = true;
    if (zeroShotUrl) URL.revokeObjectURL(zeroShotUrl);
    stopLive();
    chart?.destroy();
    for (const p of plots) p.destroy();
  };
}
