// Minimal mesh readers for previews of files in the page (a file chosen or dropped, and the
// "search without storing" mode): OFF, OBJ, STL (ASCII and binary), PLY (ASCII and binary)
// and glTF 2.0 (.glb, and .gltf with embedded data: buffers). A file with vertices and no
// faces (a PLY without faces, an OFF with 0 faces, an OBJ with `v` lines only, a glTF whose
// primitives are all POINTS) is a point cloud: its positions and zero faces. The service
// validates uploads itself; these readers only draw what they can and throw on nonsense.

const MAX_VERTICES = 2_000_000;
const MAX_TRIANGLES = 4_000_000;

/**
 * Parses `buffer` (ArrayBuffer) as `format` ('off' | 'obj' | 'stl' | 'ply' | 'glb' | 'gltf'
 * | '' to guess). Returns {positions: Float32Array (3n), faces: Uint32Array (3m, empty for
 * a point cloud), values: null}; throws an Error saying what is wrong.
 */
export function parseMesh(buffer, format) {
  const fmt = format || sniff(buffer);
  if (fmt === 'stl') return readStl(buffer);
  if (fmt === 'ply') return readPly(buffer);
  if (fmt === 'glb' || fmt === 'gltf') return readGltf(buffer);
  const text = new TextDecoder().decode(buffer);
  if (fmt === 'obj') return readObj(text);
  if (fmt === 'off') return readOff(text);
  throw new Error('unknown mesh format');
}

function sniff(buffer) {
  if (buffer.byteLength >= 4 && new DataView(buffer).getUint32(0, true) === GLB_MAGIC) return 'glb';
  const head = new TextDecoder().decode(buffer.slice(0, 256)).replace(/^\uFEFF/, '').trimStart();
  if (head.startsWith('ply')) return 'ply';
  if (/^[CN]*OFF/.test(head)) return 'off';
  if (head.startsWith('{')) return 'gltf';
  if (head.startsWith('solid') || buffer.byteLength >= 84) {
    const n = new DataView(buffer).getUint32(80, true);
    if (buffer.byteLength === 84 + 50 * n || head.startsWith('solid')) return 'stl';
  }
  return 'obj';
}

/** The readers' common answer; `faces` may be empty (a point cloud), `pos` may not. */
function result(pos, faces) {
  const n = pos.length / 3;
  if (!n) throw new Error('no vertices');
  for (let i = 0; i < pos.length; i++) {
    if (!Number.isFinite(pos[i])) throw new Error(`vertex ${Math.floor(i / 3)} has a coordinate that is not a finite number`);
  }
  for (const i of faces) if (!(i >= 0 && i < n)) throw new Error('face index out of range');
  return { positions: Float32Array.from(pos), faces: Uint32Array.from(faces), values: null };
}

function fan(out, idx) {
  for (let k = 1; k + 1 < idx.length; k++) out.push(idx[0], idx[k], idx[k + 1]);
}

