// The tdsearch page: upload (store or search-only), job progress, the query in 3D with its
// temperature field, its TD histogram, its nearest neighbours, and the stored-shape list. A
// file chosen or dropped is previewed at once (read in the page by meshparse.js), meshes and
// point clouds alike.
import * as api from './api.js';
import { Viewer, renderThumbnail, colormapCss } from './viewer.js';
import { histogramPlot, highlightSeries, sparkline, seriesColour } from './plot.js';
import { parseMesh } from './meshparse.js';

const $ = (id) => document.getElementById(id);

const ui = {
  form: $('upload-form'), drop: $('drop-zone'), file: $('file-input'), dropFile: $('drop-file'),
  name: $('name-input'), label: $('label-input'), k: $('k-input'), submit: $('submit-button'),
  job: $('job'), status: $('status'), error: $('error'),
  queryName: $('query-name'), queryMeta: $('query-meta'), canvas: $('viewer'), fallback: $('viewer-fallback'),
  legendMin: $('legend-min'), legendMax: $('legend-max'), hist: $('histogram'),
  nnStatus: $('nn-status'), gallery: $('gallery'),
  listForm: $('list-form'), labelFilter: $('label-filter'), pageSize: $('page-size'), rows: $('shape-rows'),
  listStatus: $('list-status'), first: $('first-page'), prev: $('prev-page'), next: $('next-page'),
  pageNo: $('page-no'), refresh: $('refresh-list'), apiKey: $('api-key'),
};

const state = {
  file: null,
  suggestedName: '',
  query: null, // {kind: 'stored'|'search'|'preview', id?, title, descriptor, neighbours}
  loadToken: 0,
  uploadToken: 0,
  pages: [null], // cursors: pages[i] is the `after` of page i
  page: 0,
  nextCursor: null,
  fields: new Map(), // id -> field (small LRU)
};

let viewer = null;
try {
  // preserveDrawingBuffer: the view can be copied (screenshots, tests) at any time.
  viewer = new Viewer(ui.canvas, { preserve: true });
} catch (e) {
  ui.fallback.hidden = false;
  ui.fallback.textContent = `3D view unavailable: ${e.message}`;
}

// ---------- small helpers ----------

function shortId(id) { return id ? String(id).slice(0, 8) : ''; }

function titleOf(rec) { return (rec && (rec.name || (rec.id && `shape ${shortId(rec.id)}`))) || 'unnamed'; }

function idOf(rec) { return rec && (rec.id ?? rec.shape_id); }

function fmtBytes(n) { return n < 1024 ? `${n} B` : n < 1048576 ? `${(n / 1024).toFixed(1)} kB` : `${(n / 1048576).toFixed(1)} MB`; }

function fmtDistance(d) { return typeof d === 'number' ? d.toPrecision(4) : String(d ?? '?'); }

function fmtDate(ms) {
  if (!ms) return '';
  const d = new Date(ms);
  return Number.isNaN(d.getTime()) ? '' : d.toLocaleString();
}

function createdMs(rec) {
  if (rec.created_at_ms) return rec.created_at_ms;
  if (rec.created_at) return Date.parse(rec.created_at);
  return 0;
}

function plural(n, word) { return `${n} ${word}${n === 1 ? '' : 's'}`; }

function sleep(ms) { return new Promise((r) => setTimeout(r, ms)); }

/** What a parsed file or a field holds, for the query's description. */
function sizeOf(mesh) {
  const n = Math.floor(mesh.positions.length / 3);
  const m = Math.floor(mesh.faces.length / 3);
  return m ? `${n} ${n === 1 ? 'vertex' : 'vertices'}, ${plural(m, 'triangle')}` : `a point cloud of ${plural(n, 'point')}`;
}

function setStatus(text) { ui.status.textContent = text; }

