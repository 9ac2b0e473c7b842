// The tdsearch page: upload (store or search-only; several files in one upload), job progress,
// the query in 3D with its temperature field, its TD histogram, its nearest neighbours, and the
// stored-shape list (edit a shape's name, label and metadata; retry a failed one). A file
// chosen or dropped is previewed at once (read in the page by meshparse.js), meshes and point
// clouds alike.
import * as api from './api.js';
import { Viewer, renderThumbnail, colormapCss } from './viewer.js';
import { histogramPlot, highlightSeries, sparkline, seriesColour } from './plot.js';
import { parseMesh } from './meshparse.js';

const $ = (id) => document.getElementById(id);

const ui = {
  form: $('upload-form'), drop: $('drop-zone'), file: $('file-input'), dropFile: $('drop-file'),
  name: $('name-input'), label: $('label-input'), k: $('k-input'), submit: $('submit-button'),
  job: $('job'), status: $('status'), error: $('error'), batch: $('batch-results'),
  queryName: $('query-name'), queryMeta: $('query-meta'), canvas: $('viewer'), fallback: $('viewer-fallback'),
  shapeActions: $('shape-actions'), editButton: $('edit-shape'), retryButton: $('retry-shape'),
  legendMin: $('legend-min'), legendMax: $('legend-max'), hist: $('histogram'),
  nnStatus: $('nn-status'), gallery: $('gallery'),
  listForm: $('list-form'), labelFilter: $('label-filter'), pageSize: $('page-size'), rows: $('shape-rows'),
  listStatus: $('list-status'), first: $('first-page'), prev: $('prev-page'), next: $('next-page'),
  pageNo: $('page-no'), refresh: $('refresh-list'), apiKey: $('api-key'), collection: $('collection-select'),
  editDialog: $('edit-dialog'), editForm: $('edit-form'), editWhich: $('edit-which'), editName: $('edit-name'),
  editLabel: $('edit-label'), editMetadata: $('edit-metadata'), editError: $('edit-error'), editSave: $('edit-save'),
};

