// The pilco-lab dashboard: every button is a REST call; live updates come over the session's
// WebSocket. Plain JavaScript, served by the service (no internet at run time).
"use strict";

const $ = (id) => document.getElementById(id);
const state = { sessions: [], sid: null, session: null, trials: [], jobs: [], config: {},
  ws: null, progress: null, frameTimer: null, clickMode: "seed", limitsFor: null };

// A service bound off loopback needs its bearer token: asked once, kept for the tab
// (sessionStorage), sent on every fetch (header) and on images and the WebSocket (?token=).
const TOKEN_KEY = "pilco-lab-token";
const token = () => sessionStorage.getItem(TOKEN_KEY);

function askToken(again) {
  const t = window.prompt(again ? "That token was refused. The service's access token:"
    : "This service needs its access token (printed by pilco-lab serve at start-up):");
  if (t) sessionStorage.setItem(TOKEN_KEY, t.trim());
  return Boolean(t);
}

function withToken(url) {
  const t = token();
  return t ? `${url}${url.includes("?") ? "&" : "?"}token=${encodeURIComponent(t)}` : url;
}

async function api(method, path, body, retried) {
  const headers = body ? { "Content-Type": "application/json" } : {};
  if (token()) headers.Authorization = `Bearer ${token()}`;
  const r = await fetch(path, { method, headers, body: body ? JSON.stringify(body) : undefined });
  if (r.status === 401 && !retried && askToken(Boolean(token()))) {
    return api(method, path, body, true);
  }
  const text = await r.text();
  const data = text ? JSON.parse(text) : null;
  if (!r.ok) throw new Error((data && data.detail) || `${r.status} ${r.statusText}`);
  return data;
}

function log(text, cls) {
  const li = document.createElement("li");
  li.textContent = `${new Date().toLocaleTimeString()}  ${text}`;
  if (cls) li.className = cls;
  $("log").prepend(li);
  while ($("log").children.length > 200) $("log").lastChild.remove();
}

function tracker(text, cls) {
  const s = $("tracker-status");
  s.textContent = text;
  s.className = "status" + (cls ? " " + cls : "");
}

// -- sessions ------------------------------------------------------------------------------
async function loadSessions(select) {
  state.sessions = await api("GET", "/api/sessions");
  const sel = $("session-select");
  sel.innerHTML = state.sessions.map((s) =>
    `<option value="${s.id}">#${s.id} ${s.task.block} setup ${s.task.setup}${s.name ? " " + s.name : ""}</option>`).join("");
  if (select !== undefined) sel.value = String(select);
  else if (state.sid !== null) sel.value = String(state.sid);
  if (sel.value) await openSession(Number(sel.value));
}

async function openSession(sid) {
  if (state.sid !== sid) {
    state.sid = sid;
    $("overlay").innerHTML = "";
    connect(sid);
    startFrames();
  }
  await refresh();
}

async function refresh() {
  if (state.sid === null) return render();
  const sid = state.sid;
  [state.session, state.trials, state.jobs] = await Promise.all([
    api("GET", `/api/sessions/${sid}`), api("GET", `/api/sessions/${sid}/trials`),
    api("GET", `/api/sessions/${sid}/jobs`)]);
  render();
  await plots();
}

// -- the camera ----------------------------------------------------------------------------
function startFrames() {
  clearInterval(state.frameTimer);
  const img = $("camera");
  const next = () => { img.src = withToken(`/api/sessions/${state.sid}/camera/latest.jpg?t=${Date.now()}`); };
  next();
  state.frameTimer = setInterval(next, 700);
}

$("camera").addEventListener("click", async (ev) => {
  if (state.sid === null) return;
  const img = ev.currentTarget, rect = img.getBoundingClientRect();
  const u = Math.round(((ev.clientX - rect.left) / rect.width) * (img.naturalWidth || 640));
  const v = Math.round(((ev.clientY - rect.top) / rect.height) * (img.naturalHeight || 480));
  if (state.clickMode === "target") {
    state.clickMode = "seed";
    try {
      const r = await api("POST", `/api/sessions/${state.sid}/target`, { u, v });
      tracker(`target measured: (${r.target.map((p) => p.toFixed(3)).join(", ")}) m; now put the block in the gripper and click it`);
      log(`target measured at (${u}, ${v})`);
    } catch (e) {
      tracker(`target not measured: ${e.message}`, "error");
    }
    return refresh();
  }
  try {
    const r = await api("POST", `/api/sessions/${state.sid}/tracker/seed`, { u, v });
    drawOutline(r.outline, r.pixel);
    tracker(`tracking: ${r.pixels} pixels, centre (${r.position.map((p) => p.toFixed(3)).join(", ")}) m`);
    log(`tracker seeded at (${u}, ${v})`);
  } catch (e) {
    tracker(`not seeded: ${e.message}`, "error");
  }
  refresh();
});

