// The page's preview readers (web/assets/meshparse.js) on one torus written in every format
// and encoding they accept: each must give back the same vertices and triangles. Then the glTF
// reader's primitive modes, transforms and refusals, and point clouds (no faces) in PLY, OFF,
// OBJ and glTF.
import { test } from 'node:test';
import assert from 'node:assert/strict';
import fs from 'node:fs';
import { torus, gltfBuilder, meshGltf, spherePoints, pointCloudPly } from './meshes.mjs';

// web/ has no package.json, so load the module by its text (it imports nothing).
const source = fs.readFileSync(new URL('../../web/assets/meshparse.js', import.meta.url), 'utf8');
const { parseMesh } = await import(`data:text/javascript,${encodeURIComponent(source)}`);

const off = torus(12, 6);
const lines = off.text.trim().split('\n');
const [nv, nf] = lines[1].split(' ').map(Number);
const V = lines.slice(2, 2 + nv).map((l) => l.split(' ').map(Number));
const F = lines.slice(2 + nv, 2 + nv + nf).map((l) => l.split(' ').slice(1).map(Number));

function same(mesh, { merged = false } = {}) {
  assert.equal(mesh.faces.length, 3 * F.length);
  assert.equal(mesh.positions.length, 3 * V.length);
  for (let f = 0; f < F.length; f++) {
    for (let k = 0; k < 3; k++) {
      const got = mesh.faces[3 * f + k];
      const want = F[f][k];
      if (!merged) assert.equal(got, want);
      for (let a = 0; a < 3; a++) assert.ok(Math.abs(mesh.positions[3 * got + a] - V[want][a]) < 1e-5);
    }
  }
}

const buf = (s) => new TextEncoder().encode(s).buffer;

test('OFF', () => same(parseMesh(buf(off.text), 'off')));

test('OBJ with quads split into triangles and relative indices', () => {
  const obj = [...V.map((v) => `v ${v.join(' ')}`), ...F.map((f) => `f ${f.map((i) => `${i + 1}/1/1`).join(' ')}`)].join('\n');
  same(parseMesh(buf(obj), 'obj'));
  const quad = parseMesh(buf('v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf -4 -3 -2 -1\n'), 'obj');
  assert.deepEqual([...quad.faces], [0, 1, 2, 0, 2, 3]);
});

test('PLY ascii, binary little and big endian', () => {
  const header = (fmt) => `ply\nformat ${fmt} 1.0\ncomment t\nelement vertex ${V.length}\nproperty float x\nproperty float y\nproperty float z\nproperty uchar red\nelement face ${F.length}\nproperty list uchar int vertex_indices\nend_header\n`;
  const ascii = header('ascii') + V.map((v) => `${v.join(' ')} 7`).join('\n') + '\n' + F.map((f) => `3 ${f.join(' ')}`).join('\n') + '\n';
  same(parseMesh(buf(ascii), 'ply'));
  for (const little of [true, false]) {
    const h = new TextEncoder().encode(header(little ? 'binary_little_endian' : 'binary_big_endian'));
    const body = new DataView(new ArrayBuffer(V.length * 13 + F.length * 13));
    let o = 0;
    for (const v of V) { for (const x of v) { body.setFloat32(o, x, little); o += 4; } body.setUint8(o++, 7); }
    for (const f of F) { body.setUint8(o++, 3); for (const i of f) { body.setInt32(o, i, little); o += 4; } }
    const all = new Uint8Array(h.length + body.byteLength);
    all.set(h, 0);
    all.set(new Uint8Array(body.buffer), h.length);
    same(parseMesh(all.buffer, 'ply'));
  }
});