function readOff(text) {
  const lines = text.split(/\r?\n/).map((l) => l.replace(/#.*/, '').trim()).filter(Boolean);
  let li = 0;
  let header = lines[li++] || '';
  if (!/^[A-Z]*OFF/.test(header)) throw new Error('missing OFF header');
  let rest = header.replace(/^[A-Z]*OFF/, '').trim();
  if (!rest) rest = lines[li++] || '';
  const [nv, nf] = rest.split(/\s+/).map(Number);
  if (!(Number.isInteger(nv) && nv >= 0 && nv <= MAX_VERTICES && Number.isInteger(nf) && nf >= 0)) throw new Error('bad OFF counts');
  const pos = [];
  for (let v = 0; v < nv; v++) {
    const t = (lines[li++] || '').split(/\s+/).map(Number);
    if (t.length < 3 || t.slice(0, 3).some((x) => !Number.isFinite(x))) throw new Error(`bad vertex ${v}`);
    pos.push(t[0], t[1], t[2]);
  }
  const faces = [];
  for (let f = 0; f < nf; f++) {
    if (li >= lines.length) throw new Error(`OFF: the file ends after ${f} of its ${nf} faces`);
    const t = lines[li++].split(/\s+/).map(Number);
    fan(faces, t.slice(1, 1 + t[0]));
  }
  return result(pos, faces);
}

function readObj(text) {
  const pos = [];
  const faces = [];
  for (const raw of text.split(/\r?\n/)) {
    const line = raw.trim();
    if (line.startsWith('v ')) {
      const t = line.split(/\s+/).slice(1, 4).map(Number);
      pos.push(t[0], t[1], t[2]);
      if (pos.length > 3 * MAX_VERTICES) throw new Error('too many vertices');
    } else if (line.startsWith('f ')) {
      const n = pos.length / 3;
      const idx = line.split(/\s+/).slice(1).map((w) => {
        const i = parseInt(w, 10);
        return i < 0 ? n + i : i - 1;
      });
      fan(faces, idx);
    }
  }
  return result(pos, faces);
}

function readStl(buffer) {
  const dv = new DataView(buffer);
  const pos = [];
  const faces = [];
  const seen = new Map();
  const vertex = (x, y, z) => {
    const key = `${x},${y},${z}`;
    let i = seen.get(key);
    if (i === undefined) { i = pos.length / 3; pos.push(x, y, z); seen.set(key, i); }
    return i;
  };
  const n = buffer.byteLength >= 84 ? dv.getUint32(80, true) : -1;
  if (n >= 0 && buffer.byteLength === 84 + 50 * n) {
    for (let t = 0; t < n; t++) {
      const o = 84 + 50 * t + 12;
      const tri = [0, 1, 2].map((k) => vertex(dv.getFloat32(o + 12 * k, true), dv.getFloat32(o + 12 * k + 4, true), dv.getFloat32(o + 12 * k + 8, true)));
      faces.push(...tri);
    }
  } else {
    const text = new TextDecoder().decode(buffer);
    const re = /vertex\s+(\S+)\s+(\S+)\s+(\S+)/g;
    let m;
    const tri = [];
    while ((m = re.exec(text))) {
      tri.push(vertex(Number(m[1]), Number(m[2]), Number(m[3])));
      if (tri.length === 3) { faces.push(...tri); tri.length = 0; }
    }
  }
  if (!faces.length) throw new Error('STL: no triangles');
  return result(pos, faces);
}

const PLY_TYPES = {
  char: ['getInt8', 1], int8: ['getInt8', 1], uchar: ['getUint8', 1], uint8: ['getUint8', 1],
  short: ['getInt16', 2], int16: ['getInt16', 2], ushort: ['getUint16', 2], uint16: ['getUint16', 2],
  int: ['getInt32', 4], int32: ['getInt32', 4], uint: ['getUint32', 4], uint32: ['getUint32', 4],
  float: ['getFloat32', 4], float32: ['getFloat32', 4], double: ['getFloat64', 8], float64: ['getFloat64', 8],
};

function readPly(buffer) {
  const bytes = new Uint8Array(buffer);
  const headText = new TextDecoder().decode(bytes.slice(0, Math.min(bytes.length, 65536)));
  const end = headText.indexOf('end_header');
  if (end < 0) throw new Error('PLY header without end_header');
  let bodyStart = end + 'end_header'.length;
  while (bodyStart < headText.length && headText[bodyStart] !== '\n') bodyStart++;
  bodyStart = new TextEncoder().encode(headText.slice(0, bodyStart + 1)).length;
  let format = 'ascii';
  const elements = [];
  for (const line of headText.slice(0, end).split(/\r?\n/)) {
    const t = line.trim().split(/\s+/);
    if (t[0] === 'format') format = t[1];
    else if (t[0] === 'element') {
      const count = Number(t[2]);
      if (!(Number.isSafeInteger(count) && count >= 0)) throw new Error(`PLY: element ${t[1]} has a bad count ${JSON.stringify(t[2] ?? '')}`);
      elements.push({ name: t[1], count, props: [] });
    } else if (t[0] === 'property' && elements.length) {
      const props = elements[elements.length - 1].props;
      if (t[1] === 'list') props.push({ list: true, countType: t[2], type: t[3], name: t[4] });
      else props.push({ list: false, type: t[1], name: t[2] });
    }
  }
  const pos = [];
  const faces = [];
  const vertexEl = elements.find((el) => el.name === 'vertex');
  if (!vertexEl) throw new Error('PLY: no vertex element');
  if (vertexEl.count > MAX_VERTICES) throw new Error('too many vertices');
  const xyz = ['x', 'y', 'z'].map((n) => vertexEl.props.findIndex((p) => p.name === n && !p.list));
  if (xyz.some((i) => i < 0)) throw new Error('PLY: the vertex element lacks an x, y or z property');
  const take = (el, values) => {
    if (el === vertexEl) {
      pos.push(Number(values[xyz[0]]), Number(values[xyz[1]]), Number(values[xyz[2]]));
    } else if (el.name === 'face') {
      const i = el.props.findIndex((p) => p.list);
      if (i >= 0) fan(faces, values[i]);
      if (faces.length > 3 * MAX_TRIANGLES) throw new Error('too many triangles');
    }
  };
  // An element without properties holds no data (and reading it would loop on nothing).
  const withData = elements.filter((el) => el.props.length);
  if (format === 'ascii') {
    const tokens = new TextDecoder().decode(bytes.slice(bodyStart)).split(/\s+/).filter(Boolean);
    let k = 0;
    for (const el of withData) {
      for (let r = 0; r < el.count; r++) {
        if (k >= tokens.length) throw new Error(`PLY: the file ends at row ${r} of its ${el.count} ${el.name} rows`);
        const values = el.props.map((p) => {
          if (!p.list) return Number(tokens[k++]);
          const c = Number(tokens[k++]);
          const out = tokens.slice(k, k + c).map(Number);
          k += c;
          return out;
        });
        take(el, values);
      }
    }
  } else {
    const little = format === 'binary_little_endian';
    if (!little && format !== 'binary_big_endian') throw new Error(`PLY: unknown format ${format}`);
    const dv = new DataView(buffer);
    let o = bodyStart;
    let where = '';
    const read = (type) => {
      const spec = PLY_TYPES[type];
      if (!spec) throw new Error(`unknown PLY type ${type}`);
      if (o + spec[1] > buffer.byteLength) throw new Error(`PLY: the file ends inside ${where}`);
      const v = dv[spec[0]](o, little);
      o += spec[1];
      return v;
    };
    for (const el of withData) {
      for (let r = 0; r < el.count; r++) {
        where = `row ${r} of its ${el.count} ${el.name} rows`;
        const values = el.props.map((p) => {
          if (!p.list) return read(p.type);
          const c = read(p.countType);
          const out = [];
          for (let j = 0; j < c; j++) out.push(read(p.type));
          return out;
        });
        take(el, values);
      }
    }
  }
  return result(pos, faces);
}

// ---------- glTF 2.0 ----------

const GLB_MAGIC = 0x46546c67; // 'glTF'
const CHUNK_JSON = 0x4e4f534a; // 'JSON'
const CHUNK_BIN = 0x004e4942; // 'BIN\0'
const MAX_DRAWS = 100_000;
/** componentType -> [DataView getter, bytes, divisor when normalized]. */
const GL_COMPONENTS = {
  5120: ['getInt8', 1, 127], 5121: ['getUint8', 1, 255], 5122: ['getInt16', 2, 32767],
  5123: ['getUint16', 2, 65535], 5125: ['getUint32', 4, 4294967295], 5126: ['getFloat32', 4, 0],
};
const GL_TYPES = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4, MAT2: 4, MAT3: 9, MAT4: 16 };
const MODES = { 0: 'POINTS', 4: 'TRIANGLES', 5: 'TRIANGLE_STRIP', 6: 'TRIANGLE_FAN' };
const LINE_MODES = new Set([1, 2, 3]);
const UNSUPPORTED_REQUIRED = ['KHR_draco_mesh_compression', 'EXT_meshopt_compression', 'EXT_mesh_gpu_instancing'];
const IDENTITY = [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1];

/** A short, printable form of an untrusted JSON value for messages (strings quoted). */
function quote(v) {
  if (v === undefined) return 'missing';
  const t = typeof v === 'string' ? v : String(JSON.stringify(v));
  const cut = t.length > 60 ? `${t.slice(0, 60)}…` : t;
  return typeof v === 'string' ? JSON.stringify(cut) : cut;
}

/** `x` as a count or byte offset: a non-negative safe integer, else an Error naming `what`. */
function nat(x, what) {
  if (!Number.isSafeInteger(x) || x < 0) throw new Error(`glTF: ${what} is ${quote(x)}, not a non-negative integer`);
  return x;
}

/** The array property `name` of `obj` ([] when absent). */
function list(obj, name, what) {
  const v = obj[name];
  if (v === undefined) return [];
  if (!Array.isArray(v)) throw new Error(`glTF: ${what} is not an array`);
  return v;
}

/** Element `i` of `arr`, an object; `what` names the reference for the message. */
function item(arr, i, what, kind) {
  nat(i, what);
  if (i >= arr.length) throw new Error(`glTF: ${what} is ${kind} ${i} but the file has ${arr.length}`);
  const v = arr[i];
  if (!v || typeof v !== 'object' || Array.isArray(v)) throw new Error(`glTF: ${kind} ${i} is not an object`);
  return v;
}

function numbers(v, n, what) {
  if (!Array.isArray(v) || v.length !== n || !v.every(Number.isFinite)) throw new Error(`glTF: ${what} is not ${n} finite numbers`);
  return v;
}

/** The JSON chunk and the first BIN chunk of a GLB (other chunk types are skipped). */
function splitGlb(buffer) {
  const size = buffer.byteLength;
  if (size < 12) throw new Error(`GLB: the file has ${size} bytes; the header alone has 12`);
  const dv = new DataView(buffer);
  const version = dv.getUint32(4, true);
  if (version !== 2) throw new Error(`GLB: container version ${version} is not supported (only 2)`);
  const declared = dv.getUint32(8, true);
  if (declared < 20) throw new Error(`GLB: the header declares a total length of ${declared} bytes, less than a header and a chunk header`);
  if (declared > size) throw new Error(`GLB: the header declares ${declared} bytes but the file has ${size}`);
  let at = 12;
  let json = null;
  let bin = null;
  while (at < declared) {
    if (declared - at < 8) throw new Error(`GLB: the file ends inside a chunk header at byte ${at}`);
    const len = dv.getUint32(at, true);
    const type = dv.getUint32(at + 4, true);
    const start = at + 8;
    if (len > declared - start) throw new Error(`GLB: a chunk at byte ${at} declares ${len} bytes but only ${declared - start} follow`);
    if (type === CHUNK_JSON && !json) json = new Uint8Array(buffer, start, len);
    else if (type === CHUNK_BIN && json && !bin) bin = new Uint8Array(buffer, start, len);
    else if (!json) throw new Error('GLB: the first chunk is not the JSON chunk');
    at = start + len;
  }
  if (!json) throw new Error('GLB: the file has no JSON chunk');
  return { json, bin };
}

function decodeBase64(payload, i) {
  let text;
  try {
    text = atob(payload.trim());
  } catch {
    throw new Error(`glTF: buffer ${i}'s data URI is not valid base64`);
  }
  const out = new Uint8Array(text.length);
  for (let k = 0; k < text.length; k++) out[k] = text.charCodeAt(k);
  return out;
}

/** Column-major 4x4 product a * b. */
function mul(a, b) {
  if (a === IDENTITY) return b;
  const c = new Array(16).fill(0);
  for (let col = 0; col < 4; col++) {
    for (let row = 0; row < 4; row++) {
      let s = 0;
      for (let k = 0; k < 4; k++) s += a[4 * k + row] * b[4 * col + k];
      c[4 * col + row] = s;
    }
  }
  return c;
}

/** A node's local matrix: `matrix`, else translation * rotation * scale. */
function localMatrix(node, n) {
  if (node.matrix !== undefined) return numbers(node.matrix, 16, `node ${n}'s matrix`);
  if (node.translation === undefined && node.rotation === undefined && node.scale === undefined) return IDENTITY;
  const [tx, ty, tz] = node.translation === undefined ? [0, 0, 0] : numbers(node.translation, 3, `node ${n}'s translation`);
  const s = node.scale === undefined ? [1, 1, 1] : numbers(node.scale, 3, `node ${n}'s scale`);
  let [x, y, z, w] = node.rotation === undefined ? [0, 0, 0, 1] : numbers(node.rotation, 4, `node ${n}'s rotation`);
  const norm = Math.hypot(x, y, z, w);
  if (!(norm > 0 && Number.isFinite(norm))) throw new Error(`glTF: node ${n}'s rotation is not a usable quaternion`);
  x /= norm; y /= norm; z /= norm; w /= norm;
  const r = [
    [1 - 2 * (y * y + z * z), 2 * (x * y + z * w), 2 * (x * z - y * w)],
    [2 * (x * y - z * w), 1 - 2 * (x * x + z * z), 2 * (y * z + x * w)],
    [2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)],
  ];
  const m = [...IDENTITY];
  for (let col = 0; col < 3; col++) for (let row = 0; row < 3; row++) m[4 * col + row] = r[col][row] * s[col];
  m[12] = tx; m[13] = ty; m[14] = tz;
  return m;
}

