// swarm-gcs operator console: draws the station's published snapshot (live, /api/state) or a
// finished run (replay, /api/replay) and sends the operator's commands. Plain JavaScript + SVG.
// World coordinates are the fleet frame [m]: x north, y east, z up.
"use strict";
(() => {
  const MODE = document.body.dataset.mode; // "live" | "replay"
  const READ_ONLY = document.body.dataset.readOnly === "true";
  const TOKEN = new URLSearchParams(location.search).get("token") || "";
  const POLL_MS = 100; // the station publishes every 0.1 s
  const TRAIL_POINTS = 3000; // per vehicle
  const EVENTS_KEPT = 200;
  const COLORS = ["#4e9cff", "#ff8c42", "#3ebd93", "#e05cf0", "#f0d43a", "#5ee0e0", "#ff5f7e",
    "#a3d65c", "#b48cff", "#ffb3a1"];
  const SVGNS = "http://www.w3.org/2000/svg";
  const $ = (id) => document.getElementById(id);
  const color = (i) => COLORS[i % COLORS.length];

  function api(path, options = {}) {
    const headers = Object.assign({ Authorization: "Bearer " + TOKEN }, options.headers || {});
    return fetch(path, Object.assign({}, options, { headers, cache: "no-store" }));
  }

  function fmt(v, digits = 2, unit = "") {
    if (v === null || v === undefined || (typeof v === "number" && !isFinite(v))) return "-";
    return (typeof v === "number" ? v.toFixed(digits) : String(v)) + unit;
  }

  function el(parent, name, attrs = {}) {
    const e = document.createElementNS(SVGNS, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    parent.appendChild(e);
    return e;
  }

  // --- the two views: one horizontal scale (east), so the side view lines up under the top -----

  const top = $("top"), side = $("side");
  const TOP = { w: 800, h: 560, pad: 30 }, SIDE = { w: 800, h: 180, pad: 22 };
  const layers = {};
  for (const [svg, names] of [[top, ["grid", "trail", "plan", "goal", "ring", "pair", "body"]],
    [side, ["grid", "trail", "plan", "body"]]]) {
    layers[svg.id] = {};
    for (const n of names) layers[svg.id][n] = el(svg, "g", { class: "layer-" + n });
  }
  // extent of everything drawn so far [m]; it only grows, so the picture stays still
  const box = { xmin: Infinity, xmax: -Infinity, ymin: Infinity, ymax: -Infinity,
    zmin: Infinity, zmax: -Infinity };
  let frame = null;

  function include(p) {
    if (!p || p[0] === null || p[1] === null || p[2] === null) return false;
    let grew = false;
    for (const [axis, v] of [["x", p[0]], ["y", p[1]], ["z", p[2]]]) {
      if (v < box[axis + "min"]) { box[axis + "min"] = v; grew = true; }
      if (v > box[axis + "max"]) { box[axis + "max"] = v; grew = true; }
    }
    return grew;
  }

  function fit(margin) {
    const span = (lo, hi, least) => {
      const mid = (lo + hi) / 2, half = Math.max((hi - lo) / 2 + margin, least / 2);
      return [mid - half, mid + half];
    };
    const [x0, x1] = span(box.xmin, box.xmax, 2), [y0, y1] = span(box.ymin, box.ymax, 2);
    const [z0, z1] = span(box.zmin, box.zmax, 1);
    const s = Math.min((TOP.w - 2 * TOP.pad) / (y1 - y0), (TOP.h - 2 * TOP.pad) / (x1 - x0));
    const u0 = TOP.w / 2 - s * (y0 + y1) / 2;
    const sz = Math.min(s, (SIDE.h - 2 * SIDE.pad) / (z1 - z0));
    frame = {
      s, sz,
      u: (y) => u0 + s * y, // east -> right, both views
      v: (x) => TOP.h / 2 + s * (x0 + x1) / 2 - s * x, // north -> up
      w: (z) => SIDE.h / 2 + sz * (z0 + z1) / 2 - sz * z, // up -> up
      east: (u) => (u - u0) / s,
      north: (v) => (TOP.h / 2 + s * (x0 + x1) / 2 - v) / s,
      bounds: { x0, x1, y0, y1, z0, z1 },
    };
    drawGrid();
  }

  function niceStep(span) {
    const raw = span / 8, p = Math.pow(10, Math.floor(Math.log10(raw)));
    return [1, 2, 5, 10].map((k) => k * p).find((k) => k >= raw);
  }

  function drawGrid() {
    const { x0, x1, y0, y1, z0, z1 } = frame.bounds;
    for (const g of [layers.top.grid, layers.side.grid]) g.replaceChildren();
    const step = niceStep(Math.max(x1 - x0, y1 - y0));
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const u = frame.u(y);
      el(layers.top.grid, "line", { x1: u, x2: u, y1: 0, y2: TOP.h, class: Math.abs(y) < 1e-9 ? "axis" : "grid" });
      el(layers.side.grid, "line", { x1: u, x2: u, y1: 0, y2: SIDE.h, class: "grid" });
      el(layers.top.grid, "text", { x: u + 2, y: TOP.h - 4 }).textContent = `${+y.toFixed(2)} E`;
    }
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const v = frame.v(x);
      el(layers.top.grid, "line", { x1: 0, x2: TOP.w, y1: v, y2: v, class: Math.abs(x) < 1e-9 ? "axis" : "grid" });
      el(layers.top.grid, "text", { x: 3, y: v - 2 }).textContent = `${+x.toFixed(2)} N`;
    }
    const zstep = niceStep((z1 - z0) * 3);
    for (let z = Math.ceil(z0 / zstep) * zstep; z <= z1; z += zstep) {
      const w = frame.w(z);
      el(layers.side.grid, "line", { x1: 0, x2: SIDE.w, y1: w, y2: w, class: Math.abs(z) < 1e-9 ? "axis" : "grid" });
      el(layers.side.grid, "text", { x: 3, y: w - 2 }).textContent = `z ${+z.toFixed(2)}`;
    }
  }

  const points = (path, a, b) => path.filter((p) => p && p[0] !== null)
    .map((p) => `${a(p).toFixed(1)},${b(p).toFixed(1)}`).join(" ");
  const topUV = [(p) => frame.u(p[1]), (p) => frame.v(p[0])];
  const sideUW = [(p) => frame.u(p[1]), (p) => frame.w(p[2])];

  // --- per vehicle drawings ---------------------------------------------------------------

  const marks = new Map();
  const trails = new Map(); // id -> [[x, y, z], ...]
  let selected = null, goalMode = false, last = null;

  function marksOf(i) {
    if (marks.has(i)) return marks.get(i);
    const c = color(i), L = layers.top, S = layers.side;
    const g = el(L.body, "g", { class: "vehicle", "data-id": i });
    const m = {
      g,
      trail: el(L.trail, "polyline", { fill: "none", stroke: c, "stroke-width": 1.5, opacity: 0.45 }),
      plan: el(L.plan, "polyline", { fill: "none", stroke: c, "stroke-width": 1.5, "stroke-dasharray": "5 3" }),
      goal: el(L.goal, "path", { fill: "none", stroke: c, "stroke-width": 2 }),
      route: el(L.goal, "g", { fill: "none", stroke: c, "stroke-width": 1.2 }),
      ring: el(L.ring, "circle", { fill: "none", stroke: c, "stroke-width": 1, "stroke-dasharray": "3 3", opacity: 0.7 }),
      body: el(g, "circle", { class: "body", r: 6, fill: c, stroke: "#fff", "stroke-width": 0 }),
      label: el(g, "text", { class: "label", dx: 8, dy: -8 }),
      sideTrail: el(S.trail, "polyline", { fill: "none", stroke: c, "stroke-width": 1.2, opacity: 0.45 }),
      sidePlan: el(S.plan, "polyline", { fill: "none", stroke: c, "stroke-width": 1.2, "stroke-dasharray": "5 3" }),
      sideBody: el(S.body, "circle", { class: "side-body", r: 4.5, fill: c }),
    };
    m.label.textContent = String(i);
    g.addEventListener("click", (e) => { e.stopPropagation(); select(i); });
    marks.set(i, m);
    return m;
  }

  function drawVehicle(v, required) {
    const m = marksOf(v.id), p = v.position, shown = p !== null;
    m.g.setAttribute("visibility", shown ? "visible" : "hidden");
    m.sideBody.setAttribute("visibility", shown ? "visible" : "hidden");
    m.ring.setAttribute("visibility", shown ? "visible" : "hidden");
    if (shown) {
      const u = frame.u(p[1]), vv = frame.v(p[0]);
      m.g.dataset.x = p[0]; m.g.dataset.y = p[1]; m.g.dataset.z = p[2];
      m.body.setAttribute("cx", u.toFixed(2)); m.body.setAttribute("cy", vv.toFixed(2));
      m.body.setAttribute("stroke-width", v.id === selected ? 2.5 : 0);
      m.label.setAttribute("x", u.toFixed(2)); m.label.setAttribute("y", vv.toFixed(2));
      m.ring.setAttribute("cx", u.toFixed(2)); m.ring.setAttribute("cy", vv.toFixed(2));
      m.ring.setAttribute("r", (required * frame.s).toFixed(2));
      m.sideBody.setAttribute("cx", u.toFixed(2)); m.sideBody.setAttribute("cy", frame.w(p[2]).toFixed(2));
    }
    const plan = v.plan || [];
    m.plan.setAttribute("points", points(plan, ...topUV));
    m.sidePlan.setAttribute("points", points(plan, ...sideUW));
    const trail = trails.get(v.id) || [];
    m.trail.setAttribute("points", points(trail, ...topUV));
    m.sideTrail.setAttribute("points", points(trail, ...sideUW));
    const goal = v.goal;
    m.goal.setAttribute("d", goal ? cross(frame.u(goal[1]), frame.v(goal[0]), 6) : "");
    m.route.replaceChildren();
    for (const q of (v.route || []).slice(0, -1)) {
      if (q) el(m.route, "rect", { x: frame.u(q[1]) - 4, y: frame.v(q[0]) - 4, width: 8, height: 8 });
    }
  }

  const cross = (u, v, r) => `M${u - r},${v - r}L${u + r},${v + r}M${u - r},${v + r}L${u + r},${v - r}`;

  function drawPair(vehicles, pair, distance, required) {
    const L = layers.top.pair;
    L.replaceChildren();
    if (!pair) return;
    const a = vehicles[pair[0]].position, b = vehicles[pair[1]].position;
    if (!a || !b) return;
    const cls = distance < required ? "bad" : "";
    el(L, "line", { x1: frame.u(a[1]), y1: frame.v(a[0]), x2: frame.u(b[1]), y2: frame.v(b[0]),
      stroke: "#ef4e4e", "stroke-width": 2, id: "closest-pair" });
    const t = el(L, "text", { class: "pair-label " + cls, x: (frame.u(a[1]) + frame.u(b[1])) / 2 + 6,
      y: (frame.v(a[0]) + frame.v(b[0])) / 2 - 6 });
    t.textContent = `${pair[0]}-${pair[1]}: ${fmt(distance, 3)} m`;
  }

  // --- the tables ---------------------------------------------------------------------------

  const FIGURES = [
    ["min_separation", "min separation so far", (f) => `${fmt(f.min_separation, 3)} m (required ${fmt(f.required, 3)})`],
    ["closest", "closest pair now", (f) => f.closest_pair ? `${f.closest_pair[0]}-${f.closest_pair[1]}: ${fmt(f.closest_distance, 3)} m` : "-"],
    ["replan", "replan p50 / last", (f) => `${fmt(ms(f.replan_p50), 1)} / ${fmt(ms(f.last_replan), 1)} ms`],
    ["misses", "replans / deadline misses", (f) => `${fmt(f.replans, 0)} / ${fmt(f.deadline_misses, 0)}`],
    ["fallbacks", "fallbacks / uncertified", (f) => `${fmt(f.fallbacks, 0)} / ${fmt(f.uncertified, 0)}`],
    ["messages_lost", "planner messages lost", (f) => fmt(f.messages_lost, 0)],
    ["estimation_margin", "estimation margin", (f) => fmt(f.estimation_margin, 3, " m")],
    ["min_planned_separation", "min planned separation", (f) => fmt(f.min_planned_separation, 3, " m")],
    ["incidents", "lost / failsafes / stalls", (f) => `${fmt(f.lost, 0)} / ${fmt(f.failsafes, 0)} / ${fmt(f.stalls, 0)}`],
    ["beyond_tracking_margin", "setpoints beyond tracking margin", (f) => fmt(f.beyond_tracking_margin, 0)],
  ];
  const ms = (v) => (v === null || v === undefined ? null : v * 1e3);
  const figureCells = new Map();
  for (const [key, label] of FIGURES) {
    const tr = $("figures").tBodies[0].insertRow();
    tr.insertCell().textContent = label;
    const td = tr.insertCell();
    td.id = "fig-" + key;
    figureCells.set(key, td);
  }

  function drawFigures(f) {
    for (const [key, , show] of FIGURES) figureCells.get(key).textContent = show(f);
    const sep = figureCells.get("min_separation");
    sep.dataset.value = f.min_separation === null ? "" : f.min_separation;
    sep.className = f.min_separation !== null && f.min_separation < f.required ? "bad" : "good";
    figureCells.get("fallbacks").className = f.uncertified > 0 ? "bad" : "";
    figureCells.get("misses").className = f.deadline_misses > 0 ? "warn" : "";
  }

  const rows = new Map();
  const COLUMNS = ["state", "mode", "autopilot", "to_goal", "track", "age", "rate", "plan", "cert"];

  function rowOf(i) {
    if (rows.has(i)) return rows.get(i);
    const tr = $("vehicles").tBodies[0].insertRow();
    tr.dataset.id = i;
    const id = tr.insertCell();
    const dot = document.createElement("span");
    dot.className = "swatch";
    dot.style.background = color(i);
    id.append(dot, String(i));
    const cells = {};
    for (const c of COLUMNS) { cells[c] = tr.insertCell(); cells[c].className = "c-" + c; }
    const act = tr.insertCell();
    act.className = "act";
    for (const command of ["hold", "land", "resume"]) {
      const b = document.createElement("button");
      b.className = "small";
      b.textContent = command;
      b.dataset.command = command;
      b.disabled = !canCommand();
      b.addEventListener("click", (e) => { e.stopPropagation(); command_(command, [i]); });
      act.appendChild(b);
    }
    tr.addEventListener("click", () => select(i));
    rows.set(i, { tr, cells });
    return rows.get(i);
  }

  function drawRow(v) {
    const { tr, cells } = rowOf(v.id);
    tr.classList.toggle("selected", v.id === selected);
    tr.dataset.state = v.state;
    const toGoal = v.position && v.goal && v.position[0] !== null
      ? Math.hypot(v.position[0] - v.goal[0], v.position[1] - v.goal[1], v.position[2] - v.goal[2]) : null;
    const values = {
      state: v.state, mode: v.mode, autopilot: v.autopilot, to_goal: fmt(toGoal, 2),
      track: fmt(v.tracking_error, 3), age: fmt(v.telemetry_age, 2), rate: fmt(v.telemetry_rate, 0),
      plan: v.candidate || "-", cert: v.certified === null || v.certified === undefined ? "-" : (v.certified ? "yes" : "NO"),
    };
    for (const c of COLUMNS) cells[c].textContent = values[c];
    cells.state.className = "c-state " + ({ lost: "bad", failsafe: "bad", hold: "warn", landing: "warn" }[v.state] || "");
    cells.cert.className = "c-cert " + (v.certified === false ? "bad" : "");
    cells.plan.className = "c-plan " + (v.candidate && v.candidate !== "full" ? "warn" : "");
    cells.age.className = "c-age " + (v.telemetry_age > 0.5 ? "bad" : "");
  }

  const events = new Map();

  let eventsDrawn = null;

  function drawEvents(list, upTo) {
    const key = `${list.length ? list[list.length - 1].seq : 0}@${upTo}`;
    if (key === eventsDrawn) return; // nothing new
    eventsDrawn = key;
    for (const e of list) events.set(e.seq, e);
    const keys = [...events.keys()].sort((a, b) => a - b);
    while (keys.length > EVENTS_KEPT) events.delete(keys.shift());
    const ol = $("events");
    ol.replaceChildren();
    for (const seq of keys.reverse()) {
      const e = events.get(seq);
      if (upTo !== undefined && (e.t === null || e.t > upTo)) continue;
      const li = document.createElement("li");
      li.className = e.level;
      li.textContent = `${e.t === null ? "     " : fmt(e.t, 2).padStart(6)}  ${e.text}`;
      ol.appendChild(li);
    }
  }

  // --- one state (a snapshot, or a replay's sample in the same shape) ----------------------------

  function render(s) {
    last = s;
    let grew = !frame;
    for (const v of s.vehicles) {
      grew = include(v.position) || grew;
      grew = include(v.goal) || grew;
      for (const q of v.route || []) grew = include(q) || grew;
      for (const q of v.plan || []) grew = include(q) || grew;
    }
    if (grew && isFinite(box.xmin)) fit(0.6);
    if (!frame) return;
    const required = s.figures.required;
    for (const v of s.vehicles) { drawVehicle(v, required); drawRow(v); }
    drawPair(s.vehicles, s.figures.closest_pair, s.figures.closest_distance, required);
    drawFigures(s.figures);
    $("scenario").textContent = s.scenario;
    $("station-state").textContent = s.state;
    $("clock").textContent = `t = ${fmt(s.t, 1)} / ${fmt(s.duration, 0)} s`;
    document.body.dataset.seq = s.seq;
    document.body.dataset.t = s.t === null ? "" : s.t;
  }

  // --- selection, goals, commands ----------------------------------------------------------------

  const canCommand = () => MODE === "live" && !READ_ONLY;

  function select(i) {
    selected = selected === i ? null : i;
    $("set-goal").disabled = !canCommand() || selected === null;
    const v = last && last.vehicles[selected];
    if (v && v.goal) $("goal-z").value = v.goal[2];
    if (last) render(last);
  }

  function setGoalMode(on) {
    goalMode = on && selected !== null;
    top.classList.toggle("goal-mode", goalMode);
    $("goal-hint").hidden = !goalMode;
    $("goal-vehicle").textContent = selected === null ? "" : String(selected);
  }

  function viewPoint(svg, clientX, clientY) {
    const pt = svg.createSVGPoint();
    pt.x = clientX; pt.y = clientY;
    return pt.matrixTransform(svg.getScreenCTM().inverse());
  }

  function status(text, bad = false) {
    const s = $("status");
    s.textContent = text;
    s.className = "status" + (bad ? " error" : "");
  }

  async function post(path, payload, what) {
    try {
      const r = await api(path, { method: "POST", body: JSON.stringify(payload),
        headers: { "Content-Type": "application/json" } });
      const answer = await r.json();
      if (!r.ok) { status(`${what}: ${answer.error || r.status}`, true); return answer; }
      const failed = answer.outcomes.filter((o) => !o.ok);
      const ok = answer.outcomes.length - failed.length;
      status(`${what}: ${ok} done` + failed.map((o) => `; vehicle ${o.vehicle}: ${o.detail}`).join(""), failed.length > 0);
      return answer;
    } catch (e) {
      status(`${what}: ${e}`, true);
      return null;
    }
  }

  function command_(command, vehicles) {
    return post("api/command", { command, vehicles }, `${command} ${vehicles === "all" ? "all" : vehicles.join(",")}`);
  }

  top.addEventListener("click", (e) => {
    if (!goalMode || !frame) return;
    const p = viewPoint(top, e.clientX, e.clientY);
    const goal = [+frame.north(p.y).toFixed(3), +frame.east(p.x).toFixed(3), +(+$("goal-z").value).toFixed(3)];
    const drone = selected;
    setGoalMode(false);
    post("api/goal", { drone, goal }, `goal of ${drone}`);
  });
  document.addEventListener("keydown", (e) => { if (e.key === "Escape") setGoalMode(false); });
  $("set-goal").addEventListener("click", () => setGoalMode(true));
  $("hold-all").addEventListener("click", () => command_("hold", "all"));
  $("resume-all").addEventListener("click", () => command_("resume", "all"));
  $("land-all").addEventListener("click", () => {
    if (confirm("Land every vehicle?")) command_("land", "all");
  });
  for (const id of ["hold-all", "resume-all", "land-all"]) $(id).disabled = !canCommand();

  // --- live: poll the published snapshot ---------------------------------------------------------

  async function poll() {
    try {
      const r = await api("api/state");
      if (r.status === 200) {
        const s = await r.json();
        for (const v of s.vehicles) extendTrail(v.id, v.position);
        render(s);
        drawEvents(s.events);
      } else if (r.status === 503) {
        $("station-state").textContent = "waiting for the station";
      } else {
        status(`the station answered ${r.status}` + (r.status === 401 ? ": open the URL with its token" : ""), true);
      }
    } catch (e) {
      $("station-state").textContent = "station unreachable";
    }
    setTimeout(poll, POLL_MS);
  }

  function extendTrail(i, p) {
    if (!p || p[0] === null) return;
    const trail = trails.get(i) || [];
    const q = trail[trail.length - 1];
    if (!q || Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]) > 0.01) trail.push(p);
    if (trail.length > TRAIL_POINTS) trail.splice(0, trail.length - TRAIL_POINTS);
    trails.set(i, trail);
  }

  async function startLive() {
    $("badge").textContent = READ_ONLY ? "LIVE, READ-ONLY" : "LIVE";
    $("badge").classList.toggle("read-only", READ_ONLY);
    try {
      const r = await api("api/trail");
      if (r.ok) {
        const trail = await r.json();
        for (const sample of trail.positions) sample.forEach((p, i) => extendTrail(i, p));
      }
    } catch (e) { /* the trail then starts now */ }
    poll();
  }

  // --- replay: a finished run, with a time slider ---------------------------------------------------

  let run = null, playing = null;

  function replayState(k) {
    const p = run.positions[k], size = p.length;
    for (let i = 0; i < size; i++) trails.set(i, run.positions.slice(0, k + 1).map((s) => s[i]));
    const pair = run.closest[k];
    const vehicles = p.map((position, i) => {
      const goal = run.goals ? run.goals[i] : null;
      const mode = run.modes ? run.modes[k][i] : null;
      return { id: i, state: mode ? mode.toLowerCase() : "-", mode: mode || "-", autopilot: "-",
        active: true, position, velocity: null, goal, route: goal ? [goal] : [], plan: null,
        candidate: null, certified: null, tracking_error: null, telemetry_age: null, telemetry_rate: null };
    });
    const f = run.figures;
    return {
      seq: k, t: run.t[k], state: "replay of " + run.run, scenario: run.scenario,
      duration: run.t[run.t.length - 1], vehicles,
      figures: { min_separation: run.min_so_far ? run.min_so_far[k] : null, required: run.required,
        closest_pair: pair ? [pair[0], pair[1]] : null, closest_distance: pair ? pair[2] : null,
        replans: f.replans, replan_p50: null, last_replan: null, deadline_misses: f.deadline_misses,
        fallbacks: f.fallbacks, uncertified: f.uncertified, messages_lost: f.messages_lost,
        estimation_margin: f.estimation_margin, min_planned_separation: null, lost: null,
        failsafes: null, stalls: f.stalls, beyond_tracking_margin: f.beyond_tracking_margin },
    };
  }

  function showSample(k) {
    const s = replayState(k);
    render(s);
    drawEvents(run.events, s.t);
    $("slider-time").textContent = `t = ${fmt(s.t, 2)} s`;
    $("slider").dataset.t = s.t;
  }

  async function startReplay() {
    $("badge").textContent = "REPLAY";
    $("replay-bar").hidden = false;
    const r = await api("api/replay");
    if (!r.ok) { status(`the run could not be read (${r.status})`, true); return; }
    run = await r.json();
    for (const sample of run.positions) for (const p of sample) include(p);
    for (const g of run.goals || []) include(g);
    fit(0.6);
    const slider = $("slider");
    slider.max = run.t.length - 1;
    slider.addEventListener("input", () => showSample(+slider.value));
    $("play").addEventListener("click", () => {
      if (playing) { clearInterval(playing); playing = null; $("play").textContent = "Play"; return; }
      $("play").textContent = "Pause";
      const wall0 = performance.now(), k0 = +slider.value >= run.t.length - 1 ? 0 : +slider.value;
      const t0 = run.t[k0];
      playing = setInterval(() => {
        const t = t0 + (performance.now() - wall0) / 1e3;
        let k = k0;
        while (k < run.t.length - 1 && run.t[k + 1] <= t) k++;
        slider.value = k;
        showSample(k);
        if (k >= run.t.length - 1) $("play").click();
      }, 50);
    });
    showSample(0);
    document.body.dataset.ready = "true";
  }

  // test hooks: where a world point is on the screen, and the state drawn last
  window.swarmConsole = {
    clientPoint(x, y) {
      const m = top.getScreenCTM(), pt = top.createSVGPoint();
      pt.x = frame.u(y); pt.y = frame.v(x);
      const c = pt.matrixTransform(m);
      return { x: c.x, y: c.y };
    },
    state: () => last,
  };

  if (MODE === "replay") startReplay(); else startLive();
})();
