// swarm-gcs operator console: shows the station's published snapshots (live, /api/stream) or a
// finished run (replay, /api/replay) in the views (views.js), the tables and the event log, and
// sends the operator's commands. Plain JavaScript; fleet frame [m]: x north, y east, z up.
"use strict";
(() => {
  const MODE = document.body.dataset.mode; // "live" | "replay"
  const READ_ONLY = document.body.dataset.readOnly === "true";
  const TOKEN = new URLSearchParams(location.search).get("token") || "";
  const RETRY_MS = 1000; // between two attempts to open the stream
  const EVENTS_KEPT = 200;
  const NUMBERS_MS = 1000; // live, the vehicles' numbers are written at most this often
  const $ = (id) => document.getElementById(id);
  const top = $("top");
  const views = window.SwarmViews(top, $("side"), (i) => select(i));
  const color = views.color, extendTrail = views.extendTrail;
  let selected = null, goalMode = false, last = null;

  function api(path, options = {}) {
    const headers = Object.assign({ Authorization: "Bearer " + TOKEN }, options.headers || {});
    return fetch(path, Object.assign({}, options, { headers, cache: "no-store" }));
  }

  // only what changed is written: the browser then lays out and paints only that
  function setText(e, text) {
    if (e.textContent !== text) e.textContent = text;
  }

  function fmt(v, digits = 2, unit = "") {
    if (v === null || v === undefined || (typeof v === "number" && !isFinite(v))) return "-";
    return (typeof v === "number" ? v.toFixed(digits) : String(v)) + unit;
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
    ["incidents", "lost / failsafes / resumed / stalls", (f) => `${fmt(f.lost, 0)} / ${fmt(f.failsafes, 0)} / ${fmt(f.resumed, 0)} / ${fmt(f.stalls, 0)}`],
    ["longest_stall", "longest stall", (f) => fmt(f.longest_stall, 2, " s")],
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
    for (const [key, , show] of FIGURES) setText(figureCells.get(key), show(f));
    const sep = figureCells.get("min_separation");
    sep.dataset.value = f.min_separation === null ? "" : f.min_separation;
    sep.className = f.min_separation !== null && f.min_separation < f.required ? "bad" : "good";
    figureCells.get("fallbacks").className = f.uncertified > 0 ? "bad" : "";
    figureCells.get("misses").className = f.deadline_misses > 0 ? "warn" : "";
  }

  const rows = new Map();
  const COLUMNS = ["state", "mode", "autopilot", "to_goal", "track", "age", "rate", "plan", "cert"];
  const NUMBERS = new Set(["to_goal", "track", "age", "rate"]);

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

  // a vehicle's state, mode, plan and certificate are written as each snapshot says; its
  // numbers (to goal, tracking error, telemetry age and rate) once a second: a table of 24
  // rows rewritten 5 times a second cost the page as much as the views, and read no better
  let numbersDue = 0;

  function drawRow(v, numbers) {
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
    for (const c of COLUMNS) if (numbers || !NUMBERS.has(c)) setText(cells[c], values[c]);
    cells.state.className = "c-state " + ({ lost: "bad", failsafe: "bad", hold: "warn", landing: "warn" }[v.state] || "");
    cells.cert.className = "c-cert " + (v.certified === false ? "bad" : "");
    cells.plan.className = "c-plan " + (v.candidate && v.candidate !== "full" ? "warn" : "");
    if (numbers) cells.age.className = "c-age " + (v.telemetry_age > 0.5 ? "bad" : "");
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
    if (!views.draw(s, selected)) return;
    const now = performance.now(), numbers = MODE === "replay" || now >= numbersDue;
    if (numbers) numbersDue = now + NUMBERS_MS;
    for (const v of s.vehicles) drawRow(v, numbers);
    drawFigures(s.figures);
    setText($("scenario"), s.scenario);
    setText($("station-state"), s.state);
    setText($("clock"), `t = ${fmt(s.t, 1)} / ${fmt(s.duration, 0)} s`);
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
    const at = goalMode ? views.worldAt(e.clientX, e.clientY) : null;
    if (!at) return;
    const goal = [+at[0].toFixed(3), +at[1].toFixed(3), +(+$("goal-z").value).toFixed(3)];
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

  // --- live: the station sends each snapshot as it publishes it -------------------------------

  // on a WebSocket: a request per snapshot cost the browser four times as much. A snapshot is
  // drawn once; a hidden page closes the stream and, back, reads the path flown meanwhile.
  let socket = null, drawnSeq = null;

  function show(s) {
    if (s.seq === drawnSeq) return;
    drawnSeq = s.seq;
    for (const v of s.vehicles) extendTrail(v.id, v.position);
    render(s);
    drawEvents(s.events);
  }

  function connect() {
    if (socket || document.hidden) return;
    const url = new URL("api/stream", location.href);
    url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
    url.search = "?token=" + encodeURIComponent(TOKEN);
    const ws = socket = new WebSocket(url);
    ws.onmessage = (e) => show(JSON.parse(e.data));
    ws.onclose = () => {
      if (socket !== ws) return; // closed on purpose
      socket = null;
      $("station-state").textContent = "station unreachable";
      setTimeout(() => loadTrail().then(connect), RETRY_MS);
    };
  }

  async function loadTrail() {
    try {
      const r = await api("api/trail");
      if (!r.ok) {
        status(`the station answered ${r.status}` + (r.status === 401 ? ": open the URL with its token" : ""), true);
        return;
      }
      const trail = await r.json(), first = trail.positions[0] || [];
      views.setTrails(first.map((_, i) => trail.positions.map((sample) => sample[i])));
    } catch (e) {
      $("station-state").textContent = "station unreachable";
    }
  }

  async function startLive() {
    $("badge").textContent = READ_ONLY ? "LIVE, READ-ONLY" : "LIVE";
    $("badge").classList.toggle("read-only", READ_ONLY);
    document.addEventListener("visibilitychange", async () => {
      if (document.hidden) {
        const ws = socket;
        socket = null;
        if (ws) ws.close();
      } else if (!socket) {
        await loadTrail();
        connect();
      }
    });
    await loadTrail();
    connect();
  }

  // --- replay: a finished run, with a time slider ---------------------------------------------------

  let run = null, playing = null;

  function replayState(k) {
    const p = run.positions[k];
    const upTo = run.positions.slice(0, k + 1);
    views.setTrails(p.map((_, i) => upTo.map((s) => s[i])));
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
        failsafes: null, resumed: null, longest_stall: null, stalls: f.stalls, beyond_tracking_margin: f.beyond_tracking_margin },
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
    for (const sample of run.positions) for (const p of sample) views.include(p);
    for (const g of run.goals || []) views.include(g);
    views.fit(0.6);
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
  window.swarmConsole = { clientPoint: views.clientPoint, state: () => last };

  if (MODE === "replay") startReplay(); else startLive();
})();
