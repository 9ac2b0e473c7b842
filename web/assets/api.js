// The tdsearch HTTP API, as the page uses it. Every call is relative to the page's own
// location, so the page works at "/", under a base path, and behind a reverse proxy.
//
// Each function returns the decoded JSON answer or throws an ApiError carrying the
// service's {"error": {"code", "message"}} (or a description of what went wrong).

/** The API base: the folder the page was loaded from, e.g. "https://host/prefix/". */
export const BASE = new URL('./', document.baseURI);

const API_KEY_STORAGE = 'tdsearch.apiKey';

/** An error answer of the service, or a network failure. */
export class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.name = 'ApiError';
    this.status = status;
    this.code = code;
  }
}

export function apiKey() {
  try { return sessionStorage.getItem(API_KEY_STORAGE) || ''; } catch { return ''; }
}

export function setApiKey(key) {
  try {
    if (key) sessionStorage.setItem(API_KEY_STORAGE, key); else sessionStorage.removeItem(API_KEY_STORAGE);
  } catch { /* storage disabled: the key lives for this call only */ }
}

// The collection uploads, searches and the list go to (`default`: the unscoped routes).
let collection = 'default';

/** The collection the page works in. */
export function currentCollection() { return collection; }

/** Makes uploads, searches and the list use `name` (`default`: /v1/shapes, /v1/search). */
export function setCollection(name) { collection = name || 'default'; }

/** `v1/shapes` or `v1/search` within the current collection. */
function scoped(path) {
  if (collection === 'default') return path;
  return `v1/collections/${encodeURIComponent(collection)}/${path.slice('v1/'.length)}`;
}

/** GET /v1/collections: [{name, descriptor_id, shapes, created_at_ms?}], `default` first. */
export async function listCollections() {
  return ((await call('GET', 'v1/collections')).json || {}).items || [];
}

function url(path, params) {
  const u = new URL(path, BASE);
  for (const [k, v] of Object.entries(params || {})) {
    if (v !== undefined && v !== null && v !== '') u.searchParams.set(k, String(v));
  }
  return u;
}

async function call(method, path, { params, body, headers, signal, write } = {}) {
  const h = new Headers(headers || {});
  h.set('Accept', 'application/json');
  const key = apiKey();
  if (write && key) h.set('Authorization', `Bearer ${key}`);
  let resp;
  try {
    resp = await fetch(url(path, params), { method, body, headers: h, signal, credentials: 'same-origin' });
  } catch (e) {
    if (e.name === 'AbortError') throw e;
    throw new ApiError(0, 'network', `The service could not be reached (${e.message}).`);
  }
  const text = await resp.text();
  let json = null;
  if (text) {
    try { json = JSON.parse(text); } catch { /* not JSON: handled below */ }
  }
  if (!resp.ok) {
    const err = json && json.error;
    if (err && err.message) throw new ApiError(resp.status, err.code || String(resp.status), err.message);
    const detail = text && text.length < 300 ? `: ${text.trim()}` : '';
    throw new ApiError(resp.status, String(resp.status), `${resp.status} ${resp.statusText}${detail}`);
  }
  return { status: resp.status, json, headers: resp.headers };
}

/** The file extensions the service reads, which are also its `?format=` names. */
export const MESH_FORMATS = ['ply', 'off', 'obj', 'stl', 'glb', 'gltf'];

/** The mesh format implied by a file name ("glb" for "chair.GLB"), or "" to let the service detect it. */
export function formatOf(fileName) {
  const m = /\.([a-z0-9]+)$/i.exec(fileName || '');
  const ext = m ? m[1].toLowerCase() : '';
  return MESH_FORMATS.includes(ext) ? ext : '';
}

/**
 * POST /v1/shapes as multipart/form-data (fields file, name, label).
 * Answers {status, shape_id, job_id, ...}: 202 when queued, 200 for a known mesh.
 */
export async function uploadShape(file, { name, label } = {}) {
  const form = new FormData();
  if (name) form.append('name', name);
  if (label) form.append('label', label);
  form.append('file', file, file.name || 'mesh');
  const r = await call('POST', scoped('v1/shapes'), { body: form, write: true, params: { format: formatOf(file.name) } });
  return { httpStatus: r.status, ...r.json };
}

/** The most `file` parts one upload takes. */
export const MAX_BATCH_FILES = 256;

/**
 * POST /v1/shapes as one multipart/form-data request with several `file` parts (and `label`,
 * which applies to every file; each shape is named after its file). Answers 207
 * {stored, refused, items: [{file, status, shape_id, job_id, duplicate, ignored, error}]},
 * one item per file in order, each with the status its own upload would have had.
 */
export async function uploadShapes(files, { label } = {}) {
  const form = new FormData();
  if (label) form.append('label', label);
  for (const file of files) form.append('file', file, file.name || 'mesh');
  const r = await call('POST', scoped('v1/shapes'), { body: form, write: true });
  return { httpStatus: r.status, ...r.json };
}

