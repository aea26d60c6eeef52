// mocapdb's browser UI: the library, a take's player with its key-frame
// strip, and queries by a selected range or a dropped BVH, FBX or glTF file. Canvas 2D,
// no libraries. Served by `mocapdb serve` (data from /v1), or saved by
// `mocapdb browse --html` as one file with its take inlined
// (window.MOCAPDB_OFFLINE). Everything lives inside this function: no
// top-level names that could collide with the window's own (window.top,
// window.name, ...).
(function () {
'use strict';

const OFFLINE = window.MOCAPDB_OFFLINE || null;
const SIDE = ['#3b3f46', '#1f6fd1', '#e0562b'];  // centre, left, right
const SPEEDS = [0.1, 0.25, 0.5, 1, 1.5, 2];

// State the browser test reads (window.mocapdbState).
const state = { view: 'loading', errors: [], player: null, hits: [],
                previews: [], compare: null, selection: null, lastExport: null };
window.mocapdbState = state;

// ---- small DOM helpers ------------------------------------------------------
function el(tag, props, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(props || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k === 'class') e.className = v;
    else if (k === 'text') e.textContent = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else if (k === 'data') Object.assign(e.dataset, v);
    else e.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children.flat()) {
    if (c === null || c === undefined || c === false) continue;
    e.appendChild(typeof c === 'string' ? document.createTextNode(c) : c);
  }
  return e;
}
const $ = (sel, root) => (root || document).querySelector(sel);
const fmt = (x, d) => Number(x).toFixed(d === undefined ? 2 : d);
const secs = (x) => fmt(x) + ' s';

function banner(message, kind) {
  const b = $('#banner');
  if (!message) { b.hidden = true; return; }
  b.className = kind || '';
  b.textContent = message;
  b.hidden = false;
  if (kind !== 'info') state.errors.push(message);
}

// ---- the API ----------------------------------------------------------------
class ApiError extends Error {
  constructor(status, code, message) {
    super(message);
    this.status = status;
    this.code = code;
  }
}
const api = {
  token: sessionStorage.getItem('mocapdb.token') || '',
  headers(extra) {
    const h = Object.assign({}, extra || {});
    if (this.token) h.Authorization = 'Bearer ' + this.token;
    return h;
  },
  async call(path, init) {
    let res;
    try {
      res = await fetch(path, init);
    } catch (e) {
      throw new ApiError(0, 'network', 'the server did not answer (' + e.message + ')');
    }
    if (res.ok) return res;
    let code = 'http_' + res.status, message = res.status + ' ' + res.statusText, clips = null;
    try {
      const j = await res.json();
      if (j && j.error) { code = j.error.code; message = j.error.message; clips = j.error.clips; }
    } catch (e) { /* not JSON */ }
    if (res.status === 401) askForToken(message);
    const err = new ApiError(res.status, code, message);
    if (clips) err.clips = clips;  // choose_clip: a multi-clip upload
    throw err;
  },
  async get(path) {
    const res = await this.call(path, { headers: this.headers() });
    return res.json();
  },
  async blob(path, body) {
    const init = { headers: this.headers() };
    // A body (a character's skeleton file) makes it a POST.
    if (body !== undefined) Object.assign(init, { method: 'POST', body, headers: this.headers({ 'Content-Type': 'application/octet-stream' }) });
    const res = await this.call(path, init);
    return res.blob();
  },
  async post(path, body, type) {
    const res = await this.call(path, {
      method: 'POST',
      headers: this.headers({ 'Content-Type': type || 'application/json' }),
      body: type ? body : JSON.stringify(body),
    });
    return res.json();
  },
};

// ---- motion and drawing -----------------------------------------------------
// A clip: a skeleton's points over frames, Y-up (as /v1/takes/{id}/motion
// and the key-frame routes give them).
class Clip {
  constructor(skeleton, fps, frames, points, positions) {
    this.skeleton = skeleton;
    this.fps = fps;
    this.frames = frames;
    this.points = points;
    this.pos = Float32Array.from(positions);
    this.ref = Math.min(skeleton.reference || 0, points - 1);
    this.head = -1;
    skeleton.names.forEach((n, i) => {
      if (this.head < 0 && /head/i.test(n) && /end/i.test(n)) this.head = i;
    });
    if (this.head < 0) skeleton.names.forEach((n, i) => {
      if (this.head < 0 && /head/i.test(n)) this.head = i;
    });
    // Floor, body height and the reference point's ground track.
    let floor = Infinity, lo = Infinity, hi = -Infinity;
    const minx = [Infinity, Infinity], maxx = [-Infinity, -Infinity];
    for (let f = 0; f < frames; ++f) {
      for (let p = 0; p < points; ++p) floor = Math.min(floor, this.pos[(f * points + p) * 3 + 1]);
      const r = this.at(f, this.ref);
      minx[0] = Math.min(minx[0], r[0]); maxx[0] = Math.max(maxx[0], r[0]);
      minx[1] = Math.min(minx[1], r[2]); maxx[1] = Math.max(maxx[1], r[2]);
    }
    for (let p = 0; p < points; ++p) {
      const y = this.pos[p * 3 + 1];
      lo = Math.min(lo, y); hi = Math.max(hi, y);
    }
    this.floor = isFinite(floor) ? floor : 0;
    this.height = Math.max(hi - lo, 1e-3);
    this.track = { min: minx, max: maxx };
  }
  static fromMotion(m) {
    return new Clip(m.skeleton, m.fps, m.frames, m.points, m.positions);
  }
  at(f, p) {
    const i = (f * this.points + p) * 3;
    return [this.pos[i], this.pos[i + 1], this.pos[i + 2]];
  }
  get duration() { return this.frames / this.fps; }
}

function niceStep(x) {
  const e = Math.pow(10, Math.floor(Math.log10(x)));
  const m = x / e;
  return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * e;
}

// A perspective camera orbiting a target on the ground; drag to turn it.
class Camera {
  constructor() {
    this.yaw = 0.7; this.pitch = 0.32; this.fov = 0.9;
    this.target = [0, 0, 0]; this.dist = 500; this.follow = false;
  }
  // Frames the clip: its whole ground track when the body stays near one
  // spot, else the body itself, followed. `margin`: room around the body,
  // in body heights.
  fit(clip, margin) {
    const h = clip.height, t = clip.track, m = margin || 0.75;
    const cx = (t.min[0] + t.max[0]) / 2, cz = (t.min[1] + t.max[1]) / 2;
    const radius = Math.hypot(t.max[0] - t.min[0], t.max[1] - t.min[1]) / 2;
    this.follow = radius > m * h;
    // Half the view's height at the target; the head needs 0.55 h of it.
    const reach = Math.max(0.72 * h, this.follow ? (m + 0.5) * h : radius + m * h);
    const r0 = clip.at(0, clip.ref);
    this.target = this.follow ? [r0[0], clip.floor + 0.5 * h, r0[2]] : [cx, clip.floor + 0.5 * h, cz];
    this.dist = reach / Math.tan(this.fov / 2) * 1.15;
    this.height = h;
  }
  track(clip, frame) {
    if (!this.follow) return;
    const r = clip.at(frame, clip.ref);
    this.target[0] += (r[0] - this.target[0]) * 0.25;
    this.target[2] += (r[2] - this.target[2]) * 0.25;
  }
  // [screen x, screen y, depth] for a world point on a w x h canvas.
  project(p, w, h) {
    const dx = p[0] - this.target[0], dy = p[1] - this.target[1], dz = p[2] - this.target[2];
    const cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
    const x1 = cy * dx - sy * dz, z1 = sy * dx + cy * dz;
    const cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
    const y2 = cp * dy + sp * z1, z2 = -sp * dy + cp * z1;
    const depth = this.dist + z2;
    const f = h / (2 * Math.tan(this.fov / 2));
    return [w / 2 + f * x1 / depth, h / 2 - f * y2 / depth, depth];
  }
}

// Sizes a canvas's backing store to its CSS size; returns its 2D context.
function fitCanvas(canvas) {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(canvas.clientWidth * dpr));
  const h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  const ctx = canvas.getContext('2d');
  ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
  return [ctx, canvas.clientWidth, canvas.clientHeight];
}

