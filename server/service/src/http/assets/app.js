// lfd inspector: browse the skill store, place obstacles, watch the verified
// reproduction. Plain JS and SVG; talks only to this server's /api/.
'use strict';

const SVGNS = 'http://www.w3.org/2000/svg';
const $ = (id) => document.getElementById(id);

const state = {
  token: sessionStorage.getItem('lfd-token') || '',
  filter: '',
  nextToken: '',
  skill: null,          // GET /api/skills/{id}
  generation: 0,        // bumps on every skill load; stale answers are dropped
  obstacles: [],        // scenario-format obstacles
  selected: null,       // id of the selected obstacle
  addMode: null,        // 'sphere' | 'box' | 'capsule' while placing
  result: null,         // last reproduction answer
  error: null,
  inFlight: false,
  pending: false,
  nextId: 1,
  plots: [],            // {svg, axes, map, layers}
  bounds: null,
};

// ---------------------------------------------------------------- latency
// Pointer move -> the reproduction for a scene that includes that move is
// drawn (DOM updated), and -> the next animation frame after that.
const moveTimes = [];
const latency = { samples: [], frames: [] };
function stats(xs) {
  if (!xs.length) return null;
  const s = [...xs].sort((a, b) => a - b);
  const q = (p) => s[Math.min(s.length - 1, Math.floor(p * s.length))];
  return { count: s.length, p50_ms: q(0.5), p95_ms: q(0.95), max_ms: s[s.length - 1] };
}
function publishLatency() {
  const drawn = stats(latency.samples);
  const frame = stats(latency.frames);
  window.__lfdLatency = {
    drawn, frame,
    samples_ms: latency.samples.slice(),
    frame_samples_ms: latency.frames.slice(),
    reset() { latency.samples.length = 0; latency.frames.length = 0; publishLatency(); },
  };
  if (drawn) {
    const f = (x) => x.toFixed(1);
    $('latency').textContent =
      `Pointer move → reproduction drawn: median ${f(drawn.p50_ms)} ms, 95th percentile ${f(drawn.p95_ms)} ms, ` +
      `worst ${f(drawn.max_ms)} ms over ${drawn.count} moves` +
      (frame ? `; → next frame: median ${f(frame.p50_ms)} ms, worst ${f(frame.max_ms)} ms.` : '.');
  }
}
publishLatency();

// ---------------------------------------------------------------- API
async function api(method, path, body) {
  const headers = { 'Accept': 'application/json' };
  if (state.token) headers['Authorization'] = 'Bearer ' + state.token;
  if (body !== undefined) headers['Content-Type'] = 'application/json';
  const r = await fetch(path, { method, headers, body: body === undefined ? undefined : JSON.stringify(body) });
  let v = null;
  try { v = await r.json(); } catch (_) { v = null; }
  if (!r.ok) {
    const e = (v && v.error) || { code: 'HTTP_' + r.status, message: r.statusText };
    const err = new Error(`${e.code}: ${e.message}`);
    err.code = e.code;
    err.status = r.status;
    throw err;
  }
  return v;
}
window.__lfdApi = api;

function el(tag, attrs, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === null || v === undefined || v === false) continue;
    if (k === 'text') e.textContent = v;
    else if (k.startsWith('on')) e.addEventListener(k.slice(2), v);
    else e.setAttribute(k, v === true ? '' : v);
  }
  for (const c of children) e.append(c);
  return e;
}
function svg(tag, attrs) {
  const e = document.createElementNS(SVGNS, tag);
  for (const [k, v] of Object.entries(attrs || {})) e.setAttribute(k, v);
  return e;
}
const fmt = (x, d = 4) => (typeof x === 'number' && isFinite(x) ? +x.toFixed(d) : String(x));
const mm = (x) => (typeof x === 'number' && isFinite(x) ? (x * 1000).toFixed(2) + ' mm' : '—');

// ---------------------------------------------------------------- session
async function refreshSession() {
  try {
    const s = await api('GET', '/api/session');
    $('session').textContent = s.authentication
      ? `token "${s.token}", scope ${s.scope}` + (s.scope === 'read' ? ' (view and try scenes; no changes)' : '')
      : 'authentication off';
    $('session').className = '';
  } catch (e) {
    $('session').textContent = e.message;
    $('session').className = 'error';
  }
}
$('token').value = state.token;
$('token-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  state.token = $('token').value.trim();
  sessionStorage.setItem('lfd-token', state.token);
  refreshSession();
  loadList(false);
  if (state.skill) loadSkill(state.skill.id, state.skill.revision);
});

