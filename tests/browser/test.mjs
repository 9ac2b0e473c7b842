// Real-browser test of the tdsearch web page against the real `tdsearch serve`.
//
// Starts the built binary (TDSEARCH_BIN, else target/ci/tdsearch, else target/debug/tdsearch)
// on 127.0.0.1:0 with a fresh data directory and `server.base_path = /tdsearch`, drives
// Debian's Chromium (headless, fresh profile) through the page, and saves screenshots in
// tests/browser/artifacts/. It builds nothing. Run: `node --test test.mjs` (see README.md).
import { test as nodeTest, before, after } from 'node:test';
import assert from 'node:assert/strict';
import { spawn } from 'node:child_process';
import fs from 'node:fs';
import http from 'node:http';
import os from 'node:os';
import path from 'node:path';
import { fileURLToPath } from 'node:url';
import { chromium } from 'playwright-core';
import { icosphere, torus, meshGltf, spherePoints, pointCloudPly } from './meshes.mjs';

const HERE = path.dirname(fileURLToPath(import.meta.url));
const ROOT = path.resolve(HERE, '../..');
const ARTIFACTS = path.join(HERE, 'artifacts');
const BASE_PATH = '/tdsearch';
const CHROMIUM = process.env.CHROMIUM_BIN || '/usr/bin/chromium';
const READY_TIMEOUT = 120_000;
const AXE = path.join(HERE, 'node_modules/axe-core/axe.min.js');

const ctx = {
  server: null, origin: '', pageUrl: '', proxy: null, proxyUrl: '', browser: null, page: null,
  requests: [], pageErrors: [], consoleErrors: [], tmp: '', ids: {},
};

function findBinary() {
  const candidates = [process.env.TDSEARCH_BIN, path.join(ROOT, 'target/ci/tdsearch'), path.join(ROOT, 'target/debug/tdsearch')]
    .filter(Boolean);
  const found = candidates.find((p) => fs.existsSync(p));
  if (!found) throw new Error(`no tdsearch binary: tried ${candidates.join(', ')} (build it first: cargo build -p tdsearch)`);
  return found;
}

/** Starts `tdsearch serve --listen 127.0.0.1:0` and resolves with its origin, read from stdout. */
function startServer(bin, dataDir, env = {}, logName = 'server.log') {
  const log = fs.createWriteStream(path.join(ARTIFACTS, logName));
  const child = spawn(bin, ['serve', '--listen', '127.0.0.1:0', '--data', dataDir], {
    env: { ...process.env, TDSEARCH__SERVER__BASE_PATH: BASE_PATH, RUST_LOG: process.env.RUST_LOG || 'info', ...env },
    stdio: ['ignore', 'pipe', 'pipe'],
  });
  child.stderr.pipe(log);
  return new Promise((resolve, reject) => {
    let out = '';
    const timer = setTimeout(() => reject(new Error(`tdsearch printed no listening address in 60 s; stdout: ${out}`)), 60_000);
    child.stdout.on('data', (chunk) => {
      out += chunk;
      log.write(chunk);
      const m = /listening on (https?:\/\/[^\s/]+)/.exec(out);
      if (m) { clearTimeout(timer); resolve({ child, origin: m[1] }); }
    });
    child.on('exit', (code, signal) => {
      clearTimeout(timer);
      reject(new Error(`tdsearch exited (${code ?? signal}) before listening; see artifacts/${logName}`));
    });
  });
}

/** A reverse proxy that serves the app under /outer/ by rewriting to the server's /tdsearch/. */
function startProxy(origin) {
  const target = new URL(origin);
  const server = http.createServer((req, res) => {
    if (!req.url.startsWith('/outer/')) { res.writeHead(404).end('not under /outer/'); return; }
    const upstream = http.request({
      host: target.hostname, port: target.port, method: req.method,
      path: BASE_PATH + req.url.slice('/outer'.length), headers: { ...req.headers, host: target.host },
    }, (up) => { res.writeHead(up.statusCode, up.headers); up.pipe(res); });
    upstream.on('error', (e) => { res.writeHead(502).end(String(e)); });
    req.pipe(upstream);
  });
  return new Promise((resolve) => server.listen(0, '127.0.0.1', () => resolve(server)));
}

/** A request to the API of the server at `origin` (default: the main one), answered as {status, json}. */
async function api(pathAndQuery, init, origin = ctx.origin) {
  const resp = await fetch(`${origin}${BASE_PATH}/${pathAndQuery}`, init);
  const text = await resp.text();
  return { status: resp.status, json: text ? JSON.parse(text) : null };
}

async function newPage(viewport = { width: 1280, height: 900 }) {
  const page = await ctx.browser.newPage();
  await page.setViewportSize(viewport);
  page.on('request', (r) => ctx.requests.push(r.url()));
  page.on('pageerror', (e) => ctx.pageErrors.push(String(e)));
  page.on('console', (m) => {
    // Error answers the test provokes on purpose show up as "Failed to load resource".
    if (m.type() === 'error' && !m.text().startsWith('Failed to load resource')) ctx.consoleErrors.push(m.text());
  });
  return page;
}

async function waitText(page, selector, needle, timeout = 30_000) {
  await page.waitForFunction(
    ([sel, n]) => { const e = document.querySelector(sel); return !!e && e.textContent.includes(n); },
    [selector, needle], { timeout },
  ).catch(async (e) => {
    const got = await page.locator(selector).textContent().catch(() => '(missing)');
    const err = await page.locator('#error').textContent().catch(() => '');
    throw new Error(`waiting for ${selector} to contain ${JSON.stringify(needle)}: has ${JSON.stringify(got)}; error box ${JSON.stringify(err)}; ${e.message}`);
  });
}