// Ground grid around the camera's target, fading with distance.
function drawGrid(ctx, cam, w, h, floor) {
  const step = niceStep(cam.height * 0.5);
  const n = 14;
  const cx = Math.round(cam.target[0] / step) * step, cz = Math.round(cam.target[2] / step) * step;
  const near = cam.dist * 0.08;
  ctx.lineWidth = 1;
  for (let axis = 0; axis < 2; ++axis) {
    for (let i = -n; i <= n; ++i) {
      for (let s = -n; s < n; ++s) {
        const a = axis === 0 ? [cx + i * step, floor, cz + s * step] : [cx + s * step, floor, cz + i * step];
        const b = axis === 0 ? [cx + i * step, floor, cz + (s + 1) * step] : [cx + (s + 1) * step, floor, cz + i * step];
        const pa = cam.project(a, w, h), pb = cam.project(b, w, h);
        if (pa[2] < near || pb[2] < near) continue;
        const fade = Math.max(0, 1 - Math.hypot(a[0] - cam.target[0], a[2] - cam.target[2]) / (n * step));
        ctx.strokeStyle = 'rgba(90, 100, 120,' + (0.28 * fade).toFixed(3) + ')';
        ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
      }
    }
  }
}

// The reference point's path on the floor: travelled part solid.
function drawTrace(ctx, cam, w, h, clip, frame) {
  const path = (from, to, style) => {
    ctx.strokeStyle = style; ctx.lineWidth = 2; ctx.beginPath();
    let started = false;
    for (let f = from; f <= to; ++f) {
      const r = clip.at(f, clip.ref);
      const p = cam.project([r[0], clip.floor, r[2]], w, h);
      if (p[2] <= 0) { started = false; continue; }
      if (!started) { ctx.moveTo(p[0], p[1]); started = true; } else ctx.lineTo(p[0], p[1]);
    }
    ctx.stroke();
  };
  path(0, frame, 'rgba(13, 148, 136, 0.85)');
  path(frame, clip.frames - 1, 'rgba(13, 148, 136, 0.25)');
}

// One pose: a soft shadow, the bones far to near, and the head.
function drawPose(ctx, cam, w, h, clip, frame, ghost) {
  const f = Math.max(0, Math.min(clip.frames - 1, Math.round(frame)));
  const pts = [];
  for (let p = 0; p < clip.points; ++p) pts.push(cam.project(clip.at(f, p), w, h));
  const focal = h / (2 * Math.tan(cam.fov / 2));
  const scale = (d) => focal / Math.max(d, 1e-6);
  if (!ghost) {
    const r = clip.at(f, clip.ref);
    const s = cam.project([r[0], clip.floor, r[2]], w, h);
    if (s[2] > 0) {
      const rad = clip.height * 0.22 * scale(s[2]);
      ctx.fillStyle = 'rgba(30, 40, 60, 0.10)';
      ctx.beginPath(); ctx.ellipse(s[0], s[1], rad, rad * 0.35, 0, 0, 2 * Math.PI); ctx.fill();
    }
  }
  const bones = clip.skeleton.bones.slice().sort(
    (a, b) => (pts[b[0]][2] + pts[b[1]][2]) - (pts[a[0]][2] + pts[a[1]][2]));
  ctx.lineCap = 'round';
  for (const [a, b, side] of bones) {
    const pa = pts[a], pb = pts[b];
    if (pa[2] <= 0 || pb[2] <= 0) continue;
    ctx.strokeStyle = ghost ? 'rgba(120, 124, 132, 0.45)' : SIDE[side];
    ctx.lineWidth = Math.max(1.5, clip.height * (ghost ? 0.04 : 0.03) * scale((pa[2] + pb[2]) / 2));
    ctx.beginPath(); ctx.moveTo(pa[0], pa[1]); ctx.lineTo(pb[0], pb[1]); ctx.stroke();
  }
  if (clip.head >= 0 && pts[clip.head][2] > 0 && !ghost) {
    const p = pts[clip.head];
    const rad = Math.max(3, clip.height * 0.05 * scale(p[2]));
    ctx.fillStyle = '#ffffff'; ctx.strokeStyle = SIDE[0]; ctx.lineWidth = 2;
    ctx.beginPath(); ctx.arc(p[0], p[1], rad, 0, 2 * Math.PI); ctx.fill(); ctx.stroke();
  }
}

// A still pose in a small canvas, side view, fitted to the pose.
function drawThumb(canvas, clip, frame, yaw) {
  const [ctx, w, h] = fitCanvas(canvas);
  ctx.clearRect(0, 0, w, h);
  const cam = new Camera();
  cam.yaw = yaw; cam.pitch = 0.12; cam.fov = 0.6;
  const r = clip.at(frame, clip.ref);
  cam.target = [r[0], clip.floor + clip.height * 0.5, r[2]];
  cam.height = clip.height;
  cam.dist = clip.height * 0.62 / Math.tan(cam.fov / 2);
  const g = cam.project([r[0], clip.floor, r[2]], w, h);
  ctx.strokeStyle = '#c9ced6'; ctx.lineWidth = 1;
  ctx.beginPath(); ctx.moveTo(4, g[1]); ctx.lineTo(w - 4, g[1]); ctx.stroke();
  drawPose(ctx, cam, w, h, clip, frame, false);
}

// A looping view of a clip (or two, time-aligned) with its own camera.
class View {
  constructor(canvas, opts) {
    this.canvas = canvas;
    this.opts = Object.assign({ grid: true, trace: true, drag: true }, opts || {});
    this.cam = new Camera();
    this.clip = null;
    this.ghost = null;  // drawn grey behind (the key-frame reconstruction)
    if (this.opts.drag) this.enableDrag();
  }
  setClip(clip) {
    this.clip = clip;
    const yaw = this.cam.yaw;
    this.cam.fit(clip, this.opts.margin);
    this.cam.yaw = yaw;
  }
  enableDrag() {
    let last = null;
    this.canvas.addEventListener('pointerdown', (e) => {
      last = [e.clientX, e.clientY]; this.canvas.setPointerCapture(e.pointerId);
    });
    this.canvas.addEventListener('pointermove', (e) => {
      if (!last) return;
      this.cam.yaw += (e.clientX - last[0]) * 0.008;
      this.cam.pitch = Math.max(0.02, Math.min(1.2, this.cam.pitch + (e.clientY - last[1]) * 0.006));
      last = [e.clientX, e.clientY];
      this.dirty = true;
    });
    this.canvas.addEventListener('pointerup', () => { last = null; });
    this.canvas.addEventListener('wheel', (e) => {
      e.preventDefault();
      this.cam.dist *= Math.exp(Math.sign(e.deltaY) * 0.1);
      this.dirty = true;
    }, { passive: false });
  }
  draw(frame, showGhost, showTrace) {
    const [ctx, w, h] = fitCanvas(this.canvas);
    ctx.clearRect(0, 0, w, h);
    if (!this.clip) return;
    const f = Math.max(0, Math.min(this.clip.frames - 1, Math.round(frame)));
    this.cam.track(this.clip, f);
    if (this.opts.grid) drawGrid(ctx, this.cam, w, h, this.clip.floor);
    if (showTrace !== false && this.opts.trace) drawTrace(ctx, this.cam, w, h, this.clip, f);
    if (showGhost && this.ghost) {
      const gf = Math.round(f * this.ghost.fps / this.clip.fps);
      if (gf < this.ghost.frames) drawPose(ctx, this.cam, w, h, this.ghost, gf, true);
    }
    drawPose(ctx, this.cam, w, h, this.clip, f, false);
  }
}

