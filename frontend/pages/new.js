// New job: a target (dropped or chosen SVG/CSV file, or a preset), its preview at physical scale
// with size and warnings, the fluid/nozzle/training settings in human units, and submission as
// one job or, with one setting varied, as a study (one job per value). API errors are shown at
// the field they name.

import { ApiError, createJob, createStudy, getPresets, previewTarget } from '../api.js';
import { h, nextId } from '../dom.js';
import { drawPattern, runs } from '../svgview.js';
import { UNITS, toSI, fromSI, length } from '../units.js';
import { ADVANCED, CHOICES, CONFIGURATIONS, DEFAULT_DOF, DOFS, INTEGER_FIELDS, SECTIONS, setPath } from '../settings.js';

/**
 * One labelled control with its help and its error slot, keyed by spec field. `shown` is what
 * goes in the row (the control itself, or the control wrapped with its unit).
 */
function fieldRow(field, label, control, help, shown = control) {
  const errId = `err-${field}`;
  const helpId = help ? `help-${field}` : null;
  control.setAttribute('aria-describedby', [helpId, errId].filter(Boolean).join(' '));
  control.dataset.field = field;
  return h('div', { class: 'field', 'data-field-row': field },
    h('label', { for: control.id }, label),
    shown,
    help ? h('p', { class: 'help', id: helpId }, help) : null,
    h('p', { class: 'field-error', id: errId, 'data-error-for': field, role: 'alert', hidden: true }));
}

function numberInput(field, unit, defaultSi, { min, max, step }) {
  const id = `f-${field.replace(/\./g, '-')}`;
  const input = h('input', {
    type: 'number', id, name: field, inputmode: 'decimal', min, max, step,
    value: defaultSi === null ? '' : fromSI(defaultSi, unit),
    placeholder: defaultSi === null ? 'server default' : null,
  });
  input.dataset.unit = unit;
  const wrap = h('span', { class: 'with-unit' }, input, UNITS[unit].label ? h('span', { class: 'unit', 'aria-hidden': 'true' }, UNITS[unit].label) : null);
  return { input, wrap };
}

/** A number setting row from a settings.js entry; registers its input in `inputs`. */
function numberRow([field, label, unit, def, limits, help], inputs) {
  const { input, wrap } = numberInput(field, unit, def, limits);
  inputs.set(field, input);
  return fieldRow(field, label, input, help, wrap);
}

/** "inner_radius_m" -> "Inner radius". */
function optionLabel(name) {
  const words = name.replace(/_(m|rad|s)$/, '').replaceAll('_', ' ');
  return words.charAt(0).toUpperCase() + words.slice(1);
}

