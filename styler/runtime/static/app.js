// styler studio: plain JavaScript, no build step, no network beyond this server.
"use strict";

const $ = (id) => document.getElementById(id);
const FIELDS = ["gesture", "emotion", "blend", "intensity"];
const MAX_EVENTS = 200;
const performances = new Map(); // id -> {gesture, emotion, intensity}
let library = null;
let joints = [];
let checkSeq = 0;
let lastState = null;

// ---- helpers -------------------------------------------------------------------------------

async function api(method, path, body) {
  const init = { method, headers: {} };
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = JSON.stringify(body);
  }
  const response = await fetch(path, init);
  let doc = null;
  try {
    doc = await response.json();
  } catch (e) {
    doc = { error: `${response.status} ${response.statusText}` };
  }
  return { ok: response.ok, status: response.status, doc };
}

function el(tag, attrs = {}, ...children) {
  const node = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) {
    if (k === "class") node.className = v;
    else node.setAttribute(k, v);
  }
  for (const c of children) node.append(c instanceof Node ? c : String(c));
  return node;
}

const fmt = (x, digits = 3) => (x === null || x === undefined ? "—" : Number(x).toFixed(digits));

// ---- the choice ------------------------------------------------------------------------------

function choice() {
  const blend = $("blend").value.trim();
  return {
    gesture: $("gesture").value,
    emotion: blend || $("emotion").value,
    intensity: $("intensity").value.trim(),
  };
}

function query(c) {
  return new URLSearchParams({ gesture: c.gesture, emotion: c.emotion, intensity: c.intensity })
    .toString();
}

function clearErrors(prefixes = FIELDS) {
  for (const f of prefixes) {
    $(`${f}-error`).textContent = "";
    const control = $(f);
    if (control) control.removeAttribute("aria-invalid");
  }
}

// Show the server's message next to the control it is about.
function showError(doc, fallback) {
  let field = doc.field || fallback;
  if (field === "emotion" && $("blend").value.trim()) field = "blend";
  if (!FIELDS.includes(field)) field = fallback;
  $(`${field}-error`).textContent = doc.error || "error";
  const control = $(field);
  if (control) control.setAttribute("aria-invalid", "true");
}

let unknownGesture = null; // a gesture the address named that the library does not have

function fromUrl() {
  const params = new URLSearchParams(location.search);
  const g = params.get("gesture");
  if (g && library.gestures[g] !== undefined) $("gesture").value = g;
  else if (g) unknownGesture = g;
  const e = params.get("emotion");
  if (e && library.emotions[e] !== undefined) {
    $("emotion").value = e;
    $("blend").value = "";
  } else if (e) {
    $("blend").value = e;
  }
  const x = params.get("intensity");
  if (x !== null) $("intensity").value = x;
  syncRange();
}

function toUrl(c) {
  const url = `${location.pathname}?${query(c)}`;
  if (url !== `${location.pathname}${location.search}`) history.replaceState(null, "", url);
}

function syncRange() {
  const x = Number($("intensity").value);
  if ($("intensity").value.trim() !== "" && Number.isFinite(x)) $("intensity-range").value = x;
}

// ---- verdict, preview, plot ----------------------------------------------------------------

let changeTimer = null;
function changed() {
  clearTimeout(changeTimer);
  changeTimer = setTimeout(refresh, 250); // typing settles before the check runs
}

