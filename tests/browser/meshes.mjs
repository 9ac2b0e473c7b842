// Small test meshes, generated here (no data files): an icosphere, a stretched icosphere and
// a torus as OFF text; any of them as glTF 2.0 (.glb or .gltf); points on a sphere as a PLY
// point cloud.

/** Icosphere: the icosahedron subdivided `levels` times, projected to the unit sphere. */
export function icosphere(levels = 3, scale = [1, 1, 1]) {
  const t = (1 + Math.sqrt(5)) / 2;
  let verts = [[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t], [0, 1, -t],
    [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]].map(unit);
  let faces = [[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4], [11, 10, 2],
    [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8], [3, 8, 9], [4, 9, 5], [2, 4, 11],
    [6, 2, 10], [8, 6, 7], [9, 8, 1]];
  for (let l = 0; l < levels; l++) {
    const mid = new Map();
    const midpoint = (a, b) => {
      const key = a < b ? `${a},${b}` : `${b},${a}`;
      let i = mid.get(key);
      if (i === undefined) {
        i = verts.length;
        verts.push(unit([0, 1, 2].map((k) => (verts[a][k] + verts[b][k]) / 2)));
        mid.set(key, i);
      }
      return i;
    };
    const next = [];
    for (const [a, b, c] of faces) {
      const ab = midpoint(a, b), bc = midpoint(b, c), ca = midpoint(c, a);
      next.push([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]);
    }
    faces = next;
  }
  verts = verts.map((v) => v.map((x, k) => x * scale[k]));
  return toOff(verts, faces);
}

/** Torus with major radius R, minor radius r, n x m vertices. */
export function torus(R = 1, r = 0.35, n = 48, m = 20) {
  const verts = [];
  const faces = [];
  for (let i = 0; i < n; i++) {
    const u = (2 * Math.PI * i) / n;
    for (let j = 0; j < m; j++) {
      const v = (2 * Math.PI * j) / m;
      verts.push([(R + r * Math.cos(v)) * Math.cos(u), (R + r * Math.cos(v)) * Math.sin(u), r * Math.sin(v)]);
    }
  }
  for (let i = 0; i < n; i++) {
    for (let j = 0; j < m; j++) {
      const a = i * m + j, b = ((i + 1) % n) * m + j, c = ((i + 1) % n) * m + ((j + 1) % m), d = i * m + ((j + 1) % m);
      faces.push([a, b, c], [a, c, d]);
    }
  }
  return toOff(verts, faces);
}

function unit(v) {
  const l = Math.hypot(...v);
  return v.map((x) => x / l);
}

function toOff(verts, faces) {
  const lines = ['OFF', `${verts.length} ${faces.length} 0`];
  for (const v of verts) lines.push(v.map((x) => x.toFixed(6)).join(' '));
  for (const f of faces) lines.push(`3 ${f.join(' ')}`);
  return { text: `${lines.join('\n')}\n`, vertices: verts.length, faces: faces.length, verts, tris: faces };
}

const GL_TYPES = { SCALAR: 1, VEC2: 2, VEC3: 3, VEC4: 4 };

/**
 * Assembles a glTF 2.0 file. `accessor()` appends a typed array to the one binary buffer (as
 * its own buffer view) and returns the accessor's index; the caller fills in `json.meshes`,
 * `json.nodes` and `json.scenes`. `glb()` gives a binary container, `gltf()` JSON with the
 * buffer as a base64 `data:` URI; both return an ArrayBuffer.
 */
