// mvrender studio: the song played live in WebGL with its audio, driven by the pipeline's Motion.
// The audio element is the clock: every frame reads its time and poses the drummer at that time
// (never the other way round). Node matrices arrive in chunks (server: session.Studio.chunk); a frame
// interpolates the two samples around its time. Edits are sent as {dotted key: value} and validated by
// the server, whose one-line message is shown when a value is refused.
import * as THREE from "three";
import { OrbitControls, RoomEnvironment, TransformControls } from "three";

const $ = (id) => document.getElementById(id);
const params = new URLSearchParams(location.search);
const studio = { ready: false, frames: 0, renders: [], errors: [], version: 0 };   // version: a scene edit
window.studio = studio;

let info, nodes, renderer, scene, camera, orbit, drag, audio;
let viewMode = "rig", rig = "auto";
const chunks = new Map(), cameras = new Map(), cueChunks = new Map(), pending = new Set();
const configEdits = {}, stageEdits = {};
const clock = { audio: 0, wall: 0 };
const pose = { on: false, entry: null, angles: null, loop: null, loopStart: 0, busy: false, again: false,
  framed: null };
const markers = {}, rigid = [], skinned = [];

// -- messages -----------------------------------------------------------------------------------------------
function say(text, ok = false) {
  const m = $("message");
  m.textContent = text;
  m.className = ok ? "ok" : "error";
}

async function api(path, body) {
  const r = await fetch(path, body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body) });
  if (!r.ok) {
    let text = `${r.status}`;
    try { text = (await r.json()).error; } catch (e) { /* not JSON */ }
    throw new Error(text);
  }
  return r;
}

// -- the clock: the audio element's time, smoothed between its updates --------------------------------------
function songTime() {
  const t = audio.currentTime;
  if (audio.paused) return t;
  const now = performance.now();
  if (t !== clock.audio) { clock.audio = t; clock.wall = now; }
  return Math.min(t + (now - clock.wall) / 1000 * audio.playbackRate, t + 0.1);
}

function barTime(bar) {          // bar: 1-based; past the last bar, the song's end
  const bars = info.bars;
  return bar - 1 < bars.length ? bars[Math.max(0, bar - 1)] : info.duration_s;
}

function keepLoop(t) {
  if (!$("loop").checked || audio.paused) return;
  const from = barTime(+$("loop-from").value), to = barTime(+$("loop-to").value + 1);
  if (to > from && (t >= to || t < from - 0.05)) audio.currentTime = from;
}

// -- Motion and camera chunks -------------------------------------------------------------------------------
const perChunk = () => Math.round(info.chunk_s * info.fps);

function fetchChunk(map, key, url, onto) {
  if (map.has(key) || pending.has(url)) return;
  pending.add(url);
  api(url).then((r) => r.arrayBuffer()).then((b) => { map.set(key, new Float32Array(b)); if (onto) onto(); })
    .catch((e) => say(`${url}: ${e.message}`)).finally(() => pending.delete(url));
}

function sample(t, map, keyOf, urlOf, width) {
  // (width,) floats at time t, interpolated between the two samples around it, or null while loading
  const f = Math.max(0, Math.min(t, info.duration_s)) * info.fps;
  const n = perChunk();
  const i = Math.min(Math.floor(f / n), info.n_chunks - 1);
  for (const j of [i, i + 1]) if (j < info.n_chunks) fetchChunk(map, keyOf(j), urlOf(j));
  const data = map.get(keyOf(i));
  if (!data) return null;
  const local = Math.min(f - i * n, n), a = Math.floor(local), b = Math.min(a + 1, n), u = local - a;
  const out = new Float32Array(width);
  for (let k = 0; k < width; k++) out[k] = data[a * width + k] * (1 - u) + data[b * width + k] * u;
  return out;
}

function motionAt(t) {
  return sample(t, chunks, (i) => i, (i) => `/api/chunk/${i}`, nodes.length * 16);
}

function cameraAt(t) {
  const url = (i) => `/api/camera/${i}?rig=${encodeURIComponent(rig)}`;
  return sample(t, cameras, (i) => `${rig}:${i}`, url, 10);
}

function cuesAt(t) {             // (S·3,) RGB intensities of the music-driven cue spots, or null while loading
  if (!info.cues.length) return new Float32Array(0);
  return sample(t, cueChunks, (i) => i, (i) => `/api/cues/${i}`, info.cues.length * 3);
}

// -- the scene ----------------------------------------------------------------------------------------------
function attribute(blob, ref, size) {
  const T = { f32: Float32Array, u32: Uint32Array, u16: Uint16Array }[ref.type];
  return new THREE.BufferAttribute(new T(blob, ref.offset, ref.count), size);
}

let quality = params.get("quality");     // "full" | "fast"; default: fast on a software renderer
const fast = () => quality === "fast";

function pickQuality(gl) {
  if (quality === "full" || quality === "fast") return;
  const ext = gl.getExtension("WEBGL_debug_renderer_info");
  const name = ext ? gl.getParameter(ext.UNMASKED_RENDERER_WEBGL) : "";
  quality = /swiftshader|llvmpipe|software/i.test(name) ? "fast" : "full";
}

