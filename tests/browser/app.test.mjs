// Browser tests of the ropetrick app against the real `ropetrick serve` (started by run.sh, which
// passes BASE_URL): Debian's Chromium driven by playwright-core, node's own test runner.
//
// What they check: a malformed SVG is refused at the file field with the API's message and
// queues nothing; an SVG uploaded through the page trains to succeeded with the reward curve and
// the overlay drawn, the delivered controller named with its composite score, a G-code link per
// controller of the result, and its G-code downloads and parses; Cancel works from the page; no page
// logs a console error; every page is photographed at desktop and phone width.

import { test, before, after } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import path from 'node:path';
import { chromium } from 'playwright-core';
import { parseGcode, checkGcode, bedFromComments } from './gcode-check.mjs';

const BASE_URL = process.env.BASE_URL;
const SHOTS = process.env.BROWSER_SHOTS_DIR ?? path.resolve('target-browser-shots');
const CHROMIUM = process.env.CHROMIUM ?? '/usr/bin/chromium';
const DESKTOP = { width: 1280, height: 800 };
const PHONE = { width: 390, height: 844 };
// Training a tiny job on 2 cores: the stabilisation, 2 episodes, the evaluation and baselines.
const JOB_TIMEOUT_MS = 180_000;

if (!BASE_URL) throw new Error('BASE_URL is not set: run tests/browser/run.sh');

// A 12 mm stroke with a kink: small, so that its episodes are short.
const GOOD_SVG = `<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="14mm" height="6mm" viewBox="0 0 14 6">
  <path d="M 1 3 L 7 4 L 13 3" fill="none" stroke="black"/>
</svg>`;
// A plotter-style hatching, 40 mm wide, its rows 1.5 mm apart: finer than the 1.7 mm coil the
// reference oil lays at 5 cm (issue "Before, around and after the print").
const HATCH_SVG = `<?xml version="1.0"?>
<svg xmlns="http://www.w3.org/2000/svg" width="42mm" height="14mm" viewBox="0 0 42 14">
  <path d="M 1 1 H 41 V 2.5 H 1 V 4 H 41 V 5.5 H 1 V 7 H 41 V 8.5 H 1 V 10 H 41" fill="none" stroke="black"/>
</svg>`;
const BAD_SVG = '<svg xmlns="http://www.w3.org/2000/svg" width="10mm"><path d="M 0 0 L 5 5"';

let browser;
fs.mkdirSync(SHOTS, { recursive: true });

before(async () => {
  browser = await chromium.launch({
    executablePath: CHROMIUM,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--no-first-run'],
  });
});

after(async () => {
  await browser?.close();
});

/**
 * A page that records console errors and uncaught exceptions. `allowFailedLoad(pred)` accepts
 * Chromium's "Failed to load resource" message for responses the test provoked on purpose
 * (pred gets the response); any other error fails the test in `assertClean`.
 */
async function openPage(viewport = DESKTOP) {
  const context = await browser.newContext({ viewport, acceptDownloads: true });
  const page = await context.newPage();
  const errors = [];
  const provoked = [];
  const foreign = [];
  page.on('request', (r) => {
    const u = new URL(r.url());
    if (!['data:', 'blob:'].includes(u.protocol) && u.origin !== new URL(BASE_URL).origin) foreign.push(r.url());
  });
  let allow = () => false;
  page.on('response', (r) => {
    if (r.status() >= 400 && allow(r)) provoked.push(r.url());
  });
  page.on('console', (msg) => {
    if (msg.type() !== 'error') return;
    const url = msg.location()?.url ?? '';
    if (/^Failed to load resource/.test(msg.text()) && provoked.includes(url)) return;
    errors.push(`console error: ${msg.text()} (${url})`);
  });
  page.on('pageerror', (e) => errors.push(`uncaught: ${e.stack ?? e}`));
  return {
    page,
    errors,
    allowFailedLoad(pred) { allow = pred; },
    assertClean() {
      assert.deepEqual(errors, [], 'the page logged errors');
      assert.deepEqual(foreign, [], 'the page fetched from somewhere other than the ropetrick server');
    },
    close: () => context.close(),
  };
}

async function shot(page, name) {
  await page.screenshot({ path: path.join(SHOTS, `${name}.png`), fullPage: true });
}

async function api(pathname, init) {
  const r = await fetch(new URL(pathname, BASE_URL), init);
  const body = (r.headers.get('content-type') ?? '').includes('json') ? await r.json() : await r.text();
  return { status: r.status, body, headers: r.headers };
}