// ---------------------------------------------------------------- skill list
async function loadList(more) {
  const q = new URLSearchParams({ page_size: '50' });
  if (state.filter) q.set('filter', state.filter);
  if (more && state.nextToken) q.set('page_token', state.nextToken);
  $('list-status').textContent = 'Loading…';
  try {
    const page = await api('GET', '/api/skills?' + q);
    const ul = $('skill-list');
    if (!more) ul.replaceChildren();
    for (const s of page.skills) {
      const b = el('button', {
        type: 'button', 'data-skill': s.id,
        'aria-current': state.skill && state.skill.id === s.id ? 'true' : 'false',
        onclick: () => selectSkill(s.id),
      }, s.id, el('span', { class: 'sub', text: `${s.dimension}-D · ${s.state} · rev ${s.revision}` +
        (s.description ? ' · ' + s.description : '') }));
      ul.append(el('li', {}, b));
    }
    state.nextToken = page.next_page_token;
    $('more').hidden = !page.next_page_token;
    const n = ul.children.length;
    $('list-status').textContent = n ? `${n} skill${n === 1 ? '' : 's'} shown` + (page.next_page_token ? '; more available' : '')
      : (state.filter ? `No skill matches "${state.filter}".` : 'The store holds no skills.');
  } catch (e) {
    $('list-status').textContent = e.message;
  }
}
let searchTimer = null;
$('search').addEventListener('input', () => {
  clearTimeout(searchTimer);
  searchTimer = setTimeout(() => { state.filter = $('search').value.trim(); loadList(false); }, 200);
});
$('search-form').addEventListener('submit', (ev) => {
  ev.preventDefault();
  clearTimeout(searchTimer);
  state.filter = $('search').value.trim();
  loadList(false);
});
$('more').addEventListener('click', () => loadList(true));

function selectSkill(id) {
  location.hash = '#/skills/' + encodeURIComponent(id);
}
function fromHash() {
  const m = /^#\/skills\/([^/?]+)(?:\?revision=(\d+))?$/.exec(location.hash);
  if (m) loadSkill(decodeURIComponent(m[1]), m[2] ? +m[2] : 0);
}
window.addEventListener('hashchange', fromHash);

// ---------------------------------------------------------------- one skill
async function loadSkill(id, revision) {
  const gen = ++state.generation;
  let skill;
  try {
    skill = await api('GET', `/api/skills/${encodeURIComponent(id)}` + (revision ? `?revision=${revision}` : ''));
  } catch (e) {
    $('placeholder').hidden = false;
    $('placeholder').textContent = e.message;
    $('placeholder').className = 'error';
    $('skill').hidden = true;
    return;
  }
  if (gen !== state.generation) return;
  const sameSkill = state.skill && state.skill.id === skill.id && state.skill.dimension === skill.dimension;
  state.skill = skill;
  if (!sameSkill) { state.obstacles = []; state.selected = null; }
  state.result = null;
  state.error = null;
  for (const b of document.querySelectorAll('#skill-list button')) {
    b.setAttribute('aria-current', b.dataset.skill === skill.id ? 'true' : 'false');
  }
  $('placeholder').hidden = true;
  $('skill').hidden = false;
  $('skill-title').textContent = skill.id;
  const m = skill.model;
  $('skill-meta').textContent = `${skill.dimension}-D · ${skill.state} · revision ${skill.revision} · ` +
    `${skill.demonstration_count} demonstrations, ${skill.sample_count} samples` +
    (m ? ` · K = ${m.components.length}${m.criterion ? ' (' + m.criterion.toUpperCase() + ')' : ''}, ` +
      `${m.duration.toFixed(2)} s, trained in ${m.train_seconds.toFixed(3)} s` : '') +
    (skill.description ? ' · ' + skill.description : '');
  renderAliases(skill);
  renderDemos(skill);
  loadRevisions(skill);
  buildPlots(skill);
  renderObstacleTable();
  drawAll();
  if (skill.model) requestReproduction();
  else renderVerification();
}

async function loadRevisions(skill) {
  const sel = $('revision');
  try {
    const page = await api('GET', `/api/skills/${encodeURIComponent(skill.id)}/revisions?page_size=100`);
    sel.replaceChildren(...page.revisions.map((r) => el('option', {
      value: r.revision, selected: r.revision === skill.revision,
      text: `${r.revision} · ${r.state} · ${new Date(r.update_time_ms).toISOString().replace('T', ' ').slice(0, 19)}`,
    })));
  } catch (e) {
    sel.replaceChildren(el('option', { value: skill.revision, text: String(skill.revision) }));
  }
}
$('revision').addEventListener('change', () => {
  location.hash = `#/skills/${encodeURIComponent(state.skill.id)}?revision=${$('revision').value}`;
});

function renderAliases(skill) {
  const box = $('aliases');
  box.replaceChildren();
  const names = Object.keys(skill.aliases || {});
  if (!names.length) { box.textContent = 'no aliases'; return; }
  box.append('aliases: ');
  for (const a of names) {
    const rev = skill.aliases[a];
    box.append(el('button', {
      type: 'button', 'aria-label': `show revision ${rev} (alias ${a})`,
      onclick: () => { location.hash = `#/skills/${encodeURIComponent(skill.id)}?revision=${rev}`; },
    }, `@${a} → ${rev}`), ' ');
  }
}