/** A step of the scenario: skipped once an earlier step failed (later ones build on it). */
function test(name, body) {
  nodeTest(name, { timeout: 240_000 }, async (t) => {
    if (ctx.failed) { t.skip(`skipped: "${ctx.failed}" failed`); return; }
    try { await body(t); } catch (e) {
      ctx.failed = name;
      if (ctx.page) await ctx.page.screenshot({ path: path.join(ARTIFACTS, 'failure.png'), fullPage: true }).catch(() => {});
      throw e;
    }
  });
}

/** Runs `action`, then waits until the 3D view has drawn a new frame. */
async function andRedraw(page, action) {
  const before = Number(await page.locator('#viewer').getAttribute('data-frames'));
  await action();
  await page.waitForFunction((n) => Number(document.querySelector('#viewer').dataset.frames) > n, before);
}

/** Pixel statistics of the 3D view: mesh pixels, hues of the ramp seen, dark pixels, a hash. */
function viewStats(page) {
  return page.evaluate(() => {
    const src = document.querySelector('#viewer');
    const c = document.createElement('canvas');
    c.width = src.width; c.height = src.height;
    const g = c.getContext('2d');
    g.drawImage(src, 0, 0);
    const d = g.getImageData(0, 0, c.width, c.height).data;
    let mesh = 0, dark = 0, hash = 0, object = 0, bright = 0;
    const hues = new Set();
    for (let i = 0; i < d.length; i += 4) {
      const [r, gg, b] = [d[i], d[i + 1], d[i + 2]];
      hash = (hash * 31 + r + 7 * gg + 13 * b) >>> 0;
      if (Math.max(r, gg, b) < 90) dark++;
      if (Math.abs(r - 247) + Math.abs(gg - 247) + Math.abs(b - 250) > 30) { object++; bright += r + gg + b; }
      if (Math.max(r, gg, b) - Math.min(r, gg, b) < 40) continue; // background and greys
      mesh++;
      hues.add(r >= gg && r >= b ? 'red' : b >= r && b >= gg ? 'blue' : 'green');
    }
    return { mesh, dark, hash, object, total: d.length / 4, hues: [...hues], brightness: object ? bright / object / 3 : 0 };
  });
}

const meshFile = (name, mesh) => ({ name, mimeType: 'application/octet-stream', buffer: Buffer.from(mesh.text) });

/** An OFF file the service refuses (400 malformed_mesh): a coordinate is not a number. */
const BROKEN_OFF = 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n';

/** The row of a shape in the stored-shape list. */
const rowOf = (page, id) => page.locator(`#shape-rows tr[data-id="${id}"]`);

before(async () => {
  fs.mkdirSync(ARTIFACTS, { recursive: true });
  ctx.tmp = fs.mkdtempSync(path.join(os.tmpdir(), 'tdsearch-browser-'));
  const bin = findBinary();
  ctx.bin = bin;
  const { child, origin } = await startServer(bin, path.join(ctx.tmp, 'data'));
  ctx.server = child;
  ctx.origin = origin;
  ctx.pageUrl = `${origin}${BASE_PATH}/`;
  ctx.proxy = await startProxy(origin);
  ctx.proxyUrl = `http://127.0.0.1:${ctx.proxy.address().port}/outer/`;
  ctx.browser = await chromium.launchPersistentContext(path.join(ctx.tmp, 'profile'), {
    executablePath: CHROMIUM,
    headless: true,
    args: ['--headless', '--no-sandbox', '--disable-gpu', '--no-first-run', '--disable-background-networking',
      '--disable-component-update', '--disable-sync', '--disable-quic'],
  });
  for (const p of ctx.browser.pages()) await p.close();
  ctx.page = await newPage();
  console.log(`# server ${bin} at ${origin}, page ${ctx.pageUrl}, proxy ${ctx.proxyUrl}`);
});

async function stopServer(child) {
  if (!child || child.exitCode !== null || child.signalCode !== null) return;
  const exited = new Promise((r) => child.once('exit', r));
  child.kill('SIGTERM');
  await Promise.race([exited, new Promise((r) => setTimeout(r, 10_000))]);
  if (child.exitCode === null && child.signalCode === null) child.kill('SIGKILL');
}

after(async () => {
  if (ctx.browser) await ctx.browser.close().catch(() => {});
  if (ctx.proxy) ctx.proxy.close();
  await stopServer(ctx.server);
  if (ctx.tmp) fs.rmSync(ctx.tmp, { recursive: true, force: true });
});

test('the page loads under the base path, keyboard first', async () => {
  const page = ctx.page;
  const resp = await page.goto(ctx.pageUrl);
  assert.equal(resp.status(), 200);
  await page.waitForFunction(() => document.documentElement.dataset.ready === 'true');
  await waitText(page, '#list-status', 'No shapes stored yet');
  assert.match(await page.locator('#viewer').getAttribute('data-renderer'), /webgl|canvas2d/);
  // Tab order reaches the upload controls.
  const reached = new Set();
  for (let i = 0; i < 12; i++) {
    await page.keyboard.press('Tab');
    reached.add(await page.evaluate(() => document.activeElement && (document.activeElement.id || document.activeElement.tagName)));
  }
  for (const id of ['file-input', 'name-input', 'label-input', 'k-input']) assert.ok(reached.has(id), `Tab never reached #${id}: ${[...reached]}`);
});

test('a malformed mesh is rejected with the API error message', async () => {
  const page = ctx.page;
  const bad = BROKEN_OFF;
  await page.setInputFiles('#file-input', { name: 'broken.off', mimeType: 'application/octet-stream', buffer: Buffer.from(bad) });
  await page.click('#submit-button');
  await page.waitForSelector('#error:not([hidden])', { timeout: 30_000 });
  const shown = await page.locator('#error').textContent();
  const form = new FormData();
  form.append('file', new Blob([bad]), 'broken.off');
  const direct = await api('v1/shapes?format=off', { method: 'POST', body: form });
  assert.ok(direct.status >= 400 && direct.status < 500, `API answered ${direct.status}`);
  assert.ok(shown.includes(direct.json.error.message), `page shows ${JSON.stringify(shown)}, API says ${JSON.stringify(direct.json.error)}`);
  assert.ok(shown.includes(String(direct.status)));
});