function showError(err, prefix = '') {
  if (!err) { ui.error.hidden = true; ui.error.textContent = ''; return; }
  const msg = err instanceof api.ApiError
    ? `${prefix}${err.message}${err.code && err.status ? ` (${err.code}, HTTP ${err.status})` : ''}`
    : `${prefix}${err.message || err}`;
  ui.error.textContent = msg;
  ui.error.hidden = false;
}

function setSteps(reached, failed = false) {
  ui.job.hidden = false;
  const order = ['uploaded', 'queued', 'running', 'ready'];
  const at = order.indexOf(reached);
  for (const li of ui.job.querySelectorAll('li')) {
    const i = order.indexOf(li.dataset.step);
    li.classList.toggle('done', i < at || (i === at && reached === 'ready'));
    li.classList.toggle('current', i === at && reached !== 'ready' && !failed);
    li.classList.toggle('failed', failed && i === at);
    if (i === at) li.setAttribute('aria-current', 'step'); else li.removeAttribute('aria-current');
  }
}

// ---------- file selection ----------

/** Files larger than this are not read in the page for a preview (the service still takes them). */
const PREVIEW_MAX_BYTES = 64 * 1048576;

/** Whether the page takes `file`: a mesh extension the service reads, or none (it detects the format). */
function acceptable(file) {
  const m = /\.([^./\\]+)$/.exec(file.name || '');
  return !m || api.formatOf(file.name) !== '';
}

function chooseFile(file) {
  if (file && !acceptable(file)) {
    // Keep the previous choice (its name stays on the drop zone); say why this one is refused.
    showError(new Error(`${file.name} is not a mesh file the service reads: choose a PLY, OFF, OBJ, STL, GLB or glTF file.`));
    return;
  }
  state.file = file || null;
  ui.dropFile.textContent = file ? `${file.name} (${fmtBytes(file.size)})` : '';
  ui.drop.classList.toggle('has-file', !!file);
  // Suggest the file's base name, unless the user typed a name of their own.
  if (file && (!ui.name.value || ui.name.value === state.suggestedName)) {
    state.suggestedName = file.name.replace(/\.[^.]+$/, '');
    ui.name.value = state.suggestedName;
  }
  showError(null);
  if (file) previewFile(file);
}

/** Shows a parsed file (mesh or point cloud) in the 3D view, uncoloured. */
function showPreview(mesh) {
  if (!viewer) return;
  showFallback('');
  viewer.setMesh(mesh);
  viewer.resize();
  viewer.render();
}

/** Makes the chosen file the query panel's content: its preview, read in the page. */
async function previewFile(file) {
  const token = ++state.loadToken;
  let mesh = null;
  let problem = '';
  if (file.size > PREVIEW_MAX_BYTES) {
    problem = `the file is larger than ${fmtBytes(PREVIEW_MAX_BYTES)}`;
  } else {
    try {
      mesh = parseMesh(await file.arrayBuffer(), api.formatOf(file.name));
    } catch (err) {
      problem = err.message || String(err);
    }
  }
  if (token !== state.loadToken) return; // an upload, a search or another file took over
  state.query = { kind: 'preview', id: null, title: file.name, descriptor: null, neighbours: [] };
  ui.queryName.textContent = `— ${file.name} (preview, not uploaded yet)`;
  delete ui.canvas.dataset.shapeId;
  setLegend(null);
  histogramPlot(ui.hist, null, []);
  ui.gallery.replaceChildren();
  ui.nnStatus.textContent = 'Neighbours appear here once the query is ready.';
  if (location.hash) history.replaceState(null, '', location.pathname + location.search);
  if (mesh) {
    ui.queryMeta.textContent = `Preview of the chosen file, read in this page: ${sizeOf(mesh)}, uncoloured. `
      + 'Upload it (or search with it) for its temperature field and its neighbours.';
    if (viewer) showPreview(mesh); else showFallback('');
  } else {
    ui.queryMeta.textContent = `No preview of ${file.name}: ${problem}. The service reads more than this page does and may still take it.`;
    if (viewer) viewer.clear();
    showFallback('No preview of the chosen file.');
  }
}