function renderDemos(skill) {
  const flag = (d) => d.outlier === undefined ? '—' : (d.outlier ? `outlier (score ${d.score.toFixed(1)})` : 'consistent');
  const dtw = (d) => d.dtw_distance === undefined ? '—' : (d.dtw_distance * 1e3).toFixed(2) + ' mm';
  const rows = skill.demonstrations.map((d) => el('tr', d.outlier ? { class: 'outlier' } : {},
    el('td', { text: d.id }), el('td', { text: String(d.samples.length) }),
    el('td', { text: d.duration.toFixed(3) + ' s' }), el('td', { text: d.joint_space ? 'joint' : 'task' }),
    el('td', { text: dtw(d) }), el('td', { text: flag(d) })));
  $('demo-table').replaceChildren(rows.length ? el('table', {},
    el('thead', {}, el('tr', {}, el('th', { text: 'id' }), el('th', { text: 'samples' }),
      el('th', { text: 'duration' }), el('th', { text: 'uploaded in' }),
      el('th', { text: 'DTW to mean' }), el('th', { text: 'flag' }))),
    el('tbody', {}, ...rows)) : el('p', { class: 'muted', text: 'No demonstrations.' }));
}

// ---------------------------------------------------------------- geometry
const AXES = ['x', 'y', 'z'];
function spatialPoints(skill) {
  const pts = [];
  for (const d of skill.demonstrations) for (const s of d.samples) pts.push(s.slice(1));
  for (const w of skill.reference || []) pts.push(w.position);
  if (skill.model) for (const c of skill.model.components) pts.push(c.mean);
  return pts;
}
function computeBounds(skill) {
  const dim = skill.dimension;
  const lo = Array(dim).fill(Infinity), hi = Array(dim).fill(-Infinity);
  for (const p of spatialPoints(skill)) for (let i = 0; i < dim; i++) { lo[i] = Math.min(lo[i], p[i]); hi[i] = Math.max(hi[i], p[i]); }
  if (!isFinite(lo[0])) { lo.fill(-1); hi.fill(1); }
  let ext = 0;
  for (let i = 0; i < dim; i++) ext = Math.max(ext, hi[i] - lo[i]);
  if (!(ext > 0)) ext = 1;
  for (let i = 0; i < dim; i++) {
    const pad = 0.15 * ext + 0.5 * (ext - (hi[i] - lo[i])) * 0.25;
    lo[i] -= pad; hi[i] += pad;
  }
  return { lo, hi, extent: ext };
}

const W = 640, H = 480, PAD = 28;
function makeMap(bounds, axes, w, h) {
  const [i, j] = axes;
  const du = bounds.hi[i] - bounds.lo[i], dv = bounds.hi[j] - bounds.lo[j];
  const s = Math.min((w - 2 * PAD) / du, (h - 2 * PAD) / dv);
  const uc = (bounds.hi[i] + bounds.lo[i]) / 2, vc = (bounds.hi[j] + bounds.lo[j]) / 2;
  return {
    s,
    to: (p) => [w / 2 + (p[i] - uc) * s, h / 2 - (p[j] - vc) * s],
    from: (x, y) => [uc + (x - w / 2) / s, vc - (y - h / 2) / s],   // projected (u, v)
  };
}

function buildPlots(skill) {
  const box = $('plots');
  box.replaceChildren();
  state.bounds = computeBounds(skill);
  const views = skill.dimension === 2 ? [[0, 1]] : [[0, 1], [0, 2], [1, 2]];
  const w = skill.dimension === 2 ? W : 480, h = skill.dimension === 2 ? H : 400;
  state.plots = views.map((axes) => {
    const name = AXES[axes[0]] + AXES[axes[1]];
    const s = svg('svg', { viewBox: `0 0 ${w} ${h}`, role: 'group', 'data-view': name,
      'aria-label': `${name} projection: demonstrations, components, reference, reproduction and obstacles` });
    const layers = {};
    for (const k of ['frame', 'demos', 'ellipses', 'reference', 'obstacles', 'reproduction', 'ends', 'handles']) {
      layers[k] = svg('g', { 'data-layer': k });
      s.append(layers[k]);
    }
    const plot = { svg: s, axes, name, w, h, map: makeMap(state.bounds, axes, w, h), layers };
    attachPointer(plot);
    const fig = el('figure', { class: 'plot' }, el('figcaption', { text: skill.dimension === 2 ? 'Task plane (x, y)' : `Projection ${name}` }), s);
    box.append(fig);
    drawStatic(plot, skill);
    return plot;
  });
}

function polyline(plot, pts, cls, role) {
  const p = svg('polyline', { class: cls, points: pts.map((q) => plot.map.to(q).map((v) => v.toFixed(2)).join(',')).join(' ') });
  if (role) p.setAttribute('data-role', role);
  return p;
}