test('two meshes uploaded by file picker and by drag and drop become ready', async () => {
  const page = ctx.page;
  // 1: the file picker.
  await page.setInputFiles('#file-input', meshFile('sphere.off', icosphere(3)));
  assert.equal(await page.inputValue('#name-input'), 'sphere');
  await page.fill('#label-input', 'round');
  await page.click('#submit-button');
  await waitText(page, '#status', 'is ready', READY_TIMEOUT);
  await waitText(page, '#query-name', 'sphere');
  ctx.ids.sphere = await page.locator('#viewer').getAttribute('data-shape-id');
  assert.match(ctx.ids.sphere, /^[0-9a-f]{32}$/);
  assert.ok(await page.locator('#job li[data-step="ready"].done').count(), 'the progress shows ready');
  await waitText(page, '#nn-status', 'No other stored shape');

  // 2: drag and drop onto the drop zone.
  const t = torus();
  await page.fill('#name-input', '');
  const dt = await page.evaluateHandle(({ text }) => {
    const d = new DataTransfer();
    d.items.add(new File([text], 'ring.off', { type: 'application/octet-stream' }));
    return d;
  }, { text: t.text });
  await page.dispatchEvent('#drop-zone', 'drop', { dataTransfer: dt });
  await waitText(page, '#drop-file', 'ring.off');
  assert.equal(await page.inputValue('#name-input'), 'ring');
  await page.fill('#label-input', 'ring');
  await page.click('#submit-button');
  await waitText(page, '#status', 'is ready', READY_TIMEOUT);
  await waitText(page, '#query-name', 'ring');
  ctx.ids.ring = await page.locator('#viewer').getAttribute('data-shape-id');
  assert.notEqual(ctx.ids.ring, ctx.ids.sphere);
  const rec = await api(`v1/shapes/${ctx.ids.ring}`);
  assert.equal(rec.json.status, 'ready');
  assert.equal(rec.json.n_vertices, t.vertices);
});

test('the neighbour gallery shows the other shape with its distance; the 3D view is coloured', async () => {
  const page = ctx.page;
  await waitText(page, '#gallery', 'sphere', 30_000);
  const card = page.locator(`#gallery .card[data-id="${ctx.ids.sphere}"]`);
  await card.waitFor();
  const shown = await card.locator('.card-distance').textContent();
  const sim = await api(`v1/shapes/${ctx.ids.ring}/similar?k=10`);
  assert.equal(sim.status, 200);
  const hit = sim.json.hits.find((h) => h.id === ctx.ids.sphere);
  assert.ok(hit, 'the API lists the sphere as a neighbour of the ring');
  assert.ok(hit.distance > 0);
  assert.equal(shown, `distance ${hit.distance.toPrecision(4)}`);
  assert.ok((await card.textContent()).includes('round'), 'the card shows the label');

  // The histogram: the query's area plus one line per neighbour.
  await page.waitForSelector('#histogram .query-line', { state: 'attached' });
  await page.waitForSelector(`#histogram .nn-line[data-id="${ctx.ids.sphere}"]`, { state: 'attached' });
  // The query's line spans the plot's height range of its values (it is not flattened).
  const span = await page.evaluate(() => document.querySelector('#histogram .query-line').getBBox().height);
  assert.ok(span > 20, `the query's descriptor is drawn flat (${span}px high): ${await page.evaluate(() => document.querySelector("#histogram").outerHTML.slice(0, 3000))}`);
  await page.waitForSelector(`#gallery .card[data-id="${ctx.ids.sphere}"] .thumb[data-triangles]`, { timeout: 30_000 });

  // The 3D view draws the mesh in several colours of the blue -> red ramp.
  await page.waitForFunction(() => Number(document.querySelector('#viewer').dataset.triangles) > 0);
  const colours = await viewStats(page);
  assert.ok(colours.mesh > colours.total * 0.03, `mesh covers too little of the view: ${JSON.stringify(colours)}`);
  assert.ok(colours.hues.length >= 2, `the temperature colouring shows one hue only: ${JSON.stringify(colours)}`);
  // Flat shading with edges drawn: dark edge pixels appear; back to smooth without edges.
  await andRedraw(page, () => page.check('input[name="shading"][value="flat"]'));
  await andRedraw(page, () => page.check('#wire-toggle'));
  const edged = await viewStats(page);
  assert.ok(edged.brightness < colours.brightness * 0.97,
    `edges do not darken the mesh: mean ${colours.brightness.toFixed(1)} -> ${edged.brightness.toFixed(1)}`);
  await andRedraw(page, () => page.check('input[name="shading"][value="smooth"]'));
  await andRedraw(page, () => page.uncheck('#wire-toggle'));
  // Orbit by dragging: the picture changes.
  const box = await page.locator('#viewer').boundingBox();
  await page.mouse.move(box.x + box.width / 2, box.y + box.height / 2);
  await andRedraw(page, async () => {
    await page.mouse.down();
    await page.mouse.move(box.x + box.width / 2 + 120, box.y + box.height / 2 + 40, { steps: 5 });
    await page.mouse.up();
  });
  const turned = await viewStats(page);
  assert.notEqual(turned.hash, colours.hash, 'dragging did not change the view');
  // Zoom by wheel, then Reset view.
  await andRedraw(page, () => page.mouse.wheel(0, -400));
  assert.notEqual((await viewStats(page)).hash, turned.hash, 'the wheel did not zoom');
  await andRedraw(page, () => page.click('#reset-view'));
  await page.screenshot({ path: path.join(ARTIFACTS, 'page.png'), fullPage: true });
});