// One animation loop for every view on the page.
const loops = new Set();
let lastTick = 0;
function tick(t) {
  const dt = lastTick ? Math.min(0.1, (t - lastTick) / 1000) : 0;
  lastTick = t;
  for (const fn of loops) fn(dt);
  requestAnimationFrame(tick);
}
requestAnimationFrame(tick);
function clearLoops() { loops.clear(); state.previews = []; }

// ---- routing ----------------------------------------------------------------
function route() {
  clearLoops();
  banner(null);
  state.hits = []; state.compare = null; state.selection = null;
  if (OFFLINE) return showTake(OFFLINE.take.id, {});
  const hash = location.hash.replace(/^#/, '') || '/';
  const [path, query] = hash.split('?');
  const params = new URLSearchParams(query || '');
  const m = path.match(/^\/take\/(\d+)$/);
  if (m) return showTake(Number(m[1]), params);
  if (path === '/upload' && pendingUpload) return showUpload(pendingUpload);
  return showLibrary(params);
}
window.addEventListener('hashchange', route);

function crumbs(...parts) {
  const c = $('#crumbs');
  c.textContent = '';
  parts.forEach((p, i) => {
    if (i > 0) c.appendChild(el('span', { class: 'sep', text: '/' }));
    c.appendChild(p.href ? el('a', { href: p.href, text: p.text }) : el('span', { text: p.text }));
  });
}

async function refreshStatus() {
  if (OFFLINE) {
    $('#status').textContent = 'offline page (mocapdb browse --html)';
    return;
  }
  try {
    const res = await fetch('/v1/ready', { headers: api.headers() });
    const j = await res.json();
    const dot = el('span', { class: 'dot ' + (j.ready ? 'ok' : 'wait') });
    $('#status').textContent = '';
    $('#status').append(dot, j.ready
      ? j.takes + ' takes · ' + j.windows + ' windows · model ' + j.model
      : (j.error ? 'not ready: ' + j.error.message : 'not ready'));
    state.ready = !!j.ready;
  } catch (e) {
    $('#status').textContent = 'server unreachable';
  }
}

function askForToken(message) {
  if (state.view === 'token') return;
  state.view = 'token';
  const main = $('#main');
  main.textContent = '';
  const input = el('input', { type: 'password', placeholder: 'token', autocomplete: 'off' });
  main.appendChild(el('div', { class: 'panel token' },
    el('h2', { text: 'This server needs a token' }),
    el('div', { class: 'muted', text: message }),
    el('form', { onsubmit: (e) => {
      e.preventDefault();
      api.token = input.value.trim();
      sessionStorage.setItem('mocapdb.token', api.token);
      state.view = 'loading';
      refreshStatus(); route();
    } }, input, el('button', { class: 'primary', type: 'submit', text: 'Use token' }))));
}

// ---- library ----------------------------------------------------------------
async function showLibrary(params) {
  state.view = 'library';
  document.body.dataset.view = 'library';
  crumbs({ text: 'Library' });
  const main = $('#main');
  let facets;
  try {
    facets = await api.get('/v1/sessions');
  } catch (e) {
    if (e.status !== 401) banner('Could not read the library: ' + e.message);
    return;
  }
  const filter = {
    session: params.get('session') || '', label: params.get('label') || '',
    q: params.get('q') || '', skeleton: params.get('skeleton') || '',
    min_s: params.get('min_s') || '', max_s: params.get('max_s') || '',
  };
  const sessionList = el('ul');
  const allItem = el('li', { class: filter.session ? '' : 'on', onclick: () => setFilter({ session: '' }) },
    el('span', { text: 'All sessions' }), el('span', { class: 'n', text: String(facets.takes) }));
  sessionList.appendChild(allItem);
  let seconds = 0;
  for (const s of facets.sessions) {
    seconds += s.seconds;
    sessionList.appendChild(el('li', {
      class: filter.session === s.name ? 'on' : '', title: [s.subject, s.capture_date, s.notes].filter(Boolean).join(' · '),
      onclick: () => setFilter({ session: s.name }),
    }, el('span', { text: s.name }), el('span', { class: 'n', text: String(s.takes) })));
  }
  const side = el('aside', { class: 'panel sessions' },
    el('h2', { text: 'Sessions' }), sessionList,
    el('div', { class: 'facts small muted' },
      el('div', { text: facets.takes + ' takes, ' + fmt(seconds / 60, 1) + ' min of motion' }),
      el('div', { text: facets.skeletons.length + ' skeleton' + (facets.skeletons.length === 1 ? '' : 's') }),
      el('div', { text: 'Drop a BVH, FBX or glTF file anywhere to search with it.' })));

  const search = el('input', { type: 'search', placeholder: 'Search takes by name…', value: filter.q, id: 'search' });
  const labelSel = el('select', { id: 'label', title: 'label' }, el('option', { value: '', text: 'Any label' }));
  for (const [key, values] of Object.entries(facets.labels)) {
    const group = el('optgroup', { label: key });
    for (const v of values) group.appendChild(el('option', { value: key + '=' + v, text: v }));
    labelSel.appendChild(group);
  }
  labelSel.value = filter.label;
  const skelSel = el('select', { id: 'skeleton', title: 'skeleton' }, el('option', { value: '', text: 'Any skeleton' }));
  for (const s of facets.skeletons) {
    skelSel.appendChild(el('option', { value: String(s.id), text: 'skeleton ' + s.id + ' (' + s.joints + ' joints, ' + s.takes + ' takes)' }));
  }
  skelSel.value = filter.skeleton;
  const minS = el('input', { type: 'number', min: '0', step: '0.5', placeholder: 'min s', value: filter.min_s, title: 'shortest duration (s)' });
  const maxS = el('input', { type: 'number', min: '0', step: '0.5', placeholder: 'max s', value: filter.max_s, title: 'longest duration (s)' });
  let timer = null;
  const apply = () => setFilter({ q: search.value.trim(), label: labelSel.value, skeleton: skelSel.value, min_s: minS.value, max_s: maxS.value });
  search.addEventListener('input', () => { clearTimeout(timer); timer = setTimeout(apply, 250); });
  for (const c of [labelSel, skelSel, minS, maxS]) c.addEventListener('change', apply);

  const tbody = el('tbody');
  const table = el('table', { class: 'takes' },
    el('thead', {}, el('tr', {},
      el('th', { text: 'Take' }), el('th', { text: 'Session' }), el('th', { class: 'num', text: 'Duration' }),
      el('th', { class: 'num', text: 'fps' }), el('th', { class: 'num', text: 'Frames' }), el('th', { text: 'Labels' }),
      el('th', { text: 'Key-frames' }))), tbody);
  const count = el('span', { class: 'muted' });
  const more = el('button', { text: 'Load more', id: 'more' });
  const box = el('section', { class: 'panel' },
    el('div', { class: 'filters' }, search, labelSel, skelSel, minS, el('span', { class: 'muted', text: 'to' }), maxS),
    table, el('div', { class: 'pager' }, count, more));
  main.textContent = '';
  main.appendChild(el('div', { class: 'library' }, side, box));
  if (filter.q) { search.focus(); search.setSelectionRange(search.value.length, search.value.length); }

  let cursor = null, shown = 0;
  async function load() {
    const p = new URLSearchParams({ limit: '50' });
    for (const [k, v] of Object.entries(filter)) if (v) p.set(k, v);
    if (cursor) p.set('cursor', cursor);
    more.disabled = true;
    let page;
    try {
      page = await api.get('/v1/takes?' + p.toString());
    } catch (e) {
      banner('Could not list the takes: ' + e.message);
      return;
    }
    for (const t of page.takes) {
      const labels = [];
      for (const [k, vs] of Object.entries(t.labels)) for (const v of vs) labels.push(el('span', { class: 'chip', title: k, text: v }));
      tbody.appendChild(el('tr', { data: { take: String(t.id) }, onclick: () => { location.hash = '#/take/' + t.id; } },
        el('td', { class: 'name' }, el('a', { href: '#/take/' + t.id, text: t.name })),
        el('td', {}, el('span', { class: 'chip session', text: t.session })),
        el('td', { class: 'num', text: secs(t.duration_s) }),
        el('td', { class: 'num', text: String(Math.round(t.fps * 100) / 100) }),
        el('td', { class: 'num', text: String(t.frames) }),
        el('td', {}, labels),
        el('td', { class: 'muted small', text: t.encoded_by.length ? 'model ' + t.encoded_by.join(', ') : '—' })));
    }
    shown += page.takes.length;
    cursor = page.next_cursor;
    count.textContent = shown + ' of ' + page.total + ' takes';
    more.hidden = !cursor;
    more.disabled = false;
    if (page.total === 0) {
      tbody.appendChild(el('tr', {}, el('td', { colspan: '7', class: 'empty',
        text: facets.takes ? 'No take matches these filters.' : 'The library is empty: mocapdb ingest adds takes, and they appear here.' })));
    }
    state.libraryRows = shown;
  }
  more.addEventListener('click', load);
  function setFilter(change) {
    Object.assign(filter, change);
    const p = new URLSearchParams();
    for (const [k, v] of Object.entries(filter)) if (v) p.set(k, v);
    const h = '#/' + (p.toString() ? '?' + p.toString() : '');
    if (location.hash !== h) location.hash = h; else route();
  }
  await load();
}

// ---- the take page ----------------------------------------------------------
// A player: a view, its controls, the timeline and the key-frame strip.
class Player {
  constructor(root, clip, keyframes) {
    this.clip = clip;
    this.frame = 0;
    this.playing = false;
    this.speed = 1;
    this.loop = true;
    this.showGhost = false;
    this.showTrace = true;
    this.keyframes = keyframes;  // the key-frame route's JSON, or null
    this.selection = null;  // [start_s, end_s]
    this.onSelect = null;
    const canvas = el('canvas', { class: 'view', id: 'view' });
    this.view = new View(canvas);
    this.view.setClip(clip);
    if (keyframes && keyframes.player) {
      const r = keyframes.player.reconstruction;
      this.view.ghost = new Clip(keyframes.player.skeleton, r.fps, r.frames, keyframes.player.points, r.positions);
    }
    const legend = el('div', { class: 'legend' }, el('i', { class: 'l' }), 'left', el('i', { class: 'r' }), 'right');
    legend.children[0].style.background = SIDE[1];
    legend.children[1].style.background = SIDE[2];
    const stage = el('div', { class: 'panel stage' }, canvas, legend,
      el('div', { class: 'hint', text: 'drag to turn · wheel to zoom' }));

    this.playBtn = el('button', { class: 'primary icon', id: 'play', title: 'play / pause (space)', onclick: () => this.toggle() });
    const back = el('button', { class: 'icon', id: 'step-back', title: 'previous frame (←)', text: '◀|', onclick: () => this.step(-1) });
    const fwd = el('button', { class: 'icon', id: 'step-forward', title: 'next frame (→)', text: '|▶', onclick: () => this.step(1) });
    this.timeText = el('span', { class: 'time', id: 'time' });
    const speed = el('select', { id: 'speed', title: 'speed' });
    for (const s of SPEEDS) speed.appendChild(el('option', { value: String(s), text: s + '×' }));
    speed.value = '1';
    speed.addEventListener('change', () => { this.speed = Number(speed.value); });
    const loop = el('input', { type: 'checkbox', id: 'loop', checked: true });
    loop.addEventListener('change', () => { this.loop = loop.checked; });
    const trace = el('input', { type: 'checkbox', id: 'trace', checked: true });
    trace.addEventListener('change', () => { this.showTrace = trace.checked; this.dirty = true; });
    const ghost = el('input', { type: 'checkbox', id: 'ghost', disabled: !this.view.ghost });
    ghost.addEventListener('change', () => { this.showGhost = ghost.checked; this.dirty = true; });
    const controls = el('div', { class: 'controls' }, back, this.playBtn, fwd, this.timeText,
      el('label', { class: 'check' }, 'speed', speed),
      el('label', { class: 'check' }, loop, 'loop'),
      el('label', { class: 'check' }, trace, 'root trace'),
      el('label', { class: 'check', title: this.view.ghost ? 'the take rebuilt from its key poses' : 'no key-frames for this take' },
        ghost, 'key-frame reconstruction (grey)'));
    stage.appendChild(controls);

    this.timeline = el('canvas', { class: 'timeline', id: 'timeline', title: 'click to seek · drag to select a range' });
    stage.appendChild(this.timeline);
    this.strip = el('div', { class: 'strip', id: 'strip' });
    stage.appendChild(this.strip);
    root.appendChild(stage);
    this.buildStrip();
    this.bindTimeline();
    this.bindKeys();
    this.updateButton();
    this.dirty = true;
    this.loopFn = (dt) => this.advance(dt);
    loops.add(this.loopFn);
    state.player = { frame: 0, playing: false, frames: clip.frames, fps: clip.fps };
  }
  get time() { return this.frame / this.clip.fps; }
  toggle() {
    if (!this.playing && this.frame >= this.clip.frames - 1) this.frame = this.rangeStart();
    this.playing = !this.playing;
    this.updateButton();
  }
  updateButton() { this.playBtn.textContent = this.playing ? '❚❚' : '▶'; }
  step(n) { this.playing = false; this.updateButton(); this.seek(Math.round(this.frame) + n); }
  seek(frame) {
    this.frame = Math.max(0, Math.min(this.clip.frames - 1, frame));
    this.dirty = true;
  }
  rangeStart() { return this.selection ? Math.round(this.selection[0] * this.clip.fps) : 0; }
  rangeEnd() { return this.selection ? Math.min(this.clip.frames - 1, Math.round(this.selection[1] * this.clip.fps)) : this.clip.frames - 1; }
  advance(dt) {
    if (this.playing) {
      this.frame += dt * this.clip.fps * this.speed;
      const end = this.rangeEnd();
      if (this.frame > end) {
        if (this.loop) this.frame = this.rangeStart() + (this.frame - end) % Math.max(1, end - this.rangeStart());
        else { this.frame = end; this.playing = false; this.updateButton(); }
      }
      this.dirty = true;
    }
    if (this.dirty || this.view.dirty) {
      this.view.draw(this.frame, this.showGhost, this.showTrace);
      this.drawTimeline();
      this.updateStrip();
      this.timeText.textContent = secs(this.time) + ' / ' + secs((this.clip.frames - 1) / this.clip.fps) +
        '  ·  frame ' + Math.round(this.frame);
      this.dirty = false; this.view.dirty = false;
    }
    state.player = { frame: Math.round(this.frame), playing: this.playing, frames: this.clip.frames, fps: this.clip.fps, speed: this.speed };
  }
  bindKeys() {
    this.keyHandler = (e) => {
      if (e.target.tagName === 'INPUT' || e.target.tagName === 'SELECT' || !document.body.contains(this.timeline)) return;
      if (e.key === ' ') { e.preventDefault(); this.toggle(); }
      if (e.key === 'ArrowLeft') this.step(-1);
      if (e.key === 'ArrowRight') this.step(1);
    };
    document.addEventListener('keydown', this.keyHandler);
  }
  // The timeline: seconds, key-frames, the selection, the playhead.
  drawTimeline() {
    const [ctx, w, h] = fitCanvas(this.timeline);
    const pad = 14, dur = Math.max((this.clip.frames - 1) / this.clip.fps, 1e-6);
    const x = (t) => pad + (w - 2 * pad) * t / dur;
    ctx.clearRect(0, 0, w, h);
    ctx.fillStyle = '#f2f4f7';
    ctx.fillRect(pad, 18, w - 2 * pad, 24);
    if (this.selection) {
      ctx.fillStyle = 'rgba(37, 99, 235, 0.18)';
      ctx.fillRect(x(this.selection[0]), 14, x(this.selection[1]) - x(this.selection[0]), 32);
      ctx.fillStyle = '#2563eb';
      ctx.fillRect(x(this.selection[0]) - 1, 14, 2, 32);
      ctx.fillRect(x(this.selection[1]) - 1, 14, 2, 32);
    }
    const step = niceStep(dur / 12);
    ctx.fillStyle = '#667085'; ctx.font = '11px system-ui, sans-serif'; ctx.textAlign = 'center';
    for (let t = 0; t <= dur + 1e-9; t += step) {
      ctx.fillRect(x(t), 42, 1, 5);
      ctx.fillText((step < 1 ? t.toFixed(1) : t.toFixed(0)) + ' s', x(t), 58);
    }
    if (this.keyframes) {
      ctx.fillStyle = '#4d9a1e';
      for (const k of this.keyframes.keyframes) ctx.fillRect(x(k.time_s) - 1, 20, 2, 20);
    }
    const px = x(this.time);
    ctx.fillStyle = '#e11d48';
    ctx.fillRect(px - 1, 10, 2, 36);
    ctx.beginPath(); ctx.moveTo(px - 6, 6); ctx.lineTo(px + 6, 6); ctx.lineTo(px, 13); ctx.fill();
  }
  bindTimeline() {
    const tl = this.timeline;
    const timeAt = (e) => {
      const r = tl.getBoundingClientRect(), pad = 14;
      const dur = (this.clip.frames - 1) / this.clip.fps;
      return Math.max(0, Math.min(dur, (e.clientX - r.left - pad) / (r.width - 2 * pad) * dur));
    };
    let down = null;
    tl.addEventListener('pointerdown', (e) => { down = { x: e.clientX, t: timeAt(e) }; tl.setPointerCapture(e.pointerId); });
    tl.addEventListener('pointermove', (e) => {
      if (!down) return;
      if (Math.abs(e.clientX - down.x) > 4) {
        const t = timeAt(e);
        this.setSelection([Math.min(down.t, t), Math.max(down.t, t)], false);
      }
    });
    tl.addEventListener('pointerup', (e) => {
      if (!down) return;
      if (Math.abs(e.clientX - down.x) <= 4) {
        this.seek(Math.round(timeAt(e) * this.clip.fps));
      } else {
        const t = timeAt(e);
        this.setSelection([Math.min(down.t, t), Math.max(down.t, t)], true);
        this.seek(Math.round(this.selection[0] * this.clip.fps));
      }
      down = null;
    });
  }
  setSelection(sel, done) {
    this.selection = sel && sel[1] - sel[0] > 1e-3 ? [Math.round(sel[0] * 100) / 100, Math.round(sel[1] * 100) / 100] : null;
    state.selection = this.selection;
    this.dirty = true;
    if (this.onSelect) this.onSelect(this.selection, done);
  }
  buildStrip() {
    this.cells = [];
    if (!this.keyframes) {
      this.strip.appendChild(el('div', { class: 'none', id: 'no-keyframes', text: this.noKeyframes || 'No key-frames for this take.' }));
      return;
    }
    const kp = this.keyframes.player;
    const poses = new Clip(kp.skeleton, this.keyframes.model.fps, this.keyframes.keyframes.length, kp.points, kp.key_poses);
    poses.floor = this.clip.floor; poses.height = this.clip.height;
    this.keyframes.keyframes.forEach((k, i) => {
      const c = el('canvas');
      const cell = el('div', { class: 'key', title: 'key-frame ' + (i + 1) + (k.code >= 0 ? ', code ' + k.code : '') + ': click to go there',
        onclick: () => { this.playing = false; this.updateButton(); this.seek(Math.round(k.time_s * this.clip.fps)); } },
        c, el('div', { text: fmt(k.time_s) + ' s' }));
      this.strip.appendChild(cell);
      this.cells.push(cell);
      requestAnimationFrame(() => drawThumb(c, poses, i, this.view.cam.yaw));
    });
  }
  updateStrip() {
    if (!this.cells || !this.cells.length) return;
    let on = 0;
    this.keyframes.keyframes.forEach((k, i) => { if (k.time_s <= this.time + 1e-6) on = i; });
    if (on === this.onCell) return;
    this.cells.forEach((c, i) => c.classList.toggle('on', i === on));
    this.onCell = on;
  }
}

async function showTake(id, params) {
  state.view = 'take';
  document.body.dataset.view = 'take';
  document.body.dataset.ready = '';
  const main = $('#main');
  let take, motion, keyframes = null, noKeys = null;
  try {
    if (OFFLINE) {
      ({ take, motion, keyframes } = OFFLINE);
    } else {
      [take, motion] = await Promise.all([api.get('/v1/takes/' + id), api.get('/v1/takes/' + id + '/motion?fps=30')]);
      try {
        keyframes = await api.get('/v1/takes/' + id + '/keyframes');
      } catch (e) {
        if (e.status === 401) return;
        noKeys = 'No key-frames: ' + e.message;
      }
    }
  } catch (e) {
    if (e.status !== 401) {
      main.textContent = '';
      banner(e.status === 404 ? 'No take ' + id + ' in the library.' : 'Could not open the take: ' + e.message);
    }
    return;
  }
  document.title = take.name + ' · mocapdb';
  if (OFFLINE) crumbs({ text: take.session + ' / ' + take.name });
  else crumbs({ text: 'Library', href: '#/' }, { text: take.session, href: '#/?session=' + encodeURIComponent(take.session) }, { text: take.name });
  main.textContent = '';
  const labels = [];
  for (const [k, vs] of Object.entries(take.labels)) for (const v of vs) labels.push(el('span', { class: 'chip', title: k, text: k + ': ' + v }));
  const exportBtn = OFFLINE ? null : el('button', { id: 'export-take', text: 'Export', title: 'the whole take, or the selected range' });
  // BVH, or glTF 2.0 binary (.glb: metres, Y up; Blender, three.js, game engines).
  const exportFormat = OFFLINE ? null : el('select', { id: 'export-format', title: 'BVH, or glTF 2.0 binary (.glb, metres, Y up)' },
    el('option', { value: 'bvh', text: 'BVH' }), el('option', { value: 'glb', text: 'glTF (.glb)' }));
  if (exportFormat) {
    if (storedGet('exportFormat') === 'glb') exportFormat.value = 'glb';
    exportFormat.addEventListener('change', () => storedSet('exportFormat', exportFormat.value));
  }
  // The canonical body needs the take's skeleton to map onto it.
  const exportSkeleton = OFFLINE ? null : el('select', { id: 'export-skeleton', title: take.encodable
    ? 'export on the take\'s own skeleton, or retargeted onto the canonical body (22 joints, the one the model reads)'
    : 'the canonical body needs a skeleton that maps onto it: ' + (take.mapping_problem || 'this one does not') },
  el('option', { value: 'take', text: 'take\'s skeleton' }),
  el('option', { value: 'canonical', text: 'canonical body', disabled: !take.encodable }),
  el('option', { value: 'onto', text: 'onto…', disabled: !take.encodable }));
  // "onto…": a library take's skeleton (its id), or a character file
  // (BVH, FBX, glTF) chosen or dropped on the box; the server retargets.
  const ontoBox = OFFLINE ? null : el('span', { id: 'export-onto-box', class: 'onto', hidden: true },
    el('input', { type: 'text', id: 'export-onto', size: '6', placeholder: 'take id', title: 'retarget onto this library take\'s skeleton' }),
    el('input', { type: 'file', id: 'export-onto-file', accept: '.bvh,.fbx,.glb,.gltf', title: 'or a character file (BVH, FBX, glTF): its skeleton; drop one here' }));
  if (ontoBox) {
    ontoBox.addEventListener('dragover', (e) => { e.preventDefault(); e.stopPropagation(); });
    ontoBox.addEventListener('drop', (e) => {
      e.preventDefault(); e.stopPropagation();
      const f = e.dataTransfer && e.dataTransfer.files[0];
      if (f) { state.ontoFile = f; $('#export-onto').value = ''; $('#export-onto-file').title = 'dropped: ' + f.name; }
    });
    ontoBox.querySelector('#export-onto-file').addEventListener('change', (e) => { state.ontoFile = e.target.files[0] || null; });
  }
  // The choice is kept from take to take (a user exporting for one rig).
  if (exportSkeleton) {
    if (take.encodable && storedGet('exportSkeleton') === 'canonical') exportSkeleton.value = 'canonical';
    exportSkeleton.addEventListener('change', () => {
      storedSet('exportSkeleton', exportSkeleton.value);
      ontoBox.hidden = exportSkeleton.value !== 'onto';
    });
  }
  main.appendChild(el('div', { class: 'take-head' },
    el('h1', { id: 'title', text: take.name }), el('span', { class: 'chip session', text: take.session }), labels,
    el('span', { class: 'meta', text: secs(take.duration_s) + ' · ' + take.fps + ' fps · ' + take.frames + ' frames · ' +
      (take.skeleton ? take.skeleton.names.length + ' points' : '') +
      (keyframes ? ' · ' + keyframes.keyframes.length + ' key-frames (' + fmt(keyframes.keyframes_per_s) + ' per s), model "' + keyframes.model.name + '"' : '') }),
    el('span', { class: 'spacer' }), exportSkeleton, ontoBox, exportFormat, exportBtn));
  const clip = Clip.fromMotion(motion);
  const player = new Player(main, clip, keyframes);
  if (noKeys && $('#no-keyframes')) $('#no-keyframes').textContent = noKeys;
  state.take = { id: take.id, name: take.name, keyframes: keyframes ? keyframes.keyframes.length : 0 };

  if (OFFLINE) {
    main.appendChild(el('p', { class: 'muted small', text: 'This page was written by mocapdb browse --html and needs no server. ' +
      'Green ticks on the timeline are the key-frames; click a key pose to go there. Queries need mocapdb serve.' }));
    player.playing = true; player.updateButton();
    document.body.dataset.ready = '1';
    return;
  }
  exportBtn.addEventListener('click', () => {
    const sel = player.selection;
    const canonical = exportOnCanonical();
    const onto = exportOnto();
    const params = (sel ? ['start=' + sel[0], 'end=' + sel[1]] : []).concat(canonical ? ['canonical=true'] : []).concat(onto.query);
    const ext = exportExtension();
    download('/v1/takes/' + take.id + '/export' + ext + (params.length ? '?' + params.join('&') : ''),
      take.name + (sel ? '_' + sel[0] + '-' + sel[1] : '') + (canonical ? '_canonical' : '') + onto.suffix + ext, onto.body);
  });

  // The query panel: the selected range of this take.
  const selText = el('span', { class: 'sel', id: 'selection', text: 'none: drag on the timeline' });
  const k = el('input', { type: 'number', id: 'k', min: '1', max: '100', value: '10', title: 'hits' });
  const space = el('select', { id: 'space' }, ['latent', 'codes', 'both'].map((s) => el('option', { value: s, text: s })));
  const mirror = el('input', { type: 'checkbox', id: 'mirror' });
  const exclude = el('input', { type: 'checkbox', id: 'exclude' });
  const session = el('select', { id: 'session' }, el('option', { value: '', text: 'any session' }));
  const label = el('input', { type: 'text', id: 'label-filter', placeholder: 'label, e.g. walk', title: 'only hits with this label: a value (walk) or key=value (style=happy)', size: '16' });
  api.get('/v1/sessions').then((s) => s.sessions.forEach((x) => session.appendChild(el('option', { value: x.name, text: x.name })))).catch(() => {});
  const go = el('button', { class: 'primary', id: 'search-btn', text: 'Find similar motion', disabled: true });
  main.appendChild(el('section', { class: 'panel query' },
    el('h2', { text: 'Find motion like the selection' }),
    el('div', { class: 'row' }, el('span', {}, 'range ', selText), el('label', { class: 'check' }, 'hits', k), el('label', { class: 'check' }, 'space', space),
      el('label', { class: 'check' }, mirror, 'mirrored'), el('label', { class: 'check' }, exclude, 'not in this take'),
      session, label, go),
    el('div', { class: 'drop', text: 'Drag on the timeline to select a range (at least 0.5 s), or drop a BVH, FBX or glTF file anywhere on the page to search with it.' })));
  const results = el('section', { class: 'results', id: 'results' });
  const compare = el('section', { class: 'compare', id: 'compare' });
  main.append(compare, results);
  player.onSelect = (sel) => {
    selText.textContent = sel ? secs(sel[0]) + ' – ' + secs(sel[1]) + ' (' + secs(sel[1] - sel[0]) + ')' : 'none: drag on the timeline';
    go.disabled = !sel;
  };
  const run = async () => {
    const sel = player.selection;
    if (!sel) return;
    history.replaceState(null, '', '#/take/' + take.id + '?start=' + sel[0] + '&end=' + sel[1]);
    const body = { take: take.id, start_s: sel[0], end_s: sel[1], k: Number(k.value) || 10, space: space.value,
      mirror: mirror.checked, exclude_take: exclude.checked };
    if (session.value) body.session = session.value;
    if (label.value.trim()) body.label = label.value.trim();
    const queryClip = { clip, start_s: sel[0], end_s: sel[1], name: take.name };
    await runQuery(body, null, results, compare, queryClip, go);
  };
  go.addEventListener('click', run);
  const start = Number(params.get('start')), end = Number(params.get('end'));
  if (params.has('start') && params.has('end') && end > start) {
    player.setSelection([start, end], true);
    player.seek(Math.round(start * clip.fps));
    run();
  }
  document.body.dataset.ready = '1';
}

// Preferences kept in the browser; storage may be off (private windows).
function storedGet(key) {
  try { return localStorage.getItem('mocapdb.' + key); } catch (e) { return null; }
}
function storedSet(key, value) {
  try { localStorage.setItem('mocapdb.' + key, value); } catch (e) { /* not kept */ }
}

// The take page's export format select (hits' export buttons follow it
// too): ".bvh" or ".glb", the route's and the file's extension.
function exportExtension() {
  const s = $('#export-format');
  return s && s.value === 'glb' ? '.glb' : '.bvh';
}

// The "onto…" export target: {query: [...], body, suffix}; a file wins
// over a take id. Empty when the select is not on "onto…".
function exportOnto() {
  const s = $('#export-skeleton');
  if (!s || s.value !== 'onto') return { query: [], body: undefined, suffix: '' };
  if (state.ontoFile) return { query: [], body: state.ontoFile, suffix: '_onto_' + state.ontoFile.name.replace(/\.[^.]*$/, '') };
  const id = ($('#export-onto') || {}).value || '';
  return /^\d+$/.test(id.trim()) ? { query: ['onto=' + id.trim()], body: undefined, suffix: '_onto_' + id.trim() } : { query: [], body: undefined, suffix: '' };
}

// The take page's export skeleton select, which hits' export buttons follow too
// (hits were found through the model, so their takes map onto the body).
function exportOnCanonical() {
  const s = $('#export-skeleton');
  return !!s && s.value === 'canonical';
}

async function download(path, name, body) {
  try {
    const blob = await api.blob(path, body);
    const url = URL.createObjectURL(blob);
    const file = name.replace(/[^\w.\-]+/g, '_');
    state.lastExport = { path, file, bytes: blob.size };
    const a = el('a', { href: url, download: file });
    document.body.appendChild(a); a.click(); a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 5000);
  } catch (e) {
    banner('Export failed: ' + e.message);
  }
}