/**
 * PATCH /v1/shapes/{id} with a JSON merge patch (RFC 7396) of `name`, `label` and `metadata`:
 * a field left out stays, `null` removes it. Answers the shape as it is now.
 */
export async function editShape(id, patch) {
  const r = await call('PATCH', `v1/shapes/${encodeURIComponent(id)}`, {
    body: JSON.stringify(patch),
    headers: { 'Content-Type': 'application/merge-patch+json' },
    write: true,
  });
  return r.json;
}

/** POST /v1/shapes/{id}/retry: queues a failed shape again. Answers its new job (202). */
export async function retryShape(id) {
  return (await call('POST', `v1/shapes/${encodeURIComponent(id)}/retry`, { write: true })).json;
}

/**
 * The JSON merge patch (RFC 7396) that turns the object `from` into `to`: keys of `from` that
 * `to` lacks are null (removed), objects on both sides are patched key by key, any other
 * changed value is replaced. `{}` when nothing changed. (A merge patch cannot set a value to
 * null: null always removes.)
 */
export function mergePatch(from, to) {
  const isObject = (v) => v !== null && typeof v === 'object' && !Array.isArray(v);
  const patch = {};
  for (const key of Object.keys(from)) {
    if (!Object.hasOwn(to, key)) patch[key] = null;
  }
  for (const [key, value] of Object.entries(to)) {
    const old = from[key];
    if (isObject(old) && isObject(value)) {
      const inner = mergePatch(old, value);
      if (Object.keys(inner).length) patch[key] = inner;
    } else if (!Object.hasOwn(from, key) || JSON.stringify(old) !== JSON.stringify(value)) {
      patch[key] = value;
    }
  }
  return patch;
}

/** GET /v1/shapes/{id}. */
export async function getShape(id, signal) {
  return (await call('GET', `v1/shapes/${encodeURIComponent(id)}`, { signal })).json;
}

/** GET /v1/shapes?after=&limit=&label= — one page of stored shapes. */
export async function listShapes({ after, limit, label } = {}) {
  const json = (await call('GET', scoped('v1/shapes'), { params: { after, limit, label } })).json || {};
  const items = json.items || [];
  const next = json.next ?? null;
  return { items, next };
}

/** GET /v1/shapes/{id}/similar?k= — neighbours nearest first. */
export async function similar(id, k) {
  const json = (await call('GET', `v1/shapes/${encodeURIComponent(id)}/similar`, { params: { k } })).json;
  return neighboursOf(json);
}

/** POST /v1/search?k= with the mesh as the raw body: neighbours of a shape that is not stored. */
export async function searchWithFile(file, k) {
  const r = await call('POST', scoped('v1/search'), {
    body: file,
    params: { k, format: formatOf(file.name) },
    headers: { 'Content-Type': 'application/octet-stream' },
    write: true,
  });
  return { neighbours: neighboursOf(r.json), descriptor: descriptorOf(r.json), raw: r.json };
}

/** DELETE /v1/shapes/{id}. */
export async function deleteShape(id) {
  await call('DELETE', `v1/shapes/${encodeURIComponent(id)}`, { write: true });
}

/**
 * GET /v1/shapes/{id}/field — the mesh and its per-vertex average temperature ({positions,
 * faces, avg_t} flat arrays), as {positions: Float32Array (3n), faces: Uint32Array (3m),
 * values: Float32Array (n)}. A point cloud has `n_faces: 0` and `faces: []`, and one value
 * per point.
 */
export async function getField(id, signal) {
  const json = (await call('GET', `v1/shapes/${encodeURIComponent(id)}/field`, { signal })).json || {};
  const positions = flat(json.positions ?? json.vertices, Float32Array);
  const faces = flat(json.faces ?? json.triangles ?? json.indices, Uint32Array);
  const values = flat(json.avg_t ?? json.values ?? json.avg_temperature, Float32Array);
  if (!positions.length) throw new ApiError(200, 'bad_field', 'The field answer has no vertices.');
  return { positions, faces, values, raw: json };
}

/** The neighbour list of a similar/search answer. */
export function neighboursOf(json) {
  if (Array.isArray(json)) return json;
  if (!json) return [];
  return json.hits || json.neighbors || json.neighbours || json.results || [];
}

/** The descriptor values of a shape or search answer, or null. */
export function descriptorOf(json) {
  if (!json) return null;
  const d = json.descriptor;
  if (Array.isArray(d)) return d;
  if (d && Array.isArray(d.values)) return d.values;
  if (Array.isArray(json.values)) return json.values;
  if (json.query && json.query !== json) return descriptorOf(json.query);
  return null;
}

function flat(data, Type) {
  if (!data) return new Type(0);
  if (!Array.isArray(data)) return new Type(0);
  if (data.length && Array.isArray(data[0])) {
    const width = data[0].length;
    const out = new Type(data.length * width);
    data.forEach((row, i) => { for (let j = 0; j < width; j++) out[i * width + j] = row[j]; });
    return out;
  }
  return Type.from(data);
}