/** Runs axe-core (WCAG 2.0/2.1 A and AA rules) on the page as it is: the violations found, described. */
async function axeViolations(page) {
  // Evaluated over the DevTools protocol, so the page's CSP (no inline scripts) stays on.
  if (!await page.evaluate(() => !!window.axe)) await page.evaluate(fs.readFileSync(AXE, 'utf8'));
  const result = await page.evaluate(() => window.axe.run(document, {
    runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa'] },
  }));
  assert.ok(result.passes.length > 10, 'axe ran its rules');
  return result.violations.map((v) => `${v.id} (${v.impact}): ${v.help} at ${v.nodes.slice(0, 3).map((n) => n.target.join(' ')).join('; ')}`);
}

test('axe-core finds no WCAG 2 A/AA violation on the filled page', async () => {
  assert.deepEqual(await axeViolations(ctx.page), []);
});

test('clicking a neighbour makes it the query', async () => {
  const page = ctx.page;
  await page.click(`#gallery .card[data-id="${ctx.ids.sphere}"]`);
  await waitText(page, '#query-name', 'sphere');
  assert.ok(page.url().endsWith(`#shape=${ctx.ids.sphere}`), page.url());
  await page.locator(`#gallery .card[data-id="${ctx.ids.ring}"]`).waitFor();
  // Back to the ring via history.
  await page.goBack();
  await waitText(page, '#query-name', 'ring');
});

test('search with a file without storing it', async () => {
  const page = ctx.page;
  await page.check('input[name="mode"][value="search"]');
  assert.equal(await page.locator('#submit-button').textContent(), 'Search');
  await page.setInputFiles('#file-input', meshFile('egg.off', icosphere(3, [1, 1, 1.6])));
  await page.click('#submit-button');
  await waitText(page, '#status', 'Found 2 neighbours');
  await page.locator(`#gallery .card[data-id="${ctx.ids.sphere}"]`).waitFor();
  await page.locator(`#gallery .card[data-id="${ctx.ids.ring}"]`).waitFor();
  assert.ok((await page.locator('#query-name').textContent()).includes('not stored'));
  // The file is previewed in 3D (read in the page), uncoloured: grey, not the temperature ramp.
  await page.waitForFunction(() => Number(document.querySelector('#viewer').dataset.triangles) === 1280);
  const grey = await viewStats(page);
  assert.ok(grey.brightness < 230 && grey.mesh < grey.total * 0.01, `the preview is not a grey mesh: ${JSON.stringify(grey)}`);
  // The server returns the computed descriptor: the histogram overlays the query on its neighbours.
  await page.locator('#histogram path.query-line').waitFor();
  assert.ok(await page.locator('#histogram path.nn-line').count() >= 1, 'neighbour series drawn');
  await page.screenshot({ path: path.join(ARTIFACTS, 'search.png'), fullPage: true });
  const list = await api('v1/shapes');
  assert.equal(list.json.items.length, 2, 'search stored nothing');
  await page.check('input[name="mode"][value="store"]');
});

test('a .glb chosen in the file picker is previewed in 3D, then searched with as format=glb', async () => {
  const page = ctx.page;
  const errorsBefore = ctx.consoleErrors.length + ctx.pageErrors.length;
  const accept = (await page.getAttribute('#file-input', 'accept')).split(',');
  for (const ext of ['.ply', '.off', '.obj', '.stl', '.glb', '.gltf']) assert.ok(accept.includes(ext), `the file picker does not offer ${ext}: ${accept}`);
  const ball = icosphere(3);
  const glb = Buffer.from(meshGltf(ball, { translation: [4, -2, 1] }).glb());
  await page.setInputFiles('#file-input', { name: 'ball.glb', mimeType: 'model/gltf-binary', buffer: glb });
  await waitText(page, '#query-name', 'ball.glb (preview');
  await page.waitForFunction((n) => Number(document.querySelector('#viewer').dataset.triangles) === n, ball.faces);
  assert.equal(await page.locator('#viewer').getAttribute('data-points'), '0');
  assert.match(await page.locator('#query-meta').textContent(), new RegExp(`${ball.vertices} vertices, ${ball.faces} triangles`));
  const view = await viewStats(page);
  assert.ok(view.object > view.total * 0.05, `the preview draws too little: ${JSON.stringify(view)}`);
  assert.ok(view.mesh < view.total * 0.01, `the preview is not uncoloured: ${JSON.stringify(view)}`);
  assert.equal(await page.locator('#gallery .card').count(), 0, 'the previous query\'s neighbours are gone');
  // Searching with it sends the format hint the service knows (glb), and the service reads it:
  // the same sphere, moved, is nearest to the stored sphere.
  await page.check('input[name="mode"][value="search"]');
  const sent = page.waitForRequest((r) => r.method() === 'POST' && r.url().includes('/v1/search'));
  await page.click('#submit-button');
  assert.equal(new URL((await sent).url()).searchParams.get('format'), 'glb');
  await waitText(page, '#status', 'Found 2 neighbours');
  assert.equal(await page.locator('#gallery .card').first().getAttribute('data-id'), ctx.ids.sphere);
  await page.check('input[name="mode"][value="store"]');
  // A dropped file of another kind is refused by name; the chosen .glb stays.
  const dt = await page.evaluateHandle(() => {
    const d = new DataTransfer();
    d.items.add(new File(['not a mesh'], 'notes.txt', { type: 'text/plain' }));
    return d;
  });
  await page.dispatchEvent('#drop-zone', 'drop', { dataTransfer: dt });
  await waitText(page, '#error', 'notes.txt is not a mesh file');
  assert.match(await page.locator('#drop-file').textContent(), /^ball\.glb/);
  assert.equal(ctx.consoleErrors.length + ctx.pageErrors.length, errorsBefore, [...ctx.consoleErrors, ...ctx.pageErrors].join('\n'));
});

