// The only module that knows the HTTP API's shapes (architecture.md "Contracts"). Pages call these
// functions and get plain objects back; a change of shape on the server is a change here only.

/** An error answer from the API, carrying its RFC 9457 problem details. */
export class ApiError extends Error {
  constructor(status, problem) {
    super(problem.detail || problem.title || `HTTP ${status}`);
    this.status = status;
    this.problem = problem;
  }

  /**
   * Field errors as [{field, reason}]: the problem's `errors` list, or its single `field`
   * member, or none (the error then belongs to the request as a whole).
   */
  fieldErrors() {
    const p = this.problem;
    const out = [];
    if (Array.isArray(p.errors)) {
      for (const e of p.errors) {
        if (e && (e.field || e.pointer || e.name)) {
          out.push({ field: normaliseField(e.field ?? e.pointer ?? e.name), reason: e.reason ?? e.detail ?? e.message ?? p.detail ?? '' });
        }
      }
    }
    if (out.length === 0 && typeof p.field === 'string') {
      out.push({ field: normaliseField(p.field), reason: p.reason ?? p.detail ?? p.title ?? '' });
    }
    return out;
  }
}

/** "/nozzle/height_m" (JSON pointer) or "spec.nozzle.height_m" -> "nozzle.height_m". */
function normaliseField(f) {
  let s = String(f).trim();
  if (s.startsWith('#')) s = s.slice(1);
  if (s.startsWith('/')) s = s.slice(1).replaceAll('/', '.');
  if (s.startsWith('spec.')) s = s.slice(5);
  return s;
}

async function parseError(resp) {
  const type = resp.headers.get('content-type') || '';
  let problem = { title: resp.statusText, status: resp.status };
  try {
    if (type.includes('json')) {
      problem = await resp.json();
    } else {
      const text = await resp.text();
      if (text) problem.detail = text;
    }
  } catch {
    // Keep the status line: the body was not readable.
  }
  return new ApiError(resp.status, problem);
}

async function request(method, path, { json, form, signal } = {}) {
  const init = { method, headers: { Accept: 'application/json, application/problem+json' }, signal };
  if (json !== undefined) {
    init.headers['Content-Type'] = 'application/json';
    init.body = JSON.stringify(json);
  } else if (form !== undefined) {
    init.body = form;
  }
  const resp = await fetch(path, init);
  if (!resp.ok) throw await parseError(resp);
  if (resp.status === 204) return null;
  const type = resp.headers.get('content-type') || '';
  return type.includes('json') ? resp.json() : resp.text();
}

/** The list of jobs, newest first: {items, next}. `state` filters when given. */
export async function listJobs({ state, after, limit = 50, signal } = {}) {
  const q = new URLSearchParams();
  q.set('limit', String(limit));
  if (state) q.set('state', state);
  if (after) q.set('after', after);
  const body = await request('GET', `api/jobs?${q}`, { signal });
  const items = Array.isArray(body) ? body : body.items ?? body.jobs ?? [];
  let next = Array.isArray(body) ? null : body.next ?? body.next_cursor ?? null;
  // The server may give the next page as a URL; keep only its cursor.
  if (typeof next === 'string' && next.includes('after=')) {
    next = new URL(next, location.href).searchParams.get('after');
  }
  return { items: items.map(normaliseJob), next };
}

export async function getJob(id, { signal } = {}) {
  return normaliseJob(await request('GET', `api/jobs/${encodeURIComponent(id)}`, { signal }));
}

export async function cancelJob(id) {
  const body = await request('POST', `api/jobs/${encodeURIComponent(id)}/cancel`);
  return body && typeof body === 'object' ? normaliseJob(body) : null;
}

export async function getResult(id, { signal } = {}) {
  return request('GET', `api/jobs/${encodeURIComponent(id)}/result`, { signal });
}

/** The traced physical prints stored with a job, oldest first. */
export async function listPrints(id, { signal } = {}) {
  return request('GET', `api/jobs/${encodeURIComponent(id)}/prints`, { signal });
}