function det3(m) {
  return m[0] * (m[5] * m[10] - m[9] * m[6]) - m[4] * (m[1] * m[10] - m[9] * m[2]) + m[8] * (m[1] * m[6] - m[5] * m[2]);
}

/** The meshes the default scene draws, each with its node's world matrix, depth first. */
function instances(root) {
  const nodes = list(root, 'nodes', 'nodes');
  const scenes = list(root, 'scenes', 'scenes');
  const meshes = list(root, 'meshes', 'meshes');
  let starts;
  const sceneIndex = root.scene !== undefined ? root.scene : scenes.length ? 0 : undefined;
  if (sceneIndex !== undefined) {
    const scene = item(scenes, sceneIndex, 'the default scene', 'scene');
    starts = list(scene, 'nodes', `scene ${sceneIndex}'s nodes`);
  } else if (!nodes.length) {
    return meshes.map((_, m) => [m, IDENTITY]); // no scenes, no nodes: every mesh once
  } else {
    const isChild = new Uint8Array(nodes.length);
    for (const node of nodes) {
      for (const c of (node && Array.isArray(node.children) ? node.children : [])) if (c >= 0 && c < nodes.length) isChild[c] = 1;
    }
    starts = nodes.map((_, n) => n).filter((n) => !isChild[n]);
  }
  const entered = new Uint8Array(nodes.length);
  const out = [];
  const stack = starts.slice().reverse().map((n) => [n, IDENTITY]);
  while (stack.length) {
    const [n, parent] = stack.pop();
    const node = item(nodes, n, 'a scene or node reference', 'node');
    if (entered[n]) throw new Error(`glTF: node ${n} is reached twice from the scene (node hierarchies must be trees)`);
    entered[n] = 1;
    const world = mul(parent, localMatrix(node, n));
    if (!world.every(Number.isFinite)) throw new Error(`glTF: the world transform of node ${n} is not finite`);
    if (node.mesh !== undefined) out.push([node.mesh, world]);
    const children = list(node, 'children', `node ${n}'s children`);
    for (let k = children.length - 1; k >= 0; k--) stack.push([children[k], world]);
  }
  return out;
}

