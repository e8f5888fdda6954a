// swarm-gcs console: the top and side views of the fleet. World coordinates are the fleet
// frame [m]: x north, y east, z up; the top view has north up and east right, the side view
// looks from the south (east right, up up) on the same horizontal scale. What moves (vehicles,
// plans, rings, the closest pair) is SVG; the grid and the flown paths, which only grow, are
// on a canvas under each SVG, a path drawn a segment at a time as it grows.
window.SwarmViews = (top, side, onSelect) => {
  const TRAIL_POINTS = 3000; // per vehicle; then the older half goes
  const SVGNS = "http://www.w3.org/2000/svg";
  const COLORS = ["#4e9cff", "#ff8c42", "#3ebd93", "#e05cf0", "#f0d43a", "#5ee0e0", "#ff5f7e",
    "#a3d65c", "#b48cff", "#ffb3a1"];
  const color = (i) => COLORS[i % COLORS.length];
  const fmt = (v, digits) => (v === null || v === undefined || !isFinite(v) ? "-" : v.toFixed(digits));

  // the page redraws 5 times a second: only what changed is written (the browser then lays
  // out and paints only that), on a machine it may share with the station
  function set(e, name, value) {
    const text = String(value);
    if (e.getAttribute(name) !== text) e.setAttribute(name, text);
  }

  function el(parent, name, attrs = {}) {
    const e = document.createElementNS(SVGNS, name);
    for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
    parent.appendChild(e);
    return e;
  }

  // --- the two views: one horizontal scale (east), so the side view lines up under the top -----

  const TOP = { w: 800, h: 560, pad: 30 }, SIDE = { w: 800, h: 180, pad: 22 };
  const layers = {};
  for (const [svg, names] of [[top, ["plan", "goal", "ring", "pair", "body"]],
    [side, ["plan", "body"]]]) {
    layers[svg.id] = {};
    for (const n of names) layers[svg.id][n] = el(svg, "g", { class: "layer-" + n });
  }
  // the canvas under each view, in the SVG's units (its viewBox), at the screen's resolution
  const canvases = {};
  for (const [svg, size] of [[top, TOP], [side, SIDE]]) {
    const canvas = document.createElement("canvas");
    const scale = Math.min(window.devicePixelRatio || 1, 2);
    canvas.width = size.w * scale; canvas.height = size.h * scale;
    svg.parentNode.insertBefore(canvas, svg);
    const ctx = canvas.getContext("2d");
    ctx.setTransform(scale, 0, 0, scale, 0, 0);
    canvases[svg.id] = { ctx, size };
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

  const CSS = getComputedStyle(document.documentElement);
  const GRID = CSS.getPropertyValue("--grid").trim() || "#1c2631";
  const AXIS = CSS.getPropertyValue("--axis").trim() || "#33445a";
  const DIM = CSS.getPropertyValue("--dim").trim() || "#8a98a8";
  const BACKGROUND = CSS.getPropertyValue("--view").trim() || "#0b1016";
  // a path's colour at 45 % over the background, drawn opaque: its segments, drawn one by one,
  // then do not darken where they meet
  const hex = (c) => [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16));
  const faded = (c) => "rgb(" + hex(c).map((v, k) => Math.round(0.45 * v + 0.55 * hex(BACKGROUND)[k])).join(",") + ")";
  const trailColors = COLORS.map(faded);

  function line(ctx, x1, y1, x2, y2, stroke) {
    ctx.strokeStyle = stroke;
    ctx.beginPath(); ctx.moveTo(x1, y1); ctx.lineTo(x2, y2); ctx.stroke();
  }

  function drawGrid() {
    const { x0, x1, y0, y1, z0, z1 } = frame.bounds;
    const T = canvases.top.ctx, S = canvases.side.ctx;
    for (const { ctx, size } of Object.values(canvases)) {
      ctx.clearRect(0, 0, size.w, size.h);
      ctx.lineWidth = 1; ctx.font = "11px system-ui, sans-serif";
      ctx.fillStyle = DIM;
    }
    const step = niceStep(Math.max(x1 - x0, y1 - y0));
    for (let y = Math.ceil(y0 / step) * step; y <= y1; y += step) {
      const u = Math.round(frame.u(y)) + 0.5;
      line(T, u, 0, u, TOP.h, Math.abs(y) < 1e-9 ? AXIS : GRID);
      line(S, u, 0, u, SIDE.h, GRID);
      T.fillText(`${+y.toFixed(2)} E`, u + 2, TOP.h - 4);
    }
    for (let x = Math.ceil(x0 / step) * step; x <= x1; x += step) {
      const v = Math.round(frame.v(x)) + 0.5;
      line(T, 0, v, TOP.w, v, Math.abs(x) < 1e-9 ? AXIS : GRID);
      T.fillText(`${+x.toFixed(2)} N`, 3, v - 2);
    }
    const zstep = niceStep((z1 - z0) * 3);
    for (let z = Math.ceil(z0 / zstep) * zstep; z <= z1; z += zstep) {
      const w = Math.round(frame.w(z)) + 0.5;
      line(S, 0, w, SIDE.w, w, Math.abs(z) < 1e-9 ? AXIS : GRID);
      S.fillText(`z ${+z.toFixed(2)}`, 3, w - 2);
    }
    drawn.clear(); // the paths, all again on the new grid
  }

  // --- the flown paths: drawn from where each was drawn up to ---------------------------------

  const trails = new Map(); // id -> [[x, y, z], ...]: the flown path
  const drawn = new Map(); // id -> how many of its points are on the canvases

  function extendTrail(i, p) {
    if (!p || p[0] === null) return;
    const trail = trails.get(i) || [];
    const q = trail[trail.length - 1];
    if (q && Math.hypot(p[0] - q[0], p[1] - q[1], p[2] - q[2]) <= 0.01) return;
    trail.push(p);
    if (trail.length > TRAIL_POINTS) { // the older half goes, and every path is drawn again
      trail.splice(0, trail.length - TRAIL_POINTS / 2);
      if (frame) drawGrid();
    }
    trails.set(i, trail);
  }

  function setTrails(paths) { // the whole paths anew (a replay's time)
    trails.clear();
    paths.forEach((path, i) => trails.set(i, path));
    if (frame) drawGrid();
  }

  function strokePath(ctx, path, from, a, b) {
    ctx.beginPath();
    let open = false;
    for (let k = Math.max(from - 1, 0); k < path.length; k++) {
      const p = path[k];
      if (!p || p[0] === null) { open = false; continue; }
      if (open) ctx.lineTo(a(p), b(p)); else { ctx.moveTo(a(p), b(p)); open = true; }
    }
    ctx.stroke();
  }

  function drawTrails() {
    for (const [i, path] of trails) {
      const from = drawn.get(i) || 0;
      if (from >= path.length) continue;
      for (const [view, width, uv] of [["top", 1.5, topUV], ["side", 1.2, sideUW]]) {
        const ctx = canvases[view].ctx;
        ctx.strokeStyle = trailColors[i % COLORS.length]; ctx.lineWidth = width;
        ctx.lineJoin = "round"; ctx.lineCap = "round";
        strokePath(ctx, path, from, ...uv);
      }
      drawn.set(i, path.length);
    }
  }

  const points = (path, a, b) => path.filter((p) => p && p[0] !== null)
    .map((p) => `${a(p).toFixed(1)},${b(p).toFixed(1)}`).join(" ");
  const topUV = [(p) => frame.u(p[1]), (p) => frame.v(p[0])];
  const sideUW = [(p) => frame.u(p[1]), (p) => frame.w(p[2])];

  // --- per vehicle drawings ---------------------------------------------------------------

  const marks = new Map();
  let selected = null;

  function marksOf(i) {
    if (marks.has(i)) return marks.get(i);
    const c = color(i), L = layers.top, S = layers.side;
    const g = el(L.body, "g", { class: "vehicle", "data-id": i });
    const m = {
      g,
      plan: el(L.plan, "polyline", { fill: "none", stroke: c, "stroke-width": 1.5, "stroke-dasharray": "5 3" }),
      goal: el(L.goal, "path", { fill: "none", stroke: c, "stroke-width": 2 }),
      route: el(L.goal, "g", { fill: "none", stroke: c, "stroke-width": 1.2 }),
      ring: el(L.ring, "circle", { fill: "none", stroke: c, "stroke-width": 1, "stroke-dasharray": "3 3", "stroke-opacity": 0.7 }),
      body: el(g, "circle", { class: "body", r: 6, fill: c, stroke: "#fff", "stroke-width": 0 }),
      label: el(g, "text", { class: "label", dx: 8, dy: -8 }),
      sidePlan: el(S.plan, "polyline", { fill: "none", stroke: c, "stroke-width": 1.2, "stroke-dasharray": "5 3" }),
      sideBody: el(S.body, "circle", { class: "side-body", r: 4.5, fill: c }),
    };
    m.label.textContent = String(i);
    g.addEventListener("click", (e) => { e.stopPropagation(); onSelect(i); });
    marks.set(i, m);
    return m;
  }

  function drawVehicle(v, required) {
    const m = marksOf(v.id), p = v.position, shown = p !== null;
    set(m.g, "visibility", shown ? "visible" : "hidden");
    set(m.sideBody, "visibility", shown ? "visible" : "hidden");
    set(m.ring, "visibility", shown ? "visible" : "hidden");
    if (shown) {
      const u = frame.u(p[1]), vv = frame.v(p[0]);
      m.g.dataset.x = p[0]; m.g.dataset.y = p[1]; m.g.dataset.z = p[2];
      set(m.body, "cx", u.toFixed(2)); set(m.body, "cy", vv.toFixed(2));
      set(m.body, "stroke-width", v.id === selected ? 2.5 : 0);
      set(m.label, "x", u.toFixed(2)); set(m.label, "y", vv.toFixed(2));
      set(m.ring, "cx", u.toFixed(2)); set(m.ring, "cy", vv.toFixed(2));
      set(m.ring, "r", (required * frame.s).toFixed(2));
      set(m.sideBody, "cx", u.toFixed(2)); set(m.sideBody, "cy", frame.w(p[2]).toFixed(2));
    }
    const plan = v.plan || [];
    set(m.plan, "points", points(plan, ...topUV));
    set(m.sidePlan, "points", points(plan, ...sideUW));
    const goal = v.goal;
    set(m.goal, "d", goal ? cross(frame.u(goal[1]), frame.v(goal[0]), 6) : "");
    const waypoints = (v.route || []).slice(0, -1).filter((q) => q);
    const key = JSON.stringify(waypoints) + frame.s;
    if (m.route.dataset.key !== key) {
      m.route.dataset.key = key;
      m.route.replaceChildren();
      for (const q of waypoints) {
        el(m.route, "rect", { x: frame.u(q[1]) - 4, y: frame.v(q[0]) - 4, width: 8, height: 8 });
      }
    }
  }

  const cross = (u, v, r) => `M${u - r},${v - r}L${u + r},${v + r}M${u - r},${v + r}L${u + r},${v - r}`;

  let pairLine = null, pairLabel = null;

  function drawPair(vehicles, pair, distance, required) {
    if (!pairLine) {
      pairLine = el(layers.top.pair, "line", { stroke: "#ef4e4e", "stroke-width": 2, id: "closest-pair" });
      pairLabel = el(layers.top.pair, "text", { class: "pair-label" });
    }
    const a = pair && vehicles[pair[0]].position, b = pair && vehicles[pair[1]].position;
    const shown = Boolean(a && b);
    set(pairLine, "visibility", shown ? "visible" : "hidden");
    set(pairLabel, "visibility", shown ? "visible" : "hidden");
    if (!shown) return;
    set(pairLine, "x1", frame.u(a[1]).toFixed(2)); set(pairLine, "y1", frame.v(a[0]).toFixed(2));
    set(pairLine, "x2", frame.u(b[1]).toFixed(2)); set(pairLine, "y2", frame.v(b[0]).toFixed(2));
    set(pairLabel, "class", "pair-label" + (distance < required ? " bad" : ""));
    set(pairLabel, "x", ((frame.u(a[1]) + frame.u(b[1])) / 2 + 6).toFixed(2));
    set(pairLabel, "y", ((frame.v(a[0]) + frame.v(b[0])) / 2 - 6).toFixed(2));
    const text = `${pair[0]}-${pair[1]}: ${fmt(distance, 3)} m`;
    if (pairLabel.textContent !== text) pairLabel.textContent = text;
  }


  // --- one state: every vehicle, then the closest pair -----------------------------------------

  function draw(s, chosen) {
    selected = chosen;
    let grew = !frame;
    for (const v of s.vehicles) {
      grew = include(v.position) || grew;
      grew = include(v.goal) || grew;
      for (const q of v.route || []) grew = include(q) || grew;
      for (const q of v.plan || []) grew = include(q) || grew;
    }
    if (grew && isFinite(box.xmin)) fit(0.6);
    if (!frame) return false;
    drawTrails();
    for (const v of s.vehicles) drawVehicle(v, s.figures.required);
    drawPair(s.vehicles, s.figures.closest_pair, s.figures.closest_distance, s.figures.required);
    return true;
  }

  return {
    color, extendTrail, setTrails, include, fit, draw,
    // where a world point is on the screen (client pixels), and back
    clientPoint(x, y) {
      const pt = top.createSVGPoint();
      pt.x = frame.u(y); pt.y = frame.v(x);
      const c = pt.matrixTransform(top.getScreenCTM());
      return { x: c.x, y: c.y };
    },
    worldAt(clientX, clientY) {
      if (!frame) return null;
      const pt = top.createSVGPoint();
      pt.x = clientX; pt.y = clientY;
      const p = pt.matrixTransform(top.getScreenCTM().inverse());
      return [frame.north(p.y), frame.east(p.x)];
    },
  };
};