function drawStatic(plot, skill) {
  const L = plot.layers;
  const [i, j] = plot.axes;
  L.frame.append(svg('rect', { class: 'frame', x: 0.5, y: 0.5, width: plot.w - 1, height: plot.h - 1 }));
  const t1 = svg('text', { class: 'axis', x: plot.w - 8, y: plot.h - 8, 'text-anchor': 'end' });
  t1.textContent = `${AXES[i]} →`;
  const t2 = svg('text', { class: 'axis', x: 8, y: 16 });
  t2.textContent = `↑ ${AXES[j]}`;
  const bar = niceBar(state.bounds.extent);
  const x0 = 12, y0 = plot.h - 12;
  L.frame.append(t1, t2, svg('line', { x1: x0, y1: y0, x2: x0 + bar * plot.map.s, y2: y0, stroke: '#555', 'stroke-width': 2 }));
  const t3 = svg('text', { class: 'axis', x: x0, y: y0 - 5 });
  t3.textContent = bar >= 1 ? `${bar} m` : `${+(bar * 100).toFixed(3)} cm`;
  L.frame.append(t3);
  for (const d of skill.demonstrations) {
    L.demos.append(polyline(plot, d.samples.map((s) => s.slice(1)), d.outlier ? 'demo outlier' : 'demo',
      d.outlier ? 'outlier demonstration' : 'demonstration'));
  }
  if (skill.reference) L.reference.append(polyline(plot, skill.reference.map((w) => w.position), 'ref', 'reference'));
}
function niceBar(ext) {
  const raw = ext / 5, p = Math.pow(10, Math.floor(Math.log10(raw)));
  for (const m of [1, 2, 5, 10]) if (m * p >= raw) return +(m * p).toPrecision(3);
  return raw;
}

// 2-sigma ellipse of a 2x2 covariance block, in SVG terms.
function ellipse(plot, mean, cov, k, adjusted) {
  const [i, j] = plot.axes;
  const a = cov[i][i], b = cov[i][j], c = cov[j][j];
  const tr = (a + c) / 2, det = Math.sqrt(Math.max(0, ((a - c) / 2) ** 2 + b * b));
  const l1 = tr + det, l2 = Math.max(0, tr - det);
  const ang = Math.atan2(l1 - a, b || 1e-300);          // eigenvector of l1
  const theta = Math.abs(b) < 1e-300 ? (a >= c ? 0 : Math.PI / 2) : ang;
  const [cx, cy] = plot.map.to(mean);
  const conf = 2;
  const e = svg('ellipse', {
    class: 'ell' + (adjusted ? ' adjusted' : ''), cx: cx.toFixed(2), cy: cy.toFixed(2),
    rx: (conf * Math.sqrt(l1) * plot.map.s).toFixed(2), ry: (conf * Math.sqrt(l2) * plot.map.s).toFixed(2),
    transform: `rotate(${(-theta * 180 / Math.PI).toFixed(3)} ${cx.toFixed(2)} ${cy.toFixed(2)})`,
    'data-role': 'component', 'data-component': k,
  });
  return e;
}

function drawEllipses(plot) {
  const L = plot.layers.ellipses;
  L.replaceChildren();
  const m = state.skill.model;
  if (!m) return;
  const adj = new Set((state.result && state.result.verification.adjusted_components) || []);
  m.components.forEach((c, k) => L.append(ellipse(plot, c.mean, c.covariance, k, adj.has(k))));
}

// ---------------------------------------------------------------- obstacles
function obstacleKind(o) { return o.sphere ? 'sphere' : o.box ? 'box' : 'capsule'; }
function obstacleCenter(o) {
  if (o.sphere) return o.sphere.center;
  if (o.box) return o.box.center;
  return o.capsule.a.map((v, i) => (v + o.capsule.b[i]) / 2);
}
function translate(o, d) {
  const add = (p) => p.map((v, i) => v + (d[i] || 0));
  if (o.sphere) o.sphere.center = add(o.sphere.center);
  else if (o.box) o.box.center = add(o.box.center);
  else { o.capsule.a = add(o.capsule.a); o.capsule.b = add(o.capsule.b); }
}
function scale(o, f) {
  if (o.sphere) o.sphere.radius *= f;
  else if (o.box) o.box.half_extents = o.box.half_extents.map((h) => h * f);
  else {
    const c = obstacleCenter(o);
    o.capsule.a = o.capsule.a.map((v, i) => c[i] + (v - c[i]) * f);
    o.capsule.b = o.capsule.b.map((v, i) => c[i] + (v - c[i]) * f);
    o.capsule.radius *= f;
  }
}
function boxCorners2(plot, o) {
  // The box's outline in this projection (2-D: with yaw; 3-D: axis-aligned).
  const [i, j] = plot.axes;
  const c = o.box.center, h = o.box.half_extents;
  const yaw = state.skill.dimension === 2 ? (o.box.yaw || 0) : 0;
  const cs = Math.cos(yaw), sn = Math.sin(yaw);
  return [[1, 1], [-1, 1], [-1, -1], [1, -1]].map(([sx, sy]) => {
    const lx = sx * h[i], ly = sy * h[j];
    const p = c.slice();
    p[i] = c[i] + cs * lx - sn * ly;
    p[j] = c[j] + sn * lx + cs * ly;
    return p;
  });
}

function obstacleLabel(o) {
  const f = (p) => '(' + p.map((v) => fmt(v, 3)).join(', ') + ')';
  if (o.sphere) return `sphere ${o.id} at ${f(o.sphere.center)}, radius ${fmt(o.sphere.radius, 3)} m`;
  if (o.box) return `box ${o.id} at ${f(o.box.center)}, half extents ${f(o.box.half_extents)}`;
  return `capsule ${o.id} from ${f(o.capsule.a)} to ${f(o.capsule.b)}, radius ${fmt(o.capsule.radius, 3)} m`;
}