/** Upload a physical print's trace (a File: SVG, CSV or points JSON), fitted to `fitWidthM` when given. */
export async function uploadPrint(id, { file, fitWidthM, label }) {
  const form = new FormData();
  form.append('trace', file, file.name);
  if (fitWidthM) form.append('fit_width_m', String(fitWidthM));
  if (label) form.append('label', label);
  return request('POST', `api/jobs/${encodeURIComponent(id)}/prints`, { form });
}

export async function getPresets() {
  const body = await request('GET', 'api/presets');
  const list = Array.isArray(body) ? body : body.items ?? body.presets ?? [];
  return list.map((p) => ({
    name: p.name,
    description: p.description ?? '',
    options: normaliseOptions(p.options),
  }));
}

/** Preset options come as a list of {name, default, description} or as a {name: default} map. */
function normaliseOptions(options) {
  if (!options) return [];
  if (Array.isArray(options)) {
    return options.map((o) => ({ name: o.name, default: o.default ?? o.value, description: o.description ?? o.help ?? '' }));
  }
  return Object.entries(options).map(([name, v]) => (
    v !== null && typeof v === 'object' && !Array.isArray(v)
      ? { name, default: v.default ?? v.value, description: v.description ?? '' }
      : { name, default: v, description: '' }));
}

/**
 * Parse and normalise a target without creating a job. `target` is either a File (sent as the
 * multipart `target` part, like job creation) or a TargetSpec object; `fit` is {width_m} or null.
 * `setup` ({configuration, fluid, nozzle} of a job spec, or null) asks for printability advice
 * at that set-up: the answer's `printability` (null without a set-up).
 */
export async function previewTarget({ file, target, fit, setup, signal }) {
  let body;
  if (file) {
    const form = new FormData();
    form.append('target', file, file.name);
    if (fit?.width_m) form.append('fit_width_m', String(fit.width_m));
    if (setup) form.append('spec', JSON.stringify(setup));
    body = await request('POST', 'api/targets/preview', { form, signal });
  } else {
    const json = { target, ...(setup ?? {}) };
    if (fit) json.fit = fit;
    body = await request('POST', 'api/targets/preview', { json, signal });
  }
  return { ...normaliseTarget(body), printability: body.printability ?? null };
}

/** Create a job: multipart (target file + spec JSON) when a file is given, else plain JSON. */
export async function createJob({ file, spec }) {
  if (file) {
    const form = new FormData();
    form.append('target', file, file.name);
    form.append('spec', new Blob([JSON.stringify(spec)], { type: 'application/json' }), 'spec.json');
    return normaliseJob(await request('POST', 'api/jobs', { form }));
  }
  return normaliseJob(await request('POST', 'api/jobs', { json: spec }));
}

/** A pattern::Target (possibly wrapped as {target: ...}) as {points, bridge, width_m, height_m, length_m, warnings}. */
export function normaliseTarget(body) {
  const t = body && body.target && !body.curve ? body.target : body;
  const curve = t.curve ?? t;
  const points = toXY(curve.points_m ?? curve.points ?? []);
  const bridge = Array.isArray(curve.bridge) ? curve.bridge : [];
  const ext = extent(points);
  return {
    points,
    bridge,
    width_m: t.width_m ?? ext.w,
    height_m: t.height_m ?? ext.h,
    length_m: t.length_m ?? polylineLength(points),
    warnings: (t.warnings ?? body.warnings ?? []).map((w) => (typeof w === 'string' ? w : w.message ?? JSON.stringify(w))),
  };
}

const TERMINAL = new Set(['succeeded', 'failed', 'cancelled']);
export const isTerminal = (state) => TERMINAL.has(state);

/** Fill the fields the pages read, whatever spelling the server used. */
function normaliseJob(j) {
  if (!j || typeof j !== 'object') return j;
  const job = j.job && typeof j.job === 'object' ? j.job : j;
  const p = job.progress ?? {};
  const spec = job.spec ?? null;
  const episodes = p.episodes ?? p.episodes_total ?? job.episodes ?? spec?.training?.episodes ?? null;
  return {
    ...job,
    id: String(job.id),
    state: job.state ?? job.status ?? 'unknown',
    attempt: job.attempt ?? job.attempts ?? 0,
    max_attempts: job.max_attempts ?? null,
    created_at: job.created_at ?? null,
    started_at: job.started_at ?? null,
    finished_at: job.finished_at ?? null,
    updated_at: job.updated_at ?? null,
    error: job.error ?? job.error_message ?? null,
    progress: {
      episode: p.episode ?? p.episodes_done ?? 0,
      episodes,
      best_reward: p.best_reward ?? p.best_return ?? null,
    },
    spec,
  };
}