test('STL binary and ascii, vertices merged', () => {
  const dv = new DataView(new ArrayBuffer(84 + 50 * F.length));
  dv.setUint32(80, F.length, true);
  F.forEach((f, t) => f.forEach((i, k) => V[i].forEach((x, a) => dv.setFloat32(84 + 50 * t + 12 + 12 * k + 4 * a, x, true))));
  const bin = parseMesh(dv.buffer, 'stl');
  same(bin, { merged: true });
  const ascii = `solid t\n${F.map((f) => `facet normal 0 0 1\nouter loop\n${f.map((i) => `vertex ${V[i].join(' ')}`).join('\n')}\nendloop\nendfacet`).join('\n')}\nendsolid t\n`;
  same(parseMesh(buf(ascii), 'stl'), { merged: true });
});

test('nonsense is refused', () => {
  assert.throws(() => parseMesh(buf('OFF\n3 1 0\n0 0 0\n1 x 0\n'), 'off'));
  assert.throws(() => parseMesh(buf('OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 9\n'), 'off'));
  assert.throws(() => parseMesh(buf('ply\nformat ascii 1.0\n'), 'ply'));
});

// ---------- glTF ----------

const F32 = 5126, U8 = 5121, U16 = 5123, U32 = 5125;
const TRI = [0, 0, 0, 1, 0, 0, 0, 1, 0];

/** A one-node glTF of one primitive: `prim` gets POSITION from `positions` (and indices when given). */
function onePrimitive(positions, { indices, indexType = U16, mode, node = {}, stride } = {}) {
  const b = gltfBuilder();
  let pos;
  if (stride) {
    // Interleaved: each position followed by (stride - 12) bytes of something else.
    const per = stride / 4;
    const data = new Float32Array((positions.length / 3) * per).fill(9);
    for (let i = 0; i < positions.length / 3; i++) data.set(positions.slice(3 * i, 3 * i + 3), i * per);
    pos = b.accessor(data, 'VEC3', F32, { byteStride: stride, count: positions.length / 3 });
  } else {
    pos = b.accessor(Float32Array.from(positions), 'VEC3', F32);
  }
  const prim = { attributes: { POSITION: pos } };
  if (indices) {
    const T = { [U8]: Uint8Array, [U16]: Uint16Array, [U32]: Uint32Array }[indexType];
    prim.indices = b.accessor(T.from(indices), 'SCALAR', indexType);
  }
  if (mode !== undefined) prim.mode = mode;
  b.json.meshes.push({ primitives: [prim] });
  b.json.nodes.push({ mesh: 0, ...node });
  b.json.scenes.push({ nodes: [0] });
  return b;
}

const close = (got, want) => {
  assert.equal(got.length, want.length, `${got} vs ${want}`);
  for (let i = 0; i < want.length; i++) assert.ok(Math.abs(got[i] - want[i]) < 1e-6, `component ${i}: ${got[i]} vs ${want[i]} in ${[...got]}`);
};

test('glTF: the torus as .glb and as .gltf with a data: buffer', () => {
  const b = meshGltf(off);
  same(parseMesh(b.glb(), 'glb'));
  same(parseMesh(b.gltf(), 'gltf'));
  // Sniffed without a format hint, too.
  same(parseMesh(b.glb(), ''));
  same(parseMesh(b.gltf(), ''));
});

test('glTF: an indexed triangle under a translated node, in GLB', () => {
  const b = onePrimitive(TRI, { indices: [0, 1, 2], node: { translation: [1, 2, 3] } });
  const m = parseMesh(b.glb(), 'glb');
  close(m.positions, [1, 2, 3, 2, 2, 3, 1, 3, 3]);
  assert.deepEqual([...m.faces], [0, 1, 2]);
  assert.equal(m.values, null);
});