function drawObstacles(plot) {
  const L = plot.layers.obstacles, Hd = plot.layers.handles;
  L.replaceChildren();
  Hd.replaceChildren();
  const s = plot.map.s;
  for (const o of state.obstacles) {
    const g = svg('g', { class: 'obs-group' + (o.id === state.selected ? ' selected' : ''), tabindex: '0',
      role: 'button', 'data-role': 'obstacle', 'data-id': o.id,
      'aria-label': obstacleLabel(o) + '. Arrows move, + and − resize, Delete removes.' });
    let shape;
    if (o.sphere) {
      const [cx, cy] = plot.map.to(o.sphere.center);
      shape = svg('circle', { class: 'obs', cx, cy, r: Math.max(0.5, o.sphere.radius * s) });
    } else if (o.box) {
      shape = svg('polygon', { class: 'obs', points: boxCorners2(plot, o).map((p) => plot.map.to(p).join(',')).join(' ') });
    } else {
      const [x1, y1] = plot.map.to(o.capsule.a), [x2, y2] = plot.map.to(o.capsule.b);
      shape = svg('line', { class: 'obs-capsule', x1, y1, x2, y2, 'stroke-width': Math.max(1, 2 * o.capsule.radius * s) });
    }
    g.append(shape);
    g.addEventListener('keydown', (ev) => obstacleKey(ev, plot, o));
    g.addEventListener('focus', () => { if (state.selected !== o.id) { state.selected = o.id; drawObstacleLayers(); focusObstacle(plot, o.id); } });
    L.append(g);
    if (o.id === state.selected) for (const hd of handlesOf(plot, o)) {
      const [hx, hy] = plot.map.to(hd.at);
      const c = svg('circle', { class: 'handle', cx: hx, cy: hy, r: 7, 'data-role': 'handle', 'data-handle': hd.name });
      const t = svg('title', {}); t.textContent = hd.title; c.append(t);
      c.addEventListener('pointerdown', (ev) => startDrag(ev, plot, o, hd));
      Hd.append(c);
    }
    shape.addEventListener('pointerdown', (ev) => startDrag(ev, plot, o, null));
  }
}
function focusObstacle(plot, id) {
  const g = plot.layers.obstacles.querySelector(`[data-id="${CSS.escape(id)}"]`);
  if (g) g.focus({ preventScroll: true });
}

// Resize handles of an obstacle in a projection: where they are and what a
// drag to point p (full-dimension, the other axes kept) does.
function handlesOf(plot, o) {
  const [i, j] = plot.axes;
  if (o.sphere) {
    const c = o.sphere.center, at = c.slice(); at[i] += o.sphere.radius;
    return [{ name: 'radius', title: 'drag to change the radius', at,
      apply: (p) => { o.sphere.radius = Math.max(1e-4, Math.hypot(p[i] - c[i], p[j] - c[j])); } }];
  }
  if (o.box) {
    const corner = boxCorners2(plot, o)[0];
    const yaw = state.skill.dimension === 2 ? (o.box.yaw || 0) : 0;
    const hs = [{ name: 'corner', title: 'drag to change the size', at: corner,
      apply: (p) => {
        const c = o.box.center, dx = p[i] - c[i], dy = p[j] - c[j];
        const lx = Math.cos(yaw) * dx + Math.sin(yaw) * dy, ly = -Math.sin(yaw) * dx + Math.cos(yaw) * dy;
        o.box.half_extents[i] = Math.max(1e-4, Math.abs(lx));
        o.box.half_extents[j] = Math.max(1e-4, Math.abs(ly));
      } }];
    if (state.skill.dimension === 2) {
      const c = o.box.center, r = o.box.half_extents[0] + 0.25 * Math.min(o.box.half_extents[0], o.box.half_extents[1]) + 0.02 * state.bounds.extent;
      hs.push({ name: 'yaw', title: 'drag to rotate', at: [c[0] + r * Math.cos(yaw), c[1] + r * Math.sin(yaw)],
        apply: (p) => { o.box.yaw = Math.atan2(p[1] - c[1], p[0] - c[0]); } });
    }
    return hs;
  }
  const cap = o.capsule;
  const mid = cap.a.map((v, k) => (v + cap.b[k]) / 2);
  const du = cap.b[i] - cap.a[i], dv = cap.b[j] - cap.a[j], len = Math.hypot(du, dv) || 1;
  const at = mid.slice(); at[i] += -dv / len * cap.radius; at[j] += du / len * cap.radius;
  const setEnd = (key) => (p) => { cap[key] = cap[key].slice(); cap[key][i] = p[i]; cap[key][j] = p[j]; };
  return [
    { name: 'a', title: 'drag to move this end', at: cap.a, apply: setEnd('a') },
    { name: 'b', title: 'drag to move this end', at: cap.b, apply: setEnd('b') },
    { name: 'radius', title: 'drag to change the radius', at, apply: (p) => {
      const wu = p[i] - mid[i], wv = p[j] - mid[j];
      cap.radius = Math.max(1e-4, Math.abs((-dv * wu + du * wv) / len));
    } },
  ];
}

