// shelljax editor: template (2D canvas) on the left, simulated sheet (hand-written WebGL)
// on the right. All design operations are messages to the Python session; this file only
// draws, picks and sends. Works in the served page (HTTP + Server-Sent Events) and in
// Jupyter (anywidget: default export).

const CSS = `
.sj-root{font:13px system-ui,sans-serif;color:#222;display:flex;flex-direction:column;gap:6px}
.sj-bar{display:flex;flex-wrap:wrap;gap:4px 10px;align-items:center}
.sj-bar fieldset{border:1px solid #ccc;border-radius:4px;padding:2px 6px;margin:0;display:flex;gap:4px;align-items:center}
.sj-bar legend{font-size:11px;color:#666;padding:0 2px}
.sj-bar button.on{background:#335;color:#fff}
.sj-views{display:flex;gap:6px;height:520px}
.sj-views canvas{flex:1;min-width:0;height:100%;border:1px solid #bbb;border-radius:4px;background:#fafaf7}
.sj-view3{flex:1;min-width:0;position:relative;display:flex}
.sj-view3 canvas{width:100%}
.sj-gl-note{position:absolute;left:12px;right:12px;top:40%;text-align:center;background:rgba(255,250,235,.95);border:1px solid #c90;border-radius:4px;padding:8px;color:#630;display:none}
.sj-status{font:12px monospace;color:#444}
.sj-error{color:#b00;font-weight:bold;min-height:1.2em}
.sj-slider{display:flex;flex-direction:column;font-size:11px}
.sj-slider input{width:90px}
`;

const PIN_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
  "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const MATERIAL = [["lam", "λ"], ["mu", "μ"], ["kb", "kb"], ["kp", "kp"], ["density", "density"]];
// slider range in decades around the start value; the density reaches down to light paper
// (80 g/m² is ~6e-4 in the designs' units, below 1e-3 of the default 1.0)
const DECADES = { density: [-6, 2] };
// Result.status in words
const STATUS_WORDS = { converged: "converged", converged_roundoff: "converged (to round-off)",
  line_search_failed: "stopped: the line search failed", stalled: "stopped: no more progress",
  max_iter: "iteration limit", callback: "interrupted", non_finite: "failed: non-finite values" };
// crease-pattern colours: mountain red, valley blue (a crease's rest angle > 0 is a mountain,
// see shelljax/fold.py), a crease with no fold angle grey
const CREASE = { M: "#d22", V: "#1f5fd6", F: "#999" };
const creaseKind = (a) => (a > 1e-9 ? "M" : a < -1e-9 ? "V" : "F");
const rgb = (c) => [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16) / 255);

// ------------------------------------------------------------------ transports
// The served page carries the server's session token; the API refuses requests without it.
export function pageToken() {
  const m = document.querySelector('meta[name="shelljax-token"]');
  return m ? m.content : "";
}

export function httpTransport(base = "", token = pageToken()) {
  const q = "?token=" + encodeURIComponent(token);  // EventSource and links send no headers
  return {
    send(msg) {
      return fetch(base + "/api/op", {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-Shelljax-Token": token },
        body: JSON.stringify(msg),
      }).then((r) => r.json());
    },
    subscribe(onState, onFrame) {
      const es = new EventSource(base + "/api/events" + q);
      es.addEventListener("state", (e) => onState(JSON.parse(e.data)));
      es.addEventListener("frame", (e) => onFrame(JSON.parse(e.data)));
      return () => es.close();
    },
    download: base + "/api/scene.json" + q,
    templateUrl(fmt, o) {
      return base + "/api/template." + fmt + q + "&fold_hints=" + (o.fold_hints ? 1 : 0) + "&glue_tabs=" + (o.glue_tabs ? 1 : 0);
    },
  };
}

export function widgetTransport(model) {
  let next = 1;
  const waiting = new Map();
  let onState = null, onFrame = null;
  model.on("msg:custom", (m) => {
    if (m.kind === "reply" && waiting.has(m.id)) { waiting.get(m.id)(m.reply); waiting.delete(m.id); }
    else if (m.kind === "state" && onState) onState(m.state);
    else if (m.kind === "frame" && onFrame) onFrame(m.frame);
  });
  return {
    send(msg) {
      const id = next++;
      return new Promise((resolve) => { waiting.set(id, resolve); model.send({ kind: "op", id, msg }); });
    },
    subscribe(s, f) { onState = s; onFrame = f; model.send({ kind: "hello" }); return () => {}; },
    download: null,
  };
}

// ------------------------------------------------------------------ small vector math
const sub = (a, b) => [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
const add = (a, b) => [a[0] + b[0], a[1] + b[1], a[2] + b[2]];
const scl = (a, s) => [a[0] * s, a[1] * s, a[2] * s];
const dot = (a, b) => a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
const cross = (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]];
const norm = (a) => { const l = Math.hypot(a[0], a[1], a[2]) || 1; return [a[0] / l, a[1] / l, a[2] / l]; };

// the mesh's edges, each once: flat [a0, b0, a1, b1, ...] (a < b) of triangles (m, 3) over n nodes
function uniqueEdges(tris, n) {
  const seen = new Set(), edges = [];
  for (const t of tris) for (let k = 0; k < 3; k++) {
    const a = Math.min(t[k], t[(k + 1) % 3]), b = Math.max(t[k], t[(k + 1) % 3]), key = a * n + b;
    if (!seen.has(key)) { seen.add(key); edges.push(a, b); }
  }
  return edges;
}
function decodeF32(b64) {
  const s = atob(b64), u = new Uint8Array(s.length);
  for (let i = 0; i < s.length; i++) u[i] = s.charCodeAt(i);
  return new Float32Array(u.buffer);
}

function el(tag, attrs = {}, ...kids) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k.startsWith("on")) e.addEventListener(k.slice(2), v);
    else if (k === "text") e.textContent = v;
    else e.setAttribute(k, v);
  }
  for (const c of kids) e.append(c);
  return e;
}

// point-in-triangle by barycentric coordinates (2D)
function bary2(p, a, b, c) {
  const v0 = [b[0] - a[0], b[1] - a[1]], v1 = [c[0] - a[0], c[1] - a[1]], v2 = [p[0] - a[0], p[1] - a[1]];
  const d = v0[0] * v1[1] - v1[0] * v0[1];
  const l1 = (v2[0] * v1[1] - v1[0] * v2[1]) / d, l2 = (v0[0] * v2[1] - v2[0] * v0[1]) / d;
  return [1 - l1 - l2, l1, l2];
}

// ------------------------------------------------------------------ WebGL renderer
const VS = `attribute vec3 p; attribute vec3 n; attribute vec3 c; uniform mat4 mvp; uniform float ps;
varying vec3 vn; varying vec3 vc;
void main(){ vn = n; vc = c; gl_PointSize = ps; gl_Position = mvp * vec4(p, 1.0); }`;
// useCol 1: the per-vertex colour (stretch) on both sides instead of the paper colours
const FS_SHADE = `precision mediump float; varying vec3 vn; varying vec3 vc; uniform vec3 light, front, back;
uniform float useCol;
void main(){ vec3 m = normalize(vn); float d = 0.45 + 0.55 * abs(dot(m, light));
  gl_FragColor = vec4(mix(gl_FrontFacing ? front : back, vc, useCol) * d, 1.0); }`;
const FS_FLAT = `precision mediump float; uniform vec4 color; void main(){ gl_FragColor = color; }`;
// stretch colour: paper where a triangle keeps its lengths, red at STRETCH_RED and beyond
const STRETCH_RED = 0.05;

// the renderer of a throwaway context: "" without WebGL
function glRenderer() {
  const gl = document.createElement("canvas").getContext("webgl");
  if (!gl) return "";
  const info = gl.getExtension("WEBGL_debug_renderer_info");
  const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
  const lose = gl.getExtension("WEBGL_lose_context");
  if (lose) lose.loseContext();
  return name;
}

