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

async function api(pathAndQuery, init) {
  const resp = await fetch(`${ctx.origin}${BASE_PATH}/${pathAndQuery}`, init);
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
  const bad = 'OFF\n3 1 0\n0 0 0\n1 0 0\n0 one 0\n3 0 1 2\n';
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

test('axe-core finds no WCAG 2 A/AA violation on the filled page', async () => {
  const page = ctx.page;
  // Evaluated over the DevTools protocol, so the page's CSP (no inline scripts) stays on.
  await page.evaluate(fs.readFileSync(AXE, 'utf8'));
  const result = await page.evaluate(() => window.axe.run(document, {
    runOnly: { type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa'] },
  }));
  const found = result.violations.map((v) => `${v.id} (${v.impact}): ${v.help} at ${v.nodes.slice(0, 3).map((n) => n.target.join(' ')).join('; ')}`);
  assert.deepEqual(found, []);
  assert.ok(result.passes.length > 10, 'axe ran its rules');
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
    await page.reload();
    assert.equal(await page.inputValue('#api-key'), key, 'the key survives a reload of the tab');
  } finally {
    await page.close();
    await stopServer(child);
  }
});

test('the page made no request outside its origin and raised no script error', () => {
  const origins = new Set(ctx.requests.map((u) => new URL(u).origin));
  const allowed = new Set([ctx.origin, new URL(ctx.proxyUrl).origin, ctx.keyOrigin].filter(Boolean));
  for (const o of origins) assert.ok(allowed.has(o), `request to ${o}`);
  assert.ok(ctx.requests.length > 10);
  assert.deepEqual(ctx.pageErrors, []);
  assert.deepEqual(ctx.consoleErrors, []);
});