ui.file.addEventListener('change', () => chooseFile(ui.file.files[0]));
for (const ev of ['dragenter', 'dragover']) {
  ui.drop.addEventListener(ev, (e) => { e.preventDefault(); ui.drop.classList.add('dragging'); });
}
for (const ev of ['dragleave', 'dragend']) ui.drop.addEventListener(ev, () => ui.drop.classList.remove('dragging'));
ui.drop.addEventListener('drop', (e) => {
  e.preventDefault();
  ui.drop.classList.remove('dragging');
  const f = e.dataTransfer && e.dataTransfer.files && e.dataTransfer.files[0];
  if (f) chooseFile(f);
});
// Dropping a file elsewhere on the page must not navigate away from it.
window.addEventListener('dragover', (e) => e.preventDefault());
window.addEventListener('drop', (e) => e.preventDefault());

function mode() { return ui.form.querySelector('input[name="mode"]:checked').value; }

function k() {
  const v = Math.round(Number(ui.k.value));
  return Number.isFinite(v) && v >= 1 ? Math.min(v, 100) : 10;
}

for (const r of ui.form.querySelectorAll('input[name="mode"]')) {
  r.addEventListener('change', () => { ui.submit.textContent = mode() === 'search' ? 'Search' : 'Upload'; });
}

// ---------- upload and job progress ----------

ui.form.addEventListener('submit', async (e) => {
  e.preventDefault();
  showError(null);
  const file = state.file;
  if (!file) { showError(new Error('Choose or drop a mesh file first.')); ui.file.focus(); return; }
  const token = ++state.uploadToken;
  ui.submit.disabled = true;
  try {
    if (mode() === 'search') await runSearch(file);
    else await runUpload(file, token);
  } catch (err) {
    if (err.jobFailed) {
      showError(err);
      setStatus('');
      refreshList();
      return;
    }
    if (err.status === 401 || err.status === 403) {
      showError(err, 'Not allowed: ');
      ui.error.textContent += ' Enter an API key that allows writes (under “Stored shapes”).';
    } else {
      showError(err, mode() === 'search' ? 'The search failed: ' : 'The file was rejected: ');
    }
    setStatus('');
    ui.job.hidden = true;
  } finally {
    ui.submit.disabled = false;
  }
});

async function runUpload(file, token) {
  setStatus(`Uploading ${file.name}…`);
  ui.job.hidden = true;
  const ans = await api.uploadShape(file, { name: ui.name.value.trim(), label: ui.label.value.trim() });
  const id = ans.shape_id ?? ans.id;
  const duplicate = ans.httpStatus === 200 || ans.duplicate === true;
  setSteps('uploaded');
  setStatus(duplicate
    ? `This mesh is already stored as shape ${shortId(id)}: showing it.`
    : `Uploaded ${file.name}: shape ${shortId(id)}${ans.job_id !== undefined ? `, job ${ans.job_id}` : ''}.`);
  refreshList();
  await followJob(id, token, ans.status);
}

/** Polls a shape until it is ready or failed, showing each state; then shows it. */
async function followJob(id, token, initial) {
  let status = initial || 'queued';
  let delay = 250;
  const started = performance.now();
  const elapsed = () => `${((performance.now() - started) / 1000).toFixed(1)} s`;
  for (;;) {
    if (token !== state.uploadToken) return; // a newer upload took over
    if (status === 'ready') break;
    if (status === 'queued' || status === 'running') setSteps(status);
    let rec;
    try {
      rec = await api.getShape(id);
    } catch (err) {
      if (err.status === 404) throw new api.ApiError(404, 'not_found', 'The shape was deleted before it was ready.');
      throw err;
    }
    status = rec.status;
    if (status === 'failed') {
      setSteps('running', true);
      const err = new Error(`The file was stored, but its descriptor could not be computed: ${rec.reason || 'no reason given'}`);
      err.jobFailed = true;
      throw err;
    }
    if (status === 'ready') break;
    setSteps(status);
    setStatus(`Shape ${shortId(id)} is ${status}… (${elapsed()})`);
    await sleep(delay);
    delay = Math.min(1500, delay * 1.5);
  }
  setSteps('ready');
  setStatus(`Shape ${shortId(id)} is ready (${elapsed()}).`);
  refreshList();
  openShape(id);
}