// ---- queries and their hits -------------------------------------------------
// The Content-Type of a dropped motion file, by its extension; the server
// tells other files by their first bytes.
function uploadType(file) {
  const ext = (file.name.match(/\.[^.]*$/) || [''])[0].toLowerCase();
  if (ext === '.bvh') return 'application/x-bvh';
  if (ext === '.glb') return 'model/gltf-binary';
  if (ext === '.gltf') return 'model/gltf+json';
  return 'application/octet-stream';
}

// body: POST /v1/query's JSON, or null with `bvh` (a File: BVH, FBX, glTF)
// to upload, and `clip` the clip of a file that holds several.
async function runQuery(body, bvh, results, compare, queryClip, button, clip) {
  results.textContent = '';
  compare.textContent = '';
  state.hits = []; state.previews = []; state.compare = null;
  for (const fn of [...loops]) if (fn.preview || fn.compare) loops.delete(fn);
  results.appendChild(el('p', { class: 'muted', text: 'Searching…' }));
  if (button) button.disabled = true;
  let r;
  try {
    if (bvh) {
      // The bytes as they are: FBX and GLB are binary.
      const bytes = await bvh.arrayBuffer();
      r = await api.post('/v1/query?name=' + encodeURIComponent(bvh.name) +
        (clip != null ? '&clip=' + encodeURIComponent(clip) : '') + '&return_clip=true&k=10', bytes, uploadType(bvh));
    } else {
      r = await api.post('/v1/query', body);
    }
  } catch (e) {
    results.textContent = '';
    if (e.code === 'choose_clip' && e.clips && bvh) {
      // A file of several clips: the user picks the one to search with.
      results.appendChild(el('p', { text: bvh.name + ' holds ' + e.clips.length + ' clips; search with:' }));
      const list = el('div', { class: 'clip-choice', id: 'clip-choice' });
      for (const name of e.clips) {
        list.appendChild(el('button', { class: 'choose-clip', text: name, onclick: () => showUpload(bvh, name) }));
      }
      results.appendChild(list);
      if (button) button.disabled = false;
      return null;
    }
    if (e.status !== 401) banner('The query failed: ' + e.message);
    if (button) button.disabled = false;
    return null;
  } finally {
    if (button) button.disabled = false;
  }
  banner(null);
  results.textContent = '';
  if (r.clip && !queryClip) {
    queryClip = { clip: Clip.fromMotion(r.clip), start_s: 0, end_s: r.clip.frames / r.clip.fps, name: r.clip.name };
  }
  const what = queryClip ? queryClip.name + ', ' + secs(queryClip.start_s) + ' – ' + secs(queryClip.end_s) : 'the clip';
  results.appendChild(el('div', { class: 'head' },
    el('h2', { text: r.hits.length + ' hit' + (r.hits.length === 1 ? '' : 's') + ' for ' + what }),
    el('span', { class: 'muted small', text: fmt(r.timings_ms.total, 1) + ' ms in the engine · ' + r.query_windows + ' query window' + (r.query_windows === 1 ? '' : 's') + ' · space ' + (body ? body.space : 'latent') }),
    r.notes.length ? el('span', { class: 'notes', text: r.notes.join('; ') }) : null));
  if (r.far && r.hits.length) {
    const t = r.far_threshold;
    results.appendChild(el('div', { class: 'far-banner', id: 'far', role: 'status',
      title: 'the threshold is the ' + fmt(t.percentile, 0) + 'th percentile of the best match of ' + t.samples + ' of the library\'s own clips (' + t.calibration + '), each queried against the rest of the library',
      text: 'Nothing in the library is close to this clip: the best match ' + fmt(r.hits[0].match, 3) + ' is past ' + fmt(t.value, 3) +
        ', the distance within which ' + fmt(t.percentile, 0) + '% of the library\'s own clips find another take. The hits below are the nearest there are.' }));
  }
  if (!r.hits.length) {
    results.appendChild(el('div', { class: 'panel empty', text: 'No hits: the filters may leave nothing to find.' }));
    return r;
  }
  const grid = el('div', { class: 'grid', id: 'hits' });
  results.appendChild(grid);
  r.hits.forEach((h, i) => grid.appendChild(hitCard(h, i, queryClip, compare)));
  state.hits = r.hits.map((h) => ({ take_id: h.take_id, start_s: h.start_s, end_s: h.end_s, score: h.score, match: h.match }));
  state.far = !!r.far;
  return r;
}

