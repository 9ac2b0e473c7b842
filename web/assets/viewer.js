// A small mesh renderer: plain WebGL (1 or 2), orbit by drag or arrow keys, zoom by wheel
// or +/-, per-vertex colours from a scalar field (blue = cold to red = hot, the "jet"
// ramp of the paper's figures), flat or smooth shading with normals computed here, and
// optional edges. A geometry without faces (a point cloud) is drawn as points, sized from the
// canvas. Without WebGL it falls back to a Canvas 2D painter's-algorithm view.

/** The blue -> cyan -> yellow -> red ramp for t in [0, 1], as [r, g, b] in [0, 1]. */
export function colormap(t) {
  const c = (x) => Math.min(1, Math.max(0, x));
  const u = c(t);
  return [c(1.5 - Math.abs(4 * u - 3)), c(1.5 - Math.abs(4 * u - 2)), c(1.5 - Math.abs(4 * u - 1))];
}

/** CSS colour of colormap(t). */
export function colormapCss(t) {
  const [r, g, b] = colormap(t);
  return `rgb(${Math.round(r * 255)}, ${Math.round(g * 255)}, ${Math.round(b * 255)})`;
}

const VERT = `
attribute vec3 aPos;
attribute vec3 aNormal;
attribute vec3 aColor;
uniform mat4 uMV;
uniform mat4 uP;
varying vec3 vN;
varying vec3 vC;
varying vec3 vV;
void main() {
  vec4 p = uMV * vec4(aPos, 1.0);
  vV = p.xyz;
  vN = (uMV * vec4(aNormal, 0.0)).xyz;
  vC = aColor;
  gl_Position = uP * p;
}`;

const FRAG = `
precision mediump float;
varying vec3 vN;
varying vec3 vC;
varying vec3 vV;
uniform float uLit;
void main() {
  vec3 n = normalize(vN);
  vec3 v = normalize(-vV);
  float d = abs(dot(n, v));
  vec3 lit = vC * (0.32 + 0.68 * d) + vec3(0.18) * pow(d, 48.0);
  // uLit = 0 draws edges: the surface colour, darkened, so dense meshes keep their hue.
  gl_FragColor = vec4(mix(vC * 0.45, lit, uLit), 1.0);
}`;

// Point clouds: round points whose size scales with the canvas (uSize, in pixels at the
// default distance) and with perspective, darkened with depth so the far side reads as far.
const POINT_VERT = `
attribute vec3 aPos;
attribute vec3 aColor;
uniform mat4 uMV;
uniform mat4 uP;
uniform float uSize;
uniform float uDist;
varying vec3 vC;
void main() {
  vec4 p = uMV * vec4(aPos, 1.0);
  float depth = clamp((-p.z - uDist + 1.0) / 2.0, 0.0, 1.0);
  vC = aColor * (1.0 - 0.45 * depth);
  gl_Position = uP * p;
  gl_PointSize = max(1.0, uSize * 3.0 / -p.z);
}`;

const POINT_FRAG = `
precision mediump float;
varying vec3 vC;
void main() {
  vec2 d = gl_PointCoord - vec2(0.5);
  if (dot(d, d) > 0.25) discard;
  gl_FragColor = vec4(vC, 1.0);
}`;

/** The colour of points without a field: a neutral slate, darker than the mesh grey so it shows. */
const POINT_GREY = [0.4, 0.42, 0.47];

/** Point size in pixels for a canvas of w x h pixels (at the default distance). */
export function pointSize(w, h) {
  return Math.max(2, Math.min(w, h) / 110);
}

