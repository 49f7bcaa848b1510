// The jobs list: state filter, one row per job (thumbnail, state, progress, best reward, age),
// refreshed every few seconds while the page is open, "Load more" for older pages.

import { listJobs, previewTarget, ApiError } from '../api.js';
import { h, badge } from '../dom.js';
import { thumbnail } from '../svgview.js';
import { age, number, timestamp } from '../units.js';

const STATES = ['all', 'queued', 'running', 'succeeded', 'failed', 'cancelled'];
const REFRESH_MS = 2000;

// Target previews by job id, kept for the session: a job's target never changes.
const thumbCache = new Map();

function thumbFor(job) {
  const cell = h('span', { class: 'thumb-cell', 'aria-hidden': 'true' });
  const draw = (t) => cell.replaceChildren(thumbnail(t.points, t.bridge, `target of job ${job.id}`));
  const cached = thumbCache.get(job.id);
  if (cached) {
    if (cached.points) draw(cached);
    else cached.then?.((t) => t && draw(t));
    return cell;
  }
  const target = job.spec?.target;
  if (!target) return cell;
  const p = previewTarget({ target, fit: job.spec?.fit ?? null })
    .then((t) => { thumbCache.set(job.id, t); return t; })
    .catch(() => { thumbCache.set(job.id, { points: [], bridge: [] }); return null; });
  thumbCache.set(job.id, p);
  p.then((t) => t && draw(t));
  return cell;
}

function progressCell(job) {
  const { episode, episodes } = job.progress;
  if (!episodes) return h('span', {}, '—');
  const frac = Math.min(1, episode / episodes);
  return h('span', { class: 'progress-cell' },
    h('progress', { max: episodes, value: episode, 'aria-label': `job ${job.id} progress` }),
    h('span', { class: 'progress-text' }, `${episode} / ${episodes}`),
    h('span', { class: 'visually-hidden' }, ` (${Math.round(frac * 100)} %)`));
}

function row(job) {
  const link = h('a', { href: `#/jobs/${encodeURIComponent(job.id)}` }, `#${job.id}`);
  const t = job.spec?.target ?? {};
  const name = t.preset ? `preset ${t.preset}` : t.svg ? 'SVG' : t.points_m ? 'points' : '';
  const tr = h('tr', { 'data-job-id': job.id },
    h('td', { class: 'col-thumb' }, thumbFor(job)),
    h('th', { scope: 'row', class: 'col-id' }, link, name ? h('span', { class: 'muted small' }, ` ${name}`) : null,
      job.study_id !== null && job.study_id !== undefined
        ? h('a', { class: 'small study-link', href: `#/studies/${job.study_id}`, title: 'part of a study' }, ` study #${job.study_id}`)
        : null),
    h('td', { class: 'col-state' }),
    h('td', { class: 'col-progress' }),
    h('td', { class: 'col-reward num' }),
    h('td', { class: 'col-age' }, h('time', { datetime: job.created_at ?? '', title: timestamp(job.created_at) })));
  updateRow(tr, job);
  return tr;
}

/** Refresh a row's changing cells in place, so that focus and thumbnails survive a refresh. */
function updateRow(tr, job) {
  const key = JSON.stringify([job.state, job.progress]);
  if (tr.dataset.key !== key) {
    tr.dataset.key = key;
    tr.dataset.state = job.state;
    tr.querySelector('.col-state').replaceChildren(badge(job.state));
    tr.querySelector('.col-progress').replaceChildren(progressCell(job));
    // Rewards are m² (−∫|Δx| dS), shown in mm².
    const best = job.progress.best_reward;
    tr.querySelector('.col-reward').textContent = best === null || best === undefined ? '—' : number(best * 1e6, 4);
  }
  const time = tr.querySelector('time');
  const text = age(job.created_at);
  if (time.textContent !== text) time.textContent = text;
}