// What a hit's match (the figure the hits are ordered by, lower nearer)
// measures; docs/query.md.
function matchTitle(h) {
  const what = {
    placed: 'the pose distance between the clip and the hit at its place',
    aligned: 'the mean distance in the ' + h.space + ' space along the alignment of the clip with the take',
    'aligned x frames': 'the alignment\'s distance times the distance of the two takes\' frames',
  }[h.match_by] || h.match_by;
  return 'what ranks the hits, lower nearer: ' + what + ' · distance ' + fmt(h.distance, 3) +
    (h.motion_distance !== undefined ? ' · placed ' + fmt(h.motion_distance, 3) : '') +
    (h.frame_distance !== undefined ? ' · frames ' + fmt(h.frame_distance, 3) : '');
}

function hitCard(h, i, queryClip, compare) {
  const canvas = el('canvas', { title: 'click to compare with the query' });
  const card = el('div', { class: 'panel hit', data: { rank: String(h.rank) } }, canvas,
    el('div', { class: 'info' },
      el('div', { class: 'title', title: h.session + ' / ' + h.take }, el('span', { class: 'rank', text: '#' + h.rank }), el('span', { class: 'name', text: h.take })),
      el('div', { class: 'sub', text: h.session + ' · ' + secs(h.start_s) + ' – ' + secs(h.end_s) }),
      el('div', { class: 'score', title: 'score ' + fmt(h.score, 3) }, el('div')),
      el('div', { class: 'sub match', title: matchTitle(h), text: 'match ' + fmt(h.match, 3) + ' (' + h.match_by + ') · score ' + fmt(h.score, 3) })),
    el('div', { class: 'actions' },
      el('button', { text: 'Compare', class: 'compare-btn', onclick: () => openCompare(h, queryClip, compare, card) }),
      el('button', { text: 'Open', onclick: () => { location.hash = '#/take/' + h.take_id + '?start=' + fmt(h.start_s) + '&end=' + fmt(h.end_s); } }),
      el('button', { text: 'Export', class: 'export-hit', title: 'export the hit (as BVH or .glb, on the skeleton chosen beside Export, on a take page)', onclick: () => {
        const canonical = exportOnCanonical();
        const onto = exportOnto();
        const ext = exportExtension();
        download('/v1/takes/' + h.take_id + '/export' + ext + '?start=' + h.start_s + '&end=' + h.end_s + (canonical ? '&canonical=true' : '') +
          onto.query.map((q) => '&' + q).join(''),
          h.take + '_' + fmt(h.start_s) + '-' + fmt(h.end_s) + (canonical ? '_canonical' : '') + onto.suffix + ext, onto.body);
      } })));
  $('.score > div', card).style.width = Math.max(2, Math.min(100, h.score * 100)) + '%';
  canvas.addEventListener('click', () => openCompare(h, queryClip, compare, card));
  const preview = { rank: h.rank, frame: 0, loaded: false };
  state.previews.push(preview);
  api.get('/v1/takes/' + h.take_id + '/motion?fps=20&start=' + h.start_s + '&end=' + h.end_s).then((m) => {
    const view = new View(canvas, { drag: false, trace: true, margin: 0.45 });
    view.cam.pitch = 0.3;
    view.setClip(Clip.fromMotion(m));
    let frame = 0;
    const fn = (dt) => {
      frame = (frame + dt * view.clip.fps) % view.clip.frames;
      view.draw(frame, false, true);
      preview.frame = Math.floor(frame);
    };
    fn.preview = true;
    loops.add(fn);
    preview.loaded = true;
  }).catch((e) => { preview.error = e.message; });
  return card;
}