test('glTF: node hierarchy (matrix and TRS, column-major), default scene 0, mirrored winding', () => {
  const b = onePrimitive(TRI, { indices: [0, 1, 2], indexType: U8 });
  // node 1 (root): matrix translating by (10, 0, 0); node 0 (child): scale 2 then rotate 90 degrees about z.
  b.json.nodes[0] = { mesh: 0, scale: [2, 2, 2], rotation: [0, 0, Math.SQRT1_2, Math.SQRT1_2] };
  b.json.nodes.push({ matrix: [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 10, 0, 0, 1], children: [0] });
  b.json.scenes = [{ nodes: [1] }, { nodes: [0] }];
  delete b.json.scene;
  const m = parseMesh(b.gltf(), 'gltf');
  // (1,0,0) -> scale (2,0,0) -> rotate (0,2,0) -> translate (10,2,0); (0,1,0) -> (0,2,0) -> (-2,0,0) -> (8,0,0).
  close(m.positions, [10, 0, 0, 10, 2, 0, 8, 0, 0]);
  assert.deepEqual([...m.faces], [0, 1, 2]);
  // `scene` chooses another scene; a negative determinant reverses the winding.
  b.json.scene = 1;
  b.json.nodes[0].scale = [-1, 1, 1];
  const mirrored = parseMesh(b.glb(), 'glb');
  close(mirrored.positions, [0, 0, 0, 0, -1, 0, -1, 0, 0]);
  assert.deepEqual([...mirrored.faces], [0, 2, 1]);
});

test('glTF: a triangle strip (u8 indices) and a non-indexed fan, with byteStride', () => {
  const quad = [0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0];
  const strip = parseMesh(onePrimitive(quad, { indices: [0, 1, 2, 3], indexType: U8, mode: 5 }).glb(), 'glb');
  assert.deepEqual([...strip.faces], [0, 1, 2, 2, 1, 3]);
  close(strip.positions, quad);
  const five = [0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0, -1, 1, 0];
  const fanMesh = parseMesh(onePrimitive(five, { mode: 6, stride: 24 }).glb(), 'glb');
  assert.deepEqual([...fanMesh.faces], [0, 1, 2, 0, 2, 3, 0, 3, 4]);
  close(fanMesh.positions, five);
  // Non-indexed triangles, and u32 indices with two primitives in one mesh (the second offset).
  const b = onePrimitive(TRI);
  const second = b.accessor(Float32Array.from([5, 5, 5, 6, 5, 5, 5, 6, 5]), 'VEC3', F32);
  const idx = b.accessor(Uint32Array.from([2, 1, 0]), 'SCALAR', U32);
  b.json.meshes[0].primitives.push({ attributes: { POSITION: second }, indices: idx, mode: 4 });
  const two = parseMesh(b.glb(), 'glb');
  assert.deepEqual([...two.faces], [0, 1, 2, 5, 4, 3]);
  assert.equal(two.positions.length, 18);
});

test('glTF: POINTS primitives are a point cloud; lines are skipped', () => {
  const pts = spherePoints(40).flat();
  const b = onePrimitive(pts, { mode: 0, node: { translation: [0, 0, 1] } });
  const line = b.accessor(Float32Array.from(TRI), 'VEC3', F32);
  b.json.meshes[0].primitives.push({ attributes: { POSITION: line }, mode: 1 });
  const cloud = parseMesh(b.glb(), 'glb');
  assert.equal(cloud.faces.length, 0);
  close(cloud.positions, pts.map((x, i) => (i % 3 === 2 ? x + 1 : x)));
  // With triangles in the scene too, the mesh is what is drawn.
  const tri = b.accessor(Float32Array.from(TRI), 'VEC3', F32);
  b.json.meshes[0].primitives.push({ attributes: { POSITION: tri } });
  const mesh = parseMesh(b.glb(), 'glb');
  assert.deepEqual([...mesh.faces], [0, 1, 2]);
  assert.equal(mesh.positions.length, 9);
  // Only lines: nothing to draw.
  b.json.meshes[0].primitives = [{ attributes: { POSITION: line }, mode: 3 }];
  assert.throws(() => parseMesh(b.glb(), 'glb'), /no triangles and no points \(1 line primitives skipped\)/);
});

/** `fn` must throw an Error (not hang, not return) whose message matches `re`. */
function refuses(fn, re) {
  assert.throws(fn, (e) => {
    assert.ok(e instanceof Error, `threw ${e}`);
    assert.match(e.message, re);
    return true;
  });
}