class Renderer3D {
  constructor(canvas) {
    this.canvas = canvas;
    this.renderer = glRenderer();
    // software WebGL (SwiftShader, llvmpipe: no GPU) pays for multisampling on the CPU the
    // simulation needs: at 60x90 it halved the page's renders a second (13 -> 22 without)
    this.software = /swiftshader|llvmpipe|softpipe|software/i.test(this.renderer);
    const gl = canvas.getContext("webgl", { antialias: !this.software, preserveDrawingBuffer: true });
    if (!gl) throw new Error("WebGL is not available in this browser");
    this.gl = gl;
    this.init();
  }
  // programs and buffers: made anew after a lost context is restored
  init() {
    const gl = this.gl;
    this.uint = gl.getExtension("OES_element_index_uint");
    this.shade = this.program(VS, FS_SHADE);
    this.flat = this.program(VS, FS_FLAT);
    this.buf = { pos: gl.createBuffer(), nrm: gl.createBuffer(), col: gl.createBuffer(), tri: gl.createBuffer(), edge: gl.createBuffer(), tmp: gl.createBuffer() };
    this.hasCol = false;
    this.nTri = 0; this.nEdge = 0;
    gl.enable(gl.DEPTH_TEST);
  }
  program(vs, fs) {
    const gl = this.gl, p = gl.createProgram();
    for (const [type, src] of [[gl.VERTEX_SHADER, vs], [gl.FRAGMENT_SHADER, fs]]) {
      const s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
      if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
      gl.attachShader(p, s);
    }
    gl.linkProgram(p);
    const loc = (n) => gl.getUniformLocation(p, n);
    return { p, aP: gl.getAttribLocation(p, "p"), aN: gl.getAttribLocation(p, "n"), aC: gl.getAttribLocation(p, "c"),
      mvp: loc("mvp"), ps: loc("ps"), light: loc("light"), front: loc("front"), back: loc("back"), color: loc("color"),
      useCol: loc("useCol") };
  }
  setTopology(tris, n) {
    const gl = this.gl, T = n > 65535 ? Uint32Array : Uint16Array;
    this.itype = n > 65535 ? gl.UNSIGNED_INT : gl.UNSIGNED_SHORT;
    const idx = new T(tris.length * 3), edges = uniqueEdges(tris, n);
    tris.forEach((t, i) => idx.set(t, 3 * i));
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buf.tri); gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STATIC_DRAW);
    this.edgeIdx = new T(edges);
    this.nTri = idx.length; this.nEdge = edges.length; this.tris = tris;
  }
  setPositions(x) {
    const gl = this.gl, n = x.length / 3, nr = new Float32Array(x.length);
    for (const t of this.tris) {
      const a = 3 * t[0], b = 3 * t[1], c = 3 * t[2];
      const u = [x[b] - x[a], x[b + 1] - x[a + 1], x[b + 2] - x[a + 2]];
      const v = [x[c] - x[a], x[c + 1] - x[a + 1], x[c + 2] - x[a + 2]];
      const f = cross(u, v);
      for (const i of [a, b, c]) { nr[i] += f[0]; nr[i + 1] += f[1]; nr[i + 2] += f[2]; }
    }
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.pos); gl.bufferData(gl.ARRAY_BUFFER, x, gl.DYNAMIC_DRAW);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.nrm); gl.bufferData(gl.ARRAY_BUFFER, nr, gl.DYNAMIC_DRAW);
    this.n = n;
  }
  setColors(rgbs) {  // (n*3,) per-vertex colours, or null: the paper colours
    const gl = this.gl;
    this.hasCol = !!rgbs;
    if (rgbs) { gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.col); gl.bufferData(gl.ARRAY_BUFFER, rgbs, gl.DYNAMIC_DRAW); }
  }
  resize(scale = 1) {
    const c = this.canvas, r = (window.devicePixelRatio || 1) * scale;
    const w = Math.max(1, Math.round(c.clientWidth * r)), h = Math.max(1, Math.round(c.clientHeight * r));
    if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  }
  draw(cam, overlays, showMesh, scale = 1) {
    const gl = this.gl;
    if (gl.isContextLost()) return;
    this.resize(scale);
    gl.viewport(0, 0, this.canvas.width, this.canvas.height);
    gl.clearColor(0.96, 0.96, 0.94, 1); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
    if (!this.nTri || !this.n) return;
    const mvp = cam.matrix(this.canvas.width / this.canvas.height);
    let s = this.shade; gl.useProgram(s.p);
    gl.uniformMatrix4fv(s.mvp, false, mvp);
    gl.uniform3fv(s.light, norm(add(scl(cam.forward, -1), scl(cam.up, 0.4))));
    gl.uniform3f(s.front, 0.96, 0.93, 0.85); gl.uniform3f(s.back, 0.78, 0.86, 0.95);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.pos); gl.enableVertexAttribArray(s.aP); gl.vertexAttribPointer(s.aP, 3, gl.FLOAT, false, 0, 0);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.nrm); gl.enableVertexAttribArray(s.aN); gl.vertexAttribPointer(s.aN, 3, gl.FLOAT, false, 0, 0);
    gl.uniform1f(s.useCol, this.hasCol ? 1 : 0);
    if (this.hasCol && s.aC >= 0) {
      gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.col); gl.enableVertexAttribArray(s.aC); gl.vertexAttribPointer(s.aC, 3, gl.FLOAT, false, 0, 0);
    }
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, this.buf.tri);
    gl.enable(gl.POLYGON_OFFSET_FILL); gl.polygonOffset(1, 1);
    gl.drawElements(gl.TRIANGLES, this.nTri, this.itype, 0);
    gl.disable(gl.POLYGON_OFFSET_FILL);
    gl.disableVertexAttribArray(s.aN);
    if (s.aC >= 0) gl.disableVertexAttribArray(s.aC);
    s = this.flat; gl.useProgram(s.p); gl.uniformMatrix4fv(s.mvp, false, mvp);
    gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.pos); gl.enableVertexAttribArray(s.aP); gl.vertexAttribPointer(s.aP, 3, gl.FLOAT, false, 0, 0);
    if (showMesh) this.drawIdx(gl.LINES, this.edgeIdx, [0.45, 0.42, 0.35, 0.5]);
    gl.disable(gl.DEPTH_TEST);
    for (const o of overlays) {
      gl.uniform1f(s.ps, (o.size || 6) * scale);  // the same size on screen at any resolution
      gl.bindBuffer(gl.ARRAY_BUFFER, this.buf.tmp); gl.bufferData(gl.ARRAY_BUFFER, new Float32Array(o.points), gl.STREAM_DRAW);
      gl.vertexAttribPointer(s.aP, 3, gl.FLOAT, false, 0, 0);
      gl.uniform4fv(s.color, o.color);
      gl.drawArrays(gl[o.mode], 0, o.points.length / 3);
    }
    gl.enable(gl.DEPTH_TEST);
  }
  drawIdx(mode, idx, color) {
    const gl = this.gl, b = gl.createBuffer();
    gl.bindBuffer(gl.ELEMENT_ARRAY_BUFFER, b); gl.bufferData(gl.ELEMENT_ARRAY_BUFFER, idx, gl.STREAM_DRAW);
    gl.uniform4fv(this.flat.color, color); gl.drawElements(mode, idx.length, this.itype, 0);
    gl.deleteBuffer(b);
  }
}