// fast: every light summed at the vertices, tone mapped there too, so a pixel costs one interpolation (a
// software WebGL fills ~20 Mpixel/s: per-pixel Lambert cost 45 ms a frame here, this about half of it).
// Up to MAX_LIGHTS distant lights (w = 0: the direction towards it) and spots (w = 1: its position)
const MAX_LIGHTS = 16;
const lit = {
  sky: { value: new THREE.Color() }, ground: { value: new THREE.Color() }, nLights: { value: 0 },
  lightPos: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector4()) },
  lightColour: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Color()) },
  lightAxis: { value: Array.from({ length: MAX_LIGHTS }, () => new THREE.Vector4()) },   // w: cos outer
  lightInner: { value: new Array(MAX_LIGHTS).fill(1) },
  toneMappingExposure: { value: 1 },
};
const VERTEX_LIT = `
#define MAX_LIGHTS ${MAX_LIGHTS}
#include <common>
#include <tonemapping_pars_fragment>
#include <colorspace_pars_fragment>
uniform vec3 albedo, sky, ground;
uniform int nLights;
uniform vec4 lightPos[MAX_LIGHTS], lightAxis[MAX_LIGHTS];
uniform vec3 lightColour[MAX_LIGHTS];
uniform float lightInner[MAX_LIGHTS];
varying vec3 vColour;
void main() {
  vec4 world = modelMatrix * vec4(position, 1.0);
  vec3 n = normalize(mat3(modelMatrix) * normal);
  vec3 E = mix(ground, sky, 0.5 * n.y + 0.5);
  for (int i = 0; i < MAX_LIGHTS; i++) {
    if (i >= nLights) break;
    vec3 L = lightPos[i].xyz - world.xyz * lightPos[i].w;
    float fall = lightPos[i].w > 0.5 ? 1.0 / max(dot(L, L), 0.01) : 1.0;
    L = normalize(L);
    if (lightPos[i].w > 0.5) fall *= smoothstep(lightAxis[i].w, lightInner[i], dot(-L, lightAxis[i].xyz));
    E += lightColour[i] * max(dot(n, L), 0.0) * fall;
  }
  vColour = sRGBTransferOETF(vec4(ACESFilmicToneMapping(albedo * E * RECIPROCAL_PI), 1.0)).rgb;
  gl_Position = projectionMatrix * viewMatrix * world;
}`;
const FLAT = "varying vec3 vColour;\nvoid main() { gl_FragColor = vec4(vColour, 1.0); }";

function material(m) {
  // physically based on a GPU; fast (a software renderer): lit at the vertices, half the pixels
  const color = new THREE.Color().setRGB(...m.colour);
  if (!fast()) {
    return new THREE.MeshStandardMaterial({ color, metalness: m.metalness, roughness: m.roughness });
  }
  if (m.metalness > 0.5) color.multiplyScalar(0.6);
  return new THREE.ShaderMaterial({ uniforms: { ...lit, albedo: { value: color } }, vertexShader: VERTEX_LIT,
    fragmentShader: FLAT, toneMapped: false });
}

function buildMeshes(manifest, blob) {
  for (const m of manifest.meshes) {
    const g = new THREE.BufferGeometry();
    const position = attribute(blob, m.position, 3), normal = attribute(blob, m.normal, 3);
    g.setIndex(attribute(blob, m.index, 1));
    const mesh = new THREE.Mesh(g, material(m.material));
    mesh.name = m.name;
    if (m.kind === "skinned") {          // skinned here each frame into copies of the rest arrays
      const rest = { position: position.array, normal: normal.array,
        index: new Uint16Array(blob, m.skinIndex.offset, m.skinIndex.count),
        weight: new Float32Array(blob, m.skinWeight.offset, m.skinWeight.count) };
      g.setAttribute("position", new THREE.BufferAttribute(new Float32Array(rest.position), 3));
      g.setAttribute("normal", new THREE.BufferAttribute(new Float32Array(rest.normal), 3));
      g.attributes.position.setUsage(THREE.DynamicDrawUsage);
      g.attributes.normal.setUsage(THREE.DynamicDrawUsage);
      mesh.frustumCulled = false;
      skinned.push({ mesh, rest });
    } else {
      g.setAttribute("position", position);
      g.setAttribute("normal", normal);
      if (m.kind === "rigid") {
        mesh.matrixAutoUpdate = false;       // its node's matrix; culled by its own bounds through it
        rigid.push({ mesh, node: m.node });
      }
    }
    scene.add(mesh);
  }
}

const AFFINE = [0, 1, 2, 4, 5, 6, 8, 9, 10, 12, 13, 14];   // a column-major 4x4's rows 0..2

