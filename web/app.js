// The pilco-lab dashboard: every button is a REST call; live updates come over the session's
// WebSocket. Plain JavaScript, served by the service (no internet at run time).
"use strict";

const $ = (id) => document.getElementById(id);
const state = { sessions: [], sid: null, session: null, trials: [], jobs: [], config: {},
  ws: null, progress: null, frameTimer: null, clickMode: "seed", limitsFor: null,
  detected: null, forecast: null, forecastKey: null };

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
  if (!r.ok) {
    const e = new Error((data && data.detail) || `${r.status} ${r.statusText}`);
    e.status = r.status; e.data = data;
    throw e;
  }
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
    state.detected = null; state.replay = null; state.forecastKey = null;  // the other session's
    renderDetected();
    $("replay-panel").hidden = true;
    $("detect-status").textContent = "";
    tracker("click the block in the image to seed the tracker");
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
  await Promise.all([plots(), loadForecast()]);
}

// -- the camera ----------------------------------------------------------------------------
const EMPTY = document.getElementById("camera-empty").innerHTML;  // no session: what to do first

function cameraMessage(html) {
  const box = $("camera-empty");
  box.hidden = html === null;
  if (html !== null) box.innerHTML = html;
  $("camera").hidden = html !== null;
}

function startFrames() {
  clearInterval(state.frameTimer);
  const img = $("camera");
  const url = () => withToken(`/api/sessions/${state.sid}/camera/latest.jpg?t=${Date.now()}`);
  const sid = state.sid;
  let loading = false;  // one request at a time: a slow worker start is not asked again and again
  // fetched rather than set as the <img>'s src, so that a refusal's reason can be shown where
  // the image would be (all workers busy, a camera or port that does not open)
  const next = async () => {
    if (loading) return;
    loading = true;
    try {
      const r = await fetch(url());
      if (state.sid !== sid) return;
      if (!r.ok) {
        const d = await r.json().catch(() => ({}));
        cameraMessage(`<strong>No camera image.</strong><p>${escapeHtml(d.detail || r.statusText)}</p>`);
        return;
      }
      const old = img.src;
      img.src = URL.createObjectURL(await r.blob());
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
      cameraMessage(null);
    } catch (e) {
      cameraMessage(`<strong>No camera image.</strong><p>${escapeHtml(e.message)}</p>`);
    } finally { loading = false; }
  };
  cameraMessage("<strong>Starting the session's worker and camera…</strong>");
  next();
  state.frameTimer = setInterval(next, 700);
}