async function runSearch(file) {
  setStatus(`Searching with ${file.name} (not stored)…`);
  ui.job.hidden = true;
  const res = await api.searchWithFile(file, k());
  describeAxis(res.raw && res.raw.descriptor_id);
  const token = ++state.loadToken;
  state.query = { kind: 'search', id: null, title: file.name, descriptor: res.descriptor, neighbours: res.neighbours };
  ui.queryName.textContent = `— ${file.name} (not stored)`;
  ui.queryMeta.textContent = 'Searched without storing: the file is not kept, so it is shown uncoloured '
    + '(the temperature field is computed for stored shapes only).';
  setLegend(null);
  delete ui.canvas.dataset.shapeId;
  let preview = null;
  try {
    if (file.size <= PREVIEW_MAX_BYTES) preview = parseMesh(await file.arrayBuffer(), api.formatOf(file.name));
  } catch { /* the service read it; this small reader could not: no preview */ }
  if (viewer && preview) {
    showPreview(preview);
  } else {
    if (viewer) viewer.clear();
    showFallback('The searched file was not stored; its neighbours are below.');
  }
  setStatus(`Found ${plural(res.neighbours.length, 'neighbour')} of ${file.name}.`);
  if (location.hash) history.replaceState(null, '', location.pathname + location.search);
  await showNeighbours(res.neighbours, res.descriptor, token);
}

// ---------- the query ----------

/** Names the plot's x axis after the descriptor's representation (from its identifier). */
function describeAxis(descriptorId) {
  const id = String(descriptorId || '');
  // `r=q...` (quantiles of the field) or a histogram; the identifier says which.
  const quantiles = /(^|\/)r=q/.test(id);
  ui.hist.dataset.xTitle = quantiles
    ? 'quantile level (average temperature, low → high)'
    : 'bin (average temperature, cold → hot)';
  ui.hist.dataset.xTitleShort = quantiles ? 'quantile level (cold → hot)' : 'bin (cold → hot)';
  $('hist-title').textContent = quantiles ? 'TD descriptor (quantiles of the temperature)' : 'TD histogram';
  $('hist-caption').textContent = `The query's 128 descriptor values (filled) and its neighbours' (lines)${id ? `; descriptor ${id}` : ''}.`;
}

function showFallback(text) {
  ui.fallback.hidden = !text;
  ui.fallback.textContent = text || '';
}

function setLegend(range, dataRange) {
  ui.legendMin.textContent = range ? `cold ${range[0].toFixed(2)}` : 'cold';
  ui.legendMax.textContent = range ? `hot ${range[1].toFixed(2)}` : 'hot';
  ui.legendMin.parentElement.title = dataRange
    ? `average temperature on this mesh: ${dataRange[0].toPrecision(3)} to ${dataRange[1].toPrecision(3)}` : '';
}

function openShape(id) {
  const want = `#shape=${encodeURIComponent(id)}`;
  if (location.hash !== want) history.pushState(null, '', want);
  loadQuery(id);
}

window.addEventListener('popstate', () => { const id = hashId(); if (id) loadQuery(id); });
window.addEventListener('hashchange', () => { const id = hashId(); if (id) loadQuery(id); });