function skin({ mesh, rest }, M) {
  // linear blend skinning: v' = Σ wᵢ Mᵢ v over four influences (M: column-major 4x4 per node)
  const P = mesh.geometry.attributes.position, N = mesh.geometry.attributes.normal;
  const p = P.array, n = N.array, rp = rest.position, rn = rest.normal, bi = rest.index, bw = rest.weight;
  const A = new Float32Array(12);
  for (let v = 0, V = rp.length / 3; v < V; v++) {
    A.fill(0);
    for (let k = 0; k < 4; k++) {
      const w = bw[4 * v + k];
      if (w === 0) continue;
      const o = bi[4 * v + k] * 16;
      for (let c = 0; c < 12; c++) A[c] += w * M[o + AFFINE[c]];
    }
    // A holds columns 0..3 (rows 0..2 each): [m00 m10 m20 | m01 m11 m21 | m02 m12 m22 | tx ty tz]
    const x = rp[3 * v], y = rp[3 * v + 1], z = rp[3 * v + 2];
    p[3 * v] = A[0] * x + A[3] * y + A[6] * z + A[9];
    p[3 * v + 1] = A[1] * x + A[4] * y + A[7] * z + A[10];
    p[3 * v + 2] = A[2] * x + A[5] * y + A[8] * z + A[11];
    const a = rn[3 * v], b = rn[3 * v + 1], c = rn[3 * v + 2];
    n[3 * v] = A[0] * a + A[3] * b + A[6] * c;
    n[3 * v + 1] = A[1] * a + A[4] * b + A[7] * c;
    n[3 * v + 2] = A[2] * a + A[5] * b + A[8] * c;
  }
  P.needsUpdate = true;
  N.needsUpdate = true;
}

// a dim sky over a warm floor: the fast quality's stand-in for the renders' environment and bounce light
const HEMISPHERE = { sky: new THREE.Color(0xbfc6d0), ground: new THREE.Color(0x5a4a40), intensity: 0.9 };

function vertexLights(panels, spots) {
  // the fast quality's lights into the vertex shader's uniforms (the lights past MAX_LIGHTS left out);
  // the cue spots last (their colours written each frame, setCues)
  lit.sky.value.copy(HEMISPHERE.sky).multiplyScalar(HEMISPHERE.intensity);
  lit.ground.value.copy(HEMISPHERE.ground).multiplyScalar(HEMISPHERE.intensity);
  const all = [...panels, ...spots].slice(0, MAX_LIGHTS);
  all.forEach((l, i) => {
    lit.lightColour.value[i].copy(l.colour);
    if (l.direction) lit.lightPos.value[i].set(...l.direction.toArray(), 0);
    else {
      lit.lightPos.value[i].set(...l.position, 1);
      const axis = new THREE.Vector3(...l.target).sub(new THREE.Vector3(...l.position)).normalize();
      lit.lightAxis.value[i].set(...axis.toArray(), Math.cos(l.cone));
      lit.lightInner.value[i] = Math.cos(l.cone * (1 - l.penumbra));
    }
  });
  lit.nLights.value = all.length;
  return all.findIndex((l) => l.cue !== undefined);
}

// the colour each cue spot is drawn with, in info.cues' order: fast, its slot of the vertex lights;
// full, its SpotLight's (null: a cue past MAX_LIGHTS, not drawn)
let cueColours = [];

function setCues(t) {
  // every cue spot at its intensity at t (false while the chunk is loading)
  const c = cuesAt(t);
  if (!c) return false;
  cueColours.forEach((colour, k) => colour?.setRGB(c[3 * k], c[3 * k + 1], c[3 * k + 2]));
  return true;
}

function stageLights() {
  // an area light (radiance L over an area A) as a spot of intensity L·A on its axis, fading to the sides
  // like the panel's cosine lobe and with the square of the distance; the stage's spots as they are.
  // Fast (a software WebGL): a panel is a distant light giving its target the same L·A/d², and every
  // light is summed at the vertices
  scene.children.filter((o) => o.userData.stage).forEach((o) => { scene.remove(o); o.dispose?.(); });
  const s = info.stage;
  const add = (light, from, at) => {
    light.position.set(...from);
    light.userData.stage = true;
    light.target.position.set(...at);
    scene.add(light, light.target);
  };
  const panels = [], spots = [];
  for (const l of s.lights || []) {
    const colour = new THREE.Color().setRGB(...l.colour);
    const power = l.radiance * l.size[0] * l.size[1];
    const d = new THREE.Vector3(...l.position).sub(new THREE.Vector3(...l.target));
    if (fast()) panels.push({ colour: colour.multiplyScalar(power / Math.max(d.lengthSq(), 1e-6)),
      direction: d.normalize() });
    else add(new THREE.SpotLight(colour, power, 0, Math.PI * 0.47, 1, 2), l.position, l.target);
  }
  for (const sp of s.spots || []) {
    const colour = new THREE.Color().setRGB(...sp.colour).multiplyScalar(sp.intensity);
    if (fast()) spots.push({ ...sp, colour, cone: sp.cone * Math.PI / 180, penumbra: 0.3 });
    else add(new THREE.SpotLight(colour, 1, 0, sp.cone * Math.PI / 180, 0.3, 2), sp.position, sp.target);
  }
  cueColours = [];
  cuedAt = null;
  for (const [k, cue] of info.cues.entries()) {          // dark until setCues writes them
    const cone = cue.cone * Math.PI / 180;
    if (fast()) spots.push({ ...cue, colour: new THREE.Color(0, 0, 0), cone, penumbra: 0.25, cue: k });
    else {
      const light = new THREE.SpotLight(new THREE.Color(0, 0, 0), 1, 0, cone, 0.25, 2);
      add(light, cue.position, cue.target);
      cueColours.push(light.color);
    }
  }
  if (fast()) {
    const slot = vertexLights(panels, spots);
    cueColours = info.cues.map((_, k) => (slot >= 0 && slot + k < lit.nLights.value
      ? lit.lightColour.value[slot + k] : null));
  }
  scene.environmentIntensity = 0.25 + 4 * (s.environment || 0);
  studio.version++;
}