export async function renderJobs(main, params) {
  let state = STATES.includes(params.state) ? params.state : 'all';
  document.title = 'Jobs — ropetrick';
  const filter = h('fieldset', { class: 'state-filter' },
    h('legend', {}, 'Show'),
    STATES.map((s) => {
      const id = `filter-${s}`;
      const input = h('input', { type: 'radio', name: 'state', id, value: s, checked: s === state });
      // Filter in place (no route change), so that focus stays in the group for arrow keys.
      input.addEventListener('change', () => {
        state = s;
        history.replaceState(null, '', s === 'all' ? '#/jobs' : `#/jobs?state=${s}`);
        older = [];
        nextCursor = null;
        draw();
        clearTimeout(timer);
        refresh();
      });
      return h('span', { class: 'chip' }, input, h('label', { for: id }, s));
    }));
  const tbody = h('tbody');
  const table = h('table', { class: 'jobs-table', 'aria-describedby': 'jobs-status' },
    h('caption', { class: 'visually-hidden' }, 'Jobs, newest first'),
    h('thead', {}, h('tr', {},
      h('th', { scope: 'col', class: 'col-thumb' }, h('span', { class: 'visually-hidden' }, 'Target')),
      h('th', { scope: 'col' }, 'Job'),
      h('th', { scope: 'col' }, 'State'),
      h('th', { scope: 'col' }, 'Progress'),
      h('th', { scope: 'col', class: 'num' }, 'Best reward (mm²)'),
      h('th', { scope: 'col' }, 'Age'))),
    tbody);
  const status = h('p', { id: 'jobs-status', class: 'muted small' }, 'Loading…');
  const empty = h('p', { class: 'empty', hidden: true }, 'No jobs yet. ', h('a', { href: '#/new' }, 'Start one.'));
  const more = h('button', { type: 'button', class: 'secondary', hidden: true }, 'Load more');
  main.append(
    h('div', { class: 'page-head' }, h('h1', {}, 'Jobs'), h('a', { class: 'button', href: '#/new' }, 'New job')),
    filter, h('div', { class: 'table-wrap' }, table), empty, more, status);

  // Pages beyond the first are loaded on request and kept; the first page is re-polled.
  let older = [];
  let nextCursor = null;
  let firstPage = [];
  const rowsById = new Map();
  let stopped = false;
  let timer = null;
  const controller = new AbortController();

  const draw = () => {
    const seen = new Set();
    const jobs = [...firstPage, ...older].filter((j) => (seen.has(j.id) ? false : seen.add(j.id)));
    const shown = state === 'all' ? jobs : jobs.filter((j) => j.state === state);
    const rows = shown.map((j) => {
      let tr = rowsById.get(j.id);
      if (tr) updateRow(tr, j);
      else { tr = row(j); rowsById.set(j.id, tr); }
      return tr;
    });
    const same = rows.length === tbody.children.length && rows.every((tr, i) => tbody.children[i] === tr);
    if (!same) tbody.replaceChildren(...rows);
    empty.hidden = shown.length !== 0;
    table.hidden = shown.length === 0;
    more.hidden = !nextCursor;
  };

  // Each refresh has a number; an answer that a newer refresh (a filter change) overtook is dropped.
  let generation = 0;
  const refresh = async () => {
    const mine = ++generation;
    try {
      const page = await listJobs({ state: state === 'all' ? undefined : state, signal: controller.signal });
      if (mine !== generation) return;
      firstPage = page.items;
      if (older.length === 0) nextCursor = page.next;
      draw();
      status.textContent = `Updated ${new Date().toLocaleTimeString()} · refreshes every ${REFRESH_MS / 1000} s`;
    } catch (e) {
      if (e.name === 'AbortError' || mine !== generation) return;
      status.textContent = `Could not load jobs: ${e instanceof ApiError ? e.message : e}`;
    }
    if (!stopped) timer = setTimeout(refresh, REFRESH_MS);
  };

  more.addEventListener('click', async () => {
    more.disabled = true;
    try {
      const page = await listJobs({ state: state === 'all' ? undefined : state, after: nextCursor, signal: controller.signal });
      older = older.concat(page.items);
      nextCursor = page.next;
      draw();
    } catch (e) {
      if (e.name !== 'AbortError') status.textContent = `Could not load more: ${e.message}`;
    } finally {
      more.disabled = false;
    }
  });

  await refresh();
  return () => {
    stopped = true;
    clearTimeout(timer);
    controller.abort();
  };
}