function svgPoint(plot, ev) {
  const m = plot.svg.getScreenCTM();
  const pt = new DOMPoint(ev.clientX, ev.clientY).matrixTransform(m.inverse());
  return plot.map.from(pt.x, pt.y);
}
// The full-dimension point under the pointer: the projected axes from the
// pointer, the others from `base`.
function liftPoint(plot, uv, base) {
  const p = base.slice();
  p[plot.axes[0]] = uv[0];
  p[plot.axes[1]] = uv[1];
  return p;
}

let drag = null;
function startDrag(ev, plot, o, handle) {
  if (ev.button !== 0) return;
  ev.preventDefault();
  ev.stopPropagation();
  state.selected = o.id;
  const uv = svgPoint(plot, ev);
  drag = { plot, id: o.id, handle, last: uv, pointer: ev.pointerId };
  plot.svg.setPointerCapture(ev.pointerId);
  drawObstacleLayers();
  renderObstacleTable();
}
function attachPointer(plot) {
  plot.svg.addEventListener('pointerdown', (ev) => {
    if (ev.button !== 0 || !state.addMode) return;
    ev.preventDefault();
    addObstacle(state.addMode, plot, svgPoint(plot, ev));
    setAddMode(null);
  });
  plot.svg.addEventListener('pointermove', (ev) => {
    if (!drag || drag.plot !== plot || ev.pointerId !== drag.pointer) return;
    const t0 = ev.timeStamp || performance.now();
    const o = state.obstacles.find((x) => x.id === drag.id);
    if (!o) return;
    const uv = svgPoint(plot, ev);
    if (drag.handle) {
      const hd = handlesOf(plot, o).find((h) => h.name === drag.handle.name);
      if (hd) hd.apply(liftPoint(plot, uv, hd.at));
    } else {
      const d = Array(state.skill.dimension).fill(0);
      d[plot.axes[0]] = uv[0] - drag.last[0];
      d[plot.axes[1]] = uv[1] - drag.last[1];
      translate(o, d);
    }
    drag.last = uv;
    moveTimes.push(t0);
    sceneChanged(false);
  });
  const end = (ev) => {
    if (!drag || drag.plot !== plot || ev.pointerId !== drag.pointer) return;
    drag = null;
    renderObstacleTable();
  };
  plot.svg.addEventListener('pointerup', end);
  plot.svg.addEventListener('pointercancel', end);
}

function obstacleKey(ev, plot, o) {
  const step = state.bounds.extent * (ev.shiftKey ? 0.05 : 0.01);
  const d = Array(state.skill.dimension).fill(0);
  const [i, j] = plot.axes;
  switch (ev.key) {
    case 'ArrowLeft': d[i] = -step; break;
    case 'ArrowRight': d[i] = step; break;
    case 'ArrowUp': d[j] = step; break;
    case 'ArrowDown': d[j] = -step; break;
    case '+': case '=': scale(o, 1.1); break;
    case '-': case '_': scale(o, 1 / 1.1); break;
    case 'Delete': case 'Backspace': removeObstacle(o.id); ev.preventDefault(); return;
    case 'Escape': state.selected = null; drawObstacleLayers(); ev.target.blur(); return;
    default: return;
  }
  ev.preventDefault();
  translate(o, d);
  sceneChanged(true);
  focusObstacle(plot, o.id);
}

function setAddMode(kind) {
  state.addMode = kind;
  for (const b of document.querySelectorAll('[data-add]')) b.setAttribute('aria-pressed', String(b.dataset.add === kind));
  $('hint').textContent = kind ? `Click a plot to place the ${kind} (Escape cancels).`
    : 'Drag an obstacle to move it, drag its round handles to resize. With the keyboard: Tab to an obstacle, arrows move it (Shift: faster), + and − resize it, Delete removes it.';
}
for (const b of document.querySelectorAll('[data-add]')) {
  b.setAttribute('aria-pressed', 'false');
  b.addEventListener('click', (ev) => {
    if (!state.skill) return;
    if (ev.detail === 0) {
      // Keyboard activation: place it on the middle of the reference at once.
      addObstacle(b.dataset.add, null, null);
      return;
    }
    setAddMode(state.addMode === b.dataset.add ? null : b.dataset.add);
  });
}
document.addEventListener('keydown', (ev) => { if (ev.key === 'Escape' && state.addMode) setAddMode(null); });