/** Deposited / nozzle points as [[x, y], ...] whether they came as arrays or objects. */
export function toXY(list, { xIndex = 0 } = {}) {
  if (!Array.isArray(list)) return [];
  return list.map((p) => (Array.isArray(p) ? [p[xIndex], p[xIndex + 1]] : [p.x_m ?? p.x, p.y_m ?? p.y]))
    .filter(([x, y]) => Number.isFinite(x) && Number.isFinite(y));
}

export function extent(points) {
  let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
  for (const [x, y] of points) {
    if (x < x0) x0 = x;
    if (x > x1) x1 = x;
    if (y < y0) y0 = y;
    if (y > y1) y1 = y;
  }
  if (!Number.isFinite(x0)) return { x0: 0, y0: 0, x1: 0, y1: 0, w: 0, h: 0 };
  return { x0, y0, x1, y1, w: x1 - x0, h: y1 - y0 };
}

export function polylineLength(points) {
  let s = 0;
  for (let i = 1; i < points.length; i++) s += Math.hypot(points[i][0] - points[i - 1][0], points[i][1] - points[i - 1][1]);
  return s;
}

/**
 * Follow a job's event stream (SSE). `onEvent(type, data, id)` gets each progress/state/done
 * event; the browser resends Last-Event-ID on reconnect. Returns a function that closes it.
 */
export function followEvents(id, { after, onEvent, onError }) {
  const q = after ? `?after=${encodeURIComponent(after)}` : '';
  const es = new EventSource(`api/jobs/${encodeURIComponent(id)}/events${q}`);
  let closed = false;
  const close = () => {
    closed = true;
    es.close();
  };
  const handle = (type) => (ev) => {
    let data = ev.data;
    try {
      data = JSON.parse(ev.data);
    } catch {
      // A non-JSON payload is passed on as text.
    }
    onEvent(type, data, ev.lastEventId);
    if (type === 'done') close();
  };
  for (const type of ['progress', 'state', 'done', 'metric', 'episode']) es.addEventListener(type, handle(type));
  es.onmessage = handle('message');
  es.onerror = () => {
    if (!closed && onError) onError(es.readyState);
  };
  return close;
}

/**
 * Create a study: one base spec, one varied field (`vary` = {field: [values]}). Multipart (the
 * target file, `spec` without the target, `vary`, `name`) when a file is given, else JSON.
 */
export async function createStudy({ file, spec, vary, name }) {
  if (file) {
    const form = new FormData();
    form.append('target', file, file.name);
    form.append('spec', new Blob([JSON.stringify(spec)], { type: 'application/json' }), 'spec.json');
    form.append('vary', JSON.stringify(vary));
    if (name) form.append('name', name);
    return request('POST', 'api/studies', { form });
  }
  return request('POST', 'api/studies', { json: { spec, vary, ...(name ? { name } : {}) } });
}

/** A study with its children (each with `job` normalised like a job, and `result` or null). */
export async function getStudy(id, { signal } = {}) {
  const body = await request('GET', `api/studies/${encodeURIComponent(id)}`, { signal });
  return { ...body, id: String(body.id), children: (body.children ?? []).map((c) => ({ ...c, job: normaliseJob(c.job) })) };
}

/** The studies, newest first: {items, next}. */
export async function listStudies({ after, limit = 50, signal } = {}) {
  const q = new URLSearchParams();
  q.set('limit', String(limit));
  if (after) q.set('after', after);
  const body = await request('GET', `api/studies?${q}`, { signal });
  let next = body.next ?? null;
  if (typeof next === 'string' && next.includes('after=')) next = new URL(next, location.href).searchParams.get('after');
  return { items: body.items ?? [], next };
}

/** Cancel every unfinished child of a study; the study after the call. */
export async function cancelStudy(id) {
  return request('POST', `api/studies/${encodeURIComponent(id)}/cancel`);
}
