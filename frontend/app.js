// Hash router: #/jobs (list), #/new (new job or study), #/jobs/<id> (one job), #/studies (list),
// #/studies/<id> (one study). Each page module exports
// render(main, params) and returns a cleanup function that stops its timers and streams.

import { renderJobs } from './pages/jobs.js';
import { renderNewJob } from './pages/new.js';
import { renderJob } from './pages/job.js';
import { renderStudies, renderStudy } from './pages/study.js';
import { h } from './dom.js';

const main = document.getElementById('main');
let cleanup = null;

function parseRoute() {
  const raw = location.hash.replace(/^#\/?/, '');
  const [path, query = ''] = raw.split('?');
  const parts = path.split('/').filter(Boolean).map(decodeURIComponent);
  const params = Object.fromEntries(new URLSearchParams(query));
  if (parts.length === 0 || (parts[0] === 'jobs' && parts.length === 1)) return { page: 'jobs', params };
  if (parts[0] === 'new') return { page: 'new', params };
  if (parts[0] === 'jobs' && parts.length === 2) return { page: 'job', params: { ...params, id: parts[1] } };
  if (parts[0] === 'studies' && parts.length === 1) return { page: 'studies', params };
  if (parts[0] === 'studies' && parts.length === 2) return { page: 'study', params: { ...params, id: parts[1] } };
  return { page: 'missing', params };
}

async function route() {
  if (cleanup) {
    try { cleanup(); } catch (e) { console.warn('cleanup failed', e); }
    cleanup = null;
  }
  const { page, params } = parseRoute();
  for (const a of document.querySelectorAll('[data-nav]')) {
    const section = { job: 'jobs', study: 'studies' }[page] ?? page;
    if (a.dataset.nav === section) a.setAttribute('aria-current', 'page');
    else a.removeAttribute('aria-current');
  }
  main.replaceChildren();
  main.dataset.page = page;
  const pages = { jobs: renderJobs, new: renderNewJob, job: renderJob, studies: renderStudies, study: renderStudy };
  if (!pages[page]) {
    document.title = 'Not found — ropetrick';
    main.append(h('h1', {}, 'Not found'), h('p', {}, 'No such page. ', h('a', { href: '#/jobs' }, 'See the jobs.')));
    return;
  }
  cleanup = await pages[page](main, params);
}

window.addEventListener('hashchange', () => {
  route().then(() => {
    // Move focus to the new page so keyboard and screen-reader users start at its top.
    const heading = main.querySelector('h1');
    if (heading) { heading.setAttribute('tabindex', '-1'); heading.focus({ preventScroll: false }); }
  });
});
route();