// The query and a hit side by side, from their starts, in step.
async function openCompare(h, queryClip, compare, card) {
  for (const fn of [...loops]) if (fn.compare) loops.delete(fn);
  document.querySelectorAll('.hit.on').forEach((c) => c.classList.remove('on'));
  card.classList.add('on');
  compare.textContent = '';
  let hit;
  try {
    hit = Clip.fromMotion(await api.get('/v1/takes/' + h.take_id + '/motion?fps=30&start=' + h.start_s + '&end=' + h.end_s));
  } catch (e) {
    banner('Could not load the hit: ' + e.message);
    return;
  }
  const q = queryClip.clip;
  const q0 = Math.round(queryClip.start_s * q.fps);
  const qn = Math.min(q.frames - q0, Math.round((queryClip.end_s - queryClip.start_s) * q.fps) + 1);
  const left = el('canvas', { id: 'compare-query' }), right = el('canvas', { id: 'compare-hit' });
  const lv = new View(left), rv = new View(right);
  lv.setClip(q); rv.setClip(hit);
  // Frame the query's range, not its whole take.
  const sub = new Clip(q.skeleton, q.fps, qn, q.points, q.pos.subarray(q0 * q.points * 3, (q0 + qn) * q.points * 3));
  lv.setClip(sub);
  const play = el('button', { class: 'primary icon', id: 'compare-play', text: '❚❚' });
  const seek = el('input', { type: 'range', id: 'compare-seek', min: '0', max: '1000', value: '0' });
  seek.style.flex = '1';
  const tt = el('span', { class: 'time' });
  let t = 0, playing = true;
  const dur = Math.min(sub.duration, hit.duration);
  play.addEventListener('click', () => { playing = !playing; play.textContent = playing ? '❚❚' : '▶'; });
  seek.addEventListener('input', () => { t = Number(seek.value) / 1000 * dur; playing = false; play.textContent = '▶'; });
  compare.appendChild(el('div', { class: 'panel' },
    el('div', { class: 'pair' },
      el('div', { class: 'side' }, left, el('div', { class: 'label' }, 'query ', el('b', { text: queryClip.name }), ' ' + secs(queryClip.start_s) + ' – ' + secs(queryClip.end_s))),
      el('div', { class: 'side' }, right, el('div', { class: 'label' }, '#' + h.rank + ' ', el('b', { text: h.take }), ' ' + secs(h.start_s) + ' – ' + secs(h.end_s) + ' · score ' + fmt(h.score, 3)))),
    el('div', { class: 'controls' }, play, seek, tt,
      el('button', { text: 'Close', onclick: () => { compare.textContent = ''; loops.delete(fn); card.classList.remove('on'); state.compare = null; } }))));
  const fn = (dt) => {
    // One camera angle for both sides: a drag on either turns both.
    const [from, to] = rv.dirty ? [rv, lv] : [lv, rv];
    to.cam.yaw = from.cam.yaw; to.cam.pitch = from.cam.pitch;
    lv.dirty = rv.dirty = false;
    if (playing) t = (t + dt) % Math.max(dur, 1e-3);
    lv.draw(t * sub.fps, false, true);
    rv.draw(t * hit.fps, false, true);
    if (playing) seek.value = String(Math.round(t / dur * 1000));
    tt.textContent = secs(t) + ' / ' + secs(dur);
    state.compare = { rank: h.rank, t, playing };
  };
  fn.compare = true;
  loops.add(fn);
  compare.scrollIntoView({ behavior: 'smooth', block: 'nearest' });
}