async function buildScene() {
  const [manifest, blob] = await Promise.all([api("/api/scene.json").then((r) => r.json()),
    api("/api/scene.bin").then((r) => r.arrayBuffer())]);
  nodes = manifest.nodes;
  renderer = new THREE.WebGLRenderer({ canvas: $("live"), antialias: false,
    powerPreference: "high-performance" });
  pickQuality(renderer.getContext());
  const scale = parseFloat(params.get("scale"));        // the drawing buffer's pixels per view pixel
  renderer.setPixelRatio(scale > 0 && scale <= 2 ? scale : fast() ? 0.5 : 1);
  renderer.toneMapping = THREE.ACESFilmicToneMapping;
  renderer.toneMappingExposure = Math.pow(2, info.config.render?.exposure ?? 0);
  lit.toneMappingExposure.value = renderer.toneMappingExposure;
  scene = new THREE.Scene();
  scene.background = new THREE.Color(0x101012);
  if (!fast()) scene.environment = new THREE.PMREMGenerator(renderer).fromScene(new RoomEnvironment(), 0.04).texture;
  buildMeshes(manifest, blob);
  stageLights();
  camera = new THREE.PerspectiveCamera(40, 16 / 9, 0.05, 100);
  orbit = new OrbitControls(camera, renderer.domElement);
  orbit.enabled = false;
  drag = new TransformControls(camera, renderer.domElement);
  drag.addEventListener("dragging-changed", (e) => { orbit.enabled = !e.value; if (!e.value) poseFollow(); });
  drag.addEventListener("change", () => { studio.version++; });
  scene.add(drag.getHelper());
  for (const [name, colour] of [["tip", 0x44ddff], ["hit", 0xff4444]]) {
    markers[name] = new THREE.Mesh(new THREE.SphereGeometry(0.012, 12, 8),
      new THREE.MeshBasicMaterial({ color: colour, depthTest: false }));
    markers[name].name = `${name}-marker`;
    markers[name].visible = false;
    markers[name].renderOrder = 10;
    scene.add(markers[name]);
  }
}

function sizeCanvas() {
  const forced = (params.get("size") || "").match(/^(\d+)x(\d+)$/);
  const r = info.config.render || {};
  const aspect = (r.width || 640) / (r.height || 360);
  const w = forced ? +forced[1] : $("live").parentElement.clientWidth;
  const h = forced ? +forced[2] : Math.round(w / aspect);
  const scale = renderer.getPixelRatio();
  const el = renderer.domElement;
  if (el.width !== Math.round(w * scale) || el.height !== Math.round(h * scale)) {
    renderer.setSize(w, h, false);
    studio.version++;
    camera.aspect = w / h;
    camera.updateProjectionMatrix();
  }
}

// -- every frame --------------------------------------------------------------------------------------------
function setNodes(m, offset = 0) {
  // every moving mesh at node matrices m[offset : offset + N·16]
  const n = nodes.length * 16;
  const M = offset || m.length !== n ? new Float32Array(m.slice(offset, offset + n)) : m;
  for (const r of rigid) { r.mesh.matrix.fromArray(M, r.node * 16); r.mesh.matrixWorldNeedsUpdate = true; }
  for (const s of skinned) skin(s, M);
}

function setCamera(c) {
  camera.position.set(c[0], c[1], c[2]);
  camera.up.set(c[6], c[7], c[8]);
  camera.lookAt(c[0] + c[3], c[1] + c[4], c[2] + c[5]);
  setFov(c[9]);
}

function setFov(fovX) {          // Mitsuba's fov is across the width; three.js's is across the height
  const v = 2 * Math.atan(Math.tan(fovX * Math.PI / 360) / camera.aspect) * 180 / Math.PI;
  if (Math.abs(camera.fov - v) > 1e-4) { camera.fov = v; camera.updateProjectionMatrix(); }
  camera.userData.fovX = fovX;
}

let drawn = "";      // what the last drawn frame showed: a paused, unchanged view is not drawn again
let posedAt = null;  // the song time the drummer was last posed at (null: pose it again)
let cuedAt = null;   // the song time the cue spots were last set at (null: set them again)