function referencePoints() {
  const s = state.skill;
  if (s.reference && s.reference.length) return s.reference.map((w) => w.position);
  if (s.demonstrations.length) return s.demonstrations[0].samples.map((r) => r.slice(1));
  return [state.bounds.lo.map((v, i) => (v + state.bounds.hi[i]) / 2)];
}
function addObstacle(kind, plot, uv) {
  const dim = state.skill.dimension, ref = referencePoints();
  let base;
  if (plot) {
    // The other coordinate(s) from the reference point nearest in this projection.
    const [i, j] = plot.axes;
    let best = ref[0], bd = Infinity;
    for (const p of ref) { const dd = (p[i] - uv[0]) ** 2 + (p[j] - uv[1]) ** 2; if (dd < bd) { bd = dd; best = p; } }
    base = liftPoint(plot, uv, best);
  } else {
    base = ref[Math.floor(ref.length / 2)].slice();
  }
  const r = 0.06 * state.bounds.extent;
  let id;
  do { id = 'o' + state.nextId++; } while (state.obstacles.some((o) => o.id === id));
  let o;
  if (kind === 'sphere') o = { id, sphere: { center: base, radius: r } };
  else if (kind === 'box') o = { id, box: dim === 2 ? { center: base, half_extents: [r, r], yaw: 0 } : { center: base, half_extents: [r, r, r] } };
  else {
    const a = base.slice(), b = base.slice();
    a[dim === 2 ? 1 : 2] -= 1.5 * r; b[dim === 2 ? 1 : 2] += 1.5 * r;
    if (dim === 3) { a[1] -= 1.5 * r; b[1] += 1.5 * r; }
    o = { id, capsule: { a, b, radius: 0.6 * r } };
  }
  state.obstacles.push(o);
  state.selected = id;
  renderObstacleTable();
  sceneChanged(true);
  const p = state.plots[0];
  if (p) focusObstacle(p, id);
}
function removeObstacle(id) {
  state.obstacles = state.obstacles.filter((o) => o.id !== id);
  if (state.selected === id) state.selected = null;
  renderObstacleTable();
  sceneChanged(true);
}
$('clear').addEventListener('click', () => { state.obstacles = []; state.selected = null; renderObstacleTable(); sceneChanged(true); });

function numberInput(label, value, set) {
  return el('input', { type: 'number', step: 'any', value: fmt(value, 5), 'aria-label': label,
    onchange: (ev) => { const v = parseFloat(ev.target.value); if (isFinite(v)) { set(v); sceneChanged(false); } } });
}
function vectorInputs(o, label, vec) {
  return vec.map((v, k) => numberInput(`${o.id} ${label} ${AXES[k]}`, v, (x) => { vec[k] = x; }));
}
function renderObstacleTable() {
  const box = $('obstacle-table');
  if (!state.obstacles.length) { box.replaceChildren(el('p', { class: 'muted', text: 'No obstacles: the reproduction is the reference.' })); return; }
  const rows = state.obstacles.map((o) => {
    const kind = obstacleKind(o);
    const cells = [];
    if (o.sphere) cells.push('center ', ...vectorInputs(o, 'center', o.sphere.center), ' radius ', numberInput(`${o.id} radius`, o.sphere.radius, (x) => { o.sphere.radius = x; }));
    else if (o.box) {
      cells.push('center ', ...vectorInputs(o, 'center', o.box.center), ' half extents ', ...vectorInputs(o, 'half extent', o.box.half_extents));
      if (state.skill.dimension === 2) cells.push(' yaw (rad) ', numberInput(`${o.id} yaw`, o.box.yaw || 0, (x) => { o.box.yaw = x; }));
    } else cells.push('a ', ...vectorInputs(o, 'end a', o.capsule.a), ' b ', ...vectorInputs(o, 'end b', o.capsule.b), ' radius ', numberInput(`${o.id} radius`, o.capsule.radius, (x) => { o.capsule.radius = x; }));
    const clr = state.result && (state.result.verification.clearances || []).find((c) => c.obstacle_id === o.id);
    return el('tr', { 'aria-selected': o.id === state.selected ? 'true' : 'false' },
      el('th', { scope: 'row', text: `${o.id} (${kind})` }),
      el('td', {}, ...cells),
      el('td', { text: clr ? mm(clr.clearance) : '—' }),
      el('td', {}, el('button', { type: 'button', 'aria-label': `remove ${o.id}`, onclick: () => removeObstacle(o.id) }, 'Remove')));
  });
  box.replaceChildren(el('table', {}, el('thead', {}, el('tr', {}, el('th', { text: 'obstacle' }), el('th', { text: 'shape (m)' }),
    el('th', { text: 'clearance' }), el('th', { text: '' }))), el('tbody', {}, ...rows)));
}

// ---------------------------------------------------------------- reproduction
for (const id of ['tool-radius', 'margin', 'steps']) $(id).addEventListener('change', () => sceneChanged(false));

function sceneChanged(table) {
  drawObstacleLayers();
  if (table) renderObstacleTable();
  requestReproduction();
}