test('a point-cloud PLY is previewed as points; a field without faces is drawn as points', async () => {
  const page = ctx.page;
  const errorsBefore = ctx.consoleErrors.length + ctx.pageErrors.length;
  const cloud = spherePoints(3000);
  await page.setInputFiles('#file-input', { name: 'cloud.ply', mimeType: 'application/octet-stream', buffer: Buffer.from(pointCloudPly(cloud, { binary: true })) });
  await page.waitForFunction((n) => Number(document.querySelector('#viewer').dataset.points) === n, cloud.length);
  assert.equal(await page.locator('#viewer').getAttribute('data-triangles'), '0');
  assert.match(await page.locator('#query-meta').textContent(), /a point cloud of 3000 points/);
  const view = await viewStats(page);
  assert.ok(view.object > view.total * 0.03, `the points cover too little of the view: ${JSON.stringify(view)}`);
  assert.ok(view.mesh < view.total * 0.01, `points without a field are not neutral: ${JSON.stringify(view)}`);
  // Zooming in makes the points (and the cloud) bigger.
  await page.focus('#viewer');
  await andRedraw(page, async () => { await page.keyboard.press('+'); await page.keyboard.press('+'); });
  const zoomed = await viewStats(page);
  assert.ok(zoomed.object > view.object * 1.1, `zooming in did not enlarge the cloud: ${view.object} -> ${zoomed.object}`);
  await page.screenshot({ path: path.join(ARTIFACTS, 'cloud.png'), fullPage: false });

  // What the field endpoint gives for a point cloud (positions, faces [], one avg_t a point), drawn
  // by the page's own renderer: a gallery thumbnail (WebGL) and the Canvas 2D fallback, coloured.
  const drawn = await page.evaluate(async (pts) => {
    const { renderThumbnail, Viewer } = await import(new URL('assets/viewer.js', document.baseURI).href);
    const field = {
      positions: Float32Array.from(pts.flat()),
      faces: new Uint32Array(0),
      values: Float32Array.from(pts.map((p) => (p[1] + 1) / 2)),
    };
    const stats = (c) => {
      const copy = document.createElement('canvas');
      copy.width = c.width; copy.height = c.height;
      const g = copy.getContext('2d');
      g.drawImage(c, 0, 0);
      const d = g.getImageData(0, 0, c.width, c.height).data;
      let coloured = 0;
      const hues = new Set();
      for (let i = 0; i < d.length; i += 4) {
        const [r, gg, b] = [d[i], d[i + 1], d[i + 2]];
        if (Math.max(r, gg, b) - Math.min(r, gg, b) < 40) continue;
        coloured++;
        hues.add(r >= gg && r >= b ? 'red' : b >= r && b >= gg ? 'blue' : 'green');
      }
      return { coloured, total: d.length / 4, hues: [...hues].sort() };
    };
    const thumb = document.createElement('canvas');
    thumb.width = 160; thumb.height = 120;
    renderThumbnail(field, thumb);
    const flat = document.createElement('canvas');
    flat.width = 320; flat.height = 240;
    flat.getContext('2d'); // taken: the viewer must fall back to Canvas 2D
    const v = new Viewer(flat, { interactive: false });
    v.setMesh(field);
    v.render();
    return { thumb: stats(thumb), thumbPoints: thumb.dataset.points, flat: stats(flat), renderer: flat.dataset.renderer, flatPoints: flat.dataset.points };
  }, cloud);
  assert.equal(drawn.thumbPoints, String(cloud.length));
  assert.equal(drawn.renderer, 'canvas2d');
  assert.equal(drawn.flatPoints, String(cloud.length));
  for (const [what, st] of [['thumbnail', drawn.thumb], ['Canvas 2D', drawn.flat]]) {
    assert.ok(st.coloured > st.total * 0.03, `the ${what} draws too few coloured points: ${JSON.stringify(st)}`);
    assert.deepEqual(st.hues, ['blue', 'green', 'red'], `the ${what} does not show the field's ramp: ${JSON.stringify(st)}`);
  }
  assert.equal(ctx.consoleErrors.length + ctx.pageErrors.length, errorsBefore, [...ctx.consoleErrors, ...ctx.pageErrors].join('\n'));
});

test('the stored-shape list filters by label and deletes', async () => {
  const page = ctx.page;
  await page.click('#refresh-list');
  await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 2);
  await page.fill('#label-filter', 'ring');
  await page.press('#label-filter', 'Enter');
  await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 1);
  assert.equal(await page.locator('#shape-rows tr').getAttribute('data-id'), ctx.ids.ring);
  page.once('dialog', (d) => d.accept());
  await page.click(`#shape-rows tr[data-id="${ctx.ids.ring}"] button.danger`);
  await waitText(page, '#list-status', 'Deleted ring', 30_000);
  await waitText(page, '#list-status', 'No stored shape has label');
  assert.equal((await api(`v1/shapes/${ctx.ids.ring}`)).status, 404);
  await page.fill('#label-filter', '');
  await page.press('#label-filter', 'Enter');
  await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 1);
});