// Column-major 4x4 matrices.
function perspective(fovy, aspect, near, far) {
  const f = 1 / Math.tan(fovy / 2);
  const nf = 1 / (near - far);
  return new Float32Array([f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
}

function modelView(yaw, pitch, dist) {
  const cy = Math.cos(yaw), sy = Math.sin(yaw), cp = Math.cos(pitch), sp = Math.sin(pitch);
  // Rx(pitch) * Ry(yaw), then translate by -dist along z.
  return new Float32Array([
    cy, sp * sy, -cp * sy, 0,
    0, cp, sp, 0,
    sy, -sp * cy, cp * cy, 0,
    0, 0, -dist, 1,
  ]);
}

/**
 * Geometry ready to draw: centred, scaled to unit radius, with normals and colours. With no
 * (valid) faces it is a point cloud: `points` is true and `m` is 0.
 */
export function prepareMesh({ positions, faces, values }) {
  const n = Math.floor(positions.length / 3);
  const m = Math.floor(faces.length / 3);
  let lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
  for (let i = 0; i < n; i++) {
    for (let a = 0; a < 3; a++) {
      const x = positions[3 * i + a];
      if (x < lo[a]) lo[a] = x;
      if (x > hi[a]) hi[a] = x;
    }
  }
  const centre = [0, 1, 2].map((a) => (lo[a] + hi[a]) / 2);
  let r2 = 0;
  for (let i = 0; i < n; i++) {
    let d = 0;
    for (let a = 0; a < 3; a++) d += (positions[3 * i + a] - centre[a]) ** 2;
    if (d > r2) r2 = d;
  }
  const scale = r2 > 0 ? 1 / Math.sqrt(r2) : 1;
  const pos = new Float32Array(3 * n);
  for (let i = 0; i < n; i++) for (let a = 0; a < 3; a++) pos[3 * i + a] = (positions[3 * i + a] - centre[a]) * scale;

  const idx = new Uint32Array(3 * m);
  let kept = 0;
  for (let f = 0; f < m; f++) {
    const a = faces[3 * f], b = faces[3 * f + 1], c = faces[3 * f + 2];
    if (a < n && b < n && c < n) { idx[3 * kept] = a; idx[3 * kept + 1] = b; idx[3 * kept + 2] = c; kept++; }
  }
  const tri = idx.subarray(0, 3 * kept);

  // Face normals (area-weighted, unnormalised) summed into vertex normals.
  const fnorm = new Float32Array(3 * kept);
  const vnorm = new Float32Array(3 * n);
  for (let f = 0; f < kept; f++) {
    const a = 3 * tri[3 * f], b = 3 * tri[3 * f + 1], c = 3 * tri[3 * f + 2];
    const ux = pos[b] - pos[a], uy = pos[b + 1] - pos[a + 1], uz = pos[b + 2] - pos[a + 2];
    const vx = pos[c] - pos[a], vy = pos[c + 1] - pos[a + 1], vz = pos[c + 2] - pos[a + 2];
    const nx = uy * vz - uz * vy, ny = uz * vx - ux * vz, nz = ux * vy - uy * vx;
    fnorm[3 * f] = nx; fnorm[3 * f + 1] = ny; fnorm[3 * f + 2] = nz;
    for (const v of [a, b, c]) { vnorm[v] += nx; vnorm[v + 1] += ny; vnorm[v + 2] += nz; }
  }
  const unit = (arr) => {
    for (let i = 0; i < arr.length; i += 3) {
      const l = Math.hypot(arr[i], arr[i + 1], arr[i + 2]) || 1;
      arr[i] /= l; arr[i + 1] /= l; arr[i + 2] /= l;
    }
  };
  unit(fnorm); unit(vnorm);

  let vmin = Infinity, vmax = -Infinity;
  const hasValues = values && values.length === n;
  if (hasValues) for (let i = 0; i < n; i++) { const v = values[i]; if (v < vmin) vmin = v; if (v > vmax) vmax = v; }
  // Values the API already scaled to [0, 1] are shown as they are; others are stretched.
  const unitRange = hasValues && vmin >= 0 && vmax <= 1;
  const lo0 = unitRange ? 0 : vmin;
  const span = unitRange ? 1 : hasValues && vmax > vmin ? vmax - vmin : 1;
  const points = kept === 0;
  const col = new Float32Array(3 * n);
  for (let i = 0; i < n; i++) {
    const rgb = hasValues ? colormap((values[i] - lo0) / span) : points ? POINT_GREY : [0.75, 0.75, 0.78];
    col[3 * i] = rgb[0]; col[3 * i + 1] = rgb[1]; col[3 * i + 2] = rgb[2];
  }

  // Unique edges for the optional wireframe.
  const seen = new Set();
  const edges = [];
  for (let f = 0; f < kept; f++) {
    for (let e = 0; e < 3; e++) {
      const a = tri[3 * f + e], b = tri[3 * f + ((e + 1) % 3)];
      const key = a < b ? a * n + b : b * n + a;
      if (!seen.has(key)) { seen.add(key); edges.push(a, b); }
    }
  }
  return {
    n, m: kept, points, pos, tri, fnorm, vnorm, col, edges: new Uint32Array(edges),
    range: hasValues ? [lo0, lo0 + span] : null,
    dataRange: hasValues ? [vmin, vmax] : null,
  };
}

function flatBuffers(g) {
  const P = new Float32Array(9 * g.m), N = new Float32Array(9 * g.m), C = new Float32Array(9 * g.m);
  for (let f = 0; f < g.m; f++) {
    for (let k = 0; k < 3; k++) {
      const v = g.tri[3 * f + k], o = 9 * f + 3 * k;
      for (let a = 0; a < 3; a++) {
        P[o + a] = g.pos[3 * v + a];
        N[o + a] = g.fnorm[3 * f + a];
        C[o + a] = g.col[3 * v + a];
      }
    }
  }
  return { P, N, C };
}

export class Viewer {
  /**
   * @param {HTMLCanvasElement} canvas
   * @param {{interactive?: boolean, preserve?: boolean, background?: number[]}} options
   */
  constructor(canvas, { interactive = true, preserve = false, background = [0.97, 0.97, 0.98] } = {}) {
    this.canvas = canvas;
    this.background = background;
    this.shading = 'smooth';
    this.showEdges = false;
    this.geometry = null;
    this.frame = 0;
    this.resetView();
    const attrs = { antialias: true, preserveDrawingBuffer: preserve, alpha: false };
    this.gl = canvas.getContext('webgl2', attrs) || canvas.getContext('webgl', attrs);
    this.mode = this.gl ? 'webgl' : 'canvas2d';
    if (this.gl) this.initGl(); else this.ctx = canvas.getContext('2d');
    canvas.dataset.renderer = this.mode;
    canvas.addEventListener('webglcontextlost', (e) => { e.preventDefault(); this.lost = true; });
    canvas.addEventListener('webglcontextrestored', () => { this.lost = false; this.initGl(); this.upload(); this.requestRender(); });
    if (interactive) this.bindInput();
  }

  initGl() {
    const gl = this.gl;
    this.uint = gl instanceof WebGL2RenderingContext || !!gl.getExtension('OES_element_index_uint');
    const shader = (type, src) => {
      const s = gl.createShader(type);
      gl.shaderSource(s, src);
      gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      return s;
    };
    const program = (vs, fs) => {
      const p = gl.createProgram();
      gl.attachShader(p, shader(gl.VERTEX_SHADER, vs));
      gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
      gl.linkProgram(p);
      if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
      return p;
    };
    const p = program(VERT, FRAG);
    this.prog = p;
    this.loc = {
      aPos: gl.getAttribLocation(p, 'aPos'), aNormal: gl.getAttribLocation(p, 'aNormal'),
      aColor: gl.getAttribLocation(p, 'aColor'), uMV: gl.getUniformLocation(p, 'uMV'),
      uP: gl.getUniformLocation(p, 'uP'), uLit: gl.getUniformLocation(p, 'uLit'),
    };
    const q = program(POINT_VERT, POINT_FRAG);
    this.pointProg = q;
    this.pointLoc = {
      aPos: gl.getAttribLocation(q, 'aPos'), aColor: gl.getAttribLocation(q, 'aColor'),
      uMV: gl.getUniformLocation(q, 'uMV'), uP: gl.getUniformLocation(q, 'uP'),
      uSize: gl.getUniformLocation(q, 'uSize'), uDist: gl.getUniformLocation(q, 'uDist'),
    };
    this.pointRange = gl.getParameter(gl.ALIASED_POINT_SIZE_RANGE) || [1, 1];
    this.buffers = {};
    this.enabled = new Set(); // vertex attribute arrays enabled (shared by both programs)
  }

  /** Disables every attribute array the last draw enabled: the two programs' slots differ. */
  resetAttribs() {
    for (const loc of this.enabled) this.gl.disableVertexAttribArray(loc);
    this.enabled.clear();
  }

  /** Feeds attribute `loc` (if the program has it) from buffer `b`, 3 floats a vertex. */
  bindAttrib(loc, b) {
    if (loc < 0) return;
    const gl = this.gl;
    gl.bindBuffer(gl.ARRAY_BUFFER, b);
    gl.enableVertexAttribArray(loc);
    gl.vertexAttribPointer(loc, 3, gl.FLOAT, false, 0, 0);
    this.enabled.add(loc);
  }

  resetView() {
    this.yaw = 0.6;
    this.pitch = 0.35;
    this.dist = 3.0;
    this.requestRender();
  }

  /**
   * Shows a mesh ({positions, faces, values}), or a point cloud (no faces); returns its
   * prepared geometry.
   */
  setMesh(mesh) {
    this.geometry = prepareMesh(mesh);
    this.upload();
    this.requestRender();
    return this.geometry;
  }

  clear() {
    this.geometry = null;
    this.requestRender();
  }

  setShading(mode) { this.shading = mode === 'flat' ? 'flat' : 'smooth'; this.upload(); this.requestRender(); }

  setEdges(on) { this.showEdges = !!on; this.requestRender(); }

  upload() {
    const gl = this.gl, g = this.geometry;
    if (!gl || !g || this.lost) return;
    for (const b of Object.values(this.buffers)) gl.deleteBuffer(b);
    this.buffers = {};
    const buf = (target, data) => {
      const b = gl.createBuffer();
      gl.bindBuffer(target, b);
      gl.bufferData(target, data, gl.STATIC_DRAW);
      return b;
    };
    if (g.points) {
      this.buffers.P = buf(gl.ARRAY_BUFFER, g.pos);
      this.buffers.C = buf(gl.ARRAY_BUFFER, g.col);
      this.indexed = false;
      this.count = g.n;
      return;
    }
    // Without 32-bit indices (old WebGL 1), everything is drawn unindexed.
    if (this.shading === 'flat' || !this.uint) {
      const f = flatBuffers(g);
      this.buffers.P = buf(gl.ARRAY_BUFFER, f.P);
      this.buffers.N = buf(gl.ARRAY_BUFFER, f.N);
      this.buffers.C = buf(gl.ARRAY_BUFFER, f.C);
      this.indexed = false;
      this.count = 3 * g.m;
    } else {
      this.buffers.P = buf(gl.ARRAY_BUFFER, g.pos);
      this.buffers.N = buf(gl.ARRAY_BUFFER, g.vnorm);
      this.buffers.C = buf(gl.ARRAY_BUFFER, g.col);
      this.buffers.I = buf(gl.ELEMENT_ARRAY_BUFFER, g.tri);
      this.indexed = true;
      this.count = g.tri.length;
    }
    if (this.uint) {
      this.buffers.EP = buf(gl.ARRAY_BUFFER, g.pos);
      this.buffers.EC = buf(gl.ARRAY_BUFFER, g.col);
      this.buffers.E = buf(gl.ELEMENT_ARRAY_BUFFER, g.edges);
    }
  }

  /** Draws on the next animation frame (coalesced). */
  requestRender() {
    if (this.frame) return;
    this.frame = requestAnimationFrame(() => { this.frame = 0; this.render(); });
  }

  resize() {
    const dpr = Math.min(window.devicePixelRatio || 1, 2);
    const w = Math.max(1, Math.round(this.canvas.clientWidth * dpr));
    const h = Math.max(1, Math.round(this.canvas.clientHeight * dpr));
    if (this.canvas.clientWidth && (this.canvas.width !== w || this.canvas.height !== h)) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
  }

  /** Draws now. */
  render() {
    if (this.lost) return;
    if (this.mode === 'webgl') this.renderGl(); else this.render2d();
    this.canvas.dataset.triangles = String(this.geometry ? this.geometry.m : 0);
    this.canvas.dataset.points = String(this.geometry && this.geometry.points ? this.geometry.n : 0);
    this.canvas.dataset.frames = String(Number(this.canvas.dataset.frames || 0) + 1);
  }

  renderGl() {
    const gl = this.gl, g = this.geometry, L = this.loc;
    const w = this.canvas.width, h = this.canvas.height;
    gl.viewport(0, 0, w, h);
    gl.clearColor(this.background[0], this.background[1], this.background[2], 1);
    gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!g || !this.buffers.P) return;
    gl.enable(gl.DEPTH_TEST);
    this.resetAttribs();
    if (g.points) { this.renderPointsGl(w, h); return; }
    gl.useProgram(this.prog);
    gl.uniformMatrix4fv(L.uP, false, perspective(0.7, w / h, 0.05, 50));
    gl.uniformMatrix4fv(L.uMV, false, modelView(this.yaw, this.pitch, this.dist));
    const attr = (loc, b) => this.bindAttrib(loc, b);
    attr(L.aPos, this.buffers.P);
    attr(L.aNormal, this.buffers.N);
    attr(L.aColor, this.buffers.C);
    gl.uniform1f(L.uLit, 1);
    gl.enable(gl.POLYGON_OFFSET_FILL);
    gl.polygonOffset(1, 1);
    if (this.indexed) {
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buffers.I);
      gl.drawElements(gl.TRIANGLES, this.count, gl.UNSIGNED_INT, 0);
    } else {
      gl.drawArrays(gl.TRIANGLES, 0, this.count);
    }
    gl.disable(gl.POLYGON_OFFSET_FILL);
    if (this.showEdges && this.buffers.E) {
      attr(L.aPos, this.buffers.EP);
      attr(L.aColor, this.buffers.EC);
      if (L.aNormal >= 0) { gl.disableVertexAttribArray(L.aNormal); gl.vertexAttrib3f(L.aNormal, 0, 0, 1); }
      gl.uniform1f(L.uLit, 0);
      gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buffers.E);
      gl.drawElements(gl.LINES, g.edges.length, gl.UNSIGNED_INT, 0);
    }
  }

  renderPointsGl(w, h) {
    const gl = this.gl, L = this.pointLoc;
    gl.useProgram(this.pointProg);
    gl.uniformMatrix4fv(L.uP, false, perspective(0.7, w / h, 0.05, 50));
    gl.uniformMatrix4fv(L.uMV, false, modelView(this.yaw, this.pitch, this.dist));
    // The size the shader gives at the nearest point must stay inside what the GPU draws.
    const near = Math.max(0.3, this.dist - 1);
    gl.uniform1f(L.uSize, Math.min(pointSize(w, h), this.pointRange[1] * near / 3));
    gl.uniform1f(L.uDist, this.dist);
    this.bindAttrib(L.aPos, this.buffers.P);
    this.bindAttrib(L.aColor, this.buffers.C);
    gl.drawArrays(gl.POINTS, 0, this.count);
  }

  /** Canvas 2D projection of every vertex: screen `px` (x, y pairs) and eye-space depth `pz`. */
  project2d(g, w, h) {
    const mv = modelView(this.yaw, this.pitch, this.dist);
    const f = 1 / Math.tan(0.35), s = Math.min(w, h) / 2;
    const px = new Float32Array(2 * g.n), pz = new Float32Array(g.n);
    for (let i = 0; i < g.n; i++) {
      const x = g.pos[3 * i], y = g.pos[3 * i + 1], z = g.pos[3 * i + 2];
      const ex = mv[0] * x + mv[4] * y + mv[8] * z + mv[12];
      const ey = mv[1] * x + mv[5] * y + mv[9] * z + mv[13];
      const ez = mv[2] * x + mv[6] * y + mv[10] * z + mv[14];
      px[2 * i] = w / 2 + (f * ex / -ez) * s;
      px[2 * i + 1] = h / 2 - (f * ey / -ez) * s;
      pz[i] = ez;
    }
    return { mv, px, pz };
  }

  /** Canvas 2D: the points as small squares, far ones first and darker. */
  render2dPoints(ctx, g, w, h) {
    const { px, pz } = this.project2d(g, w, h);
    const order = Uint32Array.from({ length: g.n }, (_, i) => i);
    order.sort((a, b) => pz[a] - pz[b]);
    const size = Math.max(1, Math.round(pointSize(w, h) * 3 / this.dist));
    for (const i of order) {
      const depth = Math.min(1, Math.max(0, (-pz[i] - this.dist + 1) / 2));
      const k = 1 - 0.45 * depth;
      const col = [0, 1, 2].map((ch) => Math.round(255 * k * g.col[3 * i + ch]));
      ctx.fillStyle = `rgb(${col[0]}, ${col[1]}, ${col[2]})`;
      ctx.fillRect(Math.round(px[2 * i] - size / 2), Math.round(px[2 * i + 1] - size / 2), size, size);
    }
  }

  render2d() {
    const ctx = this.ctx, g = this.geometry;
    const w = this.canvas.width, h = this.canvas.height;
    const [br, bg, bb] = this.background.map((x) => Math.round(x * 255));
    ctx.fillStyle = `rgb(${br}, ${bg}, ${bb})`;
    ctx.fillRect(0, 0, w, h);
    if (!g) return;
    if (g.points) { this.render2dPoints(ctx, g, w, h); return; }
    const { mv, px, pz } = this.project2d(g, w, h);
    const nz = new Float32Array(g.m);
    const order = new Uint32Array(g.m);
    const depth = new Float32Array(g.m);
    for (let t = 0; t < g.m; t++) {
      order[t] = t;
      depth[t] = pz[g.tri[3 * t]] + pz[g.tri[3 * t + 1]] + pz[g.tri[3 * t + 2]];
      const x = g.fnorm[3 * t], y = g.fnorm[3 * t + 1], z = g.fnorm[3 * t + 2];
      nz[t] = Math.abs(mv[2] * x + mv[6] * y + mv[10] * z);
    }
    order.sort((a, b) => depth[a] - depth[b]);
    for (const t of order) {
      const a = g.tri[3 * t], b = g.tri[3 * t + 1], c = g.tri[3 * t + 2];
      const k = 0.32 + 0.68 * nz[t];
      const col = [0, 1, 2].map((ch) => Math.round(255 * Math.min(1, k * (g.col[3 * a + ch] + g.col[3 * b + ch] + g.col[3 * c + ch]) / 3)));
      ctx.fillStyle = ctx.strokeStyle = `rgb(${col[0]}, ${col[1]}, ${col[2]})`;
      ctx.beginPath();
      ctx.moveTo(px[2 * a], px[2 * a + 1]);
      ctx.lineTo(px[2 * b], px[2 * b + 1]);
      ctx.lineTo(px[2 * c], px[2 * c + 1]);
      ctx.closePath();
      ctx.fill();
      if (!this.showEdges) ctx.stroke(); else { ctx.strokeStyle = 'rgba(30,30,50,0.6)'; ctx.stroke(); }
    }
  }

  bindInput() {
    const c = this.canvas;
    let drag = null;
    c.addEventListener('pointerdown', (e) => {
      drag = { x: e.clientX, y: e.clientY, id: e.pointerId };
      c.setPointerCapture(e.pointerId);
    });
    c.addEventListener('pointermove', (e) => {
      if (!drag || e.pointerId !== drag.id) return;
      this.orbit((e.clientX - drag.x) * 0.01, (e.clientY - drag.y) * 0.01);
      drag.x = e.clientX; drag.y = e.clientY;
    });
    const end = () => { drag = null; };
    c.addEventListener('pointerup', end);
    c.addEventListener('pointercancel', end);
    c.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.zoom(Math.exp(e.deltaY * 0.0015));
    }, { passive: false });
    c.addEventListener('keydown', (e) => {
      const step = 0.12;
      const actions = {
        ArrowLeft: () => this.orbit(-step, 0), ArrowRight: () => this.orbit(step, 0),
        ArrowUp: () => this.orbit(0, -step), ArrowDown: () => this.orbit(0, step),
        '+': () => this.zoom(1 / 1.15), '=': () => this.zoom(1 / 1.15), '-': () => this.zoom(1.15),
        '0': () => this.resetView(),
      };
      const act = actions[e.key];
      if (act) { e.preventDefault(); act(); }
    });
    if (window.ResizeObserver) new ResizeObserver(() => { this.resize(); this.render(); }).observe(c);
  }

  orbit(dYaw, dPitch) {
    this.yaw += dYaw;
    this.pitch = Math.max(-1.55, Math.min(1.55, this.pitch + dPitch));
    this.requestRender();
  }

  zoom(factor) {
    this.dist = Math.max(1.3, Math.min(12, this.dist * factor));
    this.requestRender();
  }
}

let thumbViewer = null;

/**
 * Renders a mesh (or a point cloud: a field without faces) into a 2D canvas as a still
 * thumbnail, through one shared offscreen renderer.
 */
export function renderThumbnail(mesh, target) {
  if (!thumbViewer) {
    const c = document.createElement('canvas');
    thumbViewer = new Viewer(c, { interactive: false, preserve: true, background: [1, 1, 1] });
  }
  const v = thumbViewer;
  v.canvas.width = target.width;
  v.canvas.height = target.height;
  v.setMesh(mesh);
  v.render();
  const ctx = target.getContext('2d');
  ctx.drawImage(v.canvas, 0, 0);
  target.dataset.triangles = v.canvas.dataset.triangles;
  target.dataset.points = v.canvas.dataset.points;
}