function frame() {
  requestAnimationFrame(frame);
  sizeCanvas();
  const t = songTime();
  keepLoop(t);
  let moving = !audio.paused || (pose.on && pose.loop !== null);
  if (pose.on && pose.loop) {
    const n = pose.loop.length / (nodes.length * 16);
    const k = Math.floor((performance.now() - pose.loopStart) / 1000 * 50) % n;   // 50 frames/s
    setNodes(pose.loop, k * nodes.length * 16);
  } else if (!pose.on && posedAt !== t) {
    const m = motionAt(t);
    if (m) { setNodes(m); posedAt = t; studio.version++; } else moving = true;   // loading: try again
  }
  if (info.cues.length && !pose.on && cuedAt !== t) {
    if (setCues(t)) { cuedAt = t; studio.version++; } else moving = true;   // the cues' chunk: loading
  }
  if (viewMode === "rig") {
    const c = cameraAt(t);
    if (c) setCamera(c); else moving = true;
  } else {
    orbit.update();
  }
  const state = `${t}|${camera.matrixWorld.elements.join(",")}|${camera.fov}|${studio.version}`;
  if (moving || state !== drawn) {
    renderer.render(scene, camera);
    studio.frames++;
    drawn = state;
  }
  showTime(t);
}

let shownClock = "", shownHead = -1;
function showTime(t) {
  // the clock's text and the playhead's place, touched only when they change (each touch costs the page a
  // paint; the playhead is a layer the compositor moves, the timeline under it is drawn when it changes)
  const text = clockText(t);
  if (text !== shownClock) { $("clock").textContent = text; shownClock = text; }
  drawTimeline();
  const x = Math.round(t / info.duration_s * $("timeline").clientWidth);
  if (x !== shownHead) { $("playhead").style.transform = `translateX(${x}px)`; shownHead = x; }
}

function clockText(t) {
  const m = Math.floor(t / 60), s = t - 60 * m;
  return `${m}:${s.toFixed(2).padStart(5, "0")}`;
}

// -- the timeline: bars, events, the director's shots, camera keys, the playhead ----------------------------
const RIG_COLOURS = {};
function rigColour(name) {
  if (!RIG_COLOURS[name]) {
    let h = 0;
    for (const ch of name) h = (h * 31 + ch.charCodeAt(0)) % 360;
    RIG_COLOURS[name] = `hsl(${h} 45% 38%)`;
  }
  return RIG_COLOURS[name];
}

let drawnTimeline = "", drawnInfo = null;
function drawTimeline() {
  // the bars, events, shots, loop range and camera keys: drawn again only when one of them (or the width)
  // changed; the playhead moves over them by itself. A new info (after Apply) may bring new shots.
  const c = $("timeline"), g = c.getContext("2d");
  const keys = configEdits["camera.path"] || info.config.camera?.path || [];
  const state = [c.clientWidth, $("loop").checked, $("loop-from").value, $("loop-to").value,
    keys.map((k) => k.time).join(",")].join("|");
  if (state === drawnTimeline && info === drawnInfo) return;
  drawnTimeline = state;
  drawnInfo = info;
  if (c.width !== c.clientWidth) c.width = c.clientWidth;
  const W = c.width, H = c.height, x = (s) => s / info.duration_s * W;
  g.clearRect(0, 0, W, H);
  info.shots.forEach((s, k) => {
    const end = k + 1 < info.shots.length ? info.shots[k + 1].start_s : info.duration_s;
    g.fillStyle = rigColour(s.rig); g.fillRect(x(s.start_s), 0, x(end) - x(s.start_s), 16);
    g.fillStyle = "#ddd"; g.font = "10px sans-serif"; g.fillText(s.rig, x(s.start_s) + 3, 12);
  });
  if ($("loop").checked) {
    g.fillStyle = "rgba(80,140,255,0.18)";
    const a = barTime(+$("loop-from").value), b = barTime(+$("loop-to").value + 1);
    g.fillRect(x(a), 16, x(b) - x(a), H - 16);
  }
  g.fillStyle = "#444";
  info.bars.forEach((b) => g.fillRect(x(b), 16, 1, H - 16));
  const rows = { L: 22, R: 30, LF: 38, RF: 46 };
  g.fillStyle = "#9ab";
  info.events.forEach((e) => g.fillRect(x(e.t), rows[e.limb] ?? 22, 1, 6));
  g.fillStyle = "#fc6";
  for (const k of keys) {
    if (k.time !== undefined) g.fillRect(x(k.time) - 2, H - 8, 5, 8);
  }
}

function seekFromTimeline(ev) {
  const r = $("timeline").getBoundingClientRect();
  audio.currentTime = Math.max(0, Math.min(1, (ev.clientX - r.left) / r.width)) * info.duration_s;
}

// -- camera -------------------------------------------------------------------------------------------------
function viewCamera() {
  // position, target, fov across the width: what the live view shows now
  const dir = new THREE.Vector3();
  camera.getWorldDirection(dir);
  const target = viewMode === "free" ? orbit.target.clone() : camera.position.clone().addScaledVector(dir, 3);
  return { position: camera.position.toArray(), target: target.toArray(), fov: camera.userData.fovX ?? 40 };
}

function setViewMode(mode) {
  const v = viewCamera();
  viewMode = mode;
  $("view-mode").value = mode;
  orbit.enabled = mode === "free";
  if (mode === "free") orbit.target.set(...v.target);
}