/** Every job the API lists, following the cursor. */
async function allJobs() {
  const jobs = [];
  let after = null;
  for (let i = 0; i < 100; i++) {
    const q = new URLSearchParams({ limit: '100' });
    if (after) q.set('after', after);
    const { status, body } = await api(`api/jobs?${q}`);
    assert.equal(status, 200);
    const items = Array.isArray(body) ? body : body.items;
    jobs.push(...items);
    let next = Array.isArray(body) ? null : body.next;
    if (!next) break;
    after = next.includes('after=') ? new URL(next, BASE_URL).searchParams.get('after') : next;
  }
  return jobs;
}

async function waitForState(page, states, timeout) {
  await page.waitForFunction((s) => {
    const b = document.querySelector('h1 .badge');
    return b && s.includes(b.dataset.state);
  }, states, { timeout, polling: 250 });
  return page.$eval('h1 .badge', (b) => b.dataset.state);
}

test('the G-code checker itself: finds a missing G21, a G1 without Y and a move off the bed', () => {
  const good = checkGcode(parseGcode('; bbox_mm: MINX=1 MAXX=10 MINY=1 MAXY=10 MINZ=0 MAXZ=5\nG21 ; mm\nG90\nG0 Z5\nG0 X1 Y1\nG1 E0.01 F6 ; prime\nG1 X2.5 Y3 Z5 F600\nG1 X10 Y10 Z5'), { defaultBedMm: [20, 20, 10] });
  assert.deepEqual(good.problems, []);
  assert.equal(good.moves, 2);
  assert.equal(good.extrudeOnly, 1);
  const bad = checkGcode(parseGcode('G90\nG1 X2\nG1 X30 Y1\nG1 X1 Y1 Z-1'), { defaultBedMm: [20, 20, 10] });
  assert.equal(bad.problems.length, 4, bad.problems.join('; '));
  assert.equal(checkGcode(parseGcode('; bbox_mm: MINX=0 MAXX=5 MINY=0 MAXY=5\nG21\nG90\nG1 X6 Y1')).problems.length, 1);
  assert.deepEqual(bedFromComments(parseGcode('; bed: 220 x 230 mm\nG21')), [220, 230]);
});

test('every page loads without console errors or foreign requests, at desktop and phone width', async () => {
  for (const [label, viewport] of [['desktop', DESKTOP], ['phone', PHONE]]) {
    const p = await openPage(viewport);
    await p.page.goto(BASE_URL);
    await p.page.waitForSelector('h1');
    assert.equal(await p.page.textContent('h1'), 'Jobs');
    await p.page.goto(`${BASE_URL}#/new`);
    await p.page.waitForSelector('#preset option[value]', { state: 'attached' });
    // Every control of the form has a label (or an accessible name).
    const unlabelled = await p.page.$$eval('form input:not([type=hidden]), form select', (els) => els
      .filter((el) => !(el.labels?.length || el.getAttribute('aria-label') || el.getAttribute('aria-labelledby')))
      .map((el) => el.id || el.name));
    assert.deepEqual(unlabelled, [], 'controls without a label');
    // A preset shows its preview at physical scale, with its size in mm.
    await p.page.check('#source-preset');
    await p.page.waitForSelector('.preview-box svg.pattern');
    const widthAttr = await p.page.$eval('.preview-box svg.pattern', (s) => s.getAttribute('width'));
    assert.match(widthAttr, /mm$/, 'the preview is sized in mm');
    assert.match(await p.page.textContent('[data-testid=preview-size]'), /^\d+(\.\d)? × \d+(\.\d)? mm$/);
    await shot(p.page, `${label}-new-job-preset`);
    await p.page.goto(`${BASE_URL}#/nowhere`);
    await p.page.waitForSelector('h1');
    assert.equal(await p.page.textContent('h1'), 'Not found');
    p.assertClean();
    await p.close();
  }
});

test('keyboard: the main navigation and the state filter work without a mouse', async () => {
  const p = await openPage(DESKTOP);
  await p.page.goto(BASE_URL);
  await p.page.waitForSelector('h1');
  // Tab past the skip link and the brand to "New job", press Enter.
  await p.page.keyboard.press('Tab');
  assert.equal(await p.page.evaluate(() => document.activeElement.textContent.trim()), 'Skip to content');
  let guard = 0;
  while (guard++ < 10 && (await p.page.evaluate(() => document.activeElement.textContent.trim())) !== 'New job') {
    await p.page.keyboard.press('Tab');
  }
  await p.page.keyboard.press('Enter');
  await p.page.waitForFunction(() => location.hash === '#/new');
  await p.page.waitForSelector('#target-file');
  // The file chooser is reachable by Tab (the native input, drawn by its label).
  await p.page.focus('#source-file');
  await p.page.keyboard.press('Tab');
  assert.equal(await p.page.evaluate(() => document.activeElement.id), 'target-file');
  // State filter: arrow keys move the selection, the list follows, focus stays in the group.
  await p.page.goto(BASE_URL);
  await p.page.waitForSelector('#filter-all');
  await p.page.focus('#filter-all');
  await p.page.keyboard.press('ArrowRight');
  await p.page.waitForFunction(() => location.hash === '#/jobs?state=queued');
  assert.equal(await p.page.evaluate(() => document.activeElement.id), 'filter-queued');
  await p.page.keyboard.press('ArrowRight');
  await p.page.waitForFunction(() => location.hash === '#/jobs?state=running');
  assert.equal(await p.page.evaluate(() => document.activeElement.id), 'filter-running');
  p.assertClean();
  await p.close();
});