// orbit camera around `center`, z up
class Camera {
  constructor() { this.center = [0, 0, 0]; this.dist = 5; this.yaw = -1.1; this.pitch = 0.55; this.fov = 0.8; this.update(); }
  update() {
    const cp = Math.cos(this.pitch);
    this.eye = add(this.center, scl([cp * Math.cos(this.yaw), cp * Math.sin(this.yaw), Math.sin(this.pitch)], this.dist));
    this.forward = norm(sub(this.center, this.eye));
    this.right = norm(cross(this.forward, [0, 0, 1]));
    this.up = cross(this.right, this.forward);
  }
  fit(x) {
    const lo = [Infinity, Infinity, Infinity], hi = [-Infinity, -Infinity, -Infinity];
    for (let i = 0; i < x.length; i++) { lo[i % 3] = Math.min(lo[i % 3], x[i]); hi[i % 3] = Math.max(hi[i % 3], x[i]); }
    this.center = scl(add(lo, hi), 0.5);
    this.dist = 1.3 * Math.max(hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2], 1e-3) / Math.tan(this.fov / 2) / 1.4;
    this.update();
  }
  matrix(aspect) {
    const f = 1 / Math.tan(this.fov / 2), near = this.dist / 100, far = this.dist * 100;
    const P = [f / aspect, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) / (near - far), -1, 0, 0, 2 * far * near / (near - far), 0];
    const r = this.right, u = this.up, w = this.forward, e = this.eye;
    const V = [r[0], u[0], -w[0], 0, r[1], u[1], -w[1], 0, r[2], u[2], -w[2], 0, -dot(r, e), -dot(u, e), dot(w, e), 1];
    const M = new Float32Array(16);
    for (let c = 0; c < 4; c++) for (let rr = 0; rr < 4; rr++) {
      let s = 0; for (let k = 0; k < 4; k++) s += P[k * 4 + rr] * V[c * 4 + k]; M[c * 4 + rr] = s;
    }
    return M;
  }
  ray(px, py, w, h) {  // css pixel -> (origin, direction)
    const t = Math.tan(this.fov / 2), nx = (2 * px / w - 1) * t * (w / h), ny = (1 - 2 * py / h) * t;
    return [this.eye, norm(add(this.forward, add(scl(this.right, nx), scl(this.up, ny))))];
  }
  project(p, w, h) {  // world point -> css pixel
    const d = sub(p, this.eye), z = dot(d, this.forward), t = Math.tan(this.fov / 2);
    return [(dot(d, this.right) / (z * t * (w / h)) + 1) * w / 2, (1 - dot(d, this.up) / (z * t)) * h / 2];
  }
}