function addKey() {
  const v = viewCamera(), t = +songTime().toFixed(3);
  const keys = (configEdits["camera.path"] || info.config.camera?.path || []).filter((k) => k.time !== t);
  const round = (xs) => xs.map((x) => +x.toFixed(4));
  keys.push({ time: t, position: round(v.position), target: round(v.target), fov: +v.fov.toFixed(3) });
  keys.sort((a, b) => (a.time ?? 0) - (b.time ?? 0));
  configEdits["camera.path"] = keys;
  configEdits["camera.rig"] = "path";
  showKeys();
  say(`camera key at ${t} s; Apply to follow the path, Save to keep it`, true);
}

function showKeys() {
  const ol = $("keys");
  ol.replaceChildren();
  (configEdits["camera.path"] || info.config.camera?.path || []).forEach((k, i) => {
    const li = document.createElement("li");
    li.textContent = `${k.time !== undefined ? k.time + " s" : "bar " + k.bar} fov ${k.fov ?? "-"} `;
    const del = document.createElement("button");
    del.textContent = "×";
    del.onclick = () => {
      const keys = [...(configEdits["camera.path"] || info.config.camera.path)];
      keys.splice(i, 1);
      configEdits["camera.path"] = keys;
      showKeys();
    };
    li.append(del);
    ol.append(li);
  });
}

function numberEdit(id, key, table = configEdits) {
  $(id).addEventListener("change", () => {
    const v = $(id).value;
    if (v === "") delete table[key]; else table[key] = Number(v);
  });
}

async function apply() {
  try {
    const r = await api("/api/apply", { config: configEdits, stage: stageEdits });
    info = { ...info, ...(await r.json()) };
    cameras.clear(); cueChunks.clear();
    const chosen = configEdits["camera.rig"];
    if (chosen && info.rigs.includes(chosen)) rig = chosen;
    fillRigs();
    stageLights();
    setViewMode("rig");
    say("applied", true);
  } catch (e) { say(e.message); }
}

function fillRigs() {
  const sel = $("rig");
  sel.replaceChildren(...info.rigs.map((r) => new Option(r, r)));
  sel.value = info.rigs.includes(rig) ? rig : "auto";
}

async function renderStill() {
  const v = viewCamera(), t = songTime(), start = performance.now();
  $("still-caption").textContent = `rendering t = ${t.toFixed(2)} s …`;
  $("still-view").hidden = false;
  try {
    const r = await api("/api/render", { time: t, position: v.position, target: v.target, fov: v.fov });
    const url = URL.createObjectURL(await r.blob());
    await new Promise((ok) => { $("still").onload = ok; $("still").src = url; });
    const ms = performance.now() - start;
    studio.renders.push({ time: t, ms, server_s: +r.headers.get("X-Render-Seconds") });
    $("still-caption").textContent = `path-traced draft, t = ${t.toFixed(2)} s, ${(ms / 1000).toFixed(1)} s`;
  } catch (e) { say(e.message); $("still-caption").textContent = ""; }
}

// -- lights -------------------------------------------------------------------------------------------------
function fillLights() {
  const box = $("lights");
  box.replaceChildren();
  const field = (label, key, value, step = 0.1) => {
    const l = document.createElement("label");
    l.textContent = `${label} `;
    const input = document.createElement("input");
    Object.assign(input, { type: "number", step, value, className: "light" });
    input.dataset.key = key;
    input.addEventListener("change", () => {
      stageEdits[key] = Number(input.value);
      const path = key.split(".");
      let node = info.stage;
      for (const p of path.slice(0, -1)) node = node[p];
      node[path.at(-1)] = Number(input.value);
      stageLights();
    });
    l.append(input);
    return l;
  };
  box.append(field("environment", "environment", info.stage.environment, 0.01));
  (info.stage.lights || []).forEach((l, i) => {
    const fs = document.createElement("fieldset");
    fs.innerHTML = `<legend>${l.name}</legend>`;
    fs.append(field("radiance", `lights.${i}.radiance`, l.radiance));
    for (const [what, step] of [["position", 0.1], ["target", 0.1], ["colour", 0.05]]) {
      const row = document.createElement("div");
      row.className = "triple";
      row.append(what, ...l[what].map((v, k) => field("", `lights.${i}.${what}.${k}`, v, step)));
      fs.append(row);
    }
    box.append(fs);
  });
  const cues = info.config.cues || {};
  $("cues-enabled").checked = !!cues.enabled;
  $("accent-intensity").value = cues.accent?.intensity ?? "";
  $("wash-intensity").value = cues.wash?.intensity ?? "";
  $("wash-bars").value = cues.wash?.section_bars ?? "";
}

// -- the pose editor ----------------------------------------------------------------------------------------
function fillPoseChoices() {
  const limbs = [...new Set(info.poses.map((p) => p.limb))];
  const keep = $("pose-limb").value;
  $("pose-limb").replaceChildren(...limbs.map((l) => new Option(l, l)));
  if (limbs.includes(keep)) $("pose-limb").value = keep;
  const types = [...new Set(info.poses.filter((p) => p.limb === $("pose-limb").value).map((p) => p.type))];
  const keepType = $("pose-type").value;
  $("pose-type").replaceChildren(...types.map((t) => new Option(t, t)));
  if (types.includes(keepType)) $("pose-type").value = keepType;
}

function poseEntry(table = $("pose-table").value) {
  return info.poses.find((p) => p.table === table && p.limb === $("pose-limb").value &&
    p.type === $("pose-type").value);
}