// At most one request in flight; changes made meanwhile are sent as one
// request when it returns (the latest scene wins).
function requestReproduction() {
  if (!state.skill || !state.skill.model) return;
  if (state.inFlight) { state.pending = true; return; }
  state.inFlight = true;
  state.pending = false;
  const batch = moveTimes.splice(0);
  const gen = state.generation;
  const body = {
    revision: state.skill.revision,
    obstacles: state.obstacles,
    tool_radius: parseFloat($('tool-radius').value),
    margin: parseFloat($('margin').value),
    steps: parseInt($('steps').value, 10) || 200,
  };
  const sent = performance.now();
  api('POST', `/api/skills/${encodeURIComponent(state.skill.id)}/reproduce`, body).then((r) => {
    if (gen !== state.generation) return;
    state.result = r;
    state.error = null;
    state.roundTrip = performance.now() - sent;
  }, (e) => {
    if (gen !== state.generation) return;
    state.result = null;
    state.error = e.message;
  }).finally(() => {
    state.inFlight = false;
    if (gen === state.generation) {
      drawResult();
      const now = performance.now();
      for (const t of batch) latency.samples.push(now - t);
      if (batch.length) requestAnimationFrame(() => {
        const f = performance.now();
        for (const t of batch) latency.frames.push(f - t);
        publishLatency();
      });
      publishLatency();
    }
    if (state.pending) requestReproduction();
  });
}

function drawObstacleLayers() {
  for (const p of state.plots) drawObstacles(p);
}
function drawResult() {
  for (const p of state.plots) {
    drawEllipses(p);
    const L = p.layers.reproduction, E = p.layers.ends;
    L.replaceChildren();
    E.replaceChildren();
    const r = state.result;
    if (r) {
      const ok = r.verification.success;
      L.append(polyline(p, r.trajectory.map((w) => w.position), 'repro' + (ok ? '' : ' failed'), 'reproduction'));
      const a = r.trajectory[0].position, b = r.trajectory[r.trajectory.length - 1].position;
      const [sx, sy] = p.map.to(a), [gx, gy] = p.map.to(b);
      E.append(svg('circle', { class: 'endpoint', cx: sx, cy: sy, r: 5, 'data-role': 'start' }),
        svg('rect', { class: 'endpoint', x: gx - 5, y: gy - 5, width: 10, height: 10, 'data-role': 'goal' }));
    }
  }
  renderVerification();
  if (!drag) renderObstacleTable();
}
function drawAll() {
  drawObstacleLayers();
  drawResult();
}

function renderVerification() {
  const box = $('verification-body');
  const s = state.skill;
  if (!s.model) {
    box.replaceChildren(el('p', { text: `This revision is ${s.state}: train it to reproduce.` }));
    box.dataset.success = '';
    return;
  }
  if (state.error) {
    box.replaceChildren(el('p', { class: 'verdict bad', text: 'No reproduction' }), el('p', { class: 'error', text: state.error }));
    box.dataset.success = 'false';
    return;
  }
  const r = state.result;
  if (!r) { box.replaceChildren(el('p', { text: 'Planning…' })); return; }
  const v = r.verification;
  box.dataset.success = String(v.success);
  const rows = [
    // 1e9 m is the JSON's stand-in for +∞ (no obstacles)
    ['minimum clearance', v.min_clearance >= 1e9 ? '— (no obstacles)' : mm(v.min_clearance)],
    ['goal error', mm(v.goal_error)],
    ['largest deviation from the reference', mm(v.max_deviation)],
    ['RMS deviation', mm(v.rms_deviation)],
    ['components moved', v.adjusted_components.length ? v.adjusted_components.join(', ') : 'none'],
    ['largest turn', fmt(v.max_turn, 4) + ' rad'],
    ['peak acceleration', fmt(v.peak_acceleration, 3) + ' m/s²'],
    ['peak jerk', fmt(v.peak_jerk, 2) + ' m/s³'],
    ['duration', fmt(r.trajectory[r.trajectory.length - 1].t, 3) + ' s'],
    ['planning time', (r.timing.reproduce_s * 1000).toFixed(2) + ' ms'],
    ['round trip', state.roundTrip ? state.roundTrip.toFixed(1) + ' ms' : '—'],
    ['waypoints', String(r.trajectory.length)],
  ];
  box.replaceChildren(
    el('p', { class: 'verdict ' + (v.success ? 'ok' : 'bad'), 'data-role': 'verdict',
      text: v.success ? '✔ verified: collision-free with the margin, at the goal' : '✘ not verified' }),
    ...(v.reason ? [el('p', { class: 'error', text: v.reason })] : []),
    el('dl', {}, ...rows.flatMap(([k, val]) => [el('dt', { text: k }), el('dd', { text: val })])));
}

// ---------------------------------------------------------------- export
function scenario() {
  const s = state.skill;
  const doc = {
    name: s.id,
    dimension: s.dimension,
    demonstrations: s.demonstrations.map((d) => ({ samples: d.samples })),
    train: { components: s.model ? s.model.components.length : 6 },
    tool_radius: parseFloat($('tool-radius').value),
    margin: parseFloat($('margin').value),
    steps: parseInt($('steps').value, 10) || 200,
    obstacles: JSON.parse(JSON.stringify(state.obstacles)),
  };
  return doc;
}
window.__lfdScenario = scenario;
$('export').addEventListener('click', () => {
  if (!state.skill) return;
  const blob = new Blob([JSON.stringify(scenario(), null, 2) + '\n'], { type: 'application/json' });
  const a = el('a', { href: URL.createObjectURL(blob), download: `${state.skill.id}-scene.json` });
  document.body.append(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(a.href), 1000);
});

// ---------------------------------------------------------------- start
window.__lfdState = state;
refreshSession();
loadList(false);
fromHash();