test('a collection chosen in the menu takes the uploads and lists only its own shapes', async () => {
  const page = ctx.page;
  const made = await api('v1/collections', {
    method: 'POST', headers: { 'content-type': 'application/json' },
    body: JSON.stringify({ name: 'parts', descriptor: 'd2' }),
  });
  assert.equal(made.status, 201, JSON.stringify(made.json));
  await page.click('#refresh-list');
  await page.waitForFunction(() => [...document.querySelectorAll('#collection-select option')].some((o) => o.value === 'parts'));
  await page.selectOption('#collection-select', 'parts');
  await waitText(page, '#list-status', 'No shapes stored yet.');
  await page.setInputFiles('#file-input', meshFile('bolt.off', icosphere(2)));
  // The status may still say "... is ready" of an earlier upload (whose shape a test before
  // deleted): wait for the viewer to show another shape than before, then for it to be ready.
  const before = await page.locator('#viewer').getAttribute('data-shape-id');
  await page.click('#submit-button');
  await page.waitForFunction(
    (b) => {
      const v = document.querySelector('#viewer');
      return v && v.getAttribute('data-shape-id') && v.getAttribute('data-shape-id') !== b
        && document.querySelector('#status').textContent.includes('is ready');
    },
    before,
    { timeout: READY_TIMEOUT },
  );
  const id = await page.locator('#viewer').getAttribute('data-shape-id');
  const rec = await api(`v1/shapes/${id}`);
  assert.equal(rec.json.collection, 'parts', JSON.stringify(rec.json));
  assert.match(rec.json.descriptor_id, /^d2\//);
  await waitText(page, '#nn-status', 'No other stored shape');
  await page.click('#refresh-list');
  await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 1);
  assert.equal(await page.locator('#shape-rows tr').getAttribute('data-id'), id);
  await page.selectOption('#collection-select', 'default');
  await page.waitForFunction((x) => document.querySelectorAll('#shape-rows tr').length >= 1
    && !document.querySelector(`#shape-rows tr[data-id="${x}"]`), id);
  assert.equal((await api('v1/collections/parts', { method: 'DELETE' })).status, 204);
  assert.equal((await api(`v1/shapes/${id}`)).status, 404);
  await page.click('#refresh-list');
  await page.waitForFunction(() => ![...document.querySelectorAll('#collection-select option')].some((o) => o.value === 'parts'));
});