function drawOutline(outline, pixel) {
  const svg = $("overlay");
  svg.innerHTML = "";
  if (outline && outline.length) {
    const poly = document.createElementNS("http://www.w3.org/2000/svg", "polygon");
    poly.setAttribute("points", outline.map((p) => p.join(",")).join(" "));
    poly.setAttribute("id", "outline");
    svg.appendChild(poly);
  }
  if (pixel) {
    const c = document.createElementNS("http://www.w3.org/2000/svg", "circle");
    c.setAttribute("cx", pixel[0]); c.setAttribute("cy", pixel[1]); c.setAttribute("r", 4);
    c.setAttribute("id", "centre");
    svg.appendChild(c);
  }
}

// -- controls: enabled only when the API would accept them, with the reason shown ------------
// Why each button is disabled: the service's own rules (server/rules.py), sent with the session.
function reasons() {
  const s = state.session;
  if (!s) return { all: "create or open a session" };
  const b = s.blocked;
  return { capture: b.capture, random: b.random_trial, learn: b.learn, test: b.test, stop: b.stop,
    cancel: b.cancel, resume: b.resume, transfer: b.transfer };
}

function render() {
  const s = state.session;
  if (s && s.tracker_seeded && $("tracker-status").textContent.startsWith("click the block")) {
    tracker("tracker seeded (click the block again to re-seed)");
  }
  $("session-info").textContent = s ? `${s.task.block}, setup ${s.task.setup}, seed ${s.seed}, ` +
    `${s.trials} trials${s.estop ? " — E-STOP" : ""}` : "";
  const why = reasons();
  const ids = ["capture", "random", "learn", "test", "stop", "cancel", "resume", "transfer"];
  const shown = [];
  for (const id of ids) {
    const r = why.all || why[id];
    $(id).disabled = !!r;
    $(id).title = r || "";
    if (r && !["stop", "cancel", "resume", "transfer"].includes(id)) shown.push(r);
  }
  $("reason").textContent = shown.length ? `why buttons are disabled: ${shown[0]}` : "";
  const real = !!s && s.driver === "lynx";
  $("target-mode").hidden = !real;
  $("limits-panel").hidden = !(real && !s.limits_confirmed);
  if (real && !s.limits_confirmed && state.limitsFor !== s.id) showLimits(s.id);
  $("estop").disabled = !s;
  $("estop-clear").hidden = !(s && s.estop);
  const exp = $("export");
  exp.classList.toggle("disabled", !s);
  exp.href = s ? `/api/sessions/${s.id}/export` : "#";
  renderProgress();
  renderTrials();
}

async function showLimits(sid) {
  state.limitsFor = sid;
  let l;
  try { l = await api("GET", `/api/sessions/${sid}/limits`); } catch (e) {
    state.limitsFor = null;  // asked again at the next refresh
    $("limits-text").textContent = `limits not loaded: ${e.message}`;
    return;
  }
  const hw = l.hardware || {}, lim = l.servo_limits, cal = hw.calibration || {};
  $("limits-text").textContent = [
    `pulse widths ${lim.u_min}-${lim.u_max} ms, at most ${lim.max_step} ms per command`,
    `rest pose ${l.rest_pulses_ms.join(", ")} ms -> start pose ${l.start_pulses_ms.map((u) => u.toFixed(3)).join(", ")} ms`,
    `SSC-32 on ${hw.serial} at ${hw.baud} baud, camera ${hw.camera}`,
    `channels ${(cal.channels || []).join(", ")} (base, shoulder, elbow, wrist), gripper ${cal.gripper_channel}`,
    `centre offsets ${(cal.centre_offsets_us || []).join(", ")} us, directions ${(cal.directions || []).join(", ")}`,
  ].join("\n");
}

function renderProgress() {
  const p = state.progress, job = state.session && state.session.job;
  if (!job || !p) {
    $("progress-bar").style.width = "0";
    $("progress-text").textContent = job ? `job ${job.id} (${job.kind}) ${job.status}` : "no job running";
    return;
  }
  let frac = 0, text = `job ${p.job} (${p.kind})`;
  const iters = p.iterations || 1, it = p.iteration || 0;
  if (p.phase === "policy") {
    const k = p.optimisation_iteration || 0;
    frac = (it + 0.5 * Math.min(k / 150, 1)) / iters;
    text += ` iteration ${it + 1}: policy search, L-BFGS iteration ${k}, J = ${p.J !== undefined ? p.J.toFixed(3) : "-"}`;
  } else if (p.phase === "trial") {
    frac = (it + 0.5 + 0.5 * (p.step || 0) / (p.steps || 10)) / iters;
    text += ` iteration ${it + 1}: trial step ${p.step}/${p.steps || 10}`;
  } else if (p.phase === "model") {
    frac = it / iters;
    text += ` iteration ${it + 1}: fitting the GP model`;
  }
  $("progress-bar").style.width = `${Math.round(100 * Math.min(frac, 1))}%`;
  $("progress-text").textContent = text;
  if (p.phase === "trial") {
    if (p.tracked === false) tracker(`TRACKING LOST: ${p.lost_reason}`, "lost");
    else tracker(`tracking (trial step ${p.step})`);
  }
}