const state = {
  files: [], // the chosen files: one, or several for one batch upload
  suggestedName: '',
  query: null, // {kind: 'stored'|'search'|'preview', id?, title, descriptor, neighbours}
  loadToken: 0,
  uploadToken: 0,
  pages: [null], // cursors: pages[i] is the `after` of page i
  page: 0,
  nextCursor: null,
  fields: new Map(), // id -> field (small LRU)
  editing: null, // the shape record the edit dialog was opened with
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

/** An error as the page shows it: the service's own message, with its code and HTTP status. */
function errorText(err, prefix = '') {
  return err instanceof api.ApiError
    ? `${prefix}${err.message}${err.code && err.status ? ` (${err.code}, HTTP ${err.status})` : ''}`
    : `${prefix}${err.message || err}`;
}

const KEY_HINT = ' Enter an API key that allows writes (under “Stored shapes”).';

function notAllowed(err) { return err.status === 401 || err.status === 403; }

function showError(err, prefix = '') {
  if (!err) { ui.error.hidden = true; ui.error.textContent = ''; return; }
  ui.error.textContent = errorText(err, prefix);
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

/** Takes the files chosen or dropped: one (previewed, named after it) or several (one batch upload). */
function chooseFiles(list) {
  const files = [...(list || [])];
  const refused = files.filter((f) => !acceptable(f));
  if (refused.length) {
    // Keep the previous choice (its name stays on the drop zone); say why this one is refused.
    const names = refused.map((f) => f.name).join(', ');
    showError(new Error(refused.length === 1
      ? `${names} is not a mesh file the service reads: choose a PLY, OFF, OBJ, STL, GLB or glTF file.`
      : `${names} are not mesh files the service reads: choose PLY, OFF, OBJ, STL, GLB or glTF files.`));
    return;
  }
  if (files.length > api.MAX_BATCH_FILES) {
    showError(new Error(`At most ${api.MAX_BATCH_FILES} files go in one upload; ${files.length} were chosen.`));
    return;
  }
  state.files = files;
  const [file] = files;
  const batch = files.length > 1;
  const total = files.reduce((n, f) => n + f.size, 0);
  ui.dropFile.textContent = batch ? `${files.length} files (${fmtBytes(total)}): ${files.map((f) => f.name).join(', ')}`
    : file ? `${file.name} (${fmtBytes(file.size)})` : '';
  ui.drop.classList.toggle('has-file', !!file);
  // Several files: each shape is named after its file (the service refuses one name for all).
  if (batch && ui.name.value === state.suggestedName) ui.name.value = '';
  ui.name.disabled = batch;
  ui.name.placeholder = batch ? 'from each file' : '';
  // Suggest the file's base name, unless the user typed a name of their own.
  if (file && !batch && (!ui.name.value || ui.name.value === state.suggestedName)) {
    state.suggestedName = file.name.replace(/\.[^.]+$/, '');
    ui.name.value = state.suggestedName;
  }
  showError(null);
  if (file) previewFile(file, files.length);
}

/** Shows a parsed file (mesh or point cloud) in the 3D view, uncoloured. */
function showPreview(mesh) {
  if (!viewer) return;
  showFallback('');
  viewer.setMesh(mesh);
  viewer.resize();
  viewer.render();
}

/** Makes the chosen file (the first of `count`) the query panel's content: its preview, read in the page. */
async function previewFile(file, count = 1) {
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
  setShapeActions(null);
  ui.queryName.textContent = count > 1
    ? `— ${file.name} (preview, the first of ${count} files, not uploaded yet)`
    : `— ${file.name} (preview, not uploaded yet)`;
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

ui.file.addEventListener('change', () => chooseFiles(ui.file.files));
for (const ev of ['dragenter', 'dragover']) {
  ui.drop.addEventListener(ev, (e) => { e.preventDefault(); ui.drop.classList.add('dragging'); });
}
for (const ev of ['dragleave', 'dragend']) ui.drop.addEventListener(ev, () => ui.drop.classList.remove('dragging'));
ui.drop.addEventListener('drop', (e) => {
  e.preventDefault();
  ui.drop.classList.remove('dragging');
  const files = e.dataTransfer && e.dataTransfer.files;
  if (files && files.length) chooseFiles(files);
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
  const { files } = state;
  if (!files.length) { showError(new Error('Choose or drop a mesh file first.')); ui.file.focus(); return; }
  if (files.length > 1 && mode() === 'search') {
    showError(new Error(`A search takes one file: choose one, or store these ${files.length} files.`));
    return;
  }
  const token = ++state.uploadToken;
  clearBatch();
  ui.submit.disabled = true;
  try {
    if (mode() === 'search') await runSearch(files[0]);
    else if (files.length > 1) await runBatchUpload(files, token);
    else await runUpload(files[0], token);
  } catch (err) {
    reportJobError(err, mode() === 'search' ? 'The search failed: '
      : files.length > 1 ? 'The upload was rejected: ' : 'The file was rejected: ');
  } finally {
    ui.submit.disabled = false;
  }
});

/** Shows why an upload, a search or a retry went wrong, in the upload panel. */
function reportJobError(err, prefix) {
  if (err.jobFailed) {
    showError(err);
    setStatus('');
    refreshList();
    return;
  }
  if (notAllowed(err)) {
    showError(err, 'Not allowed: ');
    ui.error.textContent += KEY_HINT;
  } else {
    showError(err, prefix);
  }
  setStatus('');
  ui.job.hidden = true;
}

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

// ---------- several files in one upload ----------

function clearBatch() {
  ui.batch.hidden = true;
  ui.batch.replaceChildren();
}

/** One multipart request with a `file` part per file; each file's outcome from the 207 answer, then each shape followed. */
async function runBatchUpload(files, token) {
  setStatus(`Uploading ${files.length} files in one request…`);
  ui.job.hidden = true;
  const ans = await api.uploadShapes(files, { label: ui.label.value.trim() });
  const rows = (ans.items || []).map(batchRow);
  ui.batch.replaceChildren(...rows.map((row) => row.li));
  ui.batch.hidden = false;
  setStatus(`Uploaded ${plural(rows.length, 'file')} in one request: ${ans.stored} stored, ${ans.refused} refused.`);
  refreshList();
  await followBatch(rows, token);
}

/** The list item of one file of a batch: stored (then followed), already stored, or refused with the service's message. */
function batchRow(item) {
  const li = document.createElement('li');
  li.dataset.file = item.file || '';
  const file = document.createElement('span');
  file.className = 'batch-file';
  file.textContent = item.file || 'unnamed file';
  const outcome = document.createElement('span');
  outcome.className = 'batch-outcome';
  li.append(file, outcome);
  const row = { li, outcome, id: item.shape_id, done: '' };
  if (item.error || !item.shape_id) {
    li.dataset.state = 'refused';
    const err = item.error || { code: String(item.status), message: 'no shape id in the answer' };
    outcome.textContent = errorText(new api.ApiError(item.status, err.code, err.message), 'refused: ');
    return row;
  }
  const ignored = item.ignored && item.ignored.length
    ? ` (its ${item.ignored.join(' and ')} not changed: edit the shape for that)` : '';
  row.done = item.duplicate ? `already stored as shape ${shortId(item.shape_id)}${ignored}` : `stored as shape ${shortId(item.shape_id)}`;
  showBatchState(row, { status: item.duplicate ? 'duplicate' : 'queued' });
  return row;
}

function showBatchState(row, rec) {
  row.li.dataset.state = rec.status;
  const reason = rec.status === 'failed' ? `: ${rec.reason || 'no reason given'}` : '';
  row.outcome.textContent = rec.status === 'duplicate' ? row.done : `${row.done}, ${rec.status}${reason}`;
  if (rec.status === 'ready' && !row.li.querySelector('button')) {
    const show = document.createElement('button');
    show.type = 'button';
    show.textContent = 'Show';
    show.setAttribute('aria-label', `Show ${rec.name || row.li.dataset.file}`);
    show.addEventListener('click', () => { openShape(row.id); $('query').focus(); });
    row.li.append(show);
  }
}

/** Polls every shape of a batch until each is ready or failed (as followJob does for one). */
async function followBatch(rows, token) {
  let pending = rows.filter((row) => row.id);
  let delay = 250;
  while (pending.length) {
    const recs = await Promise.all(pending.map((row) => api.getShape(row.id).catch((err) => {
      if (err.status === 404) return { status: 'deleted' };
      throw err;
    })));
    if (token !== state.uploadToken) return; // a newer upload took over
    pending.forEach((row, i) => showBatchState(row, recs[i]));
    pending = pending.filter((row) => ['queued', 'running'].includes(row.li.dataset.state));
    if (pending.length) {
      await sleep(delay);
      delay = Math.min(1500, delay * 1.5);
    }
  }
  const count = (st) => rows.filter((row) => row.li.dataset.state === st).length;
  const parts = [`${count('ready')} ready`];
  if (count('failed')) parts.push(`${count('failed')} failed`);
  if (count('refused')) parts.push(`${count('refused')} refused`);
  setStatus(`${plural(rows.length, 'file')} uploaded in one request: ${parts.join(', ')}.`);
  refreshList();
}

async function runSearch(file) {
  setStatus(`Searching with ${file.name} (not stored)…`);
  ui.job.hidden = true;
  const res = await api.searchWithFile(file, k());
  describeAxis(res.raw && res.raw.descriptor_id);
  const token = ++state.loadToken;
  state.query = { kind: 'search', id: null, title: file.name, descriptor: res.descriptor, neighbours: res.neighbours };
  setShapeActions(null);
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
    setShapeActions(null);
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
  if (rec.status === 'failed') bits.push(`reason: ${rec.reason || 'none given'}`);
  if (rec.descriptor_id) bits.push(`descriptor ${rec.descriptor_id}`);
  if (rec.metadata && Object.keys(rec.metadata).length) bits.push(`metadata ${JSON.stringify(rec.metadata)}`);
  ui.queryMeta.textContent = `Shape ${id}: ${bits.join(', ')}.`;
  setShapeActions(rec);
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
  if (rec.status === 'failed') {
    const reason = document.createElement('span');
    reason.className = 'reason';
    reason.textContent = rec.reason || 'no reason given';
    st.append(reason);
  }
  cell(rec.n_vertices ?? '', 'num');
  cell(fmtDate(createdMs(rec)));
  const actions = cell('', 'actions');
  const show = document.createElement('button');
  show.type = 'button';
  show.textContent = 'Show';
  show.setAttribute('aria-label', `Show ${titleOf(rec)}`);
  show.addEventListener('click', () => { openShape(id); $('query').focus(); });
  const edit = document.createElement('button');
  edit.type = 'button';
  edit.className = 'edit';
  edit.textContent = 'Edit';
  edit.setAttribute('aria-label', `Edit ${titleOf(rec)}`);
  edit.addEventListener('click', () => openEditor(id));
  actions.append(show, edit);
  if (rec.status === 'failed') {
    const again = document.createElement('button');
    again.type = 'button';
    again.className = 'retry';
    again.textContent = 'Retry';
    again.setAttribute('aria-label', `Retry ${titleOf(rec)}`);
    again.addEventListener('click', () => retry(id));
    actions.append(again);
  }
  const del = document.createElement('button');
  del.type = 'button';
  del.className = 'danger';
  del.textContent = 'Delete';
  del.setAttribute('aria-label', `Delete ${titleOf(rec)}`);
  del.addEventListener('click', () => removeShape(rec));
  actions.append(del);
  return tr;
}

async function removeShape(rec) {
  const id = idOf(rec);
  if (!window.confirm(`Delete ${titleOf(rec)} (${shortId(id)})? This cannot be undone.`)) return;
  try {
    await api.deleteShape(id);
  } catch (err) {
    ui.listStatus.textContent = notAllowed(err)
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
    setShapeActions(null);
    ui.gallery.replaceChildren();
    histogramPlot(ui.hist, null, []);
    history.replaceState(null, '', location.pathname + location.search);
  } else if (state.query && state.query.kind === 'stored') {
    loadQuery(state.query.id); // its neighbours changed
  }
  await refreshList();
  ui.listStatus.textContent = `Deleted ${titleOf(rec)}. ${ui.listStatus.textContent}`;
}

// ---------- a stored shape: edit, retry ----------

/** The query panel's Edit and Retry buttons, for a stored shape (`rec`) or none. */
function setShapeActions(rec) {
  ui.shapeActions.hidden = !rec;
  ui.retryButton.hidden = !rec || rec.status !== 'failed';
}

ui.editButton.addEventListener('click', () => state.query && state.query.id && openEditor(state.query.id));
ui.retryButton.addEventListener('click', () => state.query && state.query.id && retry(state.query.id));

/** Queues a failed shape again, then follows it in the upload panel (as an upload) and shows it. */
async function retry(id) {
  showError(null);
  const token = ++state.uploadToken;
  clearBatch();
  let job;
  try {
    job = await api.retryShape(id);
  } catch (err) {
    reportJobError(err, 'Retry failed: ');
    ui.listStatus.textContent = errorText(err, 'Retry failed: ') + (notAllowed(err) ? KEY_HINT : '');
    return;
  }
  setSteps('queued');
  setStatus(`Shape ${shortId(id)} is queued again: job ${job.id}.`);
  refreshList();
  openShape(id);
  $('query').focus();
  try {
    await followJob(id, token, 'queued');
  } catch (err) {
    reportJobError(err, 'Retry failed: ');
  }
}

/** Opens the edit dialog with the shape as the service has it now. */
async function openEditor(id) {
  let rec;
  try {
    rec = await api.getShape(id);
  } catch (err) {
    ui.listStatus.textContent = errorText(err, `Shape ${shortId(id)} could not be loaded for editing: `);
    return;
  }
  state.editing = rec;
  ui.editWhich.textContent = titleOf(rec);
  ui.editName.value = rec.name || '';
  ui.editLabel.value = rec.label || '';
  ui.editMetadata.value = JSON.stringify(rec.metadata || {}, null, 2);
  ui.editMetadata.removeAttribute('aria-invalid');
  showEditError(null);
  ui.editDialog.showModal();
  ui.editName.focus();
}

function showEditError(err, prefix = '') {
  ui.editError.hidden = !err;
  ui.editError.textContent = err ? errorText(err, prefix) + (notAllowed(err) ? KEY_HINT : '') : '';
}

/** The metadata text area's value as an object, or an Error saying why it is not a JSON object. */
function metadataOf(text) {
  if (!text.trim()) return {};
  let value;
  try {
    value = JSON.parse(text);
  } catch (err) {
    throw new Error(`Metadata must be a JSON object, e.g. {"source": "scan"}: ${err.message}.`);
  }
  if (value === null || typeof value !== 'object' || Array.isArray(value)) {
    const what = value === null ? 'null' : Array.isArray(value) ? 'an array' : `a ${typeof value}`;
    throw new Error(`Metadata must be a JSON object, e.g. {"source": "scan"}, not ${what}.`);
  }
  return value;
}

/** What a shape's name, label and metadata are, for the page's messages. */
function detailsOf(rec) {
  const meta = rec.metadata && Object.keys(rec.metadata).length ? JSON.stringify(rec.metadata) : 'none';
  return `name ${rec.name ? `“${rec.name}”` : 'none'}, label ${rec.label ? `“${rec.label}”` : 'none'}, metadata ${meta}`;
}

ui.editForm.addEventListener('submit', async (e) => {
  e.preventDefault();
  const rec = state.editing;
  if (!rec) return;
  let metadata;
  try {
    metadata = metadataOf(ui.editMetadata.value);
  } catch (err) {
    ui.editMetadata.setAttribute('aria-invalid', 'true');
    showEditError(err);
    ui.editMetadata.focus();
    return;
  }
  ui.editMetadata.removeAttribute('aria-invalid');
  // A JSON merge patch of what changed: null removes a field; metadata is patched key by key.
  const patch = {};
  const name = ui.editName.value.trim();
  const label = ui.editLabel.value.trim();
  if (name !== (rec.name || '')) patch.name = name || null;
  if (label !== (rec.label || '')) patch.label = label || null;
  const metaPatch = api.mergePatch(rec.metadata || {}, metadata);
  if (Object.keys(metaPatch).length) patch.metadata = metaPatch;
  if (!Object.keys(patch).length) {
    closeEditor();
    ui.listStatus.textContent = `Nothing to save: ${titleOf(rec)} is unchanged.`;
    return;
  }
  ui.editSave.disabled = true;
  let saved;
  try {
    saved = await api.editShape(rec.id, patch);
  } catch (err) {
    showEditError(err, 'Not saved: ');
    return;
  } finally {
    ui.editSave.disabled = false;
  }
  closeEditor();
  if (state.query && state.query.kind === 'stored') loadQuery(state.query.id); // its name or a neighbour's label changed
  await refreshList();
  ui.listStatus.textContent = `Saved ${titleOf(saved)}: ${detailsOf(saved)}. ${ui.listStatus.textContent}`;
  // The list was redrawn: give the focus back to the edited shape's row.
  if (!document.activeElement || document.activeElement === document.body) {
    const row = [...ui.rows.querySelectorAll('tr')].find((tr) => tr.dataset.id === saved.id);
    if (row) row.querySelector('button.edit').focus();
  }
});

function closeEditor() {
  state.editing = null;
  if (ui.editDialog.open) ui.editDialog.close();
}

$('edit-cancel').addEventListener('click', closeEditor);
ui.editDialog.addEventListener('close', () => { state.editing = null; });

ui.listForm.addEventListener('submit', (e) => { e.preventDefault(); state.pages = [null]; state.page = 0; refreshList(); });
ui.refresh.addEventListener('click', () => loadCollections().then(() => refreshList()));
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

// ---------- collections ----------

/** Fills the collection menu from GET /v1/collections, keeping the current choice. */
async function loadCollections() {
  let items;
  try {
    items = await api.listCollections();
  } catch {
    return; // an older service, or none reachable: the default collection only
  }
  const current = api.currentCollection();
  ui.collection.replaceChildren(...items.map((c) => {
    const o = document.createElement('option');
    o.value = c.name;
    o.textContent = `${c.name} (${plural(c.shapes, 'shape')})`;
    o.title = c.descriptor_id;
    return o;
  }));
  ui.collection.value = items.some((c) => c.name === current) ? current : 'default';
  api.setCollection(ui.collection.value);
}

ui.collection.addEventListener('change', () => {
  api.setCollection(ui.collection.value);
  state.pages = [null];
  state.page = 0;
  setStatus(`Uploads, searches and the list now use the collection “${ui.collection.value}”.`);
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
loadCollections().then(() => refreshList());
const initial = hashId();
if (initial) loadQuery(initial);
document.documentElement.dataset.ready = 'true';