test('glTF: hostile files are refused with a message', () => {
  const good = onePrimitive(TRI, { indices: [0, 1, 2] });
  const glb = new Uint8Array(good.glb());
  const copy = () => new Uint8Array(glb).buffer;
  // Truncated: inside the header, and shorter than the header's total length.
  refuses(() => parseMesh(glb.slice(0, 10).buffer, 'glb'), /GLB: the file has 10 bytes/);
  refuses(() => parseMesh(glb.slice(0, glb.length - 4).buffer, 'glb'), /declares \d+ bytes but the file has/);
  // A chunk whose length runs past the end.
  let buf = copy();
  new DataView(buf).setUint32(12, 1 << 30, true);
  refuses(() => parseMesh(buf, 'glb'), /a chunk at byte 12 declares 1073741824 bytes but only \d+ follow/);
  // The BIN chunk's length too.
  buf = copy();
  const jsonLen = new DataView(buf).getUint32(12, true);
  new DataView(buf).setUint32(20 + jsonLen, 0xffffffff, true);
  refuses(() => parseMesh(buf, 'glb'), /chunk at byte \d+ declares 4294967295 bytes/);
  // Wrong container version; a first chunk that is not JSON.
  buf = copy();
  new DataView(buf).setUint32(4, 1, true);
  refuses(() => parseMesh(buf, 'glb'), /container version 1/);
  buf = copy();
  new DataView(buf).setUint32(16, 0x004e4942, true);
  refuses(() => parseMesh(buf, 'glb'), /first chunk is not the JSON chunk/);

  const variant = (edit) => {
    const b = onePrimitive(TRI, { indices: [0, 1, 2] });
    edit(b.json);
    return b.glb();
  };
  // An accessor past its buffer view, a view past its buffer, a huge count (no allocation by it).
  refuses(() => parseMesh(variant((j) => { j.accessors[0].count = 4; }), 'glb'), /declares 4 elements needing 48 bytes of buffer view 0, which has 36/);
  refuses(() => parseMesh(variant((j) => { j.accessors[0].count = 2 ** 40; }), 'glb'), /declares 1099511627776 elements/);
  refuses(() => parseMesh(variant((j) => { j.bufferViews[0].byteLength = 4096; }), 'glb'), /buffer view 0 spans bytes 0..4096/);
  refuses(() => parseMesh(variant((j) => { j.accessors[0].byteOffset = -4; }), 'glb'), /not a non-negative integer/);
  refuses(() => parseMesh(variant((j) => { j.bufferViews[0].byteStride = 4; }), 'glb'), /byteStride 4, less than the 12-byte elements/);
  // An index out of range, a reference to a missing accessor or mesh, a node cycle.
  const bad = onePrimitive(TRI, { indices: [0, 1, 3] });
  refuses(() => parseMesh(bad.glb(), 'glb'), /index 2 of mesh 0 primitive 0 is 3 but the primitive has 3 vertices/);
  refuses(() => parseMesh(variant((j) => { j.meshes[0].primitives[0].indices = 7; }), 'glb'), /accessor 7 but the file has 2/);
  refuses(() => parseMesh(variant((j) => { j.nodes[0].mesh = 3; }), 'glb'), /mesh 3 but the file has 1/);
  refuses(() => parseMesh(variant((j) => { j.nodes[0].children = [0]; }), 'glb'), /node 0 is reached twice/);
  refuses(() => parseMesh(variant((j) => { j.meshes[0].primitives[0].mode = 9; }), 'glb'), /invalid mode 9/);
  refuses(() => parseMesh(variant((j) => { j.meshes[0].primitives[0].mode = '5'; }), 'glb'), /invalid mode "5"/);
  refuses(() => parseMesh(variant((j) => { j.accessors[1].componentType = F32; }), 'glb'), /must be unsigned integers/);
  refuses(() => parseMesh(variant((j) => { j.accessors[0].type = 'VEC2'; }), 'glb'), /must be of type VEC3/);
  refuses(() => parseMesh(variant((j) => { j.asset.version = '1.0'; }), 'glb'), /version "1.0" is not supported/);
  refuses(() => parseMesh(variant((j) => { j.nodes[0].rotation = [0, 0, 0, 0]; }), 'glb'), /not a usable quaternion/);
  // .gltf: bad JSON, an external buffer, bad base64, data shorter than declared.
  refuses(() => parseMesh(buf0('{"asset": {"version": "2.0"'), 'gltf'), /the JSON does not parse/);
  const ext = JSON.parse(new TextDecoder().decode(good.gltf()));
  ext.buffers[0].uri = 'triangle.bin';
  refuses(() => parseMesh(buf0(JSON.stringify(ext)), 'gltf'), /external file "triangle.bin"/);
  ext.buffers[0].uri = 'data:application/octet-stream;base64,@@@@';
  refuses(() => parseMesh(buf0(JSON.stringify(ext)), 'gltf'), /not valid base64/);
  ext.buffers[0].uri = 'data:application/octet-stream;base64,AAAA';
  refuses(() => parseMesh(buf0(JSON.stringify(ext)), 'gltf'), /buffer 0 declares 42 bytes but its data has 3/);
});