function openPose() {
  const e = poseEntry();
  if (!e) return;
  pose.on = true; pose.loop = null; pose.entry = e;
  pose.angles = e.angles.map((r) => [...r]);
  audio.pause();
  const state = e.edited ? "hand edit" : "solved";
  $("pose-state").textContent = `${e.table.toUpperCase()} ${e.limb} ${e.type}: ${state}`;
  const box = $("sliders");
  box.replaceChildren();
  e.joints.forEach((j, ji) => ["rx", "rz", "ry"].forEach((axis, k) => {
    if (e.upper[ji][k] <= e.lower[ji][k]) return;       // a fixed angle (the grip's)
    const row = document.createElement("div");
    row.className = "slider";
    const input = Object.assign(document.createElement("input"),
      { type: "range", min: e.lower[ji][k], max: e.upper[ji][k], step: 0.1, value: pose.angles[ji][k] });
    input.dataset.joint = j; input.dataset.axis = axis;
    const out = document.createElement("span");
    out.textContent = (+input.value).toFixed(1);
    input.addEventListener("input", () => {
      pose.angles[ji][k] = +input.value; out.textContent = (+input.value).toFixed(1); poseEval();
    });
    row.append(Object.assign(document.createElement("span"), { textContent: `${j} ${axis}` }), input, out);
    box.append(row);
  }));
  poseEval();
}

function poseBody(extra = {}) {
  const e = pose.entry;
  return { table: e.table, limb: e.limb, type: e.type, angles: pose.angles, ...extra };
}

async function poseEval() {
  // the pose at the sliders' angles, from the server; a newer request waits for this one to answer
  if (pose.busy) { pose.again = true; return; }
  pose.busy = true;
  const asked = pose.entry;
  try {
    const r = await (await api("/api/pose/eval", poseBody())).json();
    if (asked === pose.entry) showPose(r, `${asked.table} ${asked.limb} ${asked.type}`);
  } catch (e) { say(e.message); }
  pose.busy = false;
  if (pose.again) { pose.again = false; poseEval(); }
}

function showPose(r, key) {
  if (pose.on && !pose.loop) { setNodes(r.matrices); studio.version++; }
  markers.tip.position.set(...r.tip); markers.hit.position.set(...r.hit);
  markers.tip.visible = markers.hit.visible = true;
  $("pose-info").textContent = `tip → hit point: ${r.distance_mm.toFixed(1)} mm; ` +
    (r.collisions.length ? `collisions: ${r.collisions.join(", ")}` : "no collisions");
  studio.lastPose = r;
  if (pose.framed !== key) {         // a pose chosen: the view orbits its hit point, from 1.4 m and above
    pose.framed = key;
    setViewMode("free");
    orbit.target.set(...r.hit);
    const away = camera.position.clone().sub(orbit.target).normalize();
    away.y = Math.max(away.y, 0.9);
    away.setLength(1.4);
    camera.position.copy(orbit.target).add(away);
  }
}

async function poseFollow() {
  if (!pose.on) return;
  try {
    const body = poseBody({ target: markers.tip.position.toArray() });
    const r = await (await api("/api/pose/follow", body)).json();
    pose.angles = r.angles;
    syncSliders();
    poseEval();
  } catch (e) { say(e.message); }
}

function syncSliders() {
  for (const input of $("sliders").querySelectorAll("input")) {
    const ji = pose.entry.joints.indexOf(input.dataset.joint);
    const k = ["rx", "rz", "ry"].indexOf(input.dataset.axis);
    input.value = pose.angles[ji][k];
    input.nextSibling.textContent = (+input.value).toFixed(1);
  }
}

async function poseLoop() {
  if (pose.loop) { pose.loop = null; poseEval(); return; }   // poseEval draws the still pose again
  const e = pose.entry, other = poseEntry(e.table === "down" ? "up" : "down");
  const down = e.table === "down" ? pose.angles : other.angles;
  const up = e.table === "up" ? pose.angles : other.angles;
  try {
    const r = await api("/api/pose/loop", { limb: e.limb, type: e.type, down, up });
    pose.loop = new Float32Array(await r.arrayBuffer());
    pose.loopStart = performance.now();
  } catch (err) { say(err.message); }
}

async function poseWrite(action) {
  try {
    say(action === "revert" ? "solving the pose again…" : "saving…", true);
    const r = await (await api(`/api/pose/${action}`, poseBody())).json();
    info.poses = r.poses;
    chunks.clear(); cameras.clear(); posedAt = null;
    say(`${action === "save" ? "saved the hand edit into" : "reverted in"} ${r.written}`, true);
    openPose();
  } catch (e) { say(e.message); }
}

// -- saving -------------------------------------------------------------------------------------------------
async function save() {
  try {
    const r = await (await api("/api/save", { name: $("save-name").value, config: configEdits,
      stage: stageEdits, stage_name: $("save-stage").value })).json();
    $("saved").textContent = `wrote ${r.written.join("\n      ")}\n\n${r.render}`;
    say("saved", true);
  } catch (e) { say(e.message); $("saved").textContent = ""; }
}

