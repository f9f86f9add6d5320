// The page of `piezoctl serve`: a uPlot scope of the min/max stream, the loop's state,
// the parameters, start/stop and the run's metrics. No build step; uPlot is vendored.
"use strict";
(function () {
  const $ = (id) => document.getElementById(id);
  const MAXPTS = 400000;           // points kept per signal (oldest dropped)
  const RENDER_MS = 50;            // the 20 Hz view rate
  const SIG = {                    // stream signal -> [display factor, unit]
    r: [1e6, "µm"], y: [1e6, "µm"], e: [1e6, "µm"], u: [1, "V"], Q: [1e6, "µC"], Qdot: [1e6, "µA"],
  };
  const pz = window.pz = {         // read by the browser test (tests/serve/test_browser.py)
    t0: performance.now(), frames: 0, draws: 0, run: null, state: null, latency: [],
    firstStateMs: null, points: 0, lastT: null, trigger: null, params: null,
  };
  let token = "";
  let lease = null;
  let paused = false, dirty = false;
  let view = null;                 // [min, max] while paused/zoomed
  let trig = {mode: "off", fired: false, t: null, prev: null};
  let faultMask = 0xff | 0x9000;
  const data = {t: [], r: [], y: [], e: [], u: [], Q: [], Qdot: []};

  // --- token from the address (#token=...), never sent to the server in the URL ----------
  const m = /token=([^&]+)/.exec(location.hash);
  if (m) { token = decodeURIComponent(m[1]); $("token").value = token; }
  $("token").addEventListener("change", () => { token = $("token").value.trim(); });

  function say(text, ok) {
    const el = $("message"); el.textContent = text; el.className = ok ? "ok" : "error";
  }

  async function api(method, path, body) {
    const h = {"Content-Type": "application/json"};
    if (token) h["Authorization"] = "Bearer " + token;
    if (lease) h["X-Piezoctl-Lease"] = lease;
    const r = await fetch(path, {method, headers: h,
      body: body === undefined ? undefined : JSON.stringify(body)});
    let j = null;
    try { j = await r.json(); } catch (e) { j = {error: r.statusText}; }
    if (!r.ok) { const err = new Error(j.error || r.statusText); err.code = j.code; throw err; }
    return j;
  }

  // --- plots ---------------------------------------------------------------------------
  const sync = uPlot.sync("pz");
  function cursorOpts() {
    return {
      sync: {key: sync.key},
      drag: {x: true, y: false, setScale: true},
      bind: {
        mousedown: (u, targ, handler) => (e) => { if (!e.shiftKey) handler(e); return null; },
        dblclick: () => () => { follow(); return null; },
      },
    };
  }
  const width = () => Math.max(400, $("scope").clientWidth - 20);
  const hooks = {setSelect: [(u) => { if (u.select.width > 2) { paused = true; showPause(); } }],
                 setScale: [(u, key) => { if (key === "x" && paused) {
                   view = [u.scales.x.min, u.scales.x.max]; others(u, view); } }]};
  const plots = [];
  function others(src, v) {
    for (const p of plots) if (p !== src && (p.scales.x.min !== v[0] || p.scales.x.max !== v[1]))
      p.setScale("x", {min: v[0], max: v[1]});
  }
  const pos = new uPlot({
    title: "tip y, reference r, error e = r − y [µm]", width: width(), height: 260,
    scales: {x: {time: false}}, cursor: cursorOpts(), hooks,
    series: [{label: "t [s]"}, {label: "r", stroke: "#888", width: 1},
             {label: "y", stroke: "#1f5fbf", width: 1.2}, {label: "e", stroke: "#c0392b", width: 1}],
    // an empty right axis as wide as the other plot's two: both time axes line up
    axes: [{label: "t [s]"}, {label: "µm", size: 60},
           {side: 1, size: 180, values: () => [], grid: {show: false}, ticks: {show: false}}],
  }, [[], [], [], []], $("plot-pos"));
  const drive = new uPlot({
    title: "command u [V], charge Q [µC], current dQ/dt [µA]", width: width(), height: 220,
    scales: {x: {time: false}, V: {}, uC: {}, uA: {}}, cursor: cursorOpts(), hooks,
    series: [{label: "t [s]"}, {label: "u [V]", stroke: "#27853b", width: 1.2, scale: "V"},
             {label: "Q [µC]", stroke: "#8e44ad", width: 1, scale: "uC"},
             {label: "dQ/dt [µA]", stroke: "#d68910", width: 1, scale: "uA"}],
    axes: [{label: "t [s]"}, {scale: "V", label: "V", size: 60},
           {scale: "uC", side: 1, label: "µC", size: 60, grid: {show: false}},
           {scale: "uA", side: 1, label: "µA", size: 60, grid: {show: false}}],
  }, [[], [], [], []], $("plot-drive"));
  plots.push(pos, drive);
  window.addEventListener("resize", () => plots.forEach((p) => p.setSize({width: width(),
    height: p.height})));

  // wheel: zoom around the cursor; shift+drag: pan
  for (const p of plots) {
    p.over.addEventListener("wheel", (e) => {
      e.preventDefault();
      const [a, b] = [p.scales.x.min, p.scales.x.max];
      const at = p.posToVal(e.offsetX, "x");
      const f = e.deltaY < 0 ? 0.8 : 1.25;
      setView([at - (at - a) * f, at + (b - at) * f]);
    }, {passive: false});
    p.over.addEventListener("mousedown", (e) => {
      if (!e.shiftKey) return;
      const x0 = e.clientX, [a, b] = [p.scales.x.min, p.scales.x.max];
      const per = (b - a) / p.over.clientWidth;
      const move = (ev) => setView([a - (ev.clientX - x0) * per, b - (ev.clientX - x0) * per]);
      const up = () => { document.removeEventListener("mousemove", move);
                         document.removeEventListener("mouseup", up); };
      document.addEventListener("mousemove", move); document.addEventListener("mouseup", up);
    });
  }
  function setView(v) {
    paused = true; showPause(); view = v;
    draw(v[0], v[1]);
  }
  function lowerBound(a, x) {      // first index with a[i] >= x (a sorted)
    let lo = 0, hi = a.length;
    while (lo < hi) { const mid = (lo + hi) >> 1; if (a[mid] < x) lo = mid + 1; else hi = mid; }
    return lo;
  }
  // hand uPlot the points of [lo - w, hi + w] only (w = hi - lo): a frame costs what the
  // window shows, not what the page keeps
  function draw(lo, hi) {
    if (hi <= lo) hi = lo + 1e-3;
    const w = hi - lo, i0 = Math.max(0, lowerBound(data.t, lo - w) - 1),
      i1 = Math.min(data.t.length, lowerBound(data.t, hi + w) + 1);
    const sl = (a) => a.slice(i0, i1);
    pos.setData([sl(data.t), sl(data.r), sl(data.y), sl(data.e)], false);
    drive.setData([sl(data.t), sl(data.u), sl(data.Q), sl(data.Qdot)], false);
    for (const p of plots) p.setScale("x", {min: lo, max: hi});
  }
  function showPause() { $("pause").textContent = paused ? "Resume" : "Pause"; }
  function follow() { paused = false; view = null; showPause(); dirty = true; }
  $("pause").onclick = () => { if (paused) follow(); else { paused = true; showPause();
    view = [pos.scales.x.min, pos.scales.x.max]; } };
  $("follow").onclick = follow;
  const span = () => (view ? view[1] - view[0] : (parseFloat($("window").value) || 1));
  $("pan-left").onclick = () => { const v = view || [pos.scales.x.min, pos.scales.x.max];
    const d = (v[1] - v[0]) / 2; setView([v[0] - d, v[1] - d]); };
  $("pan-right").onclick = () => { const v = view || [pos.scales.x.min, pos.scales.x.max];
    const d = (v[1] - v[0]) / 2; setView([v[0] + d, v[1] + d]); };
  $("zoom-in").onclick = () => { const v = view || [pos.scales.x.min, pos.scales.x.max];
    const c = (v[0] + v[1]) / 2, h = (v[1] - v[0]) / 4; setView([c - h, c + h]); };
  $("zoom-out").onclick = () => { const v = view || [pos.scales.x.min, pos.scales.x.max];
    const c = (v[0] + v[1]) / 2, h = (v[1] - v[0]); setView([c - h, c + h]); };
  $("window").onchange = () => { dirty = true; schedule(); };

  // --- trigger -------------------------------------------------------------------------
  function armTrigger() {
    trig = {mode: $("trig-mode").value, fired: false, t: null, prev: null};
    pz.trigger = null;
    const el = $("trig-state");
    el.textContent = trig.mode === "off" ? "" : "armed"; el.className = trig.mode === "off" ? "" : "armed";
    if (trig.mode !== "off") follow();
  }
  ["trig-mode", "trig-signal", "trig-edge", "trig-level"].forEach((id) => { $(id).onchange = armTrigger; });
  function fire(t, why) {
    trig.fired = true; trig.t = t; pz.trigger = {t, why};
    const el = $("trig-state"); el.textContent = "triggered at t = " + t.toFixed(4) + " s (" + why + ")";
    el.className = "fired";
  }
  function checkTrigger(f) {
    if (trig.mode === "off" || trig.fired) return;
    if (trig.mode === "fault") {
      for (let i = 0; i < f.status.length; i++)
        if (f.status[i] & faultMask) { fire(f.t[i], "status 0x" + f.status[i].toString(16)); return; }
      return;
    }
    const s = $("trig-signal").value, lvl = parseFloat($("trig-level").value) || 0;
    const rising = $("trig-edge").value === "rising", k = SIG[s][0], v = f[s];
    for (let i = 0; i < v.length; i++) {
      if (v[i] === null) continue;
      const x = v[i] * k;
      if (trig.prev !== null && (rising ? trig.prev < lvl && x >= lvl : trig.prev > lvl && x <= lvl)) {
        fire(f.t[i], s + (rising ? " ↑ " : " ↓ ") + lvl); return;
      }
      trig.prev = x;
    }
  }

  // --- the stream ----------------------------------------------------------------------
  function onFrame(f) {
    if (f.run !== pz.run) {        // a new run: a new trace
      for (const k in data) data[k] = [];
      pz.run = f.run; trig.prev = null;
    }
    data.t.push(...f.t);
    for (const s in SIG) { const k = SIG[s][0]; data[s].push(...f[s].map((v) => v === null ? null : v * k)); }
    if (data.t.length > MAXPTS) for (const k in data) data[k].splice(0, data.t.length - MAXPTS / 2);
    pz.frames++; pz.points = data.t.length; pz.lastT = f.t[f.t.length - 1];
    pz.lastFlushed = f.flushed_at;
    checkTrigger(f);
    dirty = true;
    schedule();
  }
  // a frame is drawn at the next animation frame after it came, at most every RENDER_MS
  let scheduled = false, lastDraw = 0;
  function schedule() {
    if (scheduled) return;
    scheduled = true;
    const wait = Math.max(0, RENDER_MS * 0.8 - (performance.now() - lastDraw));
    setTimeout(() => requestAnimationFrame(() => { scheduled = false; lastDraw = performance.now(); render(); }), wait);
  }
  function render() {
    if (!dirty || data.t.length === 0) return;
    dirty = false;
    if (paused) return;
    const tmax = data.t[data.t.length - 1];
    let lo, hi;
    if (trig.fired) {              // centre the trigger; freeze once the half after it came
      const w = span(); lo = trig.t - w / 2; hi = trig.t + w / 2;
      if (tmax >= hi || ["completed", "stopped", "faulted"].includes(pz.state)) {
        paused = true; view = [lo, hi]; showPause();
      }
    } else {
      const w = parseFloat($("window").value);
      lo = w > 0 ? tmax - w : data.t[0]; hi = tmax;
    }
    draw(lo, hi);
    pz.draws++;
    if (pz.lastFlushed) {          // sample handed over by the loop's recorder -> drawn
      pz.latency.push(Date.now() / 1000 - pz.lastFlushed);
      if (pz.latency.length > 400) pz.latency.shift();
    }
  }
  setInterval(() => { if (dirty) schedule(); }, 250);   // a window or pause change

  let ws = null;
  function connectStream() {
    const q = token ? "?token=" + encodeURIComponent(token) : "";
    ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/api/stream" + q);
    ws.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.type === "frame") onFrame(msg);
      else if (msg.type === "state") showState(msg);
    };
    ws.onclose = () => setTimeout(connectStream, 1000);
  }
  setInterval(() => { if (ws && ws.readyState === 1) ws.send('{"type":"ping"}'); }, 10000);

  // --- state, metrics ------------------------------------------------------------------
  const fmt = (v, d) => (v === null || v === undefined ? "–" : (typeof v === "number" ? +v.toPrecision(d || 4) : v));
  function showState(st) {
    if (pz.firstStateMs === null) pz.firstStateMs = performance.now() - pz.t0;
    pz.state = st.state; pz.lastStateMsg = st;
    if (st.fault_mask) faultMask = st.fault_mask;
    $("exp").textContent = st.experiment + " · " + st.transport + " · " + st.clock;
    const box = $("status"); box.className = "state-" + st.state; box.dataset.state = st.state;
    let word = st.state;
    if (st.state === "stopped" && st.reason) word += ": " + st.reason +
      (st.ramped_to_0V === true ? ", output ramped to 0 V" : st.ramped_to_0V === false ? ", could not ramp to 0 V" : "");
    if (st.state === "completed" && st.verdict) word += " (" + st.verdict + ")";
    $("state-word").textContent = word;
    $("flags").innerHTML = "";
    for (const f of st.flags || []) { const s = document.createElement("span"); s.textContent = f; $("flags").appendChild(s); }
    const fe = $("fault");
    if (st.fault) { fe.hidden = false; fe.textContent = "fault: " + st.fault +
      (st.ramped_to_0V === true ? " · output ramped to 0 V" : st.ramped_to_0V === false ?
        " · could not ramp to 0 V: the amplifier's watchdog takes over" : ""); } else { fe.hidden = true; fe.textContent = ""; }
    if (st.state === "faulted" && trig.mode === "fault" && !trig.fired && st.t !== null) fire(st.t, "faulted");
    $("run-id").textContent = st.run ? "#" + st.run : "";
    const rows = [["samples", st.samples + " of " + st.planned], ["t", fmt(st.t) + " s"],
      ["missed samples", st.missed + " (longest gap " + st.longest_gap + ")"],
      ["saturated samples", st.saturated_samples], ["last command", fmt(st.output_V) + " V"],
      ["viewers", st.viewers], ["controlled by", st.controller ? st.controller.peer : "nobody"]];
    if (st.servo) rows.push(["servo (target)", (st.servo.state || "?") +  // its own SERVO_STATE
      (st.servo.link && st.servo.link !== "ok" ? " · link: " + st.servo.link : "")]);
    const mm = st.metrics || {};
    if (st.metrics) rows.push(["rms error", fmt(mm.rms_error_m * 1e6) + " µm"],
      ["peak |u|", fmt(mm.peak_abs_u_V) + " V"], ["loop rate", fmt(mm.loop_rate_hz, 3) + " Hz"],
      ["latency p99", fmt(mm.latency_p99_s * 1e6, 3) + " µs"], ["exit code", st.exit_code]);
    const tb = $("metric-table").tBodies[0]; tb.innerHTML = "";
    for (const [k, v] of rows) { const tr = tb.insertRow(); tr.insertCell().textContent = k; tr.insertCell().textContent = v; }
    $("verdict").textContent = st.verdict_line || (st.reason && st.state !== "running" ? st.reason : "");
    const dl = $("download");
    const ended = st.run && ["completed", "stopped", "faulted"].includes(st.state) &&
      st.exit_code !== null;  // a served target says faulted before its files are written
    dl.hidden = !ended;
    if (ended) dl.href = "/api/runs/" + st.run + "/log.parquet";
    const mine = lease !== null;
    $("start").disabled = !mine || ["running", "ramping", "starting"].includes(st.state);
    $("stop").disabled = !token || !["running", "ramping", "starting"].includes(st.state);
    $("apply").disabled = !mine;
    for (const b of document.querySelectorAll("button.learn"))
      b.disabled = !mine || st.state !== "running";
    $("controller").textContent = mine ? "you control the bench" : (st.controller ? "controlled by " + st.controller.peer : "");
  }

  // --- control -------------------------------------------------------------------------
  $("claim").onclick = async () => {
    token = $("token").value.trim();
    try { lease = (await api("POST", "/api/control/claim", {})).lease; say("you control the bench", true); }
    catch (e) { lease = null; say(e.message, false); }
    refresh();
  };
  setInterval(async () => {
    if (!lease) return;
    try { await api("POST", "/api/control/renew", {}); } catch (e) { lease = null; say(e.message, false); }
  }, 5000);
  $("start").onclick = async () => {
    try { const r = await api("POST", "/api/start", {}); say("run " + r.run + " started", true); armTriggerKeep(); }
    catch (e) { say(e.message, false); }
  };
  for (const act of ["freeze", "unfreeze", "reset"]) {
    $("learn-" + act).onclick = async () => {  // taken by the loop, read back from it
      try {
        const r = await api("POST", "/api/learning", {do: act});
        say("learning " + act + " at sample " + r.live.sample + ": " + r.learning.frozen +
            ", " + r.learning.updates + " updates", true);
      } catch (e) { say(e.message, false); }
    };
  }
  function armTriggerKeep() { if (trig.mode !== "off") armTrigger(); else follow(); }
  $("stop").onclick = async () => {
    try { await api("POST", "/api/stop", {wait: 0}); say("stop requested: the loop ramps to 0 V", true); }
    catch (e) { say(e.message, false); }
  };

  // --- parameters ----------------------------------------------------------------------
  function showParams(p) {
    pz.params = p;
    const tb = $("param-table").tBodies[0]; tb.innerHTML = "";
    for (const [k, v] of Object.entries(p.values)) {
      const tr = tb.insertRow(); tr.insertCell().textContent = k;
      const inp = document.createElement("input"); inp.value = v === null ? "" : String(v);
      inp.dataset.key = inp.id = "param-" + k; inp.dataset.key = k; inp.dataset.orig = inp.value;
      tr.insertCell().appendChild(inp);
      const rb = tr.insertCell(); rb.className = "readback"; rb.id = "readback-" + k;
      rb.textContent = v === null ? "" : String(v);
    }
  }
  function parseValue(s) {
    if (s === "true") return true; if (s === "false") return false;
    if (s.trim() !== "" && !isNaN(Number(s))) return Number(s);
    return s;
  }
  $("apply").onclick = async () => {
    const set = {};
    for (const inp of $("param-table").querySelectorAll("input"))
      if (inp.value !== inp.dataset.orig) set[inp.dataset.key] = parseValue(inp.value);
    if (!Object.keys(set).length) { say("nothing changed", true); return; }
    try {
      const p = await api("POST", "/api/params", {set});
      showParams(p);
      const lv = p.live;  // during a run: the sample the loop took it at, its own read-back
      say((lv ? "taken by the loop at sample " + lv.sample + ", read back: " : "set and read back: ") +
          Object.keys(set).map((k) => k + " = " + (lv ? lv.read_back[k] : p.values[k])).join(", "), true);
    } catch (e) { say(e.message, false); }
  };

  async function refresh() {
    try { showState(await api("GET", "/api/state")); } catch (e) { say(e.message, false); }
  }
  (async () => {
    await refresh();
    try { showParams(await api("GET", "/api/params")); } catch (e) { say(e.message, false); }
    connectStream();
  })();
})();