export async function renderNewJob(main, params = {}) {
  document.title = 'New job — ropetrick';
  const form = h('form', { class: 'new-job', novalidate: true });
  const formError = h('div', { class: 'form-error', role: 'alert', hidden: true });

  // --- target -----------------------------------------------------------------------------
  const sourceFile = h('input', { type: 'radio', name: 'source', id: 'source-file', value: 'file', checked: true });
  const sourcePreset = h('input', { type: 'radio', name: 'source', id: 'source-preset', value: 'preset' });
  // The native input stays in the page (keyboard, screen readers, tests) but is drawn by its label.
  const fileInput = h('input', { type: 'file', id: 'target-file', name: 'target', class: 'visually-hidden', accept: '.svg,.csv,image/svg+xml,text/csv' });
  const fileName = h('span', { class: 'file-name', 'aria-live': 'polite' }, 'No file chosen');
  const drop = h('div', { class: 'dropzone' },
    h('p', {}, h('strong', {}, 'Drop an SVG or CSV file here'), ' or ', h('label', { for: 'target-file', class: 'button secondary' }, 'choose a file')),
    fileInput, fileName,
    h('p', { class: 'help', id: 'help-target' }, 'SVG in its physical units (mm, or px at 96 dpi); CSV as x,y rows in metres.'));
  const fileErr = h('p', { class: 'field-error', id: 'err-target', 'data-error-for': 'target', role: 'alert', hidden: true });
  fileInput.setAttribute('aria-describedby', 'help-target err-target');
  fileInput.dataset.field = 'target';
  const fileBlock = h('div', { class: 'field target-file', 'data-field-row': 'target' },
    h('span', { class: 'label', id: 'target-file-label' }, 'Target file'), drop, fileErr);

  const presetSelect = h('select', { id: 'preset', name: 'preset' });
  const presetHelp = h('p', { class: 'help', id: 'help-preset' });
  const presetOptions = h('div', { class: 'preset-options' });
  const presetErr = h('p', { class: 'field-error', id: 'err-target.preset', 'data-error-for': 'target.preset', role: 'alert', hidden: true });
  presetSelect.setAttribute('aria-describedby', 'help-preset err-target.preset');
  presetSelect.dataset.field = 'target.preset';
  const presetBlock = h('div', { class: 'field', hidden: true, 'data-field-row': 'target.preset' },
    h('label', { for: 'preset' }, 'Preset'), presetSelect, presetHelp, presetOptions, presetErr);

  const fit = numberInput('fit.width_m', 'mm', null, { min: 0, step: 'any' });
  fit.input.placeholder = 'as drawn';
  const fitRow = fieldRow('fit.width_m', 'Fit to width', fit.input, 'Scale the target to this width; empty keeps its own size.', fit.wrap);

  const targetSection = h('fieldset', { class: 'section' },
    h('legend', {}, 'Target'),
    h('div', { class: 'segmented', role: 'radiogroup', 'aria-label': 'Target source' },
      h('span', {}, sourceFile, h('label', { for: 'source-file' }, 'File')),
      h('span', {}, sourcePreset, h('label', { for: 'source-preset' }, 'Preset'))),
    fileBlock, presetBlock, fitRow);

  // --- preview ------------------------------------------------------------------------------
  const previewBox = h('div', { class: 'preview-box', 'aria-live': 'polite' }, h('p', { class: 'muted' }, 'Choose a file or a preset to see it at its real size.'));
  const previewInfo = h('dl', { class: 'facts', hidden: true });
  const previewWarn = h('ul', { class: 'warnings', hidden: true, 'aria-label': 'Warnings' });
  const scaleNote = h('p', { class: 'help scale-note', hidden: true });
  // Printability at the nozzle height and fluid below: the coil the thread lays there (measured
  // by the simulator on the server), the expected print time; its warnings join the list.
  const printInfo = h('dl', { class: 'facts printability', hidden: true, 'data-testid': 'printability', 'aria-label': 'Printability' });
  const preview = h('section', { class: 'preview panel', 'aria-labelledby': 'preview-title' },
    h('h2', { id: 'preview-title' }, 'Preview'), previewBox, scaleNote, previewInfo, printInfo, previewWarn);

  // --- settings -----------------------------------------------------------------------------
  const configSelect = h('select', { id: 'configuration', name: 'configuration' },
    Object.entries(CONFIGURATIONS).map(([k, c]) => h('option', { value: k }, `${c.label}`)));
  const settingInputs = new Map();
  const settingSections = SECTIONS.map((sec) => {
    const rows = sec.fields.map((f) => numberRow(f, settingInputs));
    const extra = [];
    if (sec.id === 'fluid') {
      extra.push(fieldRow('configuration', 'Configuration', configSelect, 'Picks the fluid and nozzle below.'));
    }
    if (sec.id === 'nozzle') {
      const boxes = DOFS.map(([v, label]) => {
        const id = `dof-${v}`;
        return h('span', { class: 'check' }, h('input', { type: 'checkbox', id, name: 'dof', value: v, checked: DEFAULT_DOF.includes(v) }), h('label', { for: id }, `${v} — ${label}`));
      });
      extra.push(h('fieldset', { class: 'field dof', 'data-field-row': 'nozzle.dof' },
        h('legend', {}, 'Controlled axes'), h('div', { class: 'checks' }, boxes),
        h('p', { class: 'field-error', id: 'err-nozzle.dof', 'data-error-for': 'nozzle.dof', role: 'alert', hidden: true })));
    }
    if (sec.id === 'training') {
      for (const [field, label, options, def, help] of CHOICES) {
        const sel = h('select', { id: `f-${field.replace(/\./g, '-')}`, name: field }, options.map(([v, l]) => h('option', { value: v, selected: v === def }, l)));
        settingInputs.set(field, sel);
        rows.push(fieldRow(field, label, sel, help ?? ''));
      }
      const adv = ADVANCED.map((f) => numberRow(f, settingInputs));
      extra.push(h('details', { class: 'advanced' }, h('summary', {}, 'Advanced settings'), h('div', { class: 'grid' }, adv)));
    }
    const head = sec.id === 'fluid' ? extra.splice(0, 1) : [];
    return h('fieldset', { class: 'section' }, h('legend', {}, sec.title), head, h('div', { class: 'grid' }, rows), extra);
  });

  configSelect.addEventListener('change', () => {
    const c = CONFIGURATIONS[configSelect.value];
    for (const [field, si] of Object.entries(c.values)) {
      const input = settingInputs.get(field);
      if (input) input.value = fromSI(si, input.dataset.unit);
    }
    schedulePreview();
  });

  // --- study: one setting varied, one job per value ---------------------------------------------
  const studyOn = h('input', { type: 'checkbox', id: 'study-on', checked: params.study === '1' });
  const studyField = h('select', { id: 'study-field', 'data-field': 'vary' },
    [...SECTIONS.flatMap((sec) => sec.fields), ...ADVANCED].map(([field, label, unit]) => h('option', { value: field, 'data-unit': unit, selected: field === 'nozzle.height_m' },
      `${label}${UNITS[unit]?.label ? ` (${UNITS[unit].label})` : ''}`)),
    [...CHOICES.map(([field, label]) => [field, label]), ['configuration', 'Configuration']].map(([field, label]) => h('option', { value: field, 'data-unit': 'choice' }, `${label} (names)`)));
  const studyValues = h('input', { type: 'text', id: 'study-values', placeholder: 'e.g. 2, 4, 7, 10', 'aria-describedby': 'help-study-values err-vary', 'data-field': 'vary' });
  const studyName = h('input', { type: 'text', id: 'study-name', maxlength: 200, placeholder: 'optional' });
  const studyHelp = h('p', { class: 'help', id: 'help-study-values' });
  const studyBody = h('div', { class: 'grid', hidden: !studyOn.checked },
    fieldRow('vary.field', 'Setting to vary', studyField, 'The rest of the form is the same for every job.'),
    h('div', { class: 'field', 'data-field-row': 'vary' },
      h('label', { for: 'study-values' }, 'Values'), studyValues, studyHelp,
      h('p', { class: 'field-error', id: 'err-vary', 'data-error-for': 'vary', role: 'alert', hidden: true })),
    fieldRow('name', 'Study name', studyName, ''));
  const studySection = h('fieldset', { class: 'section', id: 'study-section' },
    h('legend', {}, 'Study'),
    h('p', { class: 'check' }, studyOn, h('label', { for: 'study-on' }, 'Vary one setting: one job per value, compared side by side (the paper\'s Fig. 3)')),
    studyBody);
  const describeStudy = () => {
    const opt = studyField.selectedOptions[0];
    const unit = opt?.dataset.unit;
    studyHelp.textContent = unit === 'choice'
      ? 'Comma-separated names, e.g. vracer, refine.'
      : `Comma-separated numbers${UNITS[unit]?.label ? ` in ${UNITS[unit].label}` : ''}; 2 to 24 values. This field's own input above is ignored.`;
  };
  describeStudy();

  const submit = h('button', { type: 'submit', class: 'primary', id: 'submit-job' }, studyOn.checked ? 'Start study' : 'Start job');
  studyField.addEventListener('change', describeStudy);
  studyOn.addEventListener('change', () => {
    studyBody.hidden = !studyOn.checked;
    submit.textContent = studyOn.checked ? 'Start study' : 'Start job';
  });
  const submitStatus = h('span', { class: 'muted', 'aria-live': 'polite' });
  // The preview follows the target in the document (so it sits under it at phone width); on a
  // wide screen the grid puts it in its own column beside the settings.
  form.append(formError, targetSection, preview, ...settingSections, studySection, h('div', { class: 'actions' }, submit, submitStatus));

  main.append(h('div', { class: 'page-head' }, h('h1', {}, 'New job')), form);

  // --- behaviour ----------------------------------------------------------------------------
  let file = null;
  let presets = [];
  let previewCtl = null;
  let previewTimer = null;

  const clearErrors = () => {
    formError.hidden = true;
    formError.replaceChildren();
    for (const el of form.querySelectorAll('[data-error-for]')) { el.hidden = true; el.textContent = ''; }
    for (const el of form.querySelectorAll('[aria-invalid]')) el.removeAttribute('aria-invalid');
  };

  /** Show one message at the field it names (or the closest parent field shown), else at the top. */
  const showFieldError = (field, message) => {
    let f = field;
    const aboutTarget = f === 'target' || f.startsWith('target.') || f === 'file' || f === 'svg';
    if (aboutTarget && !form.querySelector(`[data-error-for="${CSS.escape(f)}"]:not([hidden] *)`)) {
      // The target's own error slot is the file field or the preset field, whichever is shown.
      f = source() === 'preset' ? 'target.preset' : 'target';
    }
    while (f && !form.querySelector(`[data-error-for="${CSS.escape(f)}"]`)) f = f.includes('.') ? f.slice(0, f.lastIndexOf('.')) : '';
    const slot = f ? form.querySelector(`[data-error-for="${CSS.escape(f)}"]`) : null;
    if (!slot) {
      formError.hidden = false;
      formError.append(h('p', {}, field ? `${field}: ${message}` : message));
      return null;
    }
    slot.hidden = false;
    slot.textContent = slot.textContent ? `${slot.textContent} ${message}` : message;
    // An error inside the closed "Advanced" panel must be seen.
    const details = slot.closest('details');
    if (details) details.open = true;
    const control = form.querySelector(`[data-field="${CSS.escape(f)}"]`);
    if (control) control.setAttribute('aria-invalid', 'true');
    return control;
  };

  /** Route an API error to its fields; returns the first control to focus. */
  const showApiError = (err, { fileSent }) => {
    if (!(err instanceof ApiError)) {
      formError.hidden = false;
      formError.append(h('p', {}, `Request failed: ${err.message ?? err}`));
      return null;
    }
    let fields = err.fieldErrors();
    if (fields.length === 0 && fileSent) {
      // A refused upload that names no field is about the file itself.
      fields = [{ field: 'target', reason: err.message }];
    }
    if (fields.length === 0) {
      formError.hidden = false;
      formError.append(h('p', {}, err.problem.title && err.problem.detail ? `${err.problem.title}: ${err.problem.detail}` : err.message));
      return null;
    }
    let first = null;
    for (const { field, reason } of fields) {
      const c = showFieldError(field, reason || err.message);
      first ??= c;
    }
    return first;
  };

  const source = () => (sourcePreset.checked ? 'preset' : 'file');

  const presetTarget = () => {
    const p = presets.find((x) => x.name === presetSelect.value);
    const target = { preset: presetSelect.value };
    if (p) {
      for (const o of p.options) {
        const input = presetOptions.querySelector(`[name="preset-opt-${CSS.escape(o.name)}"]`);
        if (!input) continue;
        if (input.type === 'checkbox') target[o.name] = input.checked;
        else if (input.type === 'number') {
          if (input.value !== '') target[o.name] = input.dataset.unit ? toSI(Number(input.value), input.dataset.unit) : Number(input.value);
        }
        else if (input.value !== '') target[o.name] = input.value;
      }
    }
    return target;
  };

  const fitValue = () => (fit.input.value === '' ? null : { width_m: toSI(Number(fit.input.value), 'mm') });

  const drawPreview = (t) => {
    previewBox.replaceChildren(drawPattern([{ points: t.points, bridge: t.bridge, className: 'target', startMarker: true }], { label: `Target preview, ${Math.round(t.width_m * 1e3)} by ${Math.round(t.height_m * 1e3)} mm` }));
    previewInfo.hidden = false;
    previewInfo.replaceChildren(
      h('dt', {}, 'Size'), h('dd', { 'data-testid': 'preview-size' }, `${(t.width_m * 1e3).toFixed(1)} × ${(t.height_m * 1e3).toFixed(1)} mm`),
      h('dt', {}, 'Length'), h('dd', {}, length(t.length_m)),
      h('dt', {}, 'Points'), h('dd', {}, String(t.points.length)),
      h('dt', {}, 'Bridges'), h('dd', {}, String(runs(t.points, t.bridge).filter((r) => r.bridge).length)));
    const advice = t.printability;
    printInfo.hidden = !advice;
    if (advice) {
      const at = `at ${(advice.height_m * 100).toFixed(1)} cm`;
      printInfo.replaceChildren(
        h('dt', {}, `Coil radius ${at}`), h('dd', { 'data-testid': 'coil-radius' }, advice.thread ? `${(advice.thread.coil_radius_m * 1e3).toFixed(2)} mm${advice.thread.coiling ? '' : ' (folds)'}` : 'not measured'),
        h('dt', {}, `Laying speed ${at}`), h('dd', {}, advice.thread ? `${(advice.thread.laying_speed_m_s * 100).toFixed(2)} cm/s` : '—'),
        h('dt', {}, 'Smallest feature'), h('dd', {}, advice.features.narrowest_gap_m != null || advice.features.smallest_radius_m != null
          ? `${(Math.min(advice.features.narrowest_gap_m ?? Infinity, advice.features.smallest_radius_m ?? Infinity) * 1e3).toFixed(2)} mm` : 'none'),
        h('dt', {}, 'Expected print time'), h('dd', { 'data-testid': 'print-time' }, advice.expected_print_time_s != null ? `${advice.expected_print_time_s.toFixed(0)} s` : '—'),
        h('dt', {}, 'Printable'), h('dd', { 'data-testid': 'printable' }, advice.warnings.length === 0 ? 'yes, no warning' : `${advice.warnings.length} warning${advice.warnings.length > 1 ? 's' : ''} below (Start still works)`));
    }
    previewWarn.hidden = t.warnings.length === 0;
    previewWarn.replaceChildren(...t.warnings.map((w) => h('li', {}, w)));
    requestAnimationFrame(() => {
      const svg = previewBox.querySelector('svg');
      if (!svg) return;
      const shown = svg.getBoundingClientRect().width;
      const physical = svg.width.baseVal.value; // px for the mm attribute
      scaleNote.hidden = false;
      scaleNote.textContent = physical > 0 && shown < physical * 0.99
        ? `Shown at ${Math.round((shown / physical) * 100)} % of real size to fit the screen.`
        : 'Shown at real size (1 mm = 1 mm on a 96 dpi screen). Dashed segments are bridges between strokes.';
    });
  };

  const runPreview = async () => {
    previewCtl?.abort();
    previewCtl = new AbortController();
    for (const f of ['target', 'target.preset', 'fit.width_m']) {
      const slot = form.querySelector(`[data-error-for="${CSS.escape(f)}"]`);
      if (slot) { slot.hidden = true; slot.textContent = ''; }
      form.querySelector(`[data-field="${CSS.escape(f)}"]`)?.removeAttribute('aria-invalid');
    }
    const useFile = source() === 'file';
    if (useFile && !file) return;
    previewBox.classList.add('busy');
    const ask = (setup) => (useFile
      ? previewTarget({ file, fit: fitValue(), setup, signal: previewCtl.signal })
      : previewTarget({ target: presetTarget(), fit: fitValue(), setup, signal: previewCtl.signal }));
    try {
      let t;
      try {
        t = await ask(adviceSetup());
      } catch (e) {
        // A setting the advice cannot use is shown at its field; the target still previews.
        const setting = e instanceof ApiError && e.fieldErrors().some(({ field }) => /^(spec\.)?(nozzle|fluid|configuration)/.test(field ?? ''));
        if (!setting) throw e;
        for (const { field, reason } of e.fieldErrors()) showFieldError(field.replace(/^spec\./, ''), reason);
        t = await ask(null);
      }
      drawPreview(t);
    } catch (e) {
      if (e.name === 'AbortError') return;
      previewBox.replaceChildren(h('p', { class: 'muted' }, 'No preview: see the message at the target.'));
      previewInfo.hidden = true;
      printInfo.hidden = true;
      previewWarn.hidden = true;
      scaleNote.hidden = true;
      showApiError(e, { fileSent: useFile });
    } finally {
      previewBox.classList.remove('busy');
    }
  };
  const schedulePreview = () => { clearTimeout(previewTimer); previewTimer = setTimeout(runPreview, 250); };
  /** The spec's set-up for the printability advice: configuration, fluid and nozzle as entered. */
  const adviceSetup = () => {
    const { spec } = buildSpec();
    return { configuration: spec.configuration, fluid: spec.fluid ?? {}, nozzle: spec.nozzle ?? {} };
  };

  const setFile = (f) => {
    file = f;
    fileName.textContent = f ? `${f.name} (${f.size < 1024 ? `${f.size} B` : `${Math.round(f.size / 1024)} kB`})` : 'No file chosen';
    if (f) { sourceFile.checked = true; syncSource(); }
    runPreview();
  };
  fileInput.addEventListener('change', () => setFile(fileInput.files[0] ?? null));
  drop.addEventListener('dragover', (e) => { e.preventDefault(); drop.classList.add('over'); });
  drop.addEventListener('dragleave', () => drop.classList.remove('over'));
  drop.addEventListener('drop', (e) => {
    e.preventDefault();
    drop.classList.remove('over');
    const f = e.dataTransfer?.files?.[0];
    if (f) setFile(f);
  });

  const syncSource = () => {
    const preset = source() === 'preset';
    fileBlock.hidden = preset;
    presetBlock.hidden = !preset;
    previewBox.replaceChildren(h('p', { class: 'muted' }, preset ? 'Loading preview…' : 'Choose a file to see it at its real size.'));
    previewInfo.hidden = true; printInfo.hidden = true; previewWarn.hidden = true; scaleNote.hidden = true;
    if (preset || file) runPreview();
  };
  sourceFile.addEventListener('change', syncSource);
  sourcePreset.addEventListener('change', syncSource);
  fit.input.addEventListener('input', schedulePreview);
  // The advice depends on the fluid and the nozzle: ask again when they change.
  for (const [field, input] of settingInputs) {
    if (field.startsWith('nozzle.') || field.startsWith('fluid.')) input.addEventListener('input', schedulePreview);
  }

  const renderPresetOptions = () => {
    const p = presets.find((x) => x.name === presetSelect.value);
    presetHelp.textContent = p?.description ?? '';
    presetOptions.replaceChildren(...(p?.options ?? []).map((o) => {
      const id = nextId('preset-opt');
      let input;
      if (typeof o.default === 'boolean') input = h('input', { type: 'checkbox', id, name: `preset-opt-${o.name}`, checked: o.default });
      else if (typeof o.default === 'number' && o.name.endsWith('_m')) {
        // Lengths are metres in the spec and millimetres on screen.
        input = h('input', { type: 'number', id, name: `preset-opt-${o.name}`, value: fromSI(o.default, 'mm'), step: 'any' });
        input.dataset.unit = 'mm';
      } else if (typeof o.default === 'number') input = h('input', { type: 'number', id, name: `preset-opt-${o.name}`, value: o.default, step: 'any' });
      else input = h('input', { type: 'text', id, name: `preset-opt-${o.name}`, value: o.default ?? '' });
      input.dataset.field = `target.${o.name}`;
      input.addEventListener('input', schedulePreview);
      const errId = `err-target.${o.name}`;
      input.setAttribute('aria-describedby', errId);
      return h('div', { class: 'field', 'data-field-row': `target.${o.name}` },
        h('label', { for: id }, optionLabel(o.name)),
        input.dataset.unit ? h('span', { class: 'with-unit' }, input, h('span', { class: 'unit', 'aria-hidden': 'true' }, 'mm')) : input,
        o.description ? h('p', { class: 'help' }, o.description.replace(/, m$/, '')) : null,
        h('p', { class: 'field-error', id: errId, 'data-error-for': `target.${o.name}`, role: 'alert', hidden: true }));
    }));
  };
  presetSelect.addEventListener('change', () => { renderPresetOptions(); runPreview(); });

  try {
    presets = await getPresets();
    presetSelect.replaceChildren(...presets.map((p) => h('option', { value: p.name }, p.name)));
    renderPresetOptions();
  } catch (e) {
    presetSelect.replaceChildren(h('option', { value: '' }, 'presets unavailable'));
    presetHelp.textContent = `Could not load presets: ${e.message}`;
  }

  const buildSpec = () => {
    const spec = { spec_version: 1, configuration: configSelect.value };
    const problems = [];
    for (const [field, input] of settingInputs) {
      if (input.tagName === 'SELECT') {
        // an empty choice leaves the field to the server's default
        if (input.value !== '') setPath(spec, field, input.value);
        continue;
      }
      if (input.value === '') {
        if (!input.placeholder) problems.push([field, 'Enter a number.']);
        continue;
      }
      const v = Number(input.value);
      if (!Number.isFinite(v)) { problems.push([field, 'Enter a number.']); continue; }
      setPath(spec, field, INTEGER_FIELDS.has(field) ? Math.round(v) : toSI(v, input.dataset.unit));
    }
    spec.nozzle.dof = [...form.querySelectorAll('input[name="dof"]:checked')].map((c) => c.value);
    const f = fitValue();
    if (f) spec.fit = f;
    if (source() === 'preset') spec.target = presetTarget();
    else if (!file) problems.push(['target', 'Choose or drop an SVG or CSV file, or pick a preset.']);
    return { spec, problems };
  };

  /** {vary: {field: [SI values]}} from the study inputs, or {problem}. */
  const studyVary = () => {
    const field = studyField.value;
    const unit = studyField.selectedOptions[0]?.dataset.unit;
    const parts = studyValues.value.split(',').map((v) => v.trim()).filter(Boolean);
    if (parts.length < 2) return { problem: 'Enter at least two values, separated by commas.' };
    if (unit === 'choice') return { vary: { [field]: parts } };
    const values = [];
    for (const p of parts) {
      const v = Number(p);
      if (!Number.isFinite(v)) return { problem: `${p} is not a number.` };
      values.push(INTEGER_FIELDS.has(field) ? Math.round(v) : toSI(v, unit));
    }
    return { vary: { [field]: values } };
  };

  form.addEventListener('submit', async (e) => {
    e.preventDefault();
    clearErrors();
    const { spec, problems } = buildSpec();
    if (problems.length) {
      let first = null;
      for (const [field, msg] of problems) first ??= showFieldError(field, msg);
      first?.focus();
      return;
    }
    const vary = studyOn.checked ? studyVary() : null;
    if (vary?.problem) {
      showFieldError('vary', vary.problem)?.focus();
      return;
    }
    submit.disabled = true;
    submitStatus.textContent = 'Submitting…';
    const useFile = source() === 'file';
    try {
      if (vary) {
        const study = await createStudy({ file: useFile ? file : null, spec, vary: vary.vary, name: studyName.value.trim() });
        submitStatus.textContent = `Study ${study.id} queued.`;
        location.hash = `#/studies/${encodeURIComponent(study.id)}`;
        return;
      }
      const job = await createJob({ file: useFile ? file : null, spec });
      submitStatus.textContent = `Job ${job.id} queued.`;
      location.hash = `#/jobs/${encodeURIComponent(job.id)}`;
    } catch (err) {
      submitStatus.textContent = '';
      const first = showApiError(err, { fileSent: useFile });
      (first ?? formError).focus?.();
      if (!first) formError.setAttribute('tabindex', '-1');
    } finally {
      submit.disabled = false;
    }
  });

  return () => { previewCtl?.abort(); clearTimeout(previewTimer); };
}