function hashId() {
  const m = /(?:^#|&)shape=([^&]+)/.exec(location.hash);
  return m ? decodeURIComponent(m[1]) : null;
}

async function loadQuery(id) {
  const token = ++state.loadToken;
  ui.queryName.textContent = `— loading ${shortId(id)}…`;
  let rec;
  try {
    rec = await api.getShape(id);
  } catch (err) {
    if (token !== state.loadToken) return;
    ui.queryName.textContent = '';
    ui.queryMeta.textContent = `Shape ${shortId(id)} could not be loaded: ${err.message}`;
    return;
  }
  if (token !== state.loadToken) return;
  const descriptor = api.descriptorOf(rec);
  state.query = { kind: 'stored', id, title: titleOf(rec), descriptor, neighbours: [] };
  ui.queryName.textContent = `— ${titleOf(rec)}`;
  const bits = [];
  if (rec.label) bits.push(`label ${rec.label}`);
  if (rec.n_vertices && rec.n_faces === 0) bits.push(`a point cloud of ${plural(rec.n_vertices, 'point')}`);
  else if (rec.n_vertices) bits.push(`${rec.n_vertices} vertices`);
  if (rec.n_faces) bits.push(`${rec.n_faces} faces`);
  bits.push(`status ${rec.status}`);
  if (rec.descriptor_id) bits.push(`descriptor ${rec.descriptor_id}`);
  ui.queryMeta.textContent = `Shape ${id}: ${bits.join(', ')}.`;
  ui.canvas.dataset.shapeId = id;
  describeAxis(rec.descriptor_id || (rec.descriptor && rec.descriptor.id));
  histogramPlot(ui.hist, descriptor, []);
  if (rec.status !== 'ready') {
    if (viewer) viewer.clear();
    showFallback(rec.status === 'failed' ? `The descriptor failed: ${rec.reason || ''}` : `Not ready yet (${rec.status}).`);
    ui.gallery.replaceChildren();
    ui.nnStatus.textContent = 'Neighbours appear here once the query is ready.';
    if (rec.status === 'queued' || rec.status === 'running') {
      await sleep(800);
      if (token === state.loadToken) loadQuery(id);
    }
    return;
  }
  showFallback('');
  const fieldP = fieldOf(id).then((field) => {
    if (token !== state.loadToken || !viewer) return;
    const g = viewer.setMesh(field);
    setLegend(g.range, g.dataRange);
    viewer.resize();
    viewer.render();
  }).catch((err) => {
    if (token !== state.loadToken) return;
    if (viewer) viewer.clear();
    showFallback(`The temperature field could not be loaded: ${err.message}`);
  });
  let neighbours = [];
  try {
    neighbours = await api.similar(id, k());
  } catch (err) {
    if (token !== state.loadToken) return;
    ui.nnStatus.textContent = `Neighbours could not be loaded: ${err.message}`;
    ui.gallery.replaceChildren();
    return;
  }
  if (token !== state.loadToken) return;
  state.query.neighbours = neighbours;
  await showNeighbours(neighbours, descriptor, token);
  await fieldP;
}

async function fieldOf(id) {
  if (state.fields.has(id)) {
    const f = state.fields.get(id);
    state.fields.delete(id);
    state.fields.set(id, f);
    return f;
  }
  const f = await api.getField(id);
  state.fields.set(id, f);
  while (state.fields.size > 24) state.fields.delete(state.fields.keys().next().value);
  return f;
}

// ---------- neighbours ----------

async function showNeighbours(neighbours, queryDescriptor, token) {
  ui.gallery.replaceChildren();
  histogramPlot(ui.hist, queryDescriptor, []);
  if (!neighbours.length) {
    ui.nnStatus.textContent = 'No other stored shape to compare with yet.';
    return;
  }
  ui.nnStatus.textContent = `${plural(neighbours.length, 'shape')}, nearest by L2 distance between TD descriptors, nearest first.`;
  const cards = neighbours.map((nn, i) => {
    const id = idOf(nn);
    const colour = seriesColour(i);
    const li = document.createElement('li');
    const btn = document.createElement('button');
    btn.type = 'button';
    btn.className = 'card';
    btn.dataset.id = id;
    const thumb = document.createElement('canvas');
    thumb.width = 160; thumb.height = 120;
    thumb.className = 'thumb';
    thumb.setAttribute('aria-hidden', 'true');
    const name = document.createElement('span');
    name.className = 'card-name';
    name.textContent = `${i + 1}. ${titleOf({ ...nn, id })}`;
    const label = document.createElement('span');
    label.className = 'card-label';
    label.textContent = nn.label ? `label ${nn.label}` : 'no label';
    const dist = document.createElement('span');
    dist.className = 'card-distance';
    dist.textContent = `distance ${fmtDistance(nn.distance)}`;
    const spark = document.createElementNS('http://www.w3.org/2000/svg', 'svg');
    spark.setAttribute('class', 'spark');
    spark.setAttribute('aria-hidden', 'true');
    const swatch = document.createElement('span');
    swatch.className = 'swatch';
    swatch.style.backgroundColor = colour;
    const hint = document.createElement('span');
    hint.className = 'visually-hidden';
    hint.textContent = ': make it the query';
    btn.append(thumb, name, label, dist, hint, spark, swatch);
    btn.addEventListener('click', () => openShape(id));
    for (const ev of ['mouseenter', 'focus']) btn.addEventListener(ev, () => highlightSeries(ui.hist, id));
    for (const ev of ['mouseleave', 'blur']) btn.addEventListener(ev, () => highlightSeries(ui.hist, null));
    li.append(btn);
    ui.gallery.append(li);
    return { id, nn, colour, thumb, spark };
  });

  // Descriptors for the overlay and sparklines (one GET each, in parallel).
  const recs = await Promise.all(cards.map((c) => (api.descriptorOf(c.nn)
    ? Promise.resolve(c.nn) : api.getShape(c.id).catch(() => null))));
  if (token !== state.loadToken) return;
  const others = [];
  cards.forEach((c, i) => {
    const values = api.descriptorOf(recs[i]);
    if (!values) return;
    sparkline(c.spark, values, queryDescriptor, c.colour);
    others.push({ values, colour: c.colour, id: c.id, title: `${titleOf(recs[i])} (${fmtDistance(c.nn.distance)})` });
  });
  histogramPlot(ui.hist, queryDescriptor, others);

  // Thumbnails, one after the other (each needs the shape's field).
  for (const c of cards) {
    if (token !== state.loadToken) return;
    try {
      renderThumbnail(await fieldOf(c.id), c.thumb);
    } catch {
      c.thumb.classList.add('no-thumb');
    }
  }
}

// ---------- stored shapes ----------

async function refreshList() {
  const after = state.pages[state.page];
  ui.listStatus.textContent = 'Loading…';
  let page;
  try {
    page = await api.listShapes({ after, limit: Number(ui.pageSize.value), label: ui.labelFilter.value.trim() });
  } catch (err) {
    ui.listStatus.textContent = `The list could not be loaded: ${err.message}`;
    return;
  }
  state.nextCursor = page.next;
  ui.rows.replaceChildren(...page.items.map(rowOf));
  const filter = ui.labelFilter.value.trim();
  ui.listStatus.textContent = page.items.length
    ? `${plural(page.items.length, 'shape')} on this page${filter ? ` with label “${filter}”` : ''}.`
    : (filter ? `No stored shape has label “${filter}”.` : 'No shapes stored yet.');
  ui.pageNo.textContent = `page ${state.page + 1}`;
  ui.prev.disabled = state.page === 0;
  ui.first.disabled = state.page === 0;
  ui.next.disabled = !page.next;
}

function rowOf(rec) {
  const id = idOf(rec);
  const tr = document.createElement('tr');
  tr.dataset.id = id;
  const cell = (text, cls) => {
    const td = document.createElement('td');
    td.textContent = text;
    if (cls) td.className = cls;
    tr.append(td);
    return td;
  };
  cell(titleOf(rec), 'name');
  cell(rec.label || '—');
  const st = cell(rec.status, `state state-${rec.status}`);
  if (rec.status === 'failed' && rec.reason) st.title = rec.reason;
  cell(rec.n_vertices ?? '', 'num');
  cell(fmtDate(createdMs(rec)));
  const actions = cell('', 'actions');
  const show = document.createElement('button');
  show.type = 'button';
  show.textContent = 'Show';
  show.setAttribute('aria-label', `Show ${titleOf(rec)}`);
  show.addEventListener('click', () => { openShape(id); $('query').focus(); });
  const del = document.createElement('button');
  del.type = 'button';
  del.className = 'danger';
  del.textContent = 'Delete';
  del.setAttribute('aria-label', `Delete ${titleOf(rec)}`);
  del.addEventListener('click', () => removeShape(rec));
  actions.append(show, del);
  return tr;
}

async function removeShape(rec) {
  const id = idOf(rec);
  if (!window.confirm(`Delete ${titleOf(rec)} (${shortId(id)})? This cannot be undone.`)) return;
  try {
    await api.deleteShape(id);
  } catch (err) {
    ui.listStatus.textContent = err.status === 401 || err.status === 403
      ? `Not allowed to delete: ${err.message}. Enter an API key that allows writes.`
      : `Delete failed: ${err.message}`;
    return;
  }
  state.fields.delete(id);
  if (state.query && state.query.id === id) {
    state.query = null;
    ++state.loadToken;
    if (viewer) viewer.clear();
    ui.queryName.textContent = '';
    ui.queryMeta.textContent = 'The query shape was deleted.';
    ui.gallery.replaceChildren();
    histogramPlot(ui.hist, null, []);
    history.replaceState(null, '', location.pathname + location.search);
  } else if (state.query && state.query.kind === 'stored') {
    loadQuery(state.query.id); // its neighbours changed
  }
  await refreshList();
  ui.listStatus.textContent = `Deleted ${titleOf(rec)}. ${ui.listStatus.textContent}`;
}

ui.listForm.addEventListener('submit', (e) => { e.preventDefault(); state.pages = [null]; state.page = 0; refreshList(); });
ui.refresh.addEventListener('click', () => refreshList());
ui.pageSize.addEventListener('change', () => { state.pages = [null]; state.page = 0; refreshList(); });
ui.first.addEventListener('click', () => { state.page = 0; refreshList(); });
ui.prev.addEventListener('click', () => { state.page = Math.max(0, state.page - 1); refreshList(); });
ui.next.addEventListener('click', () => {
  if (!state.nextCursor) return;
  state.pages[state.page + 1] = state.nextCursor;
  state.pages.length = state.page + 2;
  state.page += 1;
  refreshList();
});

ui.apiKey.value = api.apiKey();
ui.apiKey.addEventListener('change', () => api.setApiKey(ui.apiKey.value.trim()));

// ---------- viewer controls ----------

for (const r of document.querySelectorAll('input[name="shading"]')) {
  r.addEventListener('change', () => viewer && viewer.setShading(r.value));
}
$('wire-toggle').addEventListener('change', (e) => viewer && viewer.setEdges(e.target.checked));
$('reset-view').addEventListener('click', () => viewer && viewer.resetView());

// ---------- start ----------

histogramPlot(ui.hist, null, []);
// Paint the legend ramp from the same colour map the renderer uses.
document.querySelector('.legend .ramp').style.backgroundImage =
  `linear-gradient(to right, ${[0, 0.25, 0.5, 0.75, 1].map(colormapCss).join(', ')})`;
refreshList();
const initial = hashId();
if (initial) loadQuery(initial);
document.documentElement.dataset.ready = 'true';