function renderTrials() {
  const body = $("trials").querySelector("tbody");
  body.innerHTML = state.trials.map((t) => `<tr data-index="${t.index}" class="trial-row">
    <td>${t.index}</td><td>${t.kind}${t.complete ? "" : " (stopped)"}</td>
    <td>${t.distance_cm === null ? "-" : t.distance_cm.toFixed(2)}</td>
    <td>${t.collisions ?? "-"}</td><td>${t.deposit === null ? "-" : t.deposit ? "yes" : "no"}</td>
    <td>${t.predicted_cost === null ? "-" : t.predicted_cost.toFixed(2)} / ${t.cost === null ? "-" : t.cost.toFixed(2)}</td>
    <td><input type="checkbox" class="exclude" ${t.excluded ? "checked" : ""} aria-label="exclude trial ${t.index}"></td></tr>`).join("");
  body.querySelectorAll(".exclude").forEach((box) => box.addEventListener("change", async (ev) => {
    const index = ev.target.closest("tr").dataset.index;
    try { await api("PATCH", `/api/sessions/${state.sid}/trials/${index}`, { excluded: ev.target.checked }); }
    catch (e) { log(`exclude: ${e.message}`, "error"); }
    refresh();
  }));
}

// -- plots ---------------------------------------------------------------------------------
async function plots() {
  const s = state.session;
  if (!s) return;
  // learning curve: one point per learning iteration, error bars over its test runs
  const groups = [];
  for (const t of state.trials) {
    if (t.kind !== "test" || !groups.length) groups.push([]);
    if (t.distance_cm !== null) groups[groups.length - 1].push(t.distance_cm);
  }
  const mean = groups.map((g) => g.reduce((a, b) => a + b, 0) / Math.max(g.length, 1));
  const err = groups.map((g, i) => g.length > 1 ? Math.sqrt(g.reduce((a, b) => a + (b - mean[i]) ** 2, 0) / (g.length - 1)) : 0);
  Plot.draw($("plot-curve"), [{ x: groups.map((_, i) => i), y: mean, err, color: "#1e88e5", dots: true }]);
  if (!state.trials.length) return;
  const [policies, preds] = await Promise.all([api("GET", `/api/sessions/${s.id}/policies`),
    api("GET", `/api/sessions/${s.id}/predictions`)]);
  const last = policies[policies.length - 1];
  Plot.draw($("plot-j"), [{ x: last ? last.history.map((_, i) => i) : [], y: last ? last.history : [], color: "#6a1b9a" }]);
  const pred = preds[preds.length - 1];
  const trial = pred ? await api("GET", `/api/sessions/${s.id}/trials/${pred.trial_index}`) :
    await api("GET", `/api/sessions/${s.id}/trials/${state.trials[state.trials.length - 1].index}`);
  $("pred-caption").textContent = `trial ${trial.index}: ` + (pred ? "predicted (mean ± 2σ) and observed" : "observed") +
    " block position per camera axis (m), and cost per step";
  const T = trial.states.length;
  const steps = [...Array(T).keys()];
  ["x", "y", "z"].forEach((axis, d) => {
    const series = [{ x: steps, y: trial.states.map((v) => v[d]), color: "#e65100", dots: true, cls: "observed" }];
    if (pred) {
      const m = [s.start_state[d], ...pred.means.map((v) => v[d])];
      const sd = [0.01, ...pred.covs.map((c) => Math.sqrt(c[d][d]))];
      series.unshift({ x: steps, y: m, lo: m.map((v, i) => v - 2 * sd[i]), hi: m.map((v, i) => v + 2 * sd[i]), color: "#1e88e5", cls: "predicted" });
    }
    Plot.draw($(`plot-${axis}`), series);
  });
  const observed = trial.step_costs.slice(1);  // the service's cost (server/cost_field.py)
  const cs = [{ x: steps.slice(1), y: observed, color: "#e65100", dots: true }];
  if (pred) cs.unshift({ x: steps.slice(1), y: pred.costs, color: "#1e88e5" });
  Plot.draw($("plot-cost"), cs);
}