// ---- a dropped motion file (BVH, FBX, glTF) ---------------------------------
let pendingUpload = null;
async function showUpload(file, clip) {
  state.view = 'upload';
  document.body.dataset.view = 'upload';
  const shown = clip != null ? file.name + '#' + clip : file.name;
  crumbs({ text: 'Library', href: '#/' }, { text: 'query: ' + shown });
  const main = $('#main');
  main.textContent = '';
  main.appendChild(el('div', { class: 'take-head' }, el('h1', { text: 'Motion like ' + shown }),
    el('span', { class: 'meta', text: (file.size / 1024).toFixed(0) + ' kB, uploaded to this server for the search only' })));
  const compare = el('section', { class: 'compare', id: 'compare' });
  const results = el('section', { class: 'results', id: 'results' });
  const stageHolder = el('div');
  main.append(stageHolder, compare, results);
  const r = await runQuery(null, file, results, compare, null, null, clip);
  if (r && r.clip) {
    const player = new Player(stageHolder, Clip.fromMotion(r.clip), null);
    player.playing = true; player.updateButton();
    $('#no-keyframes', stageHolder).textContent = 'An uploaded clip has no key-frames (only library takes are encoded).';
  }
  document.body.dataset.ready = '1';
}

function bindDrop() {
  if (OFFLINE) return;
  const hint = $('#drop-hint');
  let depth = 0;
  window.addEventListener('dragenter', (e) => { e.preventDefault(); depth++; hint.hidden = false; });
  window.addEventListener('dragover', (e) => e.preventDefault());
  window.addEventListener('dragleave', () => { depth = Math.max(0, depth - 1); if (!depth) hint.hidden = true; });
  window.addEventListener('drop', (e) => {
    e.preventDefault(); depth = 0; hint.hidden = true;
    const file = e.dataTransfer.files && e.dataTransfer.files[0];
    if (!file) return;
    pendingUpload = file;
    if (location.hash === '#/upload') route(); else location.hash = '#/upload';
  });
}

window.addEventListener('error', (e) => state.errors.push(String(e.message)));
bindDrop();
refreshStatus();
if (!OFFLINE) setInterval(refreshStatus, 5000);
route();
})();