export function gltfBuilder() {
  const parts = [];
  let length = 0;
  const json = { asset: { version: '2.0', generator: 'tdsearch tests' }, buffers: [], bufferViews: [], accessors: [], meshes: [], nodes: [], scenes: [] };
  const bytes = () => {
    const out = new Uint8Array(length);
    let o = 0;
    for (const p of parts) { out.set(p, o); o += p.length; }
    return out;
  };
  return {
    json,
    /** `data` (a typed array) as an accessor of `type` ('VEC3', 'SCALAR'); `componentType` is GL's. */
    accessor(data, type, componentType, { byteStride, count, target } = {}) {
      const pad = (4 - (length % 4)) % 4;
      if (pad) { parts.push(new Uint8Array(pad)); length += pad; }
      const raw = new Uint8Array(data.buffer, data.byteOffset, data.byteLength);
      json.bufferViews.push({ buffer: 0, byteOffset: length, byteLength: raw.length, ...(byteStride ? { byteStride } : {}), ...(target ? { target } : {}) });
      parts.push(raw.slice());
      length += raw.length;
      const acc = { bufferView: json.bufferViews.length - 1, componentType, type, count: count ?? data.length / GL_TYPES[type] };
      if (type === 'VEC3' && componentType === 5126 && !byteStride) {
        acc.min = [0, 1, 2].map((a) => Math.min(...[...data].filter((_, i) => i % 3 === a)));
        acc.max = [0, 1, 2].map((a) => Math.max(...[...data].filter((_, i) => i % 3 === a)));
      }
      json.accessors.push(acc);
      return json.accessors.length - 1;
    },
    glb() {
      const bin = bytes();
      const j = { ...json, buffers: [{ byteLength: bin.length }] };
      const text = new TextEncoder().encode(JSON.stringify(j));
      const jsonLen = Math.ceil(text.length / 4) * 4;
      const binLen = Math.ceil(bin.length / 4) * 4;
      const total = 12 + 8 + jsonLen + (bin.length ? 8 + binLen : 0);
      const out = new Uint8Array(total);
      const dv = new DataView(out.buffer);
      dv.setUint32(0, 0x46546c67, true); // glTF
      dv.setUint32(4, 2, true);
      dv.setUint32(8, total, true);
      dv.setUint32(12, jsonLen, true);
      dv.setUint32(16, 0x4e4f534a, true); // JSON
      out.fill(0x20, 20, 20 + jsonLen);
      out.set(text, 20);
      if (bin.length) {
        dv.setUint32(20 + jsonLen, binLen, true);
        dv.setUint32(24 + jsonLen, 0x004e4942, true); // BIN\0
        out.set(bin, 28 + jsonLen);
      }
      return out.buffer;
    },
    gltf() {
      const bin = bytes();
      const uri = `data:application/octet-stream;base64,${Buffer.from(bin).toString('base64')}`;
      return new TextEncoder().encode(JSON.stringify({ ...json, buffers: [{ byteLength: bin.length, uri }] })).buffer;
    },
  };
}

/** A mesh of meshes.mjs (icosphere(), torus()) as one indexed-triangle glTF node, `translation` applied. */
export function meshGltf(mesh, { translation } = {}) {
  const b = gltfBuilder();
  const pos = b.accessor(Float32Array.from(mesh.verts.flat()), 'VEC3', 5126, { target: 34962 });
  const idx = b.accessor(Uint32Array.from(mesh.tris.flat()), 'SCALAR', 5125, { target: 34963 });
  b.json.meshes.push({ primitives: [{ attributes: { POSITION: pos }, indices: idx }] });
  b.json.nodes.push({ mesh: 0, ...(translation ? { translation } : {}) });
  b.json.scenes.push({ nodes: [0] });
  b.json.scene = 0;
  return b;
}

/** `n` points spread evenly over the unit sphere (a Fibonacci lattice), as [x, y, z] rows. */
export function spherePoints(n) {
  const out = [];
  const golden = Math.PI * (3 - Math.sqrt(5));
  for (let i = 0; i < n; i++) {
    const y = 1 - (2 * (i + 0.5)) / n;
    const r = Math.sqrt(1 - y * y);
    out.push([r * Math.cos(golden * i), y, r * Math.sin(golden * i)]);
  }
  return out;
}

/** Points as a PLY point cloud (a vertex element, no face element): ascii or binary little endian. */
export function pointCloudPly(points, { binary = false } = {}) {
  const header = `ply\nformat ${binary ? 'binary_little_endian' : 'ascii'} 1.0\nelement vertex ${points.length}\n`
    + 'property float x\nproperty float y\nproperty float z\nend_header\n';
  if (!binary) return new TextEncoder().encode(header + points.map((p) => p.map((x) => x.toFixed(6)).join(' ')).join('\n') + '\n');
  const h = new TextEncoder().encode(header);
  const out = new Uint8Array(h.length + 12 * points.length);
  out.set(h, 0);
  const dv = new DataView(out.buffer);
  points.forEach((p, i) => p.forEach((x, a) => dv.setFloat32(h.length + 12 * i + 4 * a, x, true)));
  return out;
}