// -- live updates --------------------------------------------------------------------------
function connect(sid) {
  if (state.ws) state.ws.close();
  const ws = new WebSocket(withToken(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/api/sessions/${sid}/ws`));
  state.ws = ws;
  let timer = null;
  const later = () => { clearTimeout(timer); timer = setTimeout(refresh, 150); };
  ws.onmessage = (ev) => {
    const m = JSON.parse(ev.data);
    if (m.type === "progress") {
      state.progress = m;
      if (state.session && !state.session.job) later();
      renderProgress();
      return;
    }
    if (m.kind === "trial") {  // the real arm knows no true distance, collisions or deposit
      const known = m.distance_cm !== null && m.distance_cm !== undefined;
      log(`trial ${m.index} (${m.trial_kind})` + (known ? `: ${m.distance_cm.toFixed(2)} cm, ` +
        `collisions ${m.collisions}, deposit ${m.deposit}` : ": tracked only (no ground truth)"));
    }
    else if (m.kind === "job") log(`job ${m.id ?? ""} ${m.status}${m.error ? ": " + m.error : ""}${m.job ? " " + m.job : ""}`, m.error ? "error" : "");
    else if (m.kind === "estop") log(m.active ? "E-STOP" : "e-stop cleared", "error");
    else log(`${m.kind}`);
    if (m.kind === "job" && m.status !== "queued") state.progress = null;
    later();
  };
  ws.onclose = () => { if (state.ws === ws) setTimeout(() => state.sid === sid && connect(sid), 2000); };
}

// -- buttons -------------------------------------------------------------------------------
async function act(what, fn) {
  try { await fn(); } catch (e) { log(`${what}: ${e.message}`, "error"); $("reason").textContent = `${what}: ${e.message}`; }
  await refresh();
}

$("create-form").addEventListener("submit", (ev) => {
  ev.preventDefault();
  const f = new FormData(ev.target);
  act("create", async () => {
    const s = await api("POST", "/api/sessions", { driver: f.get("driver"),
      task: { block: f.get("block"), setup: Number(f.get("setup")) }, seed: Number(f.get("seed")),
      realtime: f.get("driver") === "sim" && f.get("realtime") === "on" });
    state.obstacles = f.get("obstacles");
    log(`session ${s.id} created`);
    await loadSessions(s.id);
  });
});
$("session-select").addEventListener("change", (ev) => openSession(Number(ev.target.value)));
$("confirm-limits").addEventListener("click", () => act("confirm limits", async () => {
  const r = await api("POST", `/api/sessions/${state.sid}/limits/confirm`);
  log(`limits confirmed; the arm is at the start pose (${r.sent.map((u) => u.toFixed(3)).join(", ")} ms)`);
}));
$("target-mode").addEventListener("click", () => {
  state.clickMode = "target";
  tracker("click the block on the tower's top to measure the target");
});
$("capture").addEventListener("click", () => act("capture", async () => {
  const body = state.obstacles === "on" ? { obstacles: true } : state.obstacles === "off" ? { obstacles: false } : {};
  const r = await api("POST", `/api/sessions/${state.sid}/capture`, body);
  log(`start state and target captured (${r.obstacles.length} obstacles)`);
}));
const job = (body) => api("POST", `/api/sessions/${state.sid}/jobs`, body);
$("random").addEventListener("click", () => act("random trial", () => job({ kind: "random_trial" })));
$("learn").addEventListener("click", () => act("learn", () => job({ kind: "learn", iterations: Number($("learn-n").value) })));
$("test").addEventListener("click", () => act("test", () => job({ kind: "test", runs: Number($("test-n").value) })));
$("stop").addEventListener("click", () => act("stop", () => api("POST", `/api/sessions/${state.sid}/stop`)));
$("cancel").addEventListener("click", () => act("cancel", () => api("POST", `/api/jobs/${state.session.job.id}/cancel`)));
$("resume").addEventListener("click", () => act("resume", () => api("POST", `/api/sessions/${state.sid}/resume`)));
$("estop").addEventListener("click", () => act("e-stop", () => api("POST", `/api/sessions/${state.sid}/estop`)));
$("estop-clear").addEventListener("click", () => act("clear e-stop", () => api("POST", `/api/sessions/${state.sid}/estop/clear`)));
$("transfer").addEventListener("click", () => act("transfer", async () => {
  const s = await api("POST", `/api/sessions/${state.sid}/transfer`, {});
  log(`session ${s.id} for ${s.task.block} created from session ${state.sid}`);
  await loadSessions(s.id);
}));

// -- start ---------------------------------------------------------------------------------
(async () => {
  try {
    state.config = await api("GET", "/api/config");
    if (state.config.token_required && !token()) askToken(false);
    if (state.config.viser_port) $("view3d").src = `${location.protocol}//${location.hostname}:${state.config.viser_port}/`;
    await loadSessions();
  } catch (e) { log(e.message, "error"); }
  render();
  setInterval(() => state.sid !== null && refresh(), 5000);
})();