async function refresh() {
  const c = choice();
  const seq = ++checkSeq;
  toUrl(c);
  clearErrors();
  $("perform-error").textContent = "";
  const verdict = $("verdict");
  verdict.setAttribute("aria-busy", "true");
  verdict.className = "pending";
  verdict.textContent = "checking…";
  // an unknown gesture from the address is checked once, to say it as the server says it
  const asked = unknownGesture === null ? c : { ...c, gesture: unknownGesture };
  unknownGesture = null;
  const { ok, doc } = await api("GET", `/check?${query(asked)}`);
  if (seq !== checkSeq) return; // a newer choice is on its way
  verdict.setAttribute("aria-busy", "false");
  if (!ok) {
    showError(doc, "gesture");
    verdict.className = "invalid";
    verdict.textContent = "no verdict: fix the choice (see the message next to it)";
    $("preview").removeAttribute("src");
    $("preview-note").textContent = "no preview";
    $("plot").removeAttribute("src");
    $("plot-note").textContent = "";
    return;
  }
  showVerdict(doc);
  loadImage("preview", `/preview?${query(c)}`, "rendering in MuJoCo…", seq,
            doc.fix.needed && doc.fix.feasible ? "as it plays: repaired by --fix"
              : doc.feasible ? "as it plays" : "infeasible: this would not be played");
  loadPlot(seq);
}

function showVerdict(v) {
  const box = $("verdict");
  box.replaceChildren();
  box.className = v.feasible ? "feasible" : v.fix.feasible ? "fixable" : "infeasible";
  const head = v.feasible ? "Feasible" : v.fix.feasible ? "Infeasible as styled; --fix repairs it"
    : "Infeasible, even with --fix";
  box.append(el("p", { class: "headline" }, head),
             el("p", {}, `${v.emotion} ${v.gesture} at intensity ${v.intensity}: `,
                `${fmt(v.duration, 2)} s styled (neutral ${fmt(v.neutral_duration, 2)} s)`));
  if (v.violations.length) {
    const table = el("table", { class: "violations" },
      el("caption", {}, `${v.violations.length} violation(s)`),
      el("thead", {}, el("tr", {}, ...["kind", "joint", "time (s)", "value", "limit"]
        .map((h) => el("th", { scope: "col" }, h)))));
    const body = el("tbody");
    for (const x of v.violations) {
      body.append(el("tr", {}, el("td", {}, x.kind), el("td", {}, x.joint),
                     el("td", {}, fmt(x.time, 2)), el("td", {}, `${fmt(x.value)} ${x.unit}`),
                     el("td", {}, `${fmt(x.limit)} ${x.unit}`)));
    }
    table.append(body);
    box.append(table);
  }
  box.append(el("p", { class: "fix" }, `--fix: ${v.fix.text}`));
}

function loadImage(id, src, waiting, seq, note) {
  const img = $(id);
  const noteEl = $(`${id}-note`);
  noteEl.textContent = waiting;
  img.setAttribute("aria-busy", "true");
  const probe = new Image();
  probe.onload = () => {
    if (seq !== checkSeq) return;
    img.src = src;
    img.setAttribute("aria-busy", "false");
    noteEl.textContent = note;
  };
  probe.onerror = () => {
    if (seq !== checkSeq) return;
    img.setAttribute("aria-busy", "false");
    noteEl.textContent = "could not render (see the server's log)";
  };
  probe.src = src;
}

function loadPlot(seq = checkSeq) {
  const c = choice();
  const torque = $("torque").checked;
  const src = `/plot?${query(c)}${torque ? "&torque=1" : ""}`;
  loadImage("plot", src, "plotting…", seq,
            torque ? "shaded: the servo's torque band at each instant" : "");
}

// ---- perform, stop, mood -------------------------------------------------------------------

async function perform(when) {
  const c = choice();
  clearErrors();
  $("perform-error").textContent = "";
  const number = Number(c.intensity);
  const intensity = c.intensity !== "" && Number.isFinite(number) ? number : c.intensity;
  const { ok, status, doc } = await api("POST", "/perform",
    { gesture: c.gesture, emotion: c.emotion, intensity, when });
  if (!ok) {
    if (status === 400) showError(doc, "gesture");
    else $("perform-error").textContent = doc.error || `refused (${status})`;
    return;
  }
  performances.set(doc.id, c);
  for (const item of document.querySelectorAll(`#events li[data-id="${doc.id}"] .what`)) {
    item.textContent = item.textContent.replace(doc.id, describe(doc.id));
  }
  refreshState();
}