function escapeHtml(s) {
  return String(s).replace(/[&<>"']/g, (c) => ({ "&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;" })[c]);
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
  return { survey: b.survey, capture: b.capture, random: b.random_trial, learn: b.learn, test: b.test, stop: b.stop,
    cancel: b.cancel, resume: b.resume, transfer: b.transfer };
}

function render() {
  const s = state.session;
  if (s && s.tracker_seeded && $("tracker-status").textContent.startsWith("click the block")) {
    tracker("tracker seeded (click the block again to re-seed)");
  }
  if (!s) cameraMessage(EMPTY);
  $("detect").disabled = !s || !!s.job;
  $("session-info").textContent = s ? `${s.task.block}, setup ${s.task.setup}, seed ${s.seed}, ` +
    `${s.trials} trials${s.estop ? " — E-STOP" : ""}` : "";
  const why = reasons();
  const ids = ["capture", "survey", "random", "learn", "test", "stop", "cancel", "resume", "transfer"];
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

// -- the forecast of the next policy trial (server/forecast.py) ------------------------------
async function loadForecast() {
  const s = state.session;
  const el = $("forecast");
  if (!s || !state.trials.length || !s.start_state) {
    el.textContent = "forecast: after the random trial";
    el.className = "forecast";
    return;
  }
  const key = `${s.id}:${state.trials.length}:${state.jobs.length}`;
  if (s.job || key === state.forecastKey) return;  // the worker forecasts each trial itself
  state.forecastKey = key;
  try {
    state.forecast = await api("GET", `/api/sessions/${s.id}/forecast`);
  } catch (e) {
    state.forecast = null;
    el.textContent = `forecast: ${e.message}`;
    el.className = "forecast";
    return;
  }
  renderForecast(state.forecast, el);
}

function pct(p) { return p === null || p === undefined ? "unknown" : `${(100 * p).toFixed(p < 0.1 ? 1 : 0)}%`; }

function renderForecast(f, el) {
  const [lo, hi] = f.distance_interval_cm;
  const risky = f.max_collision_risk !== null && (f.collision_probability === null || f.collision_probability > f.max_collision_risk);
  el.className = "forecast" + (risky || (f.collision_probability || 0) > 0.1 ? " risky" : "");
  el.innerHTML = `<strong>next policy trial, forecast${f.pending ? " (the refused policy)" : ""}:</strong> ` +
    `distance at T <span id="fc-distance">${f.distance_cm.toFixed(2)}</span> cm (95%: ${lo.toFixed(2)}-${hi.toFixed(2)}), ` +
    `J = ${f.cost.toFixed(2)}, collision probability <span id="fc-collision">${pct(f.collision_probability)}</span>` +
    (f.collision_bounds ? ` (bounds ${pct(f.collision_bounds[0])}-${pct(f.collision_bounds[1])})` : "") +
    (f.risky_steps.length ? `; risky steps ${f.risky_steps.join(", ")}` : "") +
    (f.max_collision_risk !== null ? `; the real arm refuses above ${pct(f.max_collision_risk)}` : "");
}

/** A job; on the real arm a risky forecast is refused (409 with the forecast): ask first. */
async function runJob(body) {
  try {
    return await api("POST", `/api/sessions/${state.sid}/jobs`, body);
  } catch (e) {
    if (e.status !== 409 || !e.data || !e.data.forecast) throw e;
    const f = e.data.forecast;
    if (!window.confirm(`The forecast gives this trial a ${pct(f.collision_probability)} chance of ` +
      `hitting the tower (the limit is ${pct(f.max_collision_risk)}). Run it anyway?`)) throw e;
    log(`risk accepted: collision probability ${pct(f.collision_probability)}`, "error");
    return api("POST", `/api/sessions/${state.sid}/jobs`, { ...body, accept_risk: true });
  }
}

// -- obstacles found in the depth image ------------------------------------------------------
function renderDetected() {
  const list = $("obstacle-list"), body = list.querySelector("tbody");
  const d = state.detected;
  list.hidden = !d;
  $("overlay").querySelectorAll(".detected").forEach((n) => n.remove());
  if (!d) {
    if (state.sid !== null) api("PUT", `/api/sessions/${state.sid}/view3d/detected`, { centres: [] }).catch(() => {});
    return;
  }
  body.innerHTML = d.map((o, i) => `<tr data-i="${i}"><td><input type="checkbox" class="use" ${o.use ? "checked" : ""} aria-label="use block ${i + 1}"></td>
    <td>${i + 1}</td>${o.center.map((v, k) => `<td><input type="number" step="0.001" class="coord" data-k="${k}" value="${v.toFixed(4)}" aria-label="block ${i + 1} ${"xyz"[k]}"></td>`).join("")}</tr>`).join("");
  body.querySelectorAll("input").forEach((inp) => inp.addEventListener("change", (ev) => {
    const o = d[Number(ev.target.closest("tr").dataset.i)];
    if (ev.target.classList.contains("use")) o.use = ev.target.checked;
    else o.center[Number(ev.target.dataset.k)] = Number(ev.target.value);
    renderDetected();
  }));
  api("PUT", `/api/sessions/${state.sid}/view3d/detected`,  // drawn in the 3-D view too
    { centres: d.filter((o) => o.use).map((o) => o.center) }).catch(() => {});
  const svg = $("overlay"), NS = "http://www.w3.org/2000/svg";
  d.forEach((o, i) => {
    const g = document.createElementNS(NS, "g");
    g.setAttribute("class", "detected" + (o.use ? "" : " unused"));
    const c = document.createElementNS(NS, "circle");
    c.setAttribute("cx", o.pixel[0]); c.setAttribute("cy", o.pixel[1]); c.setAttribute("r", 9);
    const t = document.createElementNS(NS, "text");
    t.setAttribute("x", o.pixel[0] + 12); t.setAttribute("y", o.pixel[1] + 4);
    t.textContent = String(i + 1);
    g.append(c, t);
    svg.appendChild(g);
  });
}

function duration(s) {
  if (!Number.isFinite(s) || s < 0) return "";
  return s >= 90 ? `${Math.floor(s / 60)} min ${Math.round(s % 60)} s` : `${Math.round(s)} s`;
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
  } else if (p.phase === "ramp") {
    frac = (it + 0.5) / iters;
    text += ` iteration ${it + 1}: ramping to the start pose`;
  } else if (p.phase === "trial") {
    frac = (it + 0.5 + 0.5 * (p.step || 0) / (p.steps || 10)) / iters;
    text += ` iteration ${it + 1}: trial step ${p.step}/${p.steps || 10}`;
  } else if (p.phase === "model") {
    frac = it / iters;
    text += ` iteration ${it + 1}: fitting the GP model`;
  }
  const row = state.jobs.find((j) => j.id === p.job);
  if (row && row.started && frac > 0.03) {  // time left at the pace so far
    const zoned = /([zZ]|[+-]\d\d:\d\d)$/.test(row.started);
    const elapsed = (Date.now() - Date.parse(zoned ? row.started : row.started + "Z")) / 1000;
    text += ` — about ${duration(elapsed * (1 - frac) / frac)} left`;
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
  body.querySelectorAll("tr").forEach((tr) => tr.addEventListener("click", (ev) => {
    if (!ev.target.classList.contains("exclude")) openReplay(Number(tr.dataset.index));
  }));
  body.querySelectorAll(".exclude").forEach((box) => box.addEventListener("change", async (ev) => {
    const index = ev.target.closest("tr").dataset.index;
    try { await api("PATCH", `/api/sessions/${state.sid}/trials/${index}`, { excluded: ev.target.checked }); }
    catch (e) { log(`exclude: ${e.message}`, "error"); }
    refresh();
  }));
}

// -- replay: a trial step by step (its thumbnails, states and prediction; the 3-D view marks it)
async function openReplay(index) {
  const sid = state.sid;
  const [trial, preds] = await Promise.all([api("GET", `/api/sessions/${sid}/trials/${index}`),
    api("GET", `/api/sessions/${sid}/predictions`)]);
  state.replay = { sid, trial, pred: preds.find((p) => p.trial_index === index) || null };
  $("replay-panel").hidden = false;
  $("replay-trial").textContent = `${index} (${trial.kind})`;
  const slider = $("replay-step");
  slider.max = String(trial.states.length - 1);
  slider.value = "0";
  await showStep(0);
}

async function showStep(k) {
  const r = state.replay;
  if (!r) return;
  const { trial, pred } = r;
  $("replay-step").value = String(k);
  $("replay-label").textContent = `step ${k} of ${trial.states.length - 1}`;
  const x = trial.states[k];
  const fmt = (v) => v.map((a) => (a === null ? "lost" : a.toFixed(3))).join(", ");
  const lines = [`observed: ${x && x[0] !== null ? fmt(x) : "lost"} m`];
  if (pred && k >= 1 && k <= pred.means.length) {
    const m = pred.means[k - 1], S = pred.covs[k - 1];
    lines.push(`predicted: ${fmt(m)} m, ±2σ ${fmt([0, 1, 2].map((d) => 2 * Math.sqrt(S[d][d])))} m`);
    lines.push(`predicted cost E[c]: ${pred.costs[k - 1].toFixed(3)}`);
  }
  if (k >= 1 && trial.step_costs[k] !== null) lines.push(`observed cost: ${trial.step_costs[k].toFixed(3)}`);
  if (k >= 1 && k - 1 < trial.controls.length) lines.push(`command u_${k - 1}: ${trial.controls[k - 1].map((u) => u.toFixed(3)).join(", ")} ms`);
  $("replay-text").textContent = lines.join("\n");
  const img = $("replay-frame");
  try {
    const f = await fetch(withToken(`/api/sessions/${r.sid}/trials/${trial.index}/frames/${k}.jpg`));
    if (f.ok) {
      const old = img.src;
      img.src = URL.createObjectURL(await f.blob());
      if (old.startsWith("blob:")) URL.revokeObjectURL(old);
      img.hidden = false;
    } else img.hidden = true;
  } catch (e) { img.hidden = true; }
  api("PUT", `/api/sessions/${r.sid}/view3d/replay`, { trial: trial.index, step: k }).catch(() => {});
}

$("replay-step").addEventListener("input", (ev) => showStep(Number(ev.target.value)));
$("replay-prev").addEventListener("click", () => showStep(Math.max(0, Number($("replay-step").value) - 1)));
$("replay-next").addEventListener("click", () => showStep(Math.min(Number($("replay-step").max), Number($("replay-step").value) + 1)));

// -- plots ---------------------------------------------------------------------------------
async function plots() {
  const s = state.session, trials = state.trials;  // as they were when this redraw began
  if (!s) return;
  // learning curve: one point per learning iteration, error bars over its test runs
  const groups = [];
  for (const t of trials) {
    if (t.kind !== "test" || !groups.length) groups.push([]);
    if (t.distance_cm !== null) groups[groups.length - 1].push(t.distance_cm);
  }
  const mean = groups.map((g) => g.reduce((a, b) => a + b, 0) / Math.max(g.length, 1));
  const err = groups.map((g, i) => g.length > 1 ? Math.sqrt(g.reduce((a, b) => a + (b - mean[i]) ** 2, 0) / (g.length - 1)) : 0);
  Plot.draw($("plot-curve"), [{ x: groups.map((_, i) => i), y: mean, err, color: "#1e88e5", dots: true,
    label: "trial, with its test runs (mean ± std)", unit: "cm" }],
  { xlabel: "learning iteration", ylabel: "distance at T (cm)", integerX: true, yMin: 0,
    refs: [{ y: 1.0, label: "paper: about 1 cm", color: "#2e7d32" }] });
  const covered = trials.filter((t) => t.coverage !== null && t.coverage !== undefined);
  Plot.draw($("plot-coverage"), [{ x: covered.map((t) => t.index), y: covered.map((t) => 100 * t.coverage),
    color: "#00897b", dots: true, label: "policy trial", unit: "%" }],
  { xlabel: "trial", ylabel: "inside 95% (%)", integerX: true, yMin: 0,
    refs: [{ y: 95, label: "calibrated: 95%", color: "#2e7d32" }] });
  if (!trials.length) {  // nothing of another session's left on the plots
    for (const id of ["plot-j", "plot-x", "plot-y", "plot-z", "plot-cost"]) $(id).innerHTML = "";
    $("pred-caption").textContent = "predicted (mean ± 2σ, the model's noise included) and observed state, and cost per step";
    return;
  }
  const [policies, preds, models] = await Promise.all([api("GET", `/api/sessions/${s.id}/policies`),
    api("GET", `/api/sessions/${s.id}/predictions`), api("GET", `/api/sessions/${s.id}/models`)]);
  const last = policies[policies.length - 1];
  Plot.draw($("plot-j"), [{ x: last ? last.history.map((_, i) => i) : [], y: last ? last.history : [], color: "#6a1b9a",
    label: "J" }], { xlabel: "L-BFGS iteration", ylabel: "J (sum of E[c])", integerX: true });
  const pred = preds[preds.length - 1];
  const trial = pred ? await api("GET", `/api/sessions/${s.id}/trials/${pred.trial_index}`) :
    await api("GET", `/api/sessions/${s.id}/trials/${trials[trials.length - 1].index}`);
  $("pred-caption").textContent = `trial ${trial.index}: ` + (pred ? "predicted (mean ± 2σ) and observed" : "observed") +
    " block position per camera axis (m), and cost per step";
  const T = trial.states.length;
  const steps = [...Array(T).keys()];
  // the model the prediction was made with: its noise widens the band to the observed state's
  const model = pred && [...models].reverse().find((m) => m.trial_index <= pred.trial_index);
  const noise = model ? model.noise_std : [0, 0, 0];
  ["x", "y", "z"].forEach((axis, d) => {
    const series = [{ x: steps, y: trial.states.map((v) => v[d]), color: "#e65100", dots: true, cls: "observed",
      label: "observed", unit: "m" }];
    if (pred) {
      const m = [s.start_state[d], ...pred.means.map((v) => v[d])];
      const sd = [0.01, ...pred.covs.map((c) => Math.sqrt(c[d][d] + noise[d] ** 2))];
      series.unshift({ x: steps, y: m, lo: m.map((v, i) => v - 2 * sd[i]), hi: m.map((v, i) => v + 2 * sd[i]),
        color: "#1e88e5", cls: "predicted", label: "predicted", unit: "m" });
    }
    Plot.draw($(`plot-${axis}`), series, { xlabel: "step", ylabel: `${axis} (m, camera)`, integerX: true });
  });
  const observed = trial.step_costs.slice(1);  // the service's cost (server/cost_field.py)
  const cs = [{ x: steps.slice(1), y: observed, color: "#e65100", dots: true, label: "observed" }];
  if (pred) cs.unshift({ x: steps.slice(1), y: pred.costs, color: "#1e88e5", label: "predicted E[c]" });
  Plot.draw($("plot-cost"), cs, { xlabel: "step", ylabel: "cost c(x_t)", integerX: true, yMin: 0 });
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
    else if (m.kind === "job") {
      log(`job ${m.id ?? ""} ${m.status}${m.error ? ": " + m.error : ""}${m.job ? " " + m.job : ""}`, m.error ? "error" : "");
      if (m.error && m.error.startsWith("refused")) askRefused();
    }
    else if (m.kind === "estop") log(m.active ? "E-STOP" : "e-stop cleared", "error");
    else log(`${m.kind}`);
    if (m.kind === "job" && m.status !== "queued") state.progress = null;
    later();
  };
  ws.onclose = () => { if (state.ws === ws) setTimeout(() => state.sid === sid && connect(sid), 2000); };
}

/** A learning iteration the worker refused after its search: its policy waits (pending). */
async function askRefused() {
  let f;
  try { f = await api("GET", `/api/sessions/${state.sid}/forecast`); } catch (e) { return; }
  state.forecastKey = null;
  renderForecast(f, $("forecast"));
  if (f.pending && window.confirm(`The searched policy's forecast gives a ${pct(f.collision_probability)} ` +
    `chance of hitting the tower (the limit is ${pct(f.max_collision_risk)}). Run its trial anyway?`)) {
    act("learn", () => api("POST", `/api/sessions/${state.sid}/jobs`, { kind: "learn", iterations: 1, accept_risk: true }));
  }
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
      realtime: f.get("driver") === "sim" && f.get("realtime") === "on",
      episode: f.get("prior") === "paper" ? { kinematic_prior: 0 } : {} });
    state.obstacles = f.get("obstacles");
    log(`session ${s.id} created`);
    await loadSessions(s.id);
  });
});
$("session-select").addEventListener("change", (ev) => openSession(Number(ev.target.value)));
$("view3d-full").addEventListener("click", () => $("view3d").requestFullscreen().catch((e) => log(`full screen: ${e.message}`, "error")));
$("confirm-limits").addEventListener("click", () => act("confirm limits", async () => {
  const r = await api("POST", `/api/sessions/${state.sid}/limits/confirm`);
  log(`limits confirmed; the arm is at the start pose (${r.sent.map((u) => u.toFixed(3)).join(", ")} ms)`);
}));
$("target-mode").addEventListener("click", () => {
  state.clickMode = "target";
  tracker("click the block on the tower's top to measure the target");
});
$("survey").addEventListener("click", () => act("camera survey", async () => {
  const r = await api("POST", `/api/sessions/${state.sid}/camera/survey`);
  log(`camera surveyed at ${r.poses} poses: residual ${(100 * r.rms_residual_m).toFixed(1)} cm rms, ` +
    `${r.from_settings_deg.toFixed(1)} deg and ${(100 * r.from_settings_m).toFixed(1)} cm from the settings' pose`);
}));
$("capture").addEventListener("click", () => act("capture", async () => {
  let body = state.obstacles === "on" ? { obstacles: true } : state.obstacles === "off" ? { obstacles: false } : {};
  if (state.detected) body = { obstacles: state.detected.filter((o) => o.use).map((o) => o.center) };
  const r = await api("POST", `/api/sessions/${state.sid}/capture`, body);
  log(`start state and target captured (${r.obstacles.length} obstacles)`);
  state.detected = null;
  renderDetected();
}));
$("detect").addEventListener("click", () => act("detect tower", async () => {
  const r = await api("POST", `/api/sessions/${state.sid}/obstacles/detect`);
  state.detected = r.obstacles.map((o) => ({ ...o, use: true }));
  $("detect-status").textContent = `${r.obstacles.length} tower blocks found in frame ${r.frame}: ` +
    "untick or edit them, then capture";
  renderDetected();
}));
const job = runJob;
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
