// hopstudy review page: the queue, one jump's trace with its events and flags, and decisions.
"use strict";

(function () {
  const TOKEN = document.querySelector('meta[name="hopstudy-token"]').content;
  const SVG_NS = "http://www.w3.org/2000/svg";
  const EVENTS = [
    { key: "t_release_s", label: "release", cls: "ev-release" },
    { key: "t_touchdown_s", label: "touchdown", cls: "ev-touchdown" },
    { key: "t_liftoff_s", label: "liftoff", cls: "ev-liftoff" },
    { key: "t_apex_s", label: "apex", cls: "ev-apex" },
    { key: "t_catch_s", label: "catch", cls: "ev-catch" },
  ];

  const state = {
    order: [],
    byId: new Map(),
    current: null,
    progress: null,
    view: null,
    filter: "all",
    experiments: {},
    groups: new Map(),
    days: new Map(),
    rejecting: null,
    sending: false,
    loadSeq: 0,
  };

  const $ = (id) => document.getElementById(id);

  class ApiError extends Error {
    constructor(status, message, busy) {
      super(message);
      this.status = status;
      this.busy = busy;
    }
  }

  async function api(path, options) {
    let response;
    try {
      response = await fetch(path, Object.assign({ cache: "no-store", credentials: "same-origin" }, options || {}));
    } catch (err) {
      throw new ApiError(0, "the review server does not answer (is `hopstudy review` still running?)", false);
    }
    let body = null;
    try {
      body = await response.json();
    } catch (err) {
      body = null;
    }
    if (!response.ok) {
      const message = (body && body.error) || response.status + " " + response.statusText;
      throw new ApiError(response.status, message, response.status === 503 || Boolean(body && body.busy));
    }
    return body;
  }

  function showBanner(err, what) {
    const banner = $("banner");
    banner.className = err.busy ? "busy" : "error";
    const prefix = err.busy ? "Warehouse busy" : "Error";
    banner.textContent = prefix + (what ? " (" + what + ")" : "") + ": " + err.message;
    banner.hidden = false;
  }

  function clearBanner() {
    $("banner").hidden = true;
    $("banner").textContent = "";
  }

  // ---- values ---------------------------------------------------------------------------------

  function flagList(value) {
    if (value === null || value === undefined) return [];
    if (Array.isArray(value)) return value.map(String).filter((s) => s.trim() !== "");
    return String(value).split(/[,;|\s]+/).filter((s) => s !== "");
  }

  function decisionOf(row) {
    return (row && row.decision) || "pending";
  }

  function fmt(value, digits) {
    return value === null || value === undefined || Number.isNaN(value) ? "—" : Number(value).toFixed(digits);
  }

  function columns(samples) {
    if (!samples) return { t: [], y: [] };
    if (Array.isArray(samples)) {
      return { t: samples.map((s) => s.t_s), y: samples.map((s) => s.com_m) };
    }
    return { t: samples.t_s || [], y: samples.com_m || [] };
  }

  function eventsOf(data) {
    const ev = {};
    for (const e of data.events || []) {
      if (e && e.name && e.t_s !== null && e.t_s !== undefined) ev["t_" + e.name + "_s"] = e.t_s;
    }
    const measures = data.measures || {};
    for (const [k, v] of Object.entries(measures)) if (v !== null && v !== undefined) ev[k] = v;
    if (data.apex && data.apex.apex_m !== null && data.apex.apex_m !== undefined) ev.apex_m = data.apex.apex_m;
    return ev;
  }

  // ---- queue ----------------------------------------------------------------------------------

  function renderProgress() {
    const p = state.progress;
    if (!p) return;
    $("progress").textContent = p.decided + " / " + p.total + " decided";
    $("progress-bar").style.width = (p.total ? (100 * p.decided) / p.total : 0).toFixed(1) + "%";
    $("counts").textContent = p.accepted + " accepted · " + p.rejected + " rejected · " + p.pending + " pending";
  }

  // The queue is grouped by day and experiment (both collapsible); an experiment's jump items are
  // made when its group first opens, so a study of 7,500 jumps stays light.

  function matches(row, filter) {
    const decision = decisionOf(row);
    if (filter === "flagged") return flagList(row.auto_flags).length > 0;
    if (filter === "pending") return decision === "pending";
    if (filter === "decided") return decision !== "pending";
    return true;
  }

  function queueItem(row) {
    const li = document.createElement("li");
    li.dataset.jumpId = row.jump_id;
    const dot = document.createElement("span");
    dot.className = "dot";
    const name = document.createElement("span");
    name.className = "qid";
    name.textContent = row.jump_id;
    const flag = document.createElement("span");
    flag.className = "qflag";
    li.append(dot, name, flag);
    li.addEventListener("click", () => show(row.jump_id));
    return li;
  }

  function updateQueueItem(li, row) {
    const flags = flagList(row.auto_flags);
    li.className = "q-" + decisionOf(row) + (flags.length ? " flagged" : "") + (row.jump_id === state.current ? " current" : "");
    li.querySelector(".qflag").textContent = flags.length ? "⚑ " + flags.length : "";
    li.title = decisionOf(row) + (flags.length ? " · flags: " + flags.join(", ") : "");
  }

  function dayLabel(info) {
    if (!info || info.day === null || info.day === undefined) return "no day";
    return "day " + info.day + (info.date ? " · " + info.date : "");
  }

  function button(text, cls, onClick) {
    const b = document.createElement("button");
    b.type = "button";
    b.className = cls;
    b.textContent = text;
    b.addEventListener("click", (event) => {
      event.preventDefault();
      event.stopPropagation();
      onClick();
    });
    return b;
  }

  function buildGroups() {
    const root = $("queue");
    root.replaceChildren();
    state.groups = new Map();
    state.days = new Map();
    for (const id of state.order) {
      const row = state.byId.get(id);
      const exp = row.experiment_id;
      if (!state.groups.has(exp)) {
        const info = state.experiments[exp] || {};
        const dayKey = dayLabel(info);
        if (!state.days.has(dayKey)) {
          const day = document.createElement("details");
          day.className = "day";
          day.dataset.day = dayKey;
          const summary = document.createElement("summary");
          const name = cell("span", dayKey, "dname");
          const counts = cell("span", "", "dcount");
          summary.append(name, counts);
          day.append(summary);
          root.append(day);
          state.days.set(dayKey, { el: day, counts: counts, experiments: [] });
        }
        const details = document.createElement("details");
        details.className = "exp";
        details.dataset.experimentId = exp;
        const summary = document.createElement("summary");
        summary.append(cell("span", exp, "ename"), cell("span", "", "ecount"),
          button("accept all", "exp-accept", () => decideExperiment(exp, "accepted", null)),
          button("reject all", "exp-reject", () => openReject({ experiment: exp })));
        const list = document.createElement("ol");
        list.className = "jumps";
        details.append(summary, list);
        details.addEventListener("toggle", () => {
          if (details.open) fillGroup(exp);
        });
        state.days.get(dayKey).el.append(details);
        state.days.get(dayKey).experiments.push(exp);
        state.groups.set(exp, { el: details, list: list, ids: [], day: dayKey, filled: false });
      }
      state.groups.get(exp).ids.push(id);
    }
  }

  function fillGroup(exp) {
    const g = state.groups.get(exp);
    if (!g || g.filled) return;
    g.filled = true;
    for (const id of g.ids) {
      const li = queueItem(state.byId.get(id));
      updateQueueItem(li, state.byId.get(id));
      g.list.append(li);
    }
  }

  function openGroup(exp) {
    const g = state.groups.get(exp);
    if (!g) return;
    fillGroup(exp);
    g.el.open = true;
    state.days.get(g.day).el.open = true;
  }

  function countGroup(exp) {
    const g = state.groups.get(exp);
    let pending = 0;
    let flagged = 0;
    let shown = 0;
    for (const id of g.ids) {
      const row = state.byId.get(id);
      if (decisionOf(row) === "pending") pending += 1;
      if (flagList(row.auto_flags).length) flagged += 1;
      if (matches(row, state.filter)) shown += 1;
    }
    g.el.querySelector(".ecount").textContent =
      g.ids.length + " jumps · " + pending + " pending" + (flagged ? " · ⚑ " + flagged : "");
    g.el.classList.toggle("done", pending === 0);
    g.el.hidden = shown === 0;
    return { total: g.ids.length, pending: pending, flagged: flagged, shown: shown };
  }

  function countDay(dayKey) {
    const d = state.days.get(dayKey);
    let total = 0;
    let pending = 0;
    let shown = 0;
    for (const exp of d.experiments) {
      const c = countGroup(exp);
      total += c.total;
      pending += c.pending;
      shown += c.shown;
    }
    d.counts.textContent = d.experiments.length + (d.experiments.length === 1 ? " experiment · " : " experiments · ") + total + " jumps · " + pending + " pending";
    d.el.hidden = shown === 0;
  }

  function renderQueue(experiments) {
    const exps = experiments || [...state.groups.keys()];
    const days = new Set();
    for (const exp of exps) {
      const g = state.groups.get(exp);
      if (!g) continue;
      days.add(g.day);
      if (!g.filled) continue;
      for (const li of g.list.children) updateQueueItem(li, state.byId.get(li.dataset.jumpId));
    }
    for (const day of days) countDay(day);
  }

  function setFilter(filter) {
    state.filter = filter;
    $("queue").dataset.filter = filter;
    for (const b of $("filters").querySelectorAll("button")) {
      b.classList.toggle("on", b.dataset.filter === filter);
      b.setAttribute("aria-pressed", String(b.dataset.filter === filter));
    }
    renderQueue();
  }

  async function loadQueue() {
    const data = await api("/api/queue");
    $("reviewer").textContent = data.reviewer;
    state.progress = data.progress;
    state.experiments = data.experiments || {};
    const rows = data.jumps.slice();
    const dayOf = (row) => {
      const info = state.experiments[row.experiment_id];
      return info && info.day !== null && info.day !== undefined ? info.day : 1e9;
    };
    rows.sort((a, b) => dayOf(a) - dayOf(b) || (a.experiment_id < b.experiment_id ? -1 : a.experiment_id > b.experiment_id ? 1 : 0) ||
      a.jump_index - b.jump_index);
    state.order = [];
    state.byId = new Map();
    for (const row of rows) {
      state.order.push(row.jump_id);
      state.byId.set(row.jump_id, row);
    }
    buildGroups();
    renderProgress();
    renderQueue();
  }

  function nextPendingAfter(id) {
    const start = state.order.indexOf(id);
    const n = state.order.length;
    for (let k = 1; k <= n; k++) {
      const candidate = state.order[(start + k + n) % n];
      if (decisionOf(state.byId.get(candidate)) === "pending") return candidate;
    }
    return null;
  }

  function step(delta) {
    if (!state.order.length) return;
    const i = state.order.indexOf(state.current);
    for (let j = i + delta; j >= 0 && j < state.order.length; j += delta) {
      if (matches(state.byId.get(state.order[j]), state.filter)) {
        show(state.order[j]);
        return;
      }
    }
  }

  // ---- one jump -------------------------------------------------------------------------------

  async function show(id) {
    if (!id) return;
    closeReject();
    state.current = id;
    if (decodeHash() !== id) history.replaceState(null, "", "#" + encodeURIComponent(id));
    const row0 = state.byId.get(id);
    if (row0) openGroup(row0.experiment_id);
    for (const el of $("queue").querySelectorAll("li.current")) el.classList.remove("current");
    const li = itemOf(id);
    if (li) {
      li.classList.add("current");
      li.scrollIntoView({ block: "nearest" });
    }
    renderHead();
    const seq = ++state.loadSeq;
    document.body.dataset.loaded = "";
    try {
      const data = await api("/api/jump/" + encodeURIComponent(id));
      if (seq !== state.loadSeq) return;
      state.view = data;
      clearBanner();
      renderJump(data);
      document.body.dataset.loaded = id;
    } catch (err) {
      if (seq !== state.loadSeq) return;
      state.view = null;
      showBanner(err, "jump " + id);
      clearCharts();
    }
  }

  function itemOf(id) {
    return $("queue").querySelector('li[data-jump-id="' + CSS.escape(id) + '"]');
  }

  function renderHead() {
    const id = state.current;
    const row = state.byId.get(id) || { jump_id: id };
    const decision = decisionOf(row);
    $("jump-title").textContent = id;
    const badge = $("jump-decision");
    badge.textContent = decision;
    badge.className = "badge d-" + decision;
    const i = state.order.indexOf(id);
    $("jump-pos").textContent = i >= 0 ? "queue position " + (i + 1) + " of " + state.order.length : "";
    $("decided-note").textContent =
      decision === "pending"
        ? "Not decided yet."
        : decision + " by " + (row.decided_by || "?") + (row.decided_at ? " at " + when(row.decided_at) : "") +
          (row.reason ? " — " + row.reason : "");
    const flags = flagList(row.auto_flags);
    renderFlags(flags);
  }

  function when(value) {
    return String(value).replace("T", " ").slice(0, 19);
  }

  function renderHistory(history) {
    const ul = $("history");
    ul.replaceChildren();
    const older = (history || []).slice(0, -1).concat((history || []).slice(-1).filter((h) => !h.on_current_signal));
    for (const h of older) {
      const li = document.createElement("li");
      li.textContent = h.decision + " by " + h.decided_by + " at " + when(h.decided_at) + " (" + h.method + ")" +
        (h.reason ? " — " + h.reason : "") + (h.on_current_signal ? "" : " · on an earlier signal");
      ul.append(li);
    }
    $("history-box").hidden = older.length === 0;
  }

  function renderFlags(flags) {
    const ul = $("flags");
    ul.replaceChildren();
    if (!flags.length) {
      const li = document.createElement("li");
      li.className = "none";
      li.textContent = "none";
      ul.append(li);
      return;
    }
    for (const f of flags) {
      const li = document.createElement("li");
      li.className = "flag";
      li.textContent = f;
      ul.append(li);
    }
  }

  function renderJump(data) {
    const row = Object.assign(state.byId.get(state.current) || { jump_id: state.current }, {
      decision: data.decision,
      decided_by: data.decided_by,
      decided_at: data.decided_at,
      reason: data.reason,
      auto_flags: data.auto_flags,
    });
    state.byId.set(state.current, row);
    const li = itemOf(state.current);
    if (li) updateQueueItem(li, row);
    renderHead();
    renderHistory(data.history);
    $("note").textContent = data.note ? "note: " + data.note : "";
    const ev = eventsOf(data);
    const { t, y } = columns(data.samples);
    const t0 = ev.t_release_s !== undefined ? ev.t_release_s : t.length ? t[0] : 0;
    drawFull($("trace-full"), t, y, ev, t0);
    drawApex($("trace-apex"), data.apex, t, y, ev, t0);
    renderEvents(ev, t0);
  }

  function renderEvents(ev, t0) {
    const rows = [
      ["release", ev.t_release_s],
      ["touchdown", ev.t_touchdown_s],
      ["bottom", ev.t_bottom_s],
      ["liftoff", ev.t_liftoff_s],
      ["apex", ev.t_apex_s],
      ["catch", ev.t_catch_s],
    ];
    const tbody = $("events").tBodies[0];
    tbody.replaceChildren();
    const head = document.createElement("tr");
    const times = document.createElement("tr");
    const rel = document.createElement("tr");
    head.append(cell("th", "event"));
    times.append(cell("th", "t (s)"));
    rel.append(cell("th", "t − release (s)"));
    for (const [name, value] of rows) {
      head.append(cell("th", name));
      times.append(cell("td", fmt(value, 3)));
      rel.append(cell("td", value === undefined ? "—" : fmt(value - t0, 3)));
    }
    tbody.append(head, times, rel);
    const m = $("measures").tBodies[0];
    m.replaceChildren();
    const names = document.createElement("tr");
    const values = document.createElement("tr");
    const items = [
      ["apex", fmt(ev.apex_m, 4) + " m", "apex-value"],
      ["flight", fmt(ev.flight_s, 3) + " s"],
      ["stance", fmt(ev.stance_s, 3) + " s"],
      ["touchdown", fmt(ev.touchdown_speed_m_per_s, 2) + " m/s"],
      ["rise", fmt(ev.rise_m === undefined ? undefined : 1000 * ev.rise_m, 1) + " mm"],
      ["g·T²/8", fmt(ev.ballistic_rise_m === undefined ? undefined : 1000 * ev.ballistic_rise_m, 1) + " mm"],
    ];
    for (const [name, text, cls] of items) {
      names.append(cell("th", name));
      values.append(cell("td", text, cls));
    }
    m.append(names, values);
  }

  function cell(tag, text, cls) {
    const el = document.createElement(tag);
    el.textContent = text;
    if (cls) el.className = cls;
    return el;
  }

  // ---- drawing --------------------------------------------------------------------------------

  function svgEl(name, attrs, text) {
    const el = document.createElementNS(SVG_NS, name);
    for (const [k, v] of Object.entries(attrs || {})) el.setAttribute(k, v);
    if (text !== undefined) el.textContent = text;
    return el;
  }

  function niceTicks(lo, hi, count) {
    const span = hi - lo;
    if (!(span > 0)) return [lo];
    const raw = span / count;
    const mag = Math.pow(10, Math.floor(Math.log10(raw)));
    const stepSize = [1, 2, 2.5, 5, 10].map((m) => m * mag).find((s) => s >= raw) || 10 * mag;
    const ticks = [];
    for (let v = Math.ceil(lo / stepSize) * stepSize; v <= hi + stepSize * 1e-9; v += stepSize) ticks.push(v);
    return ticks;
  }

  function decimals(ticks) {
    if (ticks.length < 2) return 3;
    const s = Math.abs(ticks[1] - ticks[0]);
    for (let d = 0; d < 6; d++) {
      const scaled = s * Math.pow(10, d);
      if (Math.abs(scaled - Math.round(scaled)) < 1e-6 * Math.max(1, scaled)) return d;
    }
    return 6;
  }

  function clearCharts() {
    $("trace-full").replaceChildren();
    $("trace-apex").replaceChildren();
    $("events").tBodies[0].replaceChildren();
  }

  function frame(svg, xr, yr, ylabel, xlabel) {
    const W = svg.viewBox.baseVal.width;
    const H = svg.viewBox.baseVal.height;
    const m = { l: 64, r: 16, t: 34, b: 38 };
    const sx = (x) => m.l + ((x - xr[0]) / (xr[1] - xr[0])) * (W - m.l - m.r);
    const sy = (y) => H - m.b - ((y - yr[0]) / (yr[1] - yr[0])) * (H - m.t - m.b);
    svg.replaceChildren();
    svg.append(svgEl("rect", { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b, class: "plot-bg" }));
    const xt = niceTicks(xr[0], xr[1], 8);
    const yt = niceTicks(yr[0], yr[1], 5);
    const xd = decimals(xt);
    const yd = decimals(yt);
    for (const x of xt) {
      svg.append(svgEl("line", { x1: sx(x), x2: sx(x), y1: m.t, y2: H - m.b, class: "grid" }));
      svg.append(svgEl("text", { x: sx(x), y: H - m.b + 14, class: "tick", "text-anchor": "middle" }, x.toFixed(xd)));
    }
    for (const y of yt) {
      svg.append(svgEl("line", { x1: m.l, x2: W - m.r, y1: sy(y), y2: sy(y), class: "grid" }));
      svg.append(svgEl("text", { x: m.l - 6, y: sy(y) + 4, class: "tick", "text-anchor": "end" }, y.toFixed(yd)));
    }
    svg.append(svgEl("text", { x: (m.l + W - m.r) / 2, y: H - 6, class: "axis", "text-anchor": "middle" }, xlabel));
    svg.append(svgEl("text", { x: 14, y: (m.t + H - m.b) / 2, class: "axis", "text-anchor": "middle",
      transform: "rotate(-90 14 " + (m.t + H - m.b) / 2 + ")" }, ylabel));
    const clipId = svg.id + "-clip";
    const clip = svgEl("clipPath", { id: clipId });
    clip.append(svgEl("rect", { x: m.l, y: m.t, width: W - m.l - m.r, height: H - m.t - m.b }));
    svg.append(clip);
    return { sx, sy, m, W, H, clip: "url(#" + clipId + ")" };
  }

  function medianStep(t) {
    const d = [];
    for (let i = 1; i < t.length; i++) d.push(t[i] - t[i - 1]);
    d.sort((a, b) => a - b);
    return d.length ? d[Math.floor(d.length / 2)] : 0;
  }

  function drawLine(svg, f, t, y, xr, cls) {
    const dt = medianStep(t);
    let gaps = 0;
    const g = svgEl("g", { "clip-path": f.clip });
    let pts = [];
    const flush = () => {
      if (pts.length > 1) g.append(svgEl("polyline", { points: pts.join(" "), class: cls || "trace" }));
      else if (pts.length === 1) {
        const [px, py] = pts[0].split(",");
        g.append(svgEl("circle", { cx: px, cy: py, r: 1.5, class: "trace-dot" }));
      }
      pts = [];
    };
    for (let i = 0; i < t.length; i++) {
      if (y[i] === null || t[i] < xr[0] - dt || t[i] > xr[1] + dt) {
        flush();
        continue;
      }
      if (i > 0 && dt > 0 && t[i] - t[i - 1] > 1.5 * dt && pts.length) {
        const band = svgEl("rect", { x: f.sx(t[i - 1]), y: f.m.t, width: Math.max(2, f.sx(t[i]) - f.sx(t[i - 1])),
          height: f.H - f.m.t - f.m.b, class: "gap" });
        band.append(svgEl("title", {}, "no samples for " + ((t[i] - t[i - 1]) * 1000).toFixed(0) + " ms (dropped packets)"));
        g.append(band);
        gaps += 1;
        flush();
      }
      pts.push(f.sx(t[i]).toFixed(1) + "," + f.sy(y[i]).toFixed(1));
    }
    flush();
    svg.append(g);
    return gaps;
  }

  function drawEvents(svg, f, ev, xr, shift) {
    let labelRow = 0;
    let lastX = -1e9;
    for (const e of EVENTS) {
      const v = ev[e.key];
      if (v === undefined || v === null || v < xr[0] || v > xr[1]) continue;
      const x = f.sx(v - shift);
      svg.append(svgEl("line", { x1: x, x2: x, y1: f.m.t, y2: f.H - f.m.b, class: "event " + e.cls }));
      labelRow = x - lastX < 80 ? (labelRow + 1) % 2 : 0;
      lastX = x;
      svg.append(svgEl("text", { x: x, y: f.m.t - 5 - 13 * labelRow, class: "ev-label " + e.cls,
        "text-anchor": "middle" }, e.label));
    }
  }

  function extent(values) {
    let lo = Infinity;
    let hi = -Infinity;
    for (const v of values) {
      if (v === null || v === undefined || Number.isNaN(v)) continue;
      if (v < lo) lo = v;
      if (v > hi) hi = v;
    }
    return [lo, hi];
  }

  function padded(lo, hi, frac, minSpan) {
    if (!Number.isFinite(lo) || !Number.isFinite(hi)) return [0, 1];
    let span = hi - lo;
    if (span < minSpan) {
      const mid = (lo + hi) / 2;
      lo = mid - minSpan / 2;
      hi = mid + minSpan / 2;
      span = minSpan;
    }
    return [lo - frac * span, hi + frac * span];
  }

  function drawApexMark(svg, f, ev, shift, xr) {
    if (ev.apex_m === undefined || ev.apex_m === null) return;
    const yA = f.sy(ev.apex_m);
    svg.append(svgEl("line", { x1: f.m.l, x2: f.W - f.m.r, y1: yA, y2: yA, class: "apex-line" }));
    if (ev.t_apex_s !== undefined && ev.t_apex_s !== null && ev.t_apex_s >= xr[0] + shift && ev.t_apex_s <= xr[1] + shift) {
      svg.append(svgEl("circle", { cx: f.sx(ev.t_apex_s - shift), cy: yA, r: 5, class: "apex-point" }));
    }
    const tx = ev.t_apex_s !== undefined && ev.t_apex_s !== null ? f.sx(ev.t_apex_s - shift) : f.W - f.m.r;
    const right = tx > f.W - f.m.r - 140;
    svg.append(svgEl("text", { x: right ? tx - 10 : tx + 10, y: yA + 16, class: "apex-text",
      "text-anchor": right ? "end" : "start" }, "apex " + fmt(ev.apex_m, 4) + " m"));
  }

  function drawFull(svg, t, y, ev, t0) {
    const rel = t.map((v) => v - t0);
    const xr = padded(...extent(rel), 0.01, 0.05);
    const ys = extent(y.concat(ev.apex_m !== undefined ? [ev.apex_m] : []));
    const yr = padded(ys[0], ys[1], 0.06, 0.01);
    const f = frame(svg, xr, yr, "centre of mass (m)", "time since release (s)");
    const gaps = drawLine(svg, f, rel, y, xr);
    $("gap-note").hidden = gaps === 0;
    const shifted = {};
    for (const e of EVENTS) if (ev[e.key] !== undefined && ev[e.key] !== null) shifted[e.key] = ev[e.key] - t0;
    drawEvents(svg, f, shifted, xr, 0);
    drawApexMark(svg, f, ev, t0, xr);
    if (!t.length) svg.append(svgEl("text", { x: f.W / 2, y: f.H / 2, class: "empty", "text-anchor": "middle" }, "no samples in this window"));
  }

  function drawApex(svg, apex, t, y, ev, t0) {
    const tA = apex && apex.t_s !== null && apex.t_s !== undefined ? apex.t_s : ev.t_apex_s;
    if (tA === undefined || tA === null) {
      const f = frame(svg, [0, 1], [0, 1], "centre of mass (m)", "time since release (s)");
      svg.append(svgEl("text", { x: f.W / 2, y: f.H / 2, class: "empty", "text-anchor": "middle" }, "no apex detected"));
      return;
    }
    const near = apex && apex.samples && apex.samples.t_s && apex.samples.t_s.length ? columns(apex.samples) : { t: t, y: y };
    const te = extent(near.t);
    const half = Number.isFinite(te[0]) ? Math.max(tA - te[0], te[1] - tA, 0.01) : 0.04;
    const xr = [tA - half - t0, tA + half - t0];
    const rel = near.t.map((v) => v - t0);
    const inside = [];
    for (let i = 0; i < rel.length; i++) if (rel[i] >= xr[0] && rel[i] <= xr[1]) inside.push(near.y[i]);
    const ys = extent(inside.concat(ev.apex_m !== undefined ? [ev.apex_m] : []));
    const yr = padded(ys[0], ys[1], 0.15, 0.002);
    const f = frame(svg, xr, yr, "centre of mass (m)", "time since release (s)");
    drawLine(svg, f, rel, near.y, xr, "trace-light");
    for (let i = 0; i < rel.length; i++) {
      if (rel[i] >= xr[0] && rel[i] <= xr[1] && near.y[i] !== null) {
        svg.append(svgEl("circle", { cx: f.sx(rel[i]), cy: f.sy(near.y[i]), r: 2.2, class: "trace-dot", "clip-path": f.clip }));
      }
    }
    if (apex && apex.fit && apex.fit.t_s && apex.fit.t_s.length) {
      const fit = columns(apex.fit);
      const pts = [];
      for (let i = 0; i < fit.t.length; i++) {
        const x = fit.t[i] - t0;
        if (x >= xr[0] && x <= xr[1] && fit.y[i] !== null) pts.push(f.sx(x).toFixed(1) + "," + f.sy(fit.y[i]).toFixed(1));
      }
      if (pts.length > 1) svg.append(svgEl("polyline", { points: pts.join(" "), class: "fit", "clip-path": f.clip }));
      svg.append(svgEl("text", { x: f.m.l + 8, y: f.m.t + 14, class: "fit-text" }, "— fitted flight parabola · ● samples"));
    }
    const shifted = {};
    for (const e of EVENTS) if (ev[e.key] !== undefined && ev[e.key] !== null) shifted[e.key] = ev[e.key] - t0;
    drawEvents(svg, f, shifted, xr, 0);
    drawApexMark(svg, f, ev, t0, xr);
  }

  // ---- decisions ------------------------------------------------------------------------------

  async function decide(decision, reason) {
    const id = state.current;
    if (!id || state.sending || document.body.dataset.loaded !== id) return false;
    if (document.activeElement && document.activeElement.tagName === "BUTTON") document.activeElement.blur();
    state.sending = true;
    document.body.classList.add("sending");
    try {
      const result = await api("/api/decision", {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-Hopstudy-Token": TOKEN },
        body: JSON.stringify({ jump_id: id, decision: decision, reason: reason || null }),
      });
      clearBanner();
      state.byId.set(id, Object.assign(state.byId.get(id) || {}, result.jump, reason ? { reason: reason } : {}));
      state.progress = result.progress;
      renderProgress();
      renderQueue([state.byId.get(id).experiment_id]);
      const next = nextPendingAfter(id);
      if (next) {
        show(next);
      } else {
        renderHead();
        $("decided-note").textContent += "  All jumps in the queue are decided.";
      }
      return true;
    } catch (err) {
      showBanner(err, "decision on " + id + " not saved");
      return false;
    } finally {
      state.sending = false;
      document.body.classList.remove("sending");
    }
  }

  async function decideExperiment(exp, decision, reason) {
    if (state.sending) return false;
    state.sending = true;
    document.body.classList.add("sending");
    try {
      const result = await api("/api/experiment-decision", {
        method: "POST",
        headers: { "Content-Type": "application/json", "X-Hopstudy-Token": TOKEN },
        body: JSON.stringify({ experiment_id: exp, decision: decision, reason: reason || null }),
      });
      clearBanner();
      for (const row of result.jumps) state.byId.set(row.jump_id, Object.assign(state.byId.get(row.jump_id) || {}, row));
      state.progress = result.progress;
      renderProgress();
      renderQueue([exp]);
      document.body.dataset.experimentDecided = exp + ":" + decision;
      const cur = state.byId.get(state.current);
      if (cur && cur.experiment_id === exp) {
        const next = nextPendingAfter(state.current);
        if (next && state.byId.get(next).experiment_id !== exp) show(next);
        else renderHead();
      }
      return true;
    } catch (err) {
      showBanner(err, "decision on " + exp + " not saved");
      return false;
    } finally {
      state.sending = false;
      document.body.classList.remove("sending");
    }
  }

  function openReject(target) {
    const exp = target && target.experiment;
    if (!exp && !state.current) return;
    state.rejecting = exp ? { experiment: exp } : null;
    $("reject-id").textContent = exp
      ? exp + " (all " + state.groups.get(exp).ids.length + " jumps)"
      : state.current;
    $("reason-error").hidden = true;
    $("reject-form").hidden = false;
    $("reason").value = "";
    $("reason").focus();
  }

  function closeReject() {
    state.rejecting = null;
    $("reject-form").hidden = true;
    $("reason-error").hidden = true;
    if (document.activeElement === $("reason")) $("reason").blur();
  }

  async function submitReject(event) {
    event.preventDefault();
    const reason = $("reason").value.trim();
    if (!reason) {
      $("reason-error").hidden = false;
      $("reason").focus();
      return;
    }
    const target = state.rejecting;
    const ok = target ? await decideExperiment(target.experiment, "rejected", reason) : await decide("rejected", reason);
    if (ok) closeReject();
  }

  function onKey(event) {
    if (event.ctrlKey || event.metaKey || event.altKey) return;
    const target = event.target;
    if (target && (target.tagName === "INPUT" || target.tagName === "TEXTAREA")) {
      if (event.key === "Escape") {
        event.preventDefault();
        closeReject();
      }
      return;
    }
    const key = event.key.toLowerCase();
    if (event.repeat && (key === "a" || key === "r")) return;
    if (key === "a") {
      event.preventDefault();
      decide("accepted", null);
    } else if (key === "r") {
      event.preventDefault();
      openReject(null);
    } else if (key === "n") {
      event.preventDefault();
      step(1);
    } else if (key === "p") {
      event.preventDefault();
      step(-1);
    } else if (key === "escape") {
      closeReject();
    }
  }

  function decodeHash() {
    const raw = location.hash.replace(/^#/, "");
    if (!raw) return null;
    try {
      return decodeURIComponent(raw);
    } catch (err) {
      return null;
    }
  }

  async function start() {
    $("accept").addEventListener("click", () => decide("accepted", null));
    $("reject").addEventListener("click", () => openReject(null));
    for (const b of $("filters").querySelectorAll("button")) b.addEventListener("click", () => setFilter(b.dataset.filter));
    $("next").addEventListener("click", () => step(1));
    $("prev").addEventListener("click", () => step(-1));
    $("reject-form").addEventListener("submit", submitReject);
    $("reject-cancel").addEventListener("click", closeReject);
    $("reason").addEventListener("input", () => {
      $("reason-error").hidden = true;
    });
    document.addEventListener("keydown", onKey);
    window.addEventListener("hashchange", () => {
      const id = decodeHash();
      if (id && id !== state.current) show(id);
    });
    try {
      await loadQueue();
    } catch (err) {
      showBanner(err, "loading the queue");
      $("progress").textContent = "queue not loaded";
      return;
    }
    const wanted = decodeHash();
    if (wanted) {
      show(wanted);
    } else if (state.order.length) {
      const first = state.order.find((id) => decisionOf(state.byId.get(id)) === "pending") || state.order[0];
      show(first);
    } else {
      $("jump-title").textContent = "No jumps in the warehouse yet";
      $("decided-note").textContent = "Run `hopstudy ingest` and `hopstudy jumps` first.";
    }
  }

  start();
})();