test('a malformed SVG shows the API\'s message at the file field and queues nothing', async () => {
  const before = (await allJobs()).length;
  for (const [label, viewport] of [['desktop', DESKTOP], ['phone', PHONE]]) {
    const p = await openPage(viewport);
    // The preview and the submission of the bad file answer 4xx on purpose.
    p.allowFailedLoad((r) => /api\/(targets\/preview|jobs)$/.test(new URL(r.url()).pathname));
    await p.page.goto(`${BASE_URL}#/new`);
    await p.page.waitForSelector('#target-file');
    await p.page.setInputFiles('#target-file', { name: 'broken.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(BAD_SVG) });
    await p.page.waitForSelector('[data-error-for="target"]:not([hidden])');
    const [resp] = await Promise.all([
      p.page.waitForResponse((r) => r.url().endsWith('/api/jobs') && r.request().method() === 'POST'),
      p.page.click('#submit-job'),
    ]);
    assert.ok(resp.status() >= 400 && resp.status() < 500, `expected a 4xx, got ${resp.status()}`);
    assert.match(resp.headers()['content-type'] ?? '', /application\/problem\+json/);
    const problem = await resp.json();
    const reasons = (problem.errors ?? []).map((e) => e.reason).filter(Boolean);
    const expected = reasons.length ? reasons : [problem.detail];
    await p.page.waitForFunction(() => document.querySelector('[data-error-for="target"]')?.textContent.length > 0);
    const shown = await p.page.textContent('[data-error-for="target"]');
    for (const reason of expected) assert.ok(shown.includes(reason), `"${shown}" does not include the API's "${reason}"`);
    assert.equal(await p.page.getAttribute('#target-file', 'aria-invalid'), 'true');
    await shot(p.page, `${label}-new-job-malformed-svg`);
    p.assertClean();
    await p.close();
  }
  assert.equal((await allJobs()).length, before, 'a refused upload queued a job');
});

test('the new-job page advises on printability: cells finer than the coil are named, with a height that works', async () => {
  const p = await openPage(DESKTOP);
  await p.page.goto(`${BASE_URL}#/new`);
  await p.page.waitForSelector('#target-file');
  await p.page.setInputFiles('#target-file', { name: 'hatch.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(HATCH_SVG) });
  await p.page.waitForSelector('[data-testid=printability]:not([hidden])');
  assert.match(await p.page.textContent('[data-testid=coil-radius]'), /^1\.\d\d mm$/);
  assert.match(await p.page.textContent('[data-testid=printable]'), /warning/);
  const warnings = await p.page.textContent('ul.warnings');
  assert.match(warnings, /1\.5 mm across/, 'names the gap');
  assert.match(warnings, /lower the nozzle to \d+(\.\d)? cm/, 'suggests a height');
  await shot(p.page, 'desktop-new-job-printability-warning');
  // At the height it suggests, the same drawing has no printability warning.
  const suggested = /lower the nozzle to (\d+(?:\.\d)?) cm/.exec(warnings)[1];
  await p.page.fill('#f-nozzle-height_m', suggested);
  await p.page.waitForFunction(() => /no warning/.test(document.querySelector('[data-testid=printable]')?.textContent ?? ''), null, { timeout: 20_000 });
  await shot(p.page, 'desktop-new-job-printability-ok');
  p.assertClean();
  await p.close();
});

let succeededJobId = null;

test('an SVG uploaded through the page trains to succeeded; curve, overlay and G-code', { timeout: JOB_TIMEOUT_MS + 60_000 }, async () => {
  const p = await openPage(DESKTOP);
  await p.page.goto(`${BASE_URL}#/new`);
  await p.page.waitForSelector('#target-file');
  await p.page.setInputFiles('#target-file', { name: 'kink.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(GOOD_SVG) });
  await p.page.waitForSelector('.preview-box svg.pattern');
  assert.match(await p.page.textContent('[data-testid=preview-size]'), /^12\.0 × 1\.0 mm$/);
  await shot(p.page, 'desktop-new-job-svg');
  // A small budget: two episodes.
  await p.page.fill('#f-training-episodes', '2');
  await p.page.click('#submit-job');
  await p.page.waitForFunction(() => /^#\/jobs\/[^/]+$/.test(location.hash));
  const id = decodeURIComponent((await p.page.evaluate(() => location.hash)).split('/')[2]);
  const { body: job } = await api(`api/jobs/${encodeURIComponent(id)}`);
  assert.equal(job.spec.training.episodes, 2, 'the form sent the budget typed in');
  assert.ok(job.spec.target.svg?.includes('<svg'), 'the uploaded SVG became the target');
  await shot(p.page, 'desktop-job-started');

  const state = await waitForState(p.page, ['succeeded', 'failed', 'cancelled'], JOB_TIMEOUT_MS);
  if (state !== 'succeeded') {
    await shot(p.page, `desktop-job-${state}`);
    const err = await p.page.textContent('#main .form-error, #main .note');
    assert.fail(`job ${id} ended ${state}: ${err}`);
  }
  succeededJobId = id;

  // Reward curve: uPlot drew a canvas with at least one episode in it.
  await p.page.waitForSelector('#reward-chart canvas');
  const episodesPlotted = await p.page.$$eval('#reward-chart .u-over', (els) => els.length);
  assert.equal(episodesPlotted, 1);
  const inked = await p.page.$eval('#reward-chart canvas', (c) => {
    const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
    let n = 0;
    for (let i = 3; i < d.length; i += 4) if (d[i] > 0) n++;
    return n;
  });
  assert.ok(inked > 200, `the reward chart is blank (${inked} inked pixels)`);
  assert.equal(await p.page.$eval('#job-progress', (e) => e.value === e.max), true, 'progress is full');

  // Overlay: target, deposited thread and nozzle path, each switchable.
  // 'attached', not 'visible': a perfectly straight deposit is a polyline with a zero-height
  // bounding box, which Playwright counts as invisible; the point counts below check the drawing.
  await p.page.waitForSelector('#overlay svg [data-layer="deposited"] polyline', { state: 'attached' });
  const layerPoints = await p.page.$$eval('#overlay svg [data-layer]', (gs) => Object.fromEntries(gs.map((g) => [g.dataset.layer,
    [...g.querySelectorAll('polyline')].reduce((n, pl) => n + pl.points.numberOfItems, 0)])));
  assert.ok(layerPoints.target >= 2, 'target drawn');
  assert.ok(layerPoints.deposited >= 10, `deposited thread drawn (${layerPoints.deposited} points)`);
  assert.ok(layerPoints.nozzle >= 2, 'nozzle path drawn');

  // Noise robustness: 20 noisy replays of the delivered path overlaid, with their spread;
  // the direction of the nozzle and of the print along the print.
  await p.page.waitForSelector('#noise-overlay svg [data-layer="noisy"]', { state: 'attached' });
  const noisyLayers = await p.page.$$eval('#noise-overlay svg [data-layer="noisy"]', (gs) => gs.length);
  assert.ok(noisyLayers >= 15, `noisy replays drawn (${noisyLayers})`);
  assert.match(await p.page.textContent('[data-testid=noise-runs]'), /^\d+ scored.*σ = 5 %/);
  assert.match(await p.page.textContent('[data-testid=noise-deviation]'), /mm ± .* mm/);
  await p.page.waitForSelector('#direction-chart canvas');
  // Action density: one heat map per sampled V-RACER episode, each with its counts drawn.
  const maps = await p.page.$$eval('#action-density svg.density', (svgs) => svgs.map((s) => s.querySelectorAll('rect.cell').length));
  assert.ok(maps.length >= 2, `density maps (${maps.length})`);
  assert.ok(maps.every((cells) => cells >= 1), `every map has cells: ${maps}`);
  await p.page.$eval('#h-noise', (e) => e.scrollIntoView());
  await shot(p.page, 'desktop-job-noise-and-direction');
  await p.page.uncheck('#layer-nozzle');
  assert.equal(await p.page.$eval('#overlay svg [data-layer="nozzle"]', (g) => g.hasAttribute('hidden')), true);
  await p.page.check('#layer-nozzle');
  const rollouts = await p.page.$$eval('#rollout-select option', (os) => os.map((o) => o.value));
  assert.ok(rollouts.includes('policy') && rollouts.length >= 2, `policy and baselines offered: ${rollouts}`);
  // Whatever controllers the result holds (the policy, then every baseline) are offered.
  const { status: resultStatus, body: result } = await api(`api/jobs/${encodeURIComponent(id)}/result`);
  assert.equal(resultStatus, 200);
  const names = [result.policy?.name ?? 'policy', ...(result.baselines ?? []).map((b) => b.name)];
  assert.deepEqual(rollouts, names, 'the rollout choice lists the result\'s controllers');
  // The set-up's printability advice is kept with the result, and its warnings (none for this
  // gentle 12 mm kink) are listed under the status.
  assert.ok(result.printability?.thread?.coil_radius_m > 0, `printability kept: ${JSON.stringify(result.printability)}`);
  const shownWarnings = await p.page.$$eval('[data-testid=printability-warnings] li', (lis) => lis.map((li) => li.textContent));
  assert.deepEqual(shownWarnings, result.printability.warnings.map((w) => w.message));
  assert.equal(await p.page.$eval('[data-testid=printability-warnings]', (e) => e.hidden), shownWarnings.length === 0);
  // Metrics table: the policy and each baseline, one column each, with the composite score.
  const heads = await p.page.$$eval('#metrics-table thead th[data-controller]', (ths) => ths.map((t) => t.dataset.controller));
  assert.deepEqual(heads, names);
  const rowLabels = await p.page.$$eval('#metrics-table tbody th', (ths) => ths.map((t) => t.textContent));
  assert.ok(rowLabels.some((l) => l.startsWith('Composite score')), `a composite score row: ${rowLabels}`);

  // The delivered controller: one of the result's, named on the page with its composite score.
  const delivered = result.delivered?.controller;
  assert.ok(names.includes(delivered), `result.delivered names one of ${names}: ${JSON.stringify(result.delivered)}`);
  assert.ok(Number.isFinite(result.delivered.composite_score_m), 'the delivered composite score is a number');
  await p.page.waitForSelector('#delivered:not([hidden])');
  const deliveredText = await p.page.textContent('#delivered');
  assert.match(deliveredText, /^Delivered: .+ — composite [-0-9.e+]+ mm/);
  assert.equal(await p.page.$eval('#delivered [data-controller]', (e) => e.dataset.controller), delivered);
  assert.match(await p.page.textContent('[data-download="gcode"]'), /delivered/i, 'the main G-code says it is the delivered one');
  // A G-code link per controller, each served by the API under that controller's name.
  for (const name of names) {
    const href = await p.page.getAttribute(`[data-download="gcode-${name}"]`, 'href');
    assert.ok(href?.includes(`controller=${encodeURIComponent(name)}`), `G-code link of ${name}: ${href}`);
    const got = await api(href);
    assert.equal(got.status, 200, `G-code of ${name}: ${JSON.stringify(got.body)}`);
    assert.ok((got.headers.get('content-disposition') ?? '').includes(`-${name}.gcode`), `download name of ${name}`);
    const moves = checkGcode(parseGcode(got.body)).moves;
    assert.ok(moves >= 2, `G-code of ${name} has ${moves} G1 moves`);
  }
  await shot(p.page, 'desktop-job-succeeded');

  // G-code download through the page's link.
  const [download] = await Promise.all([p.page.waitForEvent('download'), p.page.click('[data-download="gcode"]')]);
  const file = await download.path();
  const text = fs.readFileSync(file, 'utf8');
  fs.writeFileSync(path.join(SHOTS, `job-${id}.gcode`), text);
  const report = checkGcode(parseGcode(text));
  assert.deepEqual(report.problems, [], 'G-code problems');
  assert.ok(report.moves >= 2, `G-code has ${report.moves} G1 moves`);

  // The same page at phone width.
  const phone = await openPage(PHONE);
  await phone.page.goto(`${BASE_URL}#/jobs/${encodeURIComponent(id)}`);
  await phone.page.waitForSelector('#overlay svg [data-layer="deposited"]');
  await phone.page.waitForSelector('#metrics-table');
  await shot(phone.page, 'phone-job-succeeded');
  phone.assertClean();
  await phone.close();

  p.assertClean();
  await p.close();
});

test('a traced print uploaded to the finished job is laid over the target and compared; a broken one is refused', async () => {
  assert.ok(succeededJobId, 'the upload test made a succeeded job');
  const p = await openPage(DESKTOP);
  // The broken trace is answered 422 on purpose.
  p.allowFailedLoad((r) => /\/prints$/.test(new URL(r.url()).pathname));
  await p.page.goto(`${BASE_URL}#/jobs/${succeededJobId}`);
  await p.page.waitForSelector('#print-form');
  // The same kink as the target, turned by 20° as a photographed print would be.
  const turned = GOOD_SVG.replace('<path ', '<path transform="rotate(20 7 3)" ');
  await p.page.setInputFiles('#print-file', { name: 'photo-trace.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(turned) });
  await p.page.fill('#print-label', 'bench print');
  await p.page.click('#print-upload');
  await p.page.waitForSelector('#print-overlay svg [data-layer="print"] polyline', { state: 'attached' });
  // The fit is reported against the drawing as given (which the G-code lays): the 20° turn.
  const fitText = await p.page.textContent('[data-testid=print-fit]');
  const fitMatch = /turned (-?[\d.]+)° from the drawing's orientation/.exec(fitText);
  assert.ok(fitMatch, fitText);
  assert.ok(Math.abs(Math.abs(Number(fitMatch[1])) - 20) < 1, `the trace was turned by 20°: ${fitText}`);
  const firstRow = await p.page.$$eval('#print-metrics-table tbody tr:first-child td', (tds) => tds.map((t) => t.textContent));
  assert.equal(firstRow.length, 3);
  assert.match(firstRow[0], /mm$/, `print vs target: ${firstRow}`);
  assert.ok(Number.parseFloat(firstRow[0]) < 0.1, `a copy of the target lies on it after the fit: ${firstRow}`);
  await p.page.$eval('#h-print', (e) => e.scrollIntoView());
  await shot(p.page, 'desktop-job-real-print');
  // A broken trace: the field is named, nothing is stored.
  await p.page.setInputFiles('#print-file', { name: 'broken.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(BAD_SVG) });
  await p.page.click('#print-upload');
  await p.page.waitForSelector('#print-error:not([hidden])');
  assert.match(await p.page.textContent('#print-error'), /trace/);
  const stored = await (await fetch(`${BASE_URL}api/jobs/${succeededJobId}/prints`)).json();
  assert.equal(stored.length, 1, 'the broken trace stored nothing');
  p.assertClean();
  await p.close();
});

test('a running job shows the latest deposit live and the zero-shot path; Cancel on the job page cancels it', { timeout: 150_000 }, async () => {
  // A job with a budget it will not finish before the click.
  const created = await api('api/jobs', {
    method: 'POST',
    headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ target: { preset: 'line', length_m: 0.01 }, training: { episodes: 500 } }),
  });
  assert.equal(created.status, 201, JSON.stringify(created.body));
  const id = String(created.body.id ?? created.body.job?.id);
  const p = await openPage(DESKTOP);
  await p.page.goto(`${BASE_URL}#/jobs/${encodeURIComponent(id)}`);
  await waitForState(p.page, ['queued', 'running'], 10_000);
  assert.equal(await waitForState(p.page, ['running'], 60_000), 'running');
  // While it trains, the worker's progress events bring the latest deposited pattern, drawn
  // over the target before any result exists.
  await p.page.waitForSelector('#overlay svg [data-layer="deposited"] polyline', { state: 'attached', timeout: 60_000 });
  const livePoints = await p.page.$eval('#overlay svg [data-layer="deposited"] polyline', (pl) => pl.points.numberOfItems);
  assert.ok(livePoints >= 2, `live deposit drawn (${livePoints} points)`);
  // In the target's frame: the thread starts where the target starts (drawing units are mm).
  const [t0, d0] = await p.page.$$eval('#overlay svg [data-layer] polyline', (pls) => pls.slice(0, 2).map((pl) => [pl.points[0].x, pl.points[0].y]));
  assert.ok(Math.hypot(t0[0] - d0[0], t0[1] - d0[1]) < 0.5, `live deposit starts at ${d0}, the target at ${t0} (mm)`);
  assert.match(await p.page.textContent('#overlay-note'), /^Latest deposit, live: /);
  assert.equal((await api(`api/jobs/${encodeURIComponent(id)}`)).body.state, 'running', 'drawn while the job runs');
  // A default job's first event is the pretrained writer's zero-shot path: its panel shows the
  // path's scores and offers its G-code while the job still runs.
  await p.page.waitForSelector('#zero-shot:not([hidden]) #zero-shot-gcode', { timeout: 30_000 });
  assert.match(await p.page.getAttribute('#zero-shot-gcode', 'href'), /^blob:/);
  assert.match(await p.page.textContent('#zero-shot-facts'), /Composite score\s*[0-9.]+ mm/);
  // and the dead band and smoothing its print was chosen with
  assert.match(await p.page.textContent('#zero-shot-facts'), /Dead band\s*(none|5 %|15 %|30 %)/);
  assert.match(await p.page.textContent('#zero-shot-facts'), /Smoothing\s*(none|30 %|50 %|70 %|85 %)/);
  // and whether the writer acted as trained or averaged with its mirror image
  assert.match(await p.page.textContent('#zero-shot-facts'), /Writer\s*(as trained|averaged with its mirror image)/);
  // the first look is replaced by the best of all the writer's prints
  await p.page.waitForFunction(
    () => /Search\s*the best of all the prints tried on this target/.test(document.querySelector('#zero-shot-facts')?.textContent ?? ''),
    null, { timeout: 30_000 });
  await shot(p.page, 'desktop-job-running');
  await p.page.click('#cancel-job');
  const state = await waitForState(p.page, ['cancelled', 'failed', 'succeeded'], 90_000);
  assert.equal(state, 'cancelled');
  assert.equal(await p.page.isHidden('#cancel-job'), true, 'no Cancel button on a cancelled job');
  const { body } = await api(`api/jobs/${encodeURIComponent(id)}`);
  assert.equal(body.state, 'cancelled');
  await shot(p.page, 'desktop-job-cancelled');
  p.assertClean();
  await p.close();
});

test('the jobs list shows each job with thumbnail, state, progress, best reward and age, and filters by state', async () => {
  for (const [label, viewport] of [['desktop', DESKTOP], ['phone', PHONE]]) {
    const p = await openPage(viewport);
    await p.page.goto(BASE_URL);
    await p.page.waitForSelector('.jobs-table tbody tr');
    const rows = await p.page.$$eval('.jobs-table tbody tr', (trs) => trs.map((tr) => ({
      id: tr.dataset.jobId, state: tr.dataset.state, thumb: !!tr.querySelector('.thumb-cell'), age: tr.querySelector('time')?.textContent,
    })));
    const jobs = await allJobs();
    assert.equal(rows.length, Math.min(jobs.length, 50));
    for (const r of rows) {
      assert.ok(r.thumb, `row ${r.id} has a thumbnail cell`);
      assert.match(r.age ?? '', /ago$/);
    }
    if (succeededJobId) {
      assert.equal(rows.find((r) => r.id === succeededJobId)?.state, 'succeeded');
      await p.page.waitForSelector(`tr[data-job-id="${succeededJobId}"] svg.thumb polyline`);
    }
    // Filter by state with the radio chips.
    await p.page.check('#filter-cancelled');
    await p.page.waitForFunction(() => location.hash === '#/jobs?state=cancelled');
    await p.page.waitForFunction(() => [...document.querySelectorAll('.jobs-table tbody tr')].every((tr) => tr.dataset.state === 'cancelled'));
    await p.page.check('#filter-all');
    await p.page.waitForSelector('.jobs-table tbody tr');
    await shot(p.page, `${label}-jobs`);
    p.assertClean();
    await p.close();
  }
});

test('a study started from the new-job page runs a job per value; its page shows the deposits, ε against v* and the curvatures; Cancel stops one', { timeout: 2 * JOB_TIMEOUT_MS + 120_000 }, async () => {
  const p = await openPage(DESKTOP);
  p.allowFailedLoad((r) => /api\/studies$/.test(new URL(r.url()).pathname));
  await p.page.goto(`${BASE_URL}#/new?study=1`);
  await p.page.waitForSelector('#target-file');
  assert.equal(await p.page.isChecked('#study-on'), true, '?study=1 opens the study section');
  assert.equal(await p.page.textContent('#submit-job'), 'Start study');
  await p.page.setInputFiles('#target-file', { name: 'kink.svg', mimeType: 'image/svg+xml', buffer: Buffer.from(GOOD_SVG) });
  await p.page.waitForSelector('.preview-box svg.pattern');
  await p.page.fill('#f-training-episodes', '2');
  await p.page.click('details.advanced summary');
  await p.page.fill('#f-training-refine_generations', '2');
  await p.page.selectOption('#study-field', 'nozzle.height_m');
  // One value is not a study (checked in the page); a height above the highest allowed is
  // refused by the server at the values, naming the one at fault.
  await p.page.fill('#study-values', '2');
  await p.page.click('#submit-job');
  await p.page.waitForSelector('#err-vary:not([hidden])');
  assert.match(await p.page.textContent('#err-vary'), /at least two values/);
  await p.page.fill('#study-values', '1.5, 30');
  await p.page.click('#submit-job');
  await p.page.waitForFunction(() => /nozzle\.height_m/.test(document.querySelector('#err-vary')?.textContent ?? ''));
  assert.match(await p.page.textContent('#err-vary'), /0\.3/);
  const before = (await api('api/studies')).body.items.length;
  assert.equal(before, 0, 'a refused study stores nothing');
  await shot(p.page, 'desktop-new-study-refused');
  await p.page.fill('#study-values', '1.5, 3');
  await p.page.fill('#study-name', 'two heights');
  await p.page.click('#submit-job');
  await p.page.waitForFunction(() => /^#\/studies\/[^/]+$/.test(location.hash));
  const id = decodeURIComponent((await p.page.evaluate(() => location.hash)).split('/')[2]);
  const { body: created } = await api(`api/studies/${encodeURIComponent(id)}`);
  assert.equal(created.field, 'nozzle.height_m');
  assert.deepEqual(created.values, [0.015, 0.03], 'the values typed in cm, sent in m');
  assert.equal(created.children[1].job.spec.training.episodes, 2, 'the rest of the form is every child\'s');

  const state = await waitForState(p.page, ['succeeded', 'failed', 'cancelled'], 2 * JOB_TIMEOUT_MS);
  assert.equal(state, 'succeeded');
  // Deposits side by side: one drawing (one scale), a target and a deposit per child, captioned.
  await p.page.waitForSelector('#study-deposits svg.pattern [data-layer^="deposited"] polyline', { state: 'attached' });
  const layers = await p.page.$$eval('#study-deposits svg.pattern', (svgs) => svgs.map((s) => ({
    targets: s.querySelectorAll('[data-layer="target"]').length,
    deposits: s.querySelectorAll('[data-layer^="deposited"]').length,
    captions: [...s.querySelectorAll('.panel-caption')].map((t) => t.textContent),
    width: s.getAttribute('width'),
  })));
  assert.equal(layers.length, 1, 'one drawing, so one scale');
  assert.equal(layers[0].targets, 2);
  assert.equal(layers[0].deposits, 2);
  assert.match(layers[0].captions[0], /^1\.5 cm · ε /);
  assert.match(layers[0].width, /mm$/, 'drawn at real size');
  // ε against v*: a labelled point per child, and the print time against the height beside it.
  const points = await p.page.$$eval('#study-tradeoff svg.scatter .point', (gs) => gs.map((g) => g.dataset.label));
  assert.equal(points.length, 2);
  assert.match(points[0], /cm · [\d.]+ s$/);
  assert.equal(await p.page.$$eval('#study-print-time svg.scatter .point', (gs) => gs.length), 2);
  // The curvatures, as printed and aligned: uPlot drew both, with the target and both children.
  for (const box of ['#study-curvature-printed', '#study-curvature-aligned']) {
    await p.page.waitForSelector(`${box} canvas`);
    const series = await p.page.$$eval(`${box} .u-legend .u-series`, (rows) => rows.length);
    assert.equal(series, 4, `${box}: x, the target and two prints`);
  }
  const rows = await p.page.$$eval('.study-children tbody tr', (trs) => trs.map((tr) => tr.textContent));
  assert.equal(rows.length, 2);
  assert.match(rows[1], /^3 cm/);
  // The table downloads as CSV, SI units in its header.
  const [download] = await Promise.all([p.page.waitForEvent('download'), p.page.click('#study-csv')]);
  const csv = fs.readFileSync(await download.path(), 'utf8').trim().split('\n');
  assert.equal(csv.length, 3, csv.join('\n'));
  assert.match(csv[0], /^position,nozzle\.height_m,state,job,delivered,mean_deviation_m,/);
  assert.match(csv[2], /^1,0\.03,succeeded,/);
  assert.equal(await p.page.isHidden('#cancel-study'), true, 'nothing to cancel');
  await shot(p.page, 'desktop-study');
  // A child's job page links back to its study.
  await p.page.click('.study-children tbody tr:first-child a');
  await p.page.waitForSelector('[data-meta="study"] a');
  assert.equal(await p.page.getAttribute('[data-meta="study"] a', 'href'), `#/studies/${id}`);

  // Cancel from the page: a study whose jobs would run long.
  const long = await api('api/studies', {
    method: 'POST',
    headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ spec: { target: { preset: 'line', length_m: 0.01 }, training: { episodes: 500 } }, vary: { 'nozzle.max_speed_m_s': [0.02, 0.05] } }),
  });
  assert.equal(long.status, 201, JSON.stringify(long.body));
  await p.page.goto(`${BASE_URL}#/studies/${long.body.id}`);
  await p.page.waitForSelector('#cancel-study');
  await p.page.click('#cancel-study');
  assert.equal(await waitForState(p.page, ['cancelled', 'failed', 'succeeded'], 90_000), 'cancelled');
  const { body: cancelled } = await api(`api/studies/${long.body.id}`);
  assert.deepEqual(cancelled.children.map((c) => c.job.state), ['cancelled', 'cancelled']);

  // The list shows both studies, at desktop and phone width.
  await p.page.goto(`${BASE_URL}#/studies`);
  await p.page.waitForSelector(`tr[data-study-id="${id}"]`);
  assert.equal(await p.page.$$eval('.studies-table tbody tr', (trs) => trs.length), 2);
  await shot(p.page, 'desktop-studies');
  // In the jobs list, a study's children link to it.
  await p.page.goto(BASE_URL);
  await p.page.waitForSelector(`.jobs-table a.study-link[href="#/studies/${id}"]`);
  assert.equal(await p.page.$$eval(`.jobs-table a.study-link[href="#/studies/${id}"]`, (as) => as.length), 2);
  p.assertClean();
  await p.close();
  const phone = await openPage(PHONE);
  await phone.page.goto(`${BASE_URL}#/studies/${id}`);
  await phone.page.waitForSelector('#study-tradeoff svg.scatter');
  await shot(phone.page, 'phone-study');
  phone.assertClean();
  await phone.close();
});