async function stop() {
  const { ok, doc } = await api("POST", "/stop");
  $("perform-error").textContent = ok ? "" : doc.error;
  refreshState();
}

async function estop() {
  const { ok, doc } = await api("POST", "/estop");
  $("perform-error").textContent = ok ? `emergency stop: ${doc.safe_state}` : doc.error;
  refreshState();
}

async function setMood(event) {
  event.preventDefault();
  $("mood-error").textContent = "";
  const value = $("mood").value;
  const num = (id) => {
    const t = $(id).value.trim();
    const x = Number(t);
    return t !== "" && Number.isFinite(x) ? x : t;
  };
  const { ok, doc } = await api("POST", "/mood", {
    emotion: value === "" ? null : value,
    intensity: num("mood-intensity"),
    ramp: num("mood-ramp"),
  });
  if (!ok) $("mood-error").textContent = doc.error;
  refreshState();
}

// ---- live state, hardware, events ----------------------------------------------------------

function describe(id) {
  if (!id) return "nothing";
  const p = performances.get(id);
  return p ? `${p.emotion} ${p.gesture} at ${p.intensity} (${id})` : id;
}

async function lookUp(ids) {
  for (const id of ids) {
    if (!id || performances.has(id)) continue;
    performances.set(id, null);
    const { ok, doc } = await api("GET", `/performances/${encodeURIComponent(id)}`);
    if (ok) performances.set(id, { gesture: doc.gesture, emotion: doc.emotion || "mood",
                                   intensity: doc.intensity });
  }
}

async function refreshState() {
  let result;
  try {
    result = await api("GET", "/state");
  } catch (e) {
    $("link").textContent = "server unreachable";
    $("link").className = "badge bad";
    return;
  }
  if (!result.ok) return;
  const s = result.doc;
  lastState = s;
  await lookUp([s.playing, ...s.queue]);
  const box = $("state");
  const mood = s.mood.emotion ? `${s.mood.emotion} at ${s.mood.intensity}` : "none (neutral)";
  const dl = el("dl", {},
    el("dt", {}, "Playing"), el("dd", { "data-testid": "playing" }, describe(s.playing)),
    el("dt", {}, "Waiting"), el("dd", { "data-testid": "queue" },
                                s.queue.length ? s.queue.map(describe).join(", ") : "nothing"),
    el("dt", {}, "Mood"), el("dd", { "data-testid": "state-mood" }, mood));
  const pose = el("table", { class: "pose" },
    el("caption", {}, "Pose (deg, measured)"),
    el("tbody", {}, ...joints.map((j, k) => el("tr", {}, el("th", { scope: "row" }, j),
      el("td", {}, s.pose[k] === null ? "unread" : (s.pose[k] * 180 / Math.PI).toFixed(1))))));
  box.replaceChildren(dl, pose);
  box.dataset.playing = s.playing || "";
  box.dataset.queue = s.queue.join(",");
  const banner = $("banner");
  if (!s.running) {
    banner.hidden = false;
    banner.textContent = s.fault
      ? `FAULT: ${s.fault}. The arm is in its safe state; restart styler serve.`
      : "EMERGENCY STOP: the arm is in its safe state; restart styler serve.";
  } else {
    banner.hidden = true;
  }
  if (s.backend === "hw") refreshHardware();
}