test('readable on a narrow screen', async () => {
  const page = await newPage({ width: 390, height: 844 });
  await page.goto(`${ctx.pageUrl}#shape=${ctx.ids.sphere}`);
  await waitText(page, '#query-name', 'sphere');
  await page.waitForFunction(() => Number(document.querySelector('#viewer').dataset.triangles) > 0);
  const overflow = await page.evaluate(() => document.documentElement.scrollWidth - window.innerWidth);
  const culprits = await page.evaluate(() => [...document.querySelectorAll('body *')]
    .filter((e) => e.getBoundingClientRect().right > window.innerWidth + 1 && !e.closest('.table-wrap'))
    .slice(-5).map((e) => `${e.tagName.toLowerCase()}${e.id ? `#${e.id}` : ''}.${e.className}`));
  assert.ok(overflow <= 0, `the page is ${overflow}px wider than a 390px screen: ${culprits.join(', ')}`);
  await page.screenshot({ path: path.join(ARTIFACTS, 'narrow.png'), fullPage: true });
  await page.close();
});

test('works behind a reverse proxy that adds its own prefix', async () => {
  const page = await newPage();
  await page.goto(ctx.proxyUrl);
  await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 1);
  assert.equal(await page.locator('#shape-rows tr').getAttribute('data-id'), ctx.ids.sphere);
  await page.close();
});

test('several files chosen at once go up in one multipart request, with each file\'s outcome', async () => {
  const page = ctx.page;
  const files = [
    meshFile('pebble.off', icosphere(2, [1, 0.8, 1.2])),
    meshFile('donut.off', torus(1, 0.5, 32, 14)),
    { name: 'broken.off', mimeType: 'application/octet-stream', buffer: Buffer.from(BROKEN_OFF) },
  ];
  await page.setInputFiles('#file-input', files);
  await waitText(page, '#drop-file', '3 files');
  await waitText(page, '#query-name', 'pebble.off (preview, the first of 3 files');
  assert.ok(await page.locator('#name-input').isDisabled(), 'one name for several files is offered');
  await page.fill('#label-input', 'batch');
  const isUpload = (r) => r.method() === 'POST' && new URL(r.url()).pathname.endsWith('/v1/shapes');
  const uploads = [];
  const onRequest = (r) => { if (isUpload(r)) uploads.push(r); };
  page.on('request', onRequest);
  const answered = page.waitForResponse((resp) => isUpload(resp.request()));
  await page.click('#submit-button');
  // One multipart request (Chromium does not expose file-backed bodies; the 207 answer with an
  // item per file shows every file went in it, and that no `name` did: that would be a 422).
  const resp = await answered;
  assert.equal(resp.status(), 207);
  const ans = await resp.json();
  assert.match(resp.request().headers()['content-type'], /^multipart\/form-data; boundary=/);
  assert.deepEqual(ans.items.map((i) => [i.file, i.status]), [['pebble.off', 202], ['donut.off', 202], ['broken.off', 400]]);
  // Each file's outcome: the two stored ones followed until ready, the bad one with the API's message.
  await page.waitForFunction(() => document.querySelectorAll('#batch-results li[data-state="ready"]').length === 2,
    null, { timeout: READY_TIMEOUT });
  await waitText(page, '#status', '3 files uploaded in one request: 2 ready, 1 refused');
  page.off('request', onRequest);
  assert.equal(uploads.length, 1, `${uploads.length} upload requests`);
  const refused = page.locator('#batch-results li[data-file="broken.off"]');
  assert.equal(await refused.getAttribute('data-state'), 'refused');
  const shown = await refused.textContent();
  assert.ok(shown.includes(ans.items[2].error.message) && shown.includes('HTTP 400'), shown);
  for (const item of ans.items.slice(0, 2)) {
    const li = page.locator(`#batch-results li[data-file="${item.file}"]`);
    assert.match(await li.textContent(), new RegExp(`stored as shape ${item.shape_id.slice(0, 8)}, ready`));
    const rec = await api(`v1/shapes/${item.shape_id}`);
    assert.equal(rec.json.status, 'ready');
    assert.equal(rec.json.label, 'batch');
    assert.equal(rec.json.name, item.file.replace(/\.off$/, ''));
    await rowOf(page, item.shape_id).waitFor();
  }
  ctx.ids.batch = ans.items.slice(0, 2).map((i) => i.shape_id);
  await page.screenshot({ path: path.join(ARTIFACTS, 'batch.png'), fullPage: true });
  assert.deepEqual(await axeViolations(page), [], 'axe on the batch results');
  // Show opens one of them as the query.
  await page.locator('#batch-results li[data-file="donut.off"] button').click();
  await waitText(page, '#query-name', 'donut');
  // One file again: the name field is back, suggested from the file.
  await page.setInputFiles('#file-input', meshFile('egg.off', icosphere(3, [1, 1, 1.6])));
  assert.ok(await page.locator('#name-input').isEnabled());
  assert.equal(await page.inputValue('#name-input'), 'egg');
  await page.fill('#label-input', '');
});

test('a shape\'s name, label and metadata are edited with a JSON merge patch', async () => {
  const page = ctx.page;
  const id = ctx.ids.sphere;
  const patches = [];
  const onRequest = (r) => { if (r.method() === 'PATCH') patches.push(r); };
  page.on('request', onRequest);
  try {
    await rowOf(page, id).locator('button.edit').click();
    await page.locator('#edit-dialog').waitFor();
    assert.equal(await page.inputValue('#edit-name'), 'sphere');
    assert.equal(await page.inputValue('#edit-label'), 'round');
    assert.deepEqual(JSON.parse(await page.inputValue('#edit-metadata')), {});
    // Metadata that is not a JSON object is refused in the page, before anything is sent.
    for (const bad of ['["not", "an object"]', '{"source": "browser test"']) {
      await page.fill('#edit-metadata', bad);
      await page.click('#edit-save');
      await waitText(page, '#edit-error', 'Metadata must be a JSON object');
      assert.equal(await page.getAttribute('#edit-metadata', 'aria-invalid'), 'true');
    }
    assert.equal(patches.length, 0, 'invalid metadata was sent');
    await page.screenshot({ path: path.join(ARTIFACTS, 'edit.png'), fullPage: false });
    assert.deepEqual(await axeViolations(page), [], 'axe on the edit dialog');
    // Only what changed is sent, as application/merge-patch+json.
    await page.fill('#edit-label', 'ball');
    await page.fill('#edit-metadata', '{"source": "browser test", "tags": {"colour": "grey"}}');
    const sent = page.waitForRequest((r) => r.method() === 'PATCH');
    await page.click('#edit-save');
    const req = await sent;
    assert.ok(req.url().endsWith(`/v1/shapes/${id}`), req.url());
    assert.equal(req.headers()['content-type'], 'application/merge-patch+json');
    assert.deepEqual(req.postDataJSON(), { label: 'ball', metadata: { source: 'browser test', tags: { colour: 'grey' } } });
    await page.locator('#edit-dialog').waitFor({ state: 'hidden' });
    await waitText(page, '#list-status', 'Saved sphere: name “sphere”, label “ball”, metadata {"source":"browser test","tags":{"colour":"grey"}}');
    await waitText(page, `#shape-rows tr[data-id="${id}"]`, 'ball');
    let rec = await api(`v1/shapes/${id}`);
    assert.equal(rec.json.label, 'ball');
    assert.deepEqual(rec.json.metadata, { source: 'browser test', tags: { colour: 'grey' } });
    // The detail shows it, and the label filter finds the shape by its new label.
    await rowOf(page, id).locator('button[aria-label^="Show"]').click();
    await waitText(page, '#query-meta', 'label ball');
    await waitText(page, '#query-meta', 'metadata {"source":"browser test","tags":{"colour":"grey"}}');
    await page.fill('#label-filter', 'ball');
    await page.press('#label-filter', 'Enter');
    await page.waitForFunction((want) => [...document.querySelectorAll('#shape-rows tr')].map((tr) => tr.dataset.id).join() === want, id);
    await page.fill('#label-filter', '');
    await page.press('#label-filter', 'Enter');
    await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 3);
    // A key deleted from the text area is removed with null; the query panel's Edit button opens the same dialog.
    await page.click('#edit-shape');
    await page.locator('#edit-dialog').waitFor();
    await page.fill('#edit-metadata', '{"source": "browser test"}');
    const second = page.waitForRequest((r) => r.method() === 'PATCH');
    await page.click('#edit-save');
    assert.deepEqual((await second).postDataJSON(), { metadata: { tags: null } });
    await page.locator('#edit-dialog').waitFor({ state: 'hidden' });
    await waitText(page, '#query-meta', 'metadata {"source":"browser test"}');
    rec = await api(`v1/shapes/${id}`);
    assert.deepEqual(rec.json.metadata, { source: 'browser test' });

    // The service's own error is shown in the dialog: here the shape was deleted meanwhile (404).
    const gone = ctx.ids.batch[0];
    await rowOf(page, gone).locator('button.edit').click();
    await page.locator('#edit-dialog').waitFor();
    assert.equal((await api(`v1/shapes/${gone}`, { method: 'DELETE' })).status, 204);
    const direct = await api(`v1/shapes/${gone}`, {
      method: 'PATCH', headers: { 'Content-Type': 'application/merge-patch+json' }, body: '{"label": "late"}',
    });
    assert.equal(direct.status, 404);
    await page.fill('#edit-label', 'late');
    await page.click('#edit-save');
    await waitText(page, '#edit-error', direct.json.error.message);
    await waitText(page, '#edit-error', 'HTTP 404');
    assert.ok(await page.locator('#edit-dialog').isVisible(), 'the dialog stays open after an error');
    await page.click('#edit-cancel');
    await page.locator('#edit-dialog').waitFor({ state: 'hidden' });
    await page.click('#refresh-list');
    await page.waitForFunction(() => document.querySelectorAll('#shape-rows tr').length === 2);
  } finally {
    page.off('request', onRequest);
  }
});