// -- wiring -------------------------------------------------------------------------------------------------
function wire() {
  $("play").onclick = () => (audio.paused ? audio.play().catch((e) => say(e.message)) : audio.pause());
  audio.addEventListener("play", () => { $("play").textContent = "Pause"; pose.on = false; posedAt = null; });
  audio.addEventListener("pause", () => { $("play").textContent = "Play"; });
  $("speed").onchange = () => { audio.playbackRate = +$("speed").value; };
  $("timeline").addEventListener("pointerdown", seekFromTimeline);
  document.querySelectorAll("nav button").forEach((b) => b.addEventListener("click", () => {
    document.querySelectorAll("nav button").forEach((x) => x.classList.toggle("on", x === b));
    document.querySelectorAll(".tab").forEach((s) => { s.hidden = s.id !== `tab-${b.dataset.tab}`; });
  }));
  $("view-mode").onchange = () => setViewMode($("view-mode").value);
  $("rig").onchange = () => { rig = $("rig").value; configEdits["camera.rig"] = rig; setViewMode("rig"); };
  numberEdit("fov", "camera.fov"); numberEdit("aperture", "camera.aperture");
  $("fov").addEventListener("change", () => {          // the free camera takes the lens at once
    if (viewMode === "free" && +$("fov").value) setFov(+$("fov").value);
  });
  numberEdit("focus-distance", "camera.focus_distance");
  $("focus").onchange = () => { configEdits["camera.focus"] = $("focus").value; };
  $("add-key").onclick = addKey;
  $("apply").onclick = apply; $("apply-lights").onclick = apply;
  $("render").onclick = renderStill;
  $("cues-enabled").onchange = () => { configEdits["cues.enabled"] = $("cues-enabled").checked; };
  numberEdit("accent-intensity", "cues.accent.intensity");
  numberEdit("wash-intensity", "cues.wash.intensity");
  numberEdit("wash-bars", "cues.wash.section_bars");
  $("pose-limb").onchange = () => { fillPoseChoices(); openPose(); };
  for (const id of ["pose-type", "pose-table"]) $(id).onchange = openPose;
  $("pose-drag").onclick = () => { if (!pose.on) openPose(); drag.attach(markers.tip); };
  $("pose-loop").onclick = poseLoop;
  $("pose-save").onclick = () => poseWrite("save");
  $("pose-revert").onclick = () => poseWrite("revert");
  $("pose-leave").onclick = () => { pose.on = false; pose.loop = null; drag.detach(); posedAt = null;
    pose.framed = null;
    markers.tip.visible = markers.hit.visible = false; setViewMode("rig"); };
  document.querySelector('nav button[data-tab="pose"]').addEventListener("click", () => openPose());
  $("save").onclick = save;
  window.addEventListener("keydown", (e) => {
    if (e.code === "Space" && e.target === document.body) { e.preventDefault(); $("play").click(); }
  });
}

function fillCamera() {
  const c = info.config.camera || {};
  rig = c.rig === "path" && !info.rigs.includes("path") ? "auto" : (c.rig || "auto");
  fillRigs();
  $("fov").value = c.fov ?? ""; $("aperture").value = c.aperture ?? 0;
  $("focus").value = c.focus || "snare"; $("focus-distance").value = c.focus_distance ?? "";
  showKeys();
}

async function main() {
  info = await (await api("/api/info")).json();
  $("song").textContent = `${info.song} · ${info.kit} · ${info.profile}`;
  $("loop-to").value = Math.min(2, info.bars.length);
  audio = new Audio("/api/audio.wav");
  audio.preload = "auto";
  await buildScene();
  fillCamera(); fillLights(); fillPoseChoices(); wire();
  await new Promise((ok) => {
    if (audio.readyState >= 1) ok(); else audio.addEventListener("loadedmetadata", ok, { once: true });
  });
  const t = parseFloat(params.get("t"));
  if (Number.isFinite(t)) audio.currentTime = Math.max(0, Math.min(t, info.duration_s));
  await new Promise((ok) => {
    const i = Math.min(Math.floor((Number.isFinite(t) ? t : 0) / info.chunk_s), info.n_chunks - 1);
    const wait = () => (chunks.has(i) ? ok() : setTimeout(wait, 20));
    motionAt(Number.isFinite(t) ? t : 0); cameraAt(Number.isFinite(t) ? t : 0); wait();
  });
  requestAnimationFrame(frame);
  if (params.get("play") === "1") await audio.play().catch((e) => say(`press Play (${e.message})`));
  setInterval(() => { $("fps").textContent = `${studio.frames - (studio.lastFrames || 0)} fps`;
    studio.lastFrames = studio.frames; }, 1000);
  studio.three = { THREE, renderer, scene, camera };
  studio.quality = quality;
  studio.loaded = (t) => motionAt(t) !== null && (viewMode !== "rig" || cameraAt(t) !== null);
  studio.time = songTime; studio.audio = audio; studio.camera = viewCamera;
  Object.defineProperty(studio, "info", { get: () => info });      // the current one (Apply replaces it)
  studio.configEdits = configEdits;                                 // what Apply sends
  studio.ready = true;
}

main().catch((e) => { say(e.message); studio.errors.push(e.message); });