function buf0(s) { return new TextEncoder().encode(s).buffer; }

// ---------- point clouds ----------

const CLOUD = spherePoints(50);

function isCloud(m) {
  assert.equal(m.faces.length, 0);
  assert.equal(m.positions.length, 3 * CLOUD.length);
  CLOUD.forEach((p, i) => p.forEach((x, a) => assert.ok(Math.abs(m.positions[3 * i + a] - x) < 1e-5)));
}

test('point clouds: PLY (ascii, binary) without faces, OFF with 0 faces, OBJ with v lines only', () => {
  isCloud(parseMesh(pointCloudPly(CLOUD).buffer, 'ply'));
  isCloud(parseMesh(pointCloudPly(CLOUD, { binary: true }).buffer, 'ply'));
  isCloud(parseMesh(pointCloudPly(CLOUD, { binary: true }).buffer, ''));
  const text = CLOUD.map((p) => p.map((x) => x.toFixed(6)).join(' '));
  // A face element with no rows is a point cloud too.
  const withEmptyFaces = `ply\nformat ascii 1.0\nelement vertex ${CLOUD.length}\nproperty float x\nproperty float y\nproperty float z\n`
    + `element face 0\nproperty list uchar int vertex_indices\nend_header\n${text.join('\n')}\n`;
  isCloud(parseMesh(buf(withEmptyFaces), 'ply'));
  isCloud(parseMesh(buf(`OFF\n${CLOUD.length} 0 0\n${text.join('\n')}\n`), 'off'));
  isCloud(parseMesh(buf(`# points\n${text.map((l) => `v ${l}`).join('\n')}\n`), 'obj'));
});

test('point clouds and meshes that end early or say nothing are refused, not looped over', () => {
  refuses(() => parseMesh(buf('OFF\n3 1000000000000 0\n0 0 0\n1 0 0\n0 1 0\n'), 'off'), /ends after 0 of its 1000000000000 faces/);
  const head = (n) => `ply\nformat ascii 1.0\nelement vertex ${n}\nproperty float x\nproperty float y\nproperty float z\n`;
  refuses(() => parseMesh(buf(`${head(3)}element face 1000000000000\nproperty list uchar int vertex_indices\nend_header\n0 0 0 1 0 0 0 1 0\n`), 'ply'), /ends at row 0 of its 1000000000000 face rows/);
  const bin = pointCloudPly(CLOUD, { binary: true });
  refuses(() => parseMesh(bin.slice(0, bin.length - 5).buffer, 'ply'), /ends inside row 49 of its 50 vertex rows/);
  refuses(() => parseMesh(buf(`${head(0)}end_header\n`), 'ply'), /no vertices/);
  refuses(() => parseMesh(buf('hello\n'), ''), /no vertices/);
  refuses(() => parseMesh(buf('v 1 2\nv 0 0 0\n'), 'obj'), /vertex 0 .*not a finite number/);
});