// ------------------------------------------------------------------ the editor
// options.keys: "document" (the served page: shortcuts work wherever the focus is) or
// "root" (a widget in a notebook: only while the focus is inside the editor)
export function mount(root, transport, options = {}) {
  root.classList.add("sj-root");
  root.append(el("style", { text: CSS }));
  const ed = {
    state: null, x: null, tool: "drag", sel: null, selDrag: null, pinA: null, waypoints: [], freePoints: [], showMesh: true,
    frames: 0, fps: 0, frameTimes: [], cam: new Camera(), view2: { s: 100, ox: 20, oy: 20 }, fitted: false,
    transport,
  };
  // ---- toolbar
  const errorBox = el("div", { class: "sj-error", id: "sj-error" });
  const status = el("div", { class: "sj-status", id: "sj-status" });
  const btn = (id, text, title, fn) => el("button", { id, title, text, onclick: fn });
  const tools = el("fieldset", {}, el("legend", { text: "tool" }),
    ...[["drag", "Drag / select"], ["pin", "Pin"], ["cut", "Cut"], ["freecut", "Free cut"]].map(([t, label]) =>
      btn("tool-" + t, label, "", () => setTool(t))));
  const pinBox = el("fieldset", {}, el("legend", { text: "pin" }),
    el("span", { id: "sj-sel", text: "none" }),
    // angles as stored: counter-clockwise positive (the template's y axis points up)
    btn("pin-rotl", "⟲", "rotate the selected handle +15° (counter-clockwise, Shift+R)", () => pinOp("rotate_pin", { angle: Math.PI / 12 })),
    btn("pin-rotr", "⟳", "rotate the selected handle −15° (clockwise, R)", () => pinOp("rotate_pin", { angle: -Math.PI / 12 })),
    btn("pin-flip", "Flip", "flip the selected handle (F)", () => pinOp("flip_pin", {})),
    btn("pin-delete", "Delete", "delete the selected pin (Del)", () => ed.sel && op({ type: "delete_pin", pin: ed.sel.pin }).then(() => { ed.sel = null; })),
    el("label", { text: "size" }), el("input", { id: "pin-size", type: "number", value: "0.05", step: "0.01", min: "0.005", style: "width:55px" }));
  const cutBox = el("fieldset", {}, el("legend", { text: "cut" }),
    el("span", { id: "sj-cutlen", text: "0 nodes" }),
    btn("cut-confirm", "Confirm cut", "cut along the previewed path (Enter)", () => confirmCut()),
    btn("cut-clear", "Clear", "clear the preview (Esc)", () => clearCut()));
  const dragBox = el("fieldset", {}, el("legend", { text: "drags" }),
    el("span", { id: "sj-drags", text: "0 drags" }),
    btn("drag-release", "Release", "release the selected drag (click its square in the template)", () => dragOp("release_drag", {})),
    btn("drag-hold", "Make permanent", "keep the selected drag (saved with the scene)", () => dragOp("drag_permanent", { permanent: true })),
    btn("drag-release-all", "Release all", "release every drag", () => op({ type: "release_all" }).then((r) => { if (r.ok) ed.selDrag = null; })));
  const sliders = el("fieldset", {}, el("legend", { text: "material" }));
  const sliderEls = {};
  for (const [k, label] of MATERIAL) {
    const out = el("span", { id: "mat-" + k + "-value" });
    const [lo, hi] = DECADES[k] || [-3, 3];
    const inp = el("input", { id: "mat-" + k, type: "range", min: String(lo), max: String(hi), step: "0.05", value: "0" });
    inp.addEventListener("input", () => { out.textContent = fmt(sliderValue(k)); });
    inp.addEventListener("change", () => op({ type: "material", [k]: sliderValue(k) }));
    sliderEls[k] = { inp, out, base: null };
    sliders.append(el("label", { class: "sj-slider" }, el("span", {}, label + " ", out), inp));
  }
  const grav = el("input", { id: "gravity", type: "checkbox", onchange: () => op({ type: "gravity", on: grav.checked }) });
  const stretchBox = el("input", { id: "show-stretch", type: "checkbox", onchange: () => op({ type: "view", stretch: stretchBox.checked }) });
  const selfC = el("input", { id: "self-contact", type: "checkbox", onchange: () => op({ type: "contact", self: selfC.checked }) });
  const table = el("input", { id: "ground", type: "checkbox", onchange: () => op({ type: "contact", ground: table.checked }) });
  const bend = el("select", { id: "bending", onchange: () => op({ type: "bending", model: bend.value }) },
    el("option", { value: "hinge", text: "hinge" }), el("option", { value: "midedge", text: "mid-edge" }),
    el("option", { value: "midedge_dof", text: "mid-edge + edge DOFs" }));
  // creases folded part of the way (a crease pattern: 0 flat, 1 its full fold); shown when there are creases
  const foldIn = el("input", { id: "fold-fraction", type: "range", min: "0", max: "1", step: "0.01", value: "1" });
  const foldOut = el("span", { id: "fold-fraction-value", text: "1.00" });
  foldIn.addEventListener("input", () => { foldOut.textContent = (+foldIn.value).toFixed(2); });
  foldIn.addEventListener("change", () => op({ type: "fold_fraction", value: +foldIn.value }));
  const foldBox = el("label", { id: "fold-box", class: "sj-slider", style: "display:none",
    title: "fold every crease part of the way: 0 flat, 1 the full crease pattern" }, el("span", {}, "fold ", foldOut), foldIn);
  const mesh = el("input", { id: "show-mesh", type: "checkbox", onchange: () => { ed.showMesh = mesh.checked; ed.dirty = true; } });
  mesh.checked = true;
  const physics = el("fieldset", {}, el("legend", { text: "model" }),
    el("label", {}, grav, " gravity"),
    el("label", { title: "self-contact: the sheet does not pass through itself" }, selfC, " self-contact"),
    el("label", { title: "a table at z = 0 the sheet rests on" }, table, " table"),
    el("label", {}, " bending ", bend), foldBox, el("label", {}, mesh, " mesh"),
    el("label", { title: "colour the 3D sheet by stretch: paper where lengths are kept, red at 5 % and more" }, stretchBox, " stretch"),
    btn("reset", "Reset shape", "restart the simulation from the flat sheet", () => op({ type: "reset" })),
    btn("fit-view", "Fit view", "re-centre both views on the sheet", () => { if (ed.state) fit2d(); if (ed.x) ed.cam.fit(ed.x); ed.dirty = true; }));
  const pathIn = el("input", { id: "file-path", type: "text", placeholder: "scene.json", style: "width:130px" });
  const importH = el("input", { id: "import-h", type: "number", step: "0.01", min: "0", placeholder: "auto", style: "width:55px" });
  const upload = el("input", { id: "file-upload", type: "file", accept: ".json", style: "display:none" });
  upload.addEventListener("change", async () => {
    const f = upload.files[0]; if (!f) return;
    try { await op({ type: "load", scene: JSON.parse(await f.text()) }); } catch (e) { showError(String(e)); }
    upload.value = "";
  });
  const foldHints = el("input", { id: "fold-hints", type: "checkbox" });
  const glueTabs = el("input", { id: "glue-tabs", type: "checkbox" });
  const exportOptions = () => ({ fold_hints: foldHints.checked, glue_tabs: glueTabs.checked });
  // the template straight to this computer (served page only)
  const tplLink = el("a", { id: "download-template", text: "Download template", title: "the printable template, as chosen (SVG: one page only)" });
  const updateTplLink = () => { if (transport.templateUrl) tplLink.href = transport.templateUrl(fmtSel.value, exportOptions()); };
  for (const e of [foldHints, glueTabs]) e.addEventListener("change", updateTplLink);
  const fmtSel = el("select", { id: "export-format", onchange: () => updateTplLink() }, el("option", { value: "svg", text: "SVG" }), el("option", { value: "pdf", text: "PDF" }));
  const files = el("fieldset", {}, el("legend", { text: "file" }), pathIn,
    btn("save", "Save", "save the scene file", () => op(withPath({ type: "save" })).then(okSaid("saved"))),
    btn("load", "Load", "load the scene file", () => op(withPath({ type: "load" }))),
    btn("open", "Open…", "open a scene file from this computer", () => upload.click()), upload,
    btn("import", "Import", "import the SVG or FOLD crease pattern named in the file box (in the editor's folder)", () => {
      const m = withPath({ type: "import" }), h = parseFloat(importH.value);
      if (!m.path) { showError("name an .svg or .fold file in the file box first"); return; }
      if (Number.isFinite(h)) m.edge_length = h;
      op(m).then((r) => { if (r.ok) { status.dataset.note = "imported " + m.path + (r.result.warnings ? " (" + r.result.warnings.join("; ") + ")" : ""); } });
    }),
    el("label", { title: "mesh edge length for the import (empty: a FOLD file's own faces)" }, "h ", importH),
    ...(transport.download ? [el("a", { id: "download", href: transport.download, download: "scene.json", text: "Download" })] : []),
    btn("export", "Export template", "write the printable template beside the scene file", () =>
      op({ type: "export_template", format: fmtSel.value, ...exportOptions() }).then(okSaid("wrote"))), fmtSel,
    el("label", { title: "mark mountain and valley folds (of the current shape and the creases)" }, foldHints, " fold hints"),
    el("label", { title: "glue tabs next to pins near an edge" }, glueTabs, " glue tabs"),
    ...(transport.templateUrl ? [tplLink] : []));
  updateTplLink();
  const history = el("fieldset", {}, el("legend", { text: "edit" }),
    btn("undo", "Undo", "Ctrl+Z", () => op({ type: "undo" })), btn("redo", "Redo", "Ctrl+Y", () => op({ type: "redo" })));
  const c2 = el("canvas", { id: "view2d", tabindex: "0" }), c3 = el("canvas", { id: "view3d", tabindex: "0" });
  const glNote = el("div", { class: "sj-gl-note", id: "sj-gl-note" });
  root.append(el("div", { class: "sj-bar" }, tools, history, pinBox, cutBox, dragBox), el("div", { class: "sj-bar" }, sliders, physics, files),
    errorBox, el("div", { class: "sj-views" }, c2, el("div", { class: "sj-view3" }, c3, glNote)), status);
  const ctx = c2.getContext("2d");
  let gl3 = null;
  function glMessage(text) { glNote.textContent = text || ""; glNote.style.display = text ? "block" : "none"; }
  try {
    gl3 = new Renderer3D(c3);
    ed.glRenderer = gl3.renderer; ed.glSoftware = gl3.software;
  } catch (e) {
    glMessage("The 3D view needs WebGL, which this browser does not offer (" + e.message +
      "). Turn on hardware acceleration or try another browser; the template view and every tool still work.");
  }
  // a lost context (GPU reset, too many pages): keep the page, rebuild the renderer's
  // programs and buffers when the browser restores it
  c3.addEventListener("webglcontextlost", (e) => {
    e.preventDefault();  // asks the browser to restore it
    ed.glLost = true;
    glMessage("The 3D view lost its WebGL context; restoring it…");
  });
  c3.addEventListener("webglcontextrestored", () => {
    try {
      gl3.init();
      if (ed.state) gl3.setTopology(ed.state.triangles, ed.state.vertices.length);
      if (ed.x) gl3.setPositions(ed.x);
      ed.glLost = false; ed.glRestored = (ed.glRestored || 0) + 1;
      glMessage("");
    } catch (err) { glMessage("The 3D view could not be restored (" + err.message + "); reload the page."); }
    ed.dirty3 = true;
  });

  function fmt(v) { return v >= 100 ? v.toFixed(0) : v >= 1 ? v.toFixed(2) : v.toPrecision(2); }
  function sliderValue(k) { const s = sliderEls[k]; return s.base * Math.pow(10, +s.inp.value); }
  function withPath(m) { if (pathIn.value.trim()) m.path = pathIn.value.trim(); return m; }
  function okSaid(what) { return (r) => { if (r.ok && r.result) status.dataset.note = what + " " + r.result.path; }; }
  function showError(msg) { errorBox.textContent = msg || ""; }
  // messages go one at a time, in the order they were made (a preview, then its Esc)
  let chain = Promise.resolve();
  function op(msg) {
    const sent = chain.then(() => transport.send(msg)).then((r) => { showError(r.ok ? "" : r.error); return r; },
      (e) => { showError("connection: " + e); return { ok: false, error: String(e) }; });
    chain = sent;
    return sent;
  }
  function dragOp(type, extra) {
    if (ed.selDrag === null) { showError("select a drag first: click its square in the template"); return; }
    op({ type, drag: ed.selDrag, ...extra }).then((r) => { if (r.ok && type === "release_drag") ed.selDrag = null; });
  }
  function pinOp(type, extra) {
    if (!ed.sel) { showError("select a pin handle first"); return; }
    op({ type, pin: ed.sel.pin, handle: ed.sel.handle, ...extra });
  }
  // Cut: node waypoints joined along mesh edges; Free cut: a template polyline, cut where
  // drawn (the library remeshes around it: cut_polyline with snap false)
  function confirmCut() {
    if (ed.tool === "freecut") {
      return op({ type: "cut_polyline", points: ed.freePoints, snap: false }).then((r) => { if (r.ok) ed.freePoints = []; return r; });
    }
    return op({ type: "cut", nodes: ed.waypoints }).then((r) => { if (r.ok) ed.waypoints = []; return r; });
  }
  function clearCut() {
    const had = ed.waypoints.length || ed.freePoints.length ||
      (ed.state && (ed.state.cut_preview.length || ed.state.polyline_preview.length));
    ed.waypoints = []; ed.freePoints = []; ed.dirty = true;
    if (had) op({ type: "cut_clear" });
  }
  function cutLabel() {
    const s = ed.state; if (!s) return;
    cutBox.querySelector("#sj-cutlen").textContent = ed.tool === "freecut"
      ? s.polyline_preview.length + " points" : s.cut_preview.length + " nodes";
  }
  function setTool(t) {
    ed.tool = t; ed.pinA = null; cutLabel();
    for (const b of tools.querySelectorAll("button")) b.classList.toggle("on", b.id === "tool-" + t);
    ed.dirty = true;
  }
  setTool("drag");
  // latest-only sender for continuous gestures: one request in flight, newest queued
  let inflight = false, queued = null;
  function sendLatest(msg) {
    if (inflight) { queued = msg; return; }
    inflight = true;
    op(msg).finally(() => { inflight = false; if (queued) { const q = queued; queued = null; sendLatest(q); } });
  }
  function flushThen(msg) {  // send after the queued gesture messages
    const go = () => { if (inflight || queued) setTimeout(go, 5); else op(msg); };
    go();
  }

  // ---- state and frames from Python
  function onState(s) {
    // the sheet (vertices, triangles, boundary) comes only when the topology changed
    if (!s.vertices) {
      if (!ed.state || ed.state.topology !== s.topology) return;  // wait for the full state
      s.vertices = ed.state.vertices; s.triangles = ed.state.triangles; s.boundary = ed.state.boundary;
    }
    const topo = !ed.state || ed.state.topology !== s.topology || ed.state.triangles !== s.triangles;
    ed.state = s;
    // the 3D view keeps the old mesh until positions for the new one arrive
    if (topo) {
      ed.pendingTopo = true; ed.x = null;
      // an opened design (a load, an import) or a sheet of another size is fitted anew
      // (the camera on its first frame); a cut keeps the view
      const box = bbox(s.vertices).flat().map((v) => v.toPrecision(6)).join();
      if (!ed.fitted || box !== ed.box || s.opened !== ed.opened) { fit2d(); ed.camFitted = false; }
      ed.box = box;
    }
    ed.opened = s.opened;
    for (const [k] of MATERIAL) {
      const se = sliderEls[k];
      if (se.base === null) se.base = s.material[k] || 1;
      se.inp.value = String(Math.log10(Math.max(s.material[k], 1e-12) / se.base));
      se.out.textContent = fmt(s.material[k]);
    }
    grav.checked = s.gravity; bend.value = s.bending; selfC.checked = s.self_contact; table.checked = s.ground;
    const ff = s.fold_fraction;
    foldBox.style.display = ff === null || ff === undefined ? "none" : "";
    if (ff !== null && ff !== undefined && document.activeElement !== foldIn) {
      foldIn.value = String(ff); foldOut.textContent = ff.toFixed(2);
    }
    document.getElementById("undo") && (history.querySelector("#undo").disabled = !s.can_undo);
    history.querySelector("#redo").disabled = !s.can_redo;
    cutLabel();
    if (s.path && !pathIn.value) pathIn.value = s.path.split(/[\\/]/).pop();
    if (ed.sel && ed.sel.pin >= s.pins.length) ed.sel = null;
    if (ed.selDrag !== null && ed.selDrag >= s.drags.length) ed.selDrag = null;
    updateSel();
    if (s.error) showError(s.error);  // the simulation's own error (a refused edit's is in its reply)
    ed.dirty = true;
  }
  function stretchColors(dev, n) {  // per-triangle stretch (m,) -> per-vertex rgb (n*3,), max of its triangles
    const v = new Float32Array(n), out = new Float32Array(3 * n), tris = ed.state.triangles;
    for (let k = 0; k < tris.length; k++) for (const i of tris[k]) v[i] = Math.max(v[i], dev[k]);
    for (let i = 0; i < n; i++) {
      const t = Math.min(v[i] / STRETCH_RED, 1);
      out[3 * i] = 0.96 - 0.11 * t; out[3 * i + 1] = 0.93 - 0.83 * t; out[3 * i + 2] = 0.85 - 0.75 * t;
    }
    return out;
  }
  function colour(f) { if (gl3) gl3.setColors(f.stretch ? stretchColors(decodeF32(f.stretch), f.n) : null); }
  function onFrame(f) {
    if (!ed.state || f.n !== ed.state.vertices.length || f.topology !== ed.state.topology) return;
    if (ed.x && f.frame === ed.frameId && !ed.pendingTopo) {
      // the same positions again (every state message re-sends the last frame): only
      // its numbers and colours may be new; redrawing the mesh for nothing doubled the
      // renders of a drag
      const old = (ed.info && ed.info.stretch) || null;
      if ((f.stretch || null) !== old) { colour(f); ed.dirty3 = true; }
      ed.info = f; ed.statusDirty = true;
      return;
    }
    const x = decodeF32(f.x);
    if (ed.x && f.frame !== ed.frameId) {
      const now = performance.now();
      ed.frameTimes.push(now);
      while (ed.frameTimes.length && now - ed.frameTimes[0] > 2000) ed.frameTimes.shift();
      ed.frames++;
    }
    if (f.frame !== ed.frameId) ed.lastNewFrame = performance.now();
    ed.frameId = f.frame; ed.x = x; ed.info = f;
    if (gl3 && ed.pendingTopo) gl3.setTopology(ed.state.triangles, f.n);
    ed.pendingTopo = false;
    if (gl3) gl3.setPositions(x);
    colour(f);
    if (!ed.camFitted) { ed.cam.fit(x); ed.camFitted = true; }
    ed.dirty3 = true;  // positions change only the 3D view
  }
  transport.subscribe(onState, onFrame);

  // ---- 2D template view
  function bbox(v) {
    let lo = [Infinity, Infinity], hi = [-Infinity, -Infinity];
    for (const p of v) { lo = [Math.min(lo[0], p[0]), Math.min(lo[1], p[1])]; hi = [Math.max(hi[0], p[0]), Math.max(hi[1], p[1])]; }
    return [lo, hi];
  }
  function fit2d() {
    const [lo, hi] = bbox(ed.state.vertices);
    const w = c2.clientWidth || 400, h = c2.clientHeight || 400;
    const s = 0.9 * Math.min(w / (hi[0] - lo[0] || 1), h / (hi[1] - lo[1] || 1));
    ed.view2 = { s, ox: w / 2 - s * (lo[0] + hi[0]) / 2, oy: h / 2 + s * (lo[1] + hi[1]) / 2 };
    ed.fitted = true;
  }
  const to2 = (p) => [ed.view2.ox + ed.view2.s * p[0], ed.view2.oy - ed.view2.s * p[1]];
  const from2 = (q) => [(q[0] - ed.view2.ox) / ed.view2.s, (ed.view2.oy - q[1]) / ed.view2.s];
  function corners(h) {
    const k = h.flip ? [0, 2, 1] : [0, 1, 2];
    return k.map((j) => [h.center[0] + h.size * Math.cos(h.angle + 2 * Math.PI * j / 3), h.center[1] + h.size * Math.sin(h.angle + 2 * Math.PI * j / 3)]);
  }
  // The sheet's paper and mesh lines, drawn once per sheet, view and canvas size: every
  // mouse move redraws the 2D view, and a path of one closed subpath per triangle took
  // ~0.4 s a draw in Chromium's canvas at 10,800 triangles (65 % of the page's time)
  let layer = null;
  function sheetLayer(s, V, w, h, r) {
    const key = [s.topology, ed.view2.s, ed.view2.ox, ed.view2.oy, w, h, r, ed.showMesh].join();
    if (layer && layer.key === key && layer.triangles === s.triangles) return layer.canvas;
    const c = layer ? layer.canvas : document.createElement("canvas");
    c.width = Math.round(w * r); c.height = Math.round(h * r);
    const g = c.getContext("2d");
    g.setTransform(r, 0, 0, r, 0, 0); g.clearRect(0, 0, w, h);
    g.beginPath();  // the paper: its boundary loops, holes left out by the even-odd rule
    for (const loop of s.boundary) loop.forEach((n, i) => (i ? g.lineTo(...V[n]) : g.moveTo(...V[n])));
    g.fillStyle = "#f1ead6"; g.fill("evenodd");
    if (ed.showMesh) {  // each edge once, as open segments
      const e = uniqueEdges(s.triangles, V.length);
      g.beginPath();
      for (let k = 0; k < e.length; k += 2) { g.moveTo(...V[e[k]]); g.lineTo(...V[e[k + 1]]); }
      g.strokeStyle = "rgba(120,110,90,0.35)"; g.lineWidth = 0.5; g.stroke();
    }
    layer = { key, triangles: s.triangles, canvas: c };
    return c;
  }
  function draw2d() {
    const r = window.devicePixelRatio || 1, w = c2.clientWidth, h = c2.clientHeight;
    if (c2.width !== Math.round(w * r) || c2.height !== Math.round(h * r)) { c2.width = Math.round(w * r); c2.height = Math.round(h * r); }
    ctx.setTransform(r, 0, 0, r, 0, 0);
    ctx.fillStyle = "#fafaf7"; ctx.fillRect(0, 0, w, h);
    const s = ed.state; if (!s) return;
    const V = s.vertices.map(to2);
    ctx.drawImage(sheetLayer(s, V, w, h, r), 0, 0, w, h);
    for (const [a, b, ang] of s.creases || []) {  // creases and fold lines: mountain red, valley blue
      ctx.strokeStyle = CREASE[creaseKind(ang)]; ctx.lineWidth = 2;
      if (creaseKind(ang) === "V") ctx.setLineDash([7, 3]);  // valley dashed, as printed patterns do
      ctx.beginPath(); ctx.moveTo(...V[a]); ctx.lineTo(...V[b]); ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.strokeStyle = "#111"; ctx.lineWidth = 1.5;
    for (const loop of s.boundary) { ctx.beginPath(); loop.forEach((n, i) => (i ? ctx.lineTo(...V[n]) : ctx.moveTo(...V[n]))); ctx.closePath(); ctx.stroke(); }
    if (s.cut_preview.length) {
      ctx.strokeStyle = "#d00"; ctx.lineWidth = 2.5; ctx.setLineDash([6, 3]); ctx.beginPath();
      s.cut_preview.forEach((n, i) => (i ? ctx.lineTo(...V[n]) : ctx.moveTo(...V[n]))); ctx.stroke(); ctx.setLineDash([]);
    }
    ctx.fillStyle = "#d00"; for (const n of ed.waypoints) if (V[n]) { ctx.beginPath(); ctx.arc(...V[n], 4, 0, 7); ctx.fill(); }
    if (s.polyline_preview.length) {  // the free cut being drawn, exactly where it will run
      const P = s.polyline_preview.map(to2);
      ctx.strokeStyle = "#c0c"; ctx.lineWidth = 2.5; ctx.setLineDash([6, 3]); ctx.beginPath();
      P.forEach((q, i) => (i ? ctx.lineTo(...q) : ctx.moveTo(...q))); ctx.stroke(); ctx.setLineDash([]);
      ctx.fillStyle = "#c0c"; for (const q of P) { ctx.beginPath(); ctx.arc(...q, 3.5, 0, 7); ctx.fill(); }
    }
    s.pins.forEach((p, i) => {
      const col = PIN_COLORS[i % 10], ends = [p.a, p.b];
      const cs = ends.map((hd) => to2(hd.center));
      ctx.strokeStyle = col; ctx.lineWidth = 1; ctx.setLineDash([3, 3]); ctx.beginPath(); ctx.moveTo(...cs[0]); ctx.lineTo(...cs[1]); ctx.stroke(); ctx.setLineDash([]);
      ends.forEach((hd, j) => {
        const sel = ed.sel && ed.sel.pin === i && ed.sel.handle === "ab"[j];
        const c = (ed.moving && sel ? corners({ ...hd, center: ed.moving }) : corners(hd)).map(to2);
        ctx.beginPath(); ctx.moveTo(...c[0]); ctx.lineTo(...c[1]); ctx.lineTo(...c[2]); ctx.closePath();
        // a flipped handle glues the other side: drawn hollow with a dashed outline
        ctx.fillStyle = col; ctx.globalAlpha = hd.flip ? 0.2 : 0.8; ctx.fill(); ctx.globalAlpha = 1;
        if (hd.flip) ctx.setLineDash([3, 2]);
        ctx.strokeStyle = sel ? "#000" : col; ctx.lineWidth = sel ? 2.5 : hd.flip ? 2 : 1; ctx.stroke(); ctx.setLineDash([]);
        ctx.fillStyle = "#000"; ctx.beginPath(); ctx.arc(...c[0], 2.5, 0, 7); ctx.fill();  // corner A
        ctx.font = "bold 12px sans-serif";
        // labels beside the handle, away from the other end, so close handles keep them apart
        const o = cs[1 - j], away = [cs[j][0] - o[0], cs[j][1] - o[1]], L = Math.hypot(...away) || 1;
        const lx = cs[j][0] + away[0] / L * 14 - 8, ly = cs[j][1] + away[1] / L * 14 + 4;
        ctx.fillText(String(i + 1) + "ab"[j] + (hd.flip ? " (flipped)" : ""), lx, ly);
      });
    });
    s.drags.forEach((d, k) => {  // drags: squares (dark: permanent), numbered, the selected one ringed
      const q = to2(d.rest);
      ctx.fillStyle = d.permanent ? "#800" : "#e33"; ctx.fillRect(q[0] - 4, q[1] - 4, 8, 8);
      if (ed.selDrag === k) { ctx.strokeStyle = "#000"; ctx.lineWidth = 2; ctx.strokeRect(q[0] - 7, q[1] - 7, 14, 14); }
      ctx.fillStyle = "#600"; ctx.font = "10px sans-serif"; ctx.fillText("d" + (k + 1), q[0] + 5, q[1] + 11);
    });
    // fixed nodes: dark blue rings
    ctx.strokeStyle = "#003"; ctx.lineWidth = 2;
    for (const n of s.fixed) { const q = V[n]; ctx.beginPath(); ctx.arc(...q, 4, 0, 7); ctx.stroke(); }
    if (ed.pinA) { const q = to2(ed.pinA); ctx.strokeStyle = "#000"; ctx.beginPath(); ctx.arc(...q, 6, 0, 7); ctx.stroke(); }
  }
  function nearestNode(p) {
    let best = -1, bd = Infinity;
    ed.state.vertices.forEach((v, i) => { const d = (v[0] - p[0]) ** 2 + (v[1] - p[1]) ** 2; if (d < bd) { bd = d; best = i; } });
    return best;
  }
  function handleAt(p) {  // template point -> {pin, handle} under it
    const pins = ed.state ? ed.state.pins : [];
    for (let i = pins.length - 1; i >= 0; i--) for (const j of [0, 1]) {
      const hd = [pins[i].a, pins[i].b][j], c = corners(hd), w = bary2(p, ...c);
      if (Math.min(...w) >= -0.15) return { pin: i, handle: "ab"[j] };
    }
    return null;
  }
  function dragAt(q) {  // screen point (2D view) -> number of the drag square under it
    const ds = ed.state ? ed.state.drags : [];
    for (let k = ds.length - 1; k >= 0; k--) {
      const r = to2(ds[k].rest);
      if (Math.abs(r[0] - q[0]) <= 6 && Math.abs(r[1] - q[1]) <= 6) return k;
    }
    return null;
  }
  function templateClick(p) {  // a click at template point p, from either view
    if (ed.tool === "pin") {
      const size = +root.querySelector("#pin-size").value || 0.05;
      if (!ed.pinA) { ed.pinA = p; ed.dirty = true; return; }
      const a = { center: ed.pinA, size }, b = { center: p, size };
      ed.pinA = null;
      op({ type: "add_pin", a, b }).then((r) => { if (r.ok) ed.sel = { pin: r.result.pin, handle: "a" }; updateSel(); ed.dirty = true; });
    } else if (ed.tool === "cut") {
      ed.waypoints.push(nearestNode(p));
      op({ type: "cut_preview", nodes: ed.waypoints }).then((r) => { if (!r.ok) ed.waypoints.pop(); });
    } else if (ed.tool === "freecut") {
      ed.freePoints.push(p);
      op({ type: "cut_polyline_preview", points: ed.freePoints }).then((r) => { if (!r.ok) ed.freePoints.pop(); });
    }
  }
  let g2 = null;
  c2.addEventListener("mousedown", (e) => {
    const q = [e.offsetX, e.offsetY], p = from2(q);
    const dk = ed.tool === "drag" ? dragAt(q) : null;
    if (dk !== null) { ed.selDrag = dk; updateSel(); }
    const h = ed.tool === "drag" && ed.state && dk === null ? handleAt(p) : null;
    if (h) { ed.sel = h; updateSel(); }
    g2 = { q, last: q, moved: false, handle: h };
    ed.dirty = true;
  });
  window.addEventListener("mousemove", (e) => {
    if (!g2) return;
    const r = c2.getBoundingClientRect(), q = [e.clientX - r.left, e.clientY - r.top];
    if (Math.hypot(q[0] - g2.q[0], q[1] - g2.q[1]) > 3) g2.moved = true;
    if (g2.handle) ed.moving = from2(q);
    else { ed.view2.ox += q[0] - g2.last[0]; ed.view2.oy += q[1] - g2.last[1]; }  // drag moves the camera
    g2.last = q; ed.dirty = true;
  });
  window.addEventListener("mouseup", (e) => {
    if (!g2) return;
    const g = g2; g2 = null;
    if (g.handle && g.moved) {
      const c = ed.moving; ed.moving = null;
      op({ type: "move_pin", pin: g.handle.pin, handle: g.handle.handle, center: c });
    } else if (!g.moved && e.target === c2) templateClick(from2(g.q));
    ed.dirty = true;
  });
  c2.addEventListener("wheel", (e) => {
    e.preventDefault(); const f = Math.exp(-e.deltaY * 0.001), q = [e.offsetX, e.offsetY];
    ed.view2.ox = q[0] - (q[0] - ed.view2.ox) * f; ed.view2.oy = q[1] - (q[1] - ed.view2.oy) * f; ed.view2.s *= f; ed.dirty = true;
  }, { passive: false });

  // ---- 3D view
  function pos(i) { return [ed.x[3 * i], ed.x[3 * i + 1], ed.x[3 * i + 2]]; }
  function pick3(px, py) {  // nearest hit: {tri, w (barycentric), t}
    if (!ed.x) return null;
    const [o, d] = ed.cam.ray(px, py, c3.clientWidth, c3.clientHeight);
    let best = null;
    ed.state.triangles.forEach((t, k) => {
      const a = pos(t[0]), e1 = sub(pos(t[1]), a), e2 = sub(pos(t[2]), a), pv = cross(d, e2), det = dot(e1, pv);
      if (Math.abs(det) < 1e-14) return;
      const tv = sub(o, a), u = dot(tv, pv) / det; if (u < 0 || u > 1) return;
      const qv = cross(tv, e1), v = dot(d, qv) / det; if (v < 0 || u + v > 1) return;
      const tt = dot(e2, qv) / det;
      if (tt > 0 && (!best || tt < best.t)) best = { tri: k, w: [1 - u - v, u, v], t: tt };
    });
    return best;
  }
  function restOf(hit) {
    const t = ed.state.triangles[hit.tri], V = ed.state.vertices;
    return [0, 1].map((c) => hit.w[0] * V[t[0]][c] + hit.w[1] * V[t[1]][c] + hit.w[2] * V[t[2]][c]);
  }
  function nodeOf(hit) { const t = ed.state.triangles[hit.tri]; return t[hit.w.indexOf(Math.max(...hit.w))]; }
  function pointPos(pt) {  // [tri, w0, w1, w2] -> 3D
    const t = ed.state.triangles[pt[0]]; let p = [0, 0, 0];
    for (let k = 0; k < 3; k++) p = add(p, scl(pos(t[k]), pt[k + 1]));
    return p;
  }
  let g3 = null;
  c3.addEventListener("contextmenu", (e) => e.preventDefault());
  c3.addEventListener("mousedown", (e) => {
    const hit = e.button === 0 ? pick3(e.offsetX, e.offsetY) : null;
    g3 = { q: [e.offsetX, e.offsetY], last: [e.offsetX, e.offsetY], moved: false, mode: "orbit", hit };
    if (hit && ed.tool === "drag") {
      const h = handleAt(restOf(hit));
      if (h) { ed.sel = h; updateSel(); g3.mode = "pin"; }
      else {
        const node = nodeOf(hit);
        g3.mode = "node"; g3.node = node; g3.plane = pos(node); g3.normal = ed.cam.forward;
      }
    } else if (hit) g3.mode = "click";
    ed.dirty = true;
  });
  window.addEventListener("mousemove", (e) => {
    if (!g3) return;
    const r = c3.getBoundingClientRect(), q = [e.clientX - r.left, e.clientY - r.top];
    if (Math.hypot(q[0] - g3.q[0], q[1] - g3.q[1]) > 3) g3.moved = true;
    if (g3.mode === "orbit" || (g3.mode === "click" && g3.moved)) {
      g3.mode = "orbit";
      ed.cam.yaw -= (q[0] - g3.last[0]) * 0.01;
      ed.cam.pitch = Math.max(-1.55, Math.min(1.55, ed.cam.pitch + (q[1] - g3.last[1]) * 0.01));
      ed.cam.update();
    } else if (g3.mode === "node" && g3.moved) {
      const [o, d] = ed.cam.ray(q[0], q[1], c3.clientWidth, c3.clientHeight);
      const t = dot(sub(g3.plane, o), g3.normal) / dot(d, g3.normal);
      g3.target = add(o, scl(d, t));
      sendLatest({ type: "drag", node: g3.node, target: g3.target });
    } else if (g3.mode === "pin" && g3.moved) {
      const hit = pick3(q[0], q[1]); if (hit) ed.moving = restOf(hit);
    }
    g3.last = q; ed.dirty = true;
  });
  window.addEventListener("mouseup", (e) => {
    if (!g3) return;
    const g = g3; g3 = null;
    if (g.mode === "node" && g.moved) {
      const m = { type: "release", node: g.node, keep: e.ctrlKey || e.metaKey };
      if (g.target) m.target = g.target;
      flushThen(m);
    } else if (g.mode === "pin" && g.moved && ed.moving) {
      const c = ed.moving; ed.moving = null;
      op({ type: "move_pin", pin: ed.sel.pin, handle: ed.sel.handle, center: c });
    } else if (g.mode === "click" && !g.moved && g.hit) {
      if (ed.tool === "cut") {
        ed.waypoints.push(nodeOf(g.hit));
        op({ type: "cut_preview", nodes: ed.waypoints }).then((r) => { if (!r.ok) ed.waypoints.pop(); });
      } else templateClick(restOf(g.hit));
    }
    ed.dirty = true;
  });
  c3.addEventListener("wheel", (e) => { e.preventDefault(); ed.cam.dist *= Math.exp(e.deltaY * 0.001); ed.cam.update(); ed.dirty = true; }, { passive: false });
  const keyTarget = options.keys === "document" ? document : root;
  keyTarget.addEventListener("keydown", (e) => {
    const t = e.target;
    if (t && (t.tagName === "INPUT" || t.tagName === "SELECT" || t.tagName === "TEXTAREA" || t.isContentEditable)) return;
    if (options.keys === "document" && t && t !== document.body && t !== document.documentElement && !root.contains(t)) return;
    if ((e.ctrlKey || e.metaKey) && e.key === "z") op({ type: "undo" });
    else if ((e.ctrlKey || e.metaKey) && e.key === "y") op({ type: "redo" });
    else if (e.key === "Delete" || e.key === "Backspace") { if (ed.sel) op({ type: "delete_pin", pin: ed.sel.pin }).then(() => { ed.sel = null; }); }
    else if (e.key === "f") pinOp("flip_pin", {});
    else if (e.key === "r") pinOp("rotate_pin", { angle: -Math.PI / 12 });
    else if (e.key === "R") pinOp("rotate_pin", { angle: Math.PI / 12 });
    else if (e.key === "Escape") { ed.pinA = null; ed.sel = null; ed.selDrag = null; updateSel(); clearCut(); }
    else if (e.key === "Enter" && e.target.tagName !== "BUTTON" && (ed.tool === "cut" || ed.tool === "freecut")) confirmCut();
  });
  // what the solver is doing, in words (the session's phase, status and checks)
  function phaseText(i) {
    const g = i.grad_norm == null ? "–" : i.grad_norm.toExponential(1);
    if (i.phase === "compiling") return "compiling the physics of this new kind of scene (a few seconds, once)…";
    if (i.phase === "error") return "stopped: see the message above";
    if (i.phase === "solving" && i.seam_order != null && i.stage != null) {
      // (the seams' last resort: closed again from flat with contact on, each layer on its side)
      return `closing again from the flat sheet with each glued seam's layers on their side (with contact): stage ${i.stage + 1} of ${i.stages}, iteration ${i.iteration || 0}, residual |g| ${g}`;
    }
    if (i.phase === "solving" && i.seam_order != null) {
      return `putting each glued seam's two layers in one order (contact-free, solve ${i.seam_order + 1}): iteration ${i.iteration || 0}, residual |g| ${g}`;
    }
    if (i.phase === "solving" && i.stage != null) {
      const free = i.contact_phase === 0 ? " (contact-free first)" : i.contact_phase === 1 ? " (with contact)" : "";
      if (i.stage < 0) return `folding the creases first, pins and drags slack${free}: iteration ${i.iteration || 0}, residual |g| ${g}`;
      return `closing pins and drags from the flat sheet${free}: stage ${i.stage + 1} of ${i.stages}, iteration ${i.iteration || 0}, residual |g| ${g}`;
    }
    if (i.phase === "solving" && i.contact_phase === 1) {
      return `settling with contact from the contact-free shape (layers held apart): iteration ${i.iteration || 0}, residual |g| ${g}`;
    }
    if (i.phase === "solving") return `solving… iteration ${i.iteration || 0}, residual |g| ${g}`;
    const words = STATUS_WORDS[i.status] || i.status || "";
    if (i.phase === "checking") return `settled, residual |g| ${g} (${words}); checking intersections and stability…`;
    if (i.phase !== "settled") return "";
    const c = i.checks, parts = [`settled, residual |g| ${g}`, words];
    if (c && c.error) parts.push("checks failed: " + c.error);
    else if (c) {
      parts.push(c.intersection_free ? "intersection-free"
        : c.seams_only ? "SELF-INTERSECTING along glued seams (their free ends cross at the glue line)"
        : "SELF-INTERSECTING");
      const ev = c.min_eigenvalue == null ? "" : ` (smallest eigenvalue ${c.min_eigenvalue.toExponential(1)})`;
      parts.push(c.stable ? "stable" + ev : "UNSTABLE: a saddle, it may snap to another shape" + ev);
    }
    return parts.filter(Boolean).join(" · ");
  }
  function updateSel() {
    root.querySelector("#sj-sel").textContent = ed.sel ? `${ed.sel.pin + 1}${ed.sel.handle}` : "none";
    const s = ed.state; if (!s) return;
    const held = s.drags.filter((d) => d.permanent).length;
    dragBox.querySelector("#sj-drags").textContent = `${s.drags.length} drag${s.drags.length === 1 ? "" : "s"}` +
      (s.drags.length ? ` (${held} permanent)` : "") + (ed.selDrag !== null ? ` · selected ${ed.selDrag + 1}` : "");
  }

  function overlays() {
    const s = ed.state, out = [];
    if (!s || !ed.x) return out;
    s.pins.forEach((p, i) => {
      const col = rgb(PIN_COLORS[i % 10]);
      const mids = [];
      for (const hd of [p.a, p.b]) if (hd.points) {
        const c = hd.points.map(pointPos);
        out.push({ mode: "TRIANGLES", color: [...col, 0.9], points: c.flat() });
        mids.push(...scl(add(add(c[0], c[1]), c[2]), 1 / 3));
      }
      // handles are small: a dot per handle and a line joining the two glued ends
      if (mids.length === 6) out.push({ mode: "LINES", color: [...col, 1], points: mids });
      if (mids.length) out.push({ mode: "POINTS", size: 9, color: [...col, 1], points: mids });
    });
    if (s.cut_preview.length > 1) out.push({ mode: "LINE_STRIP", color: [0.85, 0, 0, 1], points: s.cut_preview.flatMap(pos) });
    if (ed.waypoints.length) out.push({ mode: "POINTS", size: 8, color: [0.85, 0, 0, 1], points: ed.waypoints.filter((n) => 3 * n < ed.x.length).flatMap(pos) });
    if (s.drags.length) {  // each drag: its point, a line to its target, the target
      const at = (d) => (d.node !== null ? pos(d.node) : pointPos(d.point));
      out.push({ mode: "LINES", color: [0.8, 0.1, 0.1, 1], points: s.drags.flatMap((d) => [...at(d), ...d.target]) });
      out.push({ mode: "POINTS", size: 7, color: [0.8, 0.1, 0.1, 1], points: s.drags.flatMap((d) => d.target) });
      out.push({ mode: "POINTS", size: 5, color: [0.5, 0, 0, 1], points: s.drags.flatMap(at) });
      if (ed.selDrag !== null && s.drags[ed.selDrag]) out.push({ mode: "POINTS", size: 13, color: [0, 0, 0, 1], points: s.drags[ed.selDrag].target });
    }
    if (s.fixed.length) out.push({ mode: "POINTS", size: 7, color: [0, 0, 0.25, 1], points: s.fixed.filter((n) => 3 * n < ed.x.length).flatMap(pos) });
    for (const kind of ["M", "V", "F"]) {
      const cr = (s.creases || []).filter((c) => creaseKind(c[2]) === kind);
      if (cr.length) out.push({ mode: "LINES", color: [...rgb(CREASE[kind]), 1], points: cr.flatMap((c) => [...pos(c[0]), ...pos(c[1])]) });
    }
    // the outline and the cuts' sides
    const bl = [];
    for (const loop of s.boundary) loop.forEach((n, k) => { bl.push(...pos(n), ...pos(loop[(k + 1) % loop.length])); });
    if (bl.length) out.push({ mode: "LINES", color: [0.1, 0.1, 0.1, 1], points: bl });
    return out;
  }
  function loop() {
    const now = performance.now();
    // large sheets: software WebGL (no GPU) spends more on 16k mesh lines than on the
    // triangles, so the lines wait until the frames pause (the 1 s tick redraws them)
    const moving = now - (ed.lastNewFrame || 0) < 300 && ed.state && ed.state.triangles.length > 4000;
    if (ed.dirty) { draw2d(); ed.dirty = false; ed.stale3 = true; }
    // a state message alone (a held drag's target moved) redraws the 3D view with the next
    // frame of positions while frames stream on a large sheet, at most 100 ms later: every
    // mouse move drew it twice, taking the cores the simulation needs
    if (ed.stale3 && (!moving || now - (ed.drawn3 || 0) > 100)) ed.dirty3 = true;
    if (ed.dirty3) {
      ed.dirty3 = ed.stale3 = false;
      ed.renders = (ed.renders || 0) + 1;
      ed.drawn3 = now; ed.statusDirty = true;
      // software WebGL: while frames stream, half the resolution (a quarter of the
      // pixels to raster, read back and composite on the CPU); sharp again when they pause
      if (gl3) gl3.draw(ed.cam, overlays(), ed.showMesh && !moving, moving && gl3.software ? 0.5 : 1);
      ed.roughDraw = moving;  // redrawn in full by the next tick once the frames pause
    }
    if (ed.statusDirty) {
      ed.statusDirty = false;
      while (ed.frameTimes.length && now - ed.frameTimes[0] > 2000) ed.frameTimes.shift();
      ed.fps = ed.frameTimes.length / 2;  // frames applied in the last 2 s
      const i = ed.info || {}, s = ed.state;
      status.textContent = s ? `${s.vertices.length} nodes · ${s.triangles.length} triangles · ${s.pins.length} pins · ` +
        `${s.drags.length} drags · ${ed.fps.toFixed(1)} frames/s · E ${i.energy == null ? "–" : i.energy.toPrecision(5)} · ` +
        phaseText(i) + (i.stretch_max != null ? ` · stretch up to ${(100 * i.stretch_max).toFixed(2)} %` : "") +
        `${status.dataset.note ? " · " + status.dataset.note : ""}` : "connecting…";
    }
    requestAnimationFrame(loop);
  }
  requestAnimationFrame(loop);
  // keeps the status line current, and draws in full what was drawn while moving
  setInterval(() => { ed.statusDirty = true; if (ed.roughDraw) ed.dirty3 = true; }, 1000);
  // for tests and scripts: screen positions of nodes and template points, current data
  ed.nodeScreen = (i) => { const r = c3.getBoundingClientRect(), p = ed.cam.project(pos(i), c3.clientWidth, c3.clientHeight); return [r.left + p[0], r.top + p[1]]; };
  ed.templateScreen = (p) => { const r = c2.getBoundingClientRect(), q = to2(p); return [r.left + q[0], r.top + q[1]]; };
  ed.positions = () => (ed.x ? Array.from(ed.x) : null);
  return ed;
}

// anywidget entry point
export default {
  render({ model, el: root }) {
    const ed = mount(root, widgetTransport(model));
    root.shelljaxEditor = ed;  // for tests and scripts, like window.shelljaxEditor on the page
    return () => { ed.closed = true; };
  },
};