async function refreshHardware() {
  const { ok, doc } = await api("GET", "/hardware");
  const box = $("hardware");
  if (!ok || !doc.servos) {
    box.hidden = true;
    return;
  }
  box.hidden = false;
  const rows = doc.servos.map((s) => el("tr", { class: s.hardware_error ? "bad" : "" },
    el("th", { scope: "row" }, `${s.joint} (ID ${s.id})`),
    el("td", {}, s.hardware_error === null ? "not read" : s.errors.length ? s.errors.join(", ")
      : "ok"),
    el("td", {}, s.temperature === null ? "—" : `${fmt(s.temperature, 0)} °C`),
    el("td", {}, s.voltage === null ? "—" : `${fmt(s.voltage, 1)} V`)));
  box.replaceChildren(el("table", { class: "health" },
    el("caption", {}, `Servos on ${doc.port}${doc.read ? "" : " (no health read yet)"}`),
    el("thead", {}, el("tr", {}, ...["servo", "hardware error", "temperature", "voltage"]
      .map((h) => el("th", { scope: "col" }, h)))),
    el("tbody", {}, ...rows)));
}

function logEvent(e) {
  const list = $("events");
  const what = [e.event];
  if (e.id) what.push(describe(e.id));
  for (const k of ["name", "reason", "message", "state", "emotion"]) {
    if (e[k] !== undefined && e[k] !== null) what.push(`${k}: ${e[k]}`);
  }
  const item = el("li", { class: `ev-${e.event}`, "data-event": e.event, "data-id": e.id || "" },
                  el("span", { class: "t" }, `${fmt(e.t, 2)} s`), " ",
                  el("span", { class: "what" }, what.join(" · ")));
  list.prepend(item);
  while (list.children.length > MAX_EVENTS) list.lastElementChild.remove();
}

function connectEvents(delay = 500) {
  const ws = new WebSocket(`${location.protocol === "https:" ? "wss" : "ws"}://${location.host}/events`);
  ws.onopen = () => {
    $("link").textContent = "live";
    $("link").className = "badge ok";
    delay = 500;
  };
  ws.onmessage = (message) => {
    const e = JSON.parse(message.data);
    logEvent(e);
    if (["refused", "failed"].includes(e.event) && performances.get(e.id)) {
      $("perform-error").textContent = `${describe(e.id)} ${e.event}: ${e.reason}`;
    }
    refreshState();
  };
  ws.onclose = () => {
    $("link").textContent = "events lost: reconnecting";
    $("link").className = "badge bad";
    setTimeout(() => connectEvents(Math.min(delay * 2, 5000)), delay);
  };
}

// ---- start -----------------------------------------------------------------------------------

async function start() {
  const { ok, doc } = await api("GET", "/library");
  if (!ok) {
    $("verdict").textContent = doc.error;
    return;
  }
  library = doc;
  joints = doc.joints;
  $("backend").textContent = doc.backend === "hw" ? "hardware" : "simulation";
  for (const [name, text] of Object.entries(doc.gestures)) {
    $("gesture").append(el("option", { value: name, title: text }, name));
  }
  $("mood").append(el("option", { value: "" }, "none (neutral)"));
  for (const [name, text] of Object.entries(doc.emotions)) {
    $("emotion").append(el("option", { value: name, title: text }, name));
    if (name !== "neutral") $("mood").append(el("option", { value: name, title: text }, name));
  }
  $("emotion").value = "neutral";
  fromUrl();
  $("gesture").addEventListener("change", refresh);
  $("emotion").addEventListener("change", () => { $("blend").value = ""; refresh(); });
  $("blend").addEventListener("input", changed);
  $("intensity").addEventListener("input", () => { syncRange(); changed(); });
  $("intensity-range").addEventListener("input", () => {
    $("intensity").value = $("intensity-range").value;
    changed();
  });
  $("choice").addEventListener("submit", (e) => { e.preventDefault(); refresh(); });
  $("torque").addEventListener("change", () => loadPlot());
  $("perform").addEventListener("click", () => perform("queue"));
  $("cut-in").addEventListener("click", () => perform("now"));
  $("stop").addEventListener("click", stop);
  $("estop").addEventListener("click", estop);
  $("mood-form").addEventListener("submit", setMood);
  connectEvents();
  refreshState();
  setInterval(refreshState, 1000); // the pose moves without events
  refresh();
}

document.addEventListener("DOMContentLoaded", start);