/**
 * Reads a .glb or a .gltf: every primitive of every mesh of every node of the default
 * scene, with the node transforms applied. Triangles (lists, strips and fans, indexed or
 * not) make a mesh; when there are none, POINTS primitives make a point cloud. Lines are
 * skipped. Every count and offset is checked against the bytes that are really there
 * before anything is allocated.
 */
function readGltf(buffer) {
  const isGlb = buffer.byteLength >= 4 && new DataView(buffer).getUint32(0, true) === GLB_MAGIC;
  const { json, bin } = isGlb ? splitGlb(buffer) : { json: new Uint8Array(buffer), bin: null };
  let root;
  try {
    root = JSON.parse(new TextDecoder().decode(json).replace(/^\uFEFF/, ''));
  } catch (e) {
    throw new Error(`glTF: the JSON does not parse (${String(e.message).slice(0, 200)})`);
  }
  if (!root || typeof root !== 'object' || Array.isArray(root)) throw new Error('glTF: the JSON is not an object');
  const version = root.asset && root.asset.version;
  if (typeof version !== 'string' || !version.startsWith('2.')) {
    throw new Error(`glTF: asset version ${quote(version)} is not supported (only glTF 2.0)`);
  }
  const required = list(root, 'extensionsRequired', 'extensionsRequired');
  const unsupported = required.find((e) => UNSUPPORTED_REQUIRED.includes(e));
  if (unsupported) throw new Error(`glTF: the file requires the extension ${unsupported}, which this preview cannot read`);

  const buffers = list(root, 'buffers', 'buffers');
  const views = list(root, 'bufferViews', 'bufferViews');
  const accessors = list(root, 'accessors', 'accessors');
  const meshes = list(root, 'meshes', 'meshes');
  const decoded = new Map();
  const bufferBytes = (i, what) => {
    const b = item(buffers, i, what, 'buffer');
    if (decoded.has(i)) return decoded.get(i);
    const declared = nat(b.byteLength, `buffer ${i}'s byteLength`);
    let data;
    if (b.uri === undefined) {
      if (i !== 0 || !bin) throw new Error(`glTF: buffer ${i} has no uri and is not the GLB's BIN chunk`);
      data = bin;
    } else if (typeof b.uri !== 'string') {
      throw new Error(`glTF: buffer ${i}'s uri is not a string`);
    } else if (b.uri.startsWith('data:')) {
      const comma = b.uri.indexOf(',');
      if (comma < 0) throw new Error(`glTF: buffer ${i}'s data URI has no ','`);
      const meta = b.uri.slice(5, comma);
      if (!meta.endsWith(';base64')) throw new Error(`glTF: buffer ${i}'s data URI is not base64 (${quote(meta)})`);
      data = decodeBase64(b.uri.slice(comma + 1), i);
    } else {
      throw new Error(`glTF: buffer ${i} refers to the external file ${quote(b.uri)}; only embedded data is read (a .glb, or a .gltf with data: URIs)`);
    }
    if (data.length < declared) throw new Error(`glTF: buffer ${i} declares ${declared} bytes but its data has ${data.length}`);
    data = data.subarray(0, declared);
    decoded.set(i, data);
    return data;
  };

  /** Accessor `a` as {count, get(k, c)}, every element checked to lie inside its buffer. */
  const elements = (a, what, type, isIndex) => {
    const acc = item(accessors, a, what, 'accessor');
    if (acc.sparse !== undefined) throw new Error(`glTF: ${what} (accessor ${a}) is sparse; sparse accessors are not supported`);
    if (acc.bufferView === undefined) throw new Error(`glTF: ${what} (accessor ${a}) has no bufferView`);
    const comp = Number.isInteger(acc.componentType) ? GL_COMPONENTS[acc.componentType] : undefined;
    if (!comp) throw new Error(`glTF: accessor ${a} has an invalid componentType ${quote(acc.componentType)}`);
    if (acc.type !== type) throw new Error(`glTF: ${what} (accessor ${a}) must be of type ${type}, not ${quote(acc.type)}`);
    if (isIndex && ![5121, 5123, 5125].includes(acc.componentType)) throw new Error(`glTF: ${what} (accessor ${a}) must be unsigned integers`);
    const v = acc.bufferView;
    const view = item(views, v, `accessor ${a}'s bufferView`, 'buffer view');
    const data = bufferBytes(view.buffer, `buffer view ${v}'s buffer`);
    const viewStart = view.byteOffset === undefined ? 0 : nat(view.byteOffset, `buffer view ${v}'s byteOffset`);
    const viewLen = nat(view.byteLength, `buffer view ${v}'s byteLength`);
    if (viewStart + viewLen > data.length) {
      throw new Error(`glTF: buffer view ${v} spans bytes ${viewStart}..${viewStart + viewLen} but buffer ${view.buffer} has ${data.length} bytes`);
    }
    const size = comp[1];
    const elem = GL_TYPES[type] * size;
    const stride = !isIndex && view.byteStride !== undefined ? nat(view.byteStride, `buffer view ${v}'s byteStride`) : elem;
    if (stride < elem) throw new Error(`glTF: buffer view ${v} has byteStride ${stride}, less than the ${elem}-byte elements of accessor ${a}`);
    const offset = acc.byteOffset === undefined ? 0 : nat(acc.byteOffset, `accessor ${a}'s byteOffset`);
    const count = nat(acc.count, `accessor ${a}'s count`);
    const needed = count === 0 ? offset : offset + (count - 1) * stride + elem;
    if (needed > viewLen) {
      throw new Error(`glTF: ${what} (accessor ${a}) declares ${count} elements needing ${needed} bytes of buffer view ${v}, which has ${viewLen}`);
    }
    const dv = new DataView(data.buffer, data.byteOffset + viewStart + offset, needed - offset);
    const [getter, , divisor] = comp;
    const scale = acc.normalized && divisor ? divisor : 0;
    const get = (k, c) => {
      const x = dv[getter](k * stride + c * size, true);
      return scale ? Math.max(-1, x / scale) : x;
    };
    return { count, get };
  };

  const pos = [];
  const faces = [];
  const points = [];
  let draws = 0;
  let lines = 0;
  for (const [m, world] of instances(root)) {
    const mesh = item(meshes, m, 'a node\'s mesh', 'mesh');
    const prims = list(mesh, 'primitives', `mesh ${m}'s primitives`);
    for (let p = 0; p < prims.length; p++) {
      const prim = prims[p];
      const name = `mesh ${m} primitive ${p}`;
      if (!prim || typeof prim !== 'object') throw new Error(`glTF: ${name} is not an object`);
      const mode = prim.mode === undefined ? 4 : prim.mode;
      if (LINE_MODES.has(mode)) { lines++; continue; }
      if (!Number.isInteger(mode) || !MODES[mode]) throw new Error(`glTF: ${name} has an invalid mode ${quote(mode)}`);
      if (++draws > MAX_DRAWS) throw new Error(`glTF: the scene draws more than ${MAX_DRAWS} primitives`);
      const attrs = prim.attributes;
      if (!attrs || typeof attrs !== 'object' || attrs.POSITION === undefined) throw new Error(`glTF: ${name} has no POSITION attribute`);
      const el = elements(attrs.POSITION, `the POSITION of ${name}`, 'VEC3', false);
      const target = mode === 0 ? points : pos;
      if (target.length / 3 + el.count > MAX_VERTICES) throw new Error(`glTF: the scene draws more than ${MAX_VERTICES} vertices`);
      const base = pos.length / 3;
      for (let k = 0; k < el.count; k++) {
        const x = el.get(k, 0), y = el.get(k, 1), z = el.get(k, 2);
        for (let r = 0; r < 3; r++) {
          const q = world[r] * x + world[4 + r] * y + world[8 + r] * z + world[12 + r];
          if (!Number.isFinite(q)) throw new Error(`glTF: vertex ${k} of ${name} has a non-finite position`);
          target.push(q);
        }
      }
      if (mode === 0) continue;
      const nv = el.count;
      const ix = prim.indices === undefined ? null : elements(prim.indices, `the indices of ${name}`, 'SCALAR', true);
      const n = ix ? ix.count : nv;
      const nTri = mode === 4 ? Math.floor(n / 3) : Math.max(0, n - 2);
      if (faces.length / 3 + nTri > MAX_TRIANGLES) throw new Error(`glTF: the scene draws more than ${MAX_TRIANGLES} triangles`);
      const corner = (k) => {
        const i = ix ? ix.get(k, 0) : k;
        if (i >= nv) throw new Error(`glTF: index ${k} of ${name} is ${i} but the primitive has ${nv} vertices`);
        return base + i;
      };
      const flip = det3(world) < 0;
      for (let t = 0; t < nTri; t++) {
        let a, b, c;
        if (mode === 4) { a = 3 * t; b = 3 * t + 1; c = 3 * t + 2; }
        else if (mode === 5) { if (t % 2 === 0) { a = t; b = t + 1; } else { a = t + 1; b = t; } c = t + 2; }
        else { a = 0; b = t + 1; c = t + 2; }
        a = corner(a); b = corner(b); c = corner(c);
        if (flip) faces.push(a, c, b); else faces.push(a, b, c);
      }
    }
  }
  if (faces.length) return result(pos, faces);
  if (points.length) return result(points, []);
  throw new Error(`glTF: the scene draws no triangles and no points${lines ? ` (${lines} line primitives skipped)` : ''}`);
}