test('a failed shape shows its reason, and Retry queues it again until it is ready', async () => {
  // A real failed shape: uploaded to a server without workers (its job stays pending), its job
  // cancelled; then the same data directory served with workers, where it stays failed.
  const dir = path.join(ctx.tmp, 'data-retry');
  const pebble = icosphere(2, [1, 0.8, 1.2]);
  let { child, origin } = await startServer(ctx.bin, dir, { TDSEARCH__WORKERS__ENABLED: 'false' }, 'server-retry-1.log');
  let id;
  try {
    const form = new FormData();
    form.append('label', 'retried');
    form.append('file', new Blob([pebble.text]), 'pebble.off');
    const up = await api('v1/shapes', { method: 'POST', body: form }, origin);
    assert.equal(up.status, 202, JSON.stringify(up.json));
    id = up.json.shape_id;
    const cancelled = await api(`v1/jobs/${up.json.job_id}/cancel`, { method: 'POST' }, origin);
    assert.equal(cancelled.status, 200, JSON.stringify(cancelled.json));
    assert.equal(cancelled.json.state, 'failed');
  } finally {
    await stopServer(child);
  }
  ({ child, origin } = await startServer(ctx.bin, dir, {}, 'server-retry-2.log'));
  ctx.retryOrigin = origin;
  const page = await newPage();
  try {
    const failed = (await api(`v1/shapes/${id}`, undefined, origin)).json;
    assert.equal(failed.status, 'failed');
    assert.ok(failed.reason, 'a failed shape has a reason');
    await page.goto(`${origin}${BASE_PATH}/`);
    const row = rowOf(page, id);
    await row.waitFor();
    assert.match(await row.locator('td.state').textContent(), new RegExp(`^failed${failed.reason}$`));
    // Shown as the query: its reason and a Retry button there too.
    await row.locator('button[aria-label^="Show"]').click();
    await waitText(page, '#query-meta', `status failed, reason: ${failed.reason}`);
    assert.ok(await page.locator('#retry-shape').isVisible(), 'no Retry button in the query panel');
    await page.screenshot({ path: path.join(ARTIFACTS, 'failed.png'), fullPage: true });
    assert.deepEqual(await axeViolations(page), [], 'axe on a failed shape');
    // Retry from the list: POST .../retry (202, a new pending job), then followed like an upload.
    const answered = page.waitForResponse((r) => r.request().method() === 'POST' && r.url().endsWith(`/v1/shapes/${id}/retry`));
    await row.locator('button.retry').click();
    const resp = await answered;
    assert.equal(resp.status(), 202);
    const job = await resp.json();
    assert.equal(job.shape_id, id);
    assert.notEqual(job.state, 'failed');
    await waitText(page, '#status', 'is ready', READY_TIMEOUT);
    assert.ok(await page.locator('#job li[data-step="ready"].done').count(), 'the progress shows ready');
    assert.ok(await page.locator('#error').isHidden());
    await waitText(page, `#shape-rows tr[data-id="${id}"] td.state`, 'ready');
    assert.equal(await row.locator('button.retry').count(), 0, 'a ready shape offers Retry');
    await page.waitForFunction(() => Number(document.querySelector('#viewer').dataset.triangles) > 0);
    assert.ok(await page.locator('#retry-shape').isHidden());
    const ready = (await api(`v1/shapes/${id}`, undefined, origin)).json;
    assert.equal(ready.status, 'ready');
    assert.equal(ready.job_id, job.id);
  } finally {
    await page.close();
    await stopServer(child);
  }
});

test('with API keys configured, writes need the key typed into the page', async () => {
  const key = 'browser-test-key-0123';
  const { child, origin } = await startServer(ctx.bin, path.join(ctx.tmp, 'data-keys'),
    { TDSEARCH__SERVER__API_KEYS: `["${key}"]` }, 'server-keys.log');
  ctx.keyOrigin = origin;
  const page = await newPage();
  try {
    await page.goto(`${origin}${BASE_PATH}/`);
    await waitText(page, '#list-status', 'No shapes stored yet');
    await page.setInputFiles('#file-input', meshFile('sphere.off', icosphere(2)));
    await page.click('#submit-button');
    await page.waitForSelector('#error:not([hidden])');
    const shown = await page.locator('#error').textContent();
    assert.match(shown, /^Not allowed: .*HTTP 401/, shown);
    await page.click('.apikey summary');
    await page.fill('#api-key', key);
    await page.press('#api-key', 'Tab');
    assert.equal(await page.evaluate(() => sessionStorage.getItem('tdsearch.apiKey')), key);
    await page.click('#submit-button');
    await waitText(page, '#status', 'is ready', READY_TIMEOUT);
    assert.ok(await page.locator('#error').isHidden());
    // The status says ready before the page has fetched the shape it then shows (the viewer's
    // id is set with the query's name): wait for that, or the id read below can be null.
    await waitText(page, '#query-name', 'sphere');
    // An edit sends the key the same way.
    const id = await page.locator('#viewer').getAttribute('data-shape-id');
    assert.match(id, /^[0-9a-f]{32}$/);
    await rowOf(page, id).locator('button.edit').click();
    await page.fill('#edit-label', 'keyed');
    const sent = page.waitForRequest((r) => r.method() === 'PATCH');
    await page.click('#edit-save');
    assert.equal((await sent).headers().authorization, `Bearer ${key}`);
    await waitText(page, `#shape-rows tr[data-id="${id}"]`, 'keyed');
    assert.equal((await api(`v1/shapes/${id}`, undefined, origin)).json.label, 'keyed');
    await page.reload();
    assert.equal(await page.inputValue('#api-key'), key, 'the key survives a reload of the tab');
  } finally {
    await page.close();
    await stopServer(child);
  }
});

test('the page made no request outside its origin and raised no script error', () => {
  const origins = new Set(ctx.requests.map((u) => new URL(u).origin));
  const allowed = new Set([ctx.origin, new URL(ctx.proxyUrl).origin, ctx.keyOrigin, ctx.retryOrigin].filter(Boolean));
  for (const o of origins) assert.ok(allowed.has(o), `request to ${o}`);
  assert.ok(ctx.requests.length > 10);
  assert.deepEqual(ctx.pageErrors, []);
  assert.deepEqual(ctx.consoleErrors, []);
});
