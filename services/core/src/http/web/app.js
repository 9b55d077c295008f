// The s2gate web interface: a page per hash route, drawn from the public /v1 API with the
// token the user signed in with (kept in this tab's session storage, sent as a bearer header).
// Everything is built with DOM calls and textContent: job names and messages are user data.
"use strict";

const TOKEN_KEY = "s2gate.token";
const TARGETS_KEY = "s2gate.targets.";
const STATES = ["submitted", "queued", "mapping", "loading", "running", "reading", "completed", "failed", "cancelled"];
const TERMINAL = new Set(["completed", "failed", "cancelled"]);
const COLOURS = ["#58a6ff", "#f0883e", "#3fb950", "#f778ba", "#d2a8ff", "#ffd33d", "#79c0ff", "#ff7b72"];

const app = {
  token: sessionStorage.getItem(TOKEN_KEY),
  admin: false,
  // Aborts the current page's requests and timers when another page is drawn.
  page: new AbortController(),
};

// What the browser tests read: the raster's progress and the page's own frame timing.
window.s2gate = { raster: null, frames: null, violations: [] };
document.addEventListener("securitypolicyviolation", (e) => window.s2gate.violations.push(`${e.violatedDirective} ${e.blockedURI}`));

// ---- DOM ----------------------------------------------------------------------------------

function h(tag, attrs, ...children) {
  const node = document.createElement(tag);
  for (const [key, value] of Object.entries(attrs || {})) {
    if (value === undefined || value === null || value === false) continue;
    if (key === "text") node.textContent = value;
    else if (key.startsWith("on")) node.addEventListener(key.slice(2), value);
    else if (key === "class") node.className = value;
    else node.setAttribute(key, value === true ? "" : value);
  }
  for (const child of children.flat()) {
    if (child === undefined || child === null || child === false) continue;
    node.append(child instanceof Node ? child : String(child));
  }
  return node;
}

// Replace `node`'s children; arrays are flattened and absent parts left out.
function fill(node, ...children) {
  node.replaceChildren(...children.flat(Infinity).filter((c) => c !== null && c !== undefined && c !== false));
}

function $(id) {
  return document.getElementById(id);
}

function notice(message, bad) {
  const line = h("p", { class: bad ? "bad" : "", text: message });
  $("notice").append(line);
  // Errors stay longer than confirmations.
  setTimeout(() => line.remove(), bad ? 15000 : 6000);
}

function badge(state) {
  return h("span", { class: `state state-${state}`, text: state });
}

function localTime(ms) {
  return ms ? new Date(ms).toLocaleString() : "–";
}

function duration(ms) {
  if (ms === null || ms === undefined) return "–";
  if (ms < 1000) return `${Math.round(ms)} ms`;
  if (ms < 120000) return `${(ms / 1000).toFixed(1)} s`;
  return `${Math.round(ms / 60000)} min`;
}

// ---- API ----------------------------------------------------------------------------------

class ApiError extends Error {
  constructor(body, status) {
    super(body.message || `HTTP ${status}`);
    this.code = body.code;
    this.field = body.field || null;
    this.status = status;
  }
}

async function api(path, options = {}) {
  const headers = { Authorization: `Bearer ${app.token}` };
  if (options.body !== undefined) headers["Content-Type"] = "application/json";
  if (options.accept) headers.Accept = options.accept;
  const response = await fetch(path, {
    method: options.method || "GET",
    headers,
    body: options.body === undefined ? undefined : JSON.stringify(options.body),
    signal: options.signal === undefined ? app.page.signal : options.signal,
  });
  if (!response.ok) {
    let body;
    try {
      body = await response.json();
    } catch {
      body = { code: `http_${response.status}`, message: response.statusText };
    }
    if (response.status === 401 && !options.signingIn) signOut("The service no longer takes your token: sign in again.");
    throw new ApiError(body, response.status);
  }
  if (options.raw) return response;
  if (response.status === 202 || response.status === 204) return null;
  return response.json();
}

// The lines of a streamed answer, as they come.
async function* lines(response) {
  const reader = response.body.getReader();
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buffer += decoder.decode(value, { stream: true });
    let at;
    while ((at = buffer.indexOf("\n")) >= 0) {
      yield buffer.slice(0, at);
      buffer = buffer.slice(at + 1);
    }
  }
  if (buffer) yield buffer;
}

// Server-sent events read with fetch (an EventSource cannot send the bearer header).
async function* events(response) {
  let event = "message";
  let data = [];
  for await (const line of lines(response)) {
    if (line === "") {
      if (data.length) yield { event, data: data.join("\n") };
      event = "message";
      data = [];
    } else if (line.startsWith("event:")) event = line.slice(6).trim();
    else if (line.startsWith("data:")) data.push(line.slice(5).replace(/^ /, ""));
  }
}

// Run `work` every `ms` until `signal` (its page's) is aborted.
function every(ms, work, signal) {
  const timer = setInterval(work, ms);
  signal.addEventListener("abort", () => clearInterval(timer));
  return () => clearInterval(timer);
}

function quietly(error) {
  if (error.name !== "AbortError") notice(error.message, true);
}

// ---- sign-in and routing --------------------------------------------------------------------

function signOut(message) {
  // The token and the fitted targets of this tab's jobs: nothing is left for the next user.
  sessionStorage.clear();
  app.token = null;
  app.admin = false;
  if (message) notice(message, true);
  location.hash = "#/signin";
  route();
}

async function learnRole() {
  try {
    await api("/v1/admin", { signal: null });
    app.admin = true;
  } catch {
    app.admin = false;
  }
  $("nav-admin").hidden = !app.admin;
}

function pageSignIn(main) {
  $("nav").hidden = true;
  const input = h("input", {
    id: "token", name: "token", type: "password", autocomplete: "off", required: true,
    "aria-describedby": "token-error",
  });
  const problem = h("p", { id: "token-error", class: "field-error", role: "alert" });
  const form = h("form", { class: "card signin", id: "signin-form" },
    h("h1", { text: "Sign in to s2gate" }),
    h("p", { class: "muted", text: "Use the access token your lab's operator gave you. It stays in this tab only." }),
    h("div", { class: "field" }, h("label", { for: "token", text: "Access token" }), input),
    problem,
    h("div", { class: "actions" }, h("button", { type: "submit", id: "signin", text: "Sign in" })));
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    app.token = input.value.trim();
    try {
      await api("/v1/board", { signingIn: true, signal: null });
      sessionStorage.setItem(TOKEN_KEY, app.token);
      await learnRole();
      location.hash = "#/lab";
    } catch (error) {
      app.token = null;
      input.setAttribute("aria-invalid", "true");
      problem.textContent = error.status === 401 ? "This token is not known to the service." : error.message;
      input.focus();
    }
  });
  main.append(form);
  input.focus();
}

const PAGES = {
  lab: pageLab,
  jobs: pageJobs,
  job: pageJob,
  submit: pageSubmit,
  admin: pageAdmin,
};

function route() {
  app.page.abort();
  app.page = new AbortController();
  window.s2gate.raster = null;
  const main = $("main");
  main.replaceChildren();
  const [, name = "lab", arg] = location.hash.replace(/^#/, "").split("/");
  if (!app.token || name === "signin") {
    pageSignIn(main);
    return;
  }
  $("nav").hidden = false;
  for (const link of document.querySelectorAll("#nav a")) {
    if (link.dataset.page === name) link.setAttribute("aria-current", "page");
    else link.removeAttribute("aria-current");
  }
  const page = PAGES[name] || pageLab;
  let decoded = arg;
  try {
    decoded = arg && decodeURIComponent(arg);
  } catch {
    // A malformed address: the page says there is no such job.
  }
  page(main, decoded, app.page.signal).catch(quietly);
  main.focus();
}

// ---- the lab ------------------------------------------------------------------------------

function boardState(view) {
  const admin = view.service.admin;
  if (admin.quarantined) return "quarantined";
  if (admin.paused) return "paused";
  if (admin.draining) return "draining";
  const board = view.service.runners.find((r) => r.status);
  if (board ? board.status.state === "running" : view.service.running > 0) return "running";
  return "idle";
}

function drawBars(canvas, values) {
  const ratio = window.devicePixelRatio || 1;
  canvas.width = Math.max(1, canvas.clientWidth * ratio);
  canvas.height = Math.max(1, canvas.clientHeight * ratio);
  const g = canvas.getContext("2d");
  g.clearRect(0, 0, canvas.width, canvas.height);
  const w = canvas.width / Math.max(1, values.length);
  g.fillStyle = "#0b5cad";
  values.forEach((v, i) => {
    const bar = Math.max(v > 0 ? 1 : 0, v * canvas.height);
    g.fillRect(i * w, canvas.height - bar, Math.max(1, w - 1), bar);
  });
}

async function pageLab(main, _, signal) {
  main.append(h("h1", { text: "The lab" }));
  const live = h("p", { class: "muted", id: "lab-live", text: "Connecting…" });
  const board = h("div", { class: "card", id: "lab-board" });
  const usage = h("div", { class: "card", id: "lab-usage" });
  const queue = h("div", { class: "card", id: "lab-queue" });
  const faults = h("div", { class: "card", id: "lab-faults" });
  const members = h("div", { class: "card", id: "lab-members" });
  main.append(live, h("div", { class: "grid" }, board, usage), members, queue, faults);
  const show = (view) => {
    const state = boardState(view);
    const runner = view.service.runners.find((r) => r.status);
    fill(board,
      h("h2", { text: view.service.service }),
      h("p", {}, h("span", { class: "muted", text: "State " }), h("span", { id: "board-state" }, badge(state))),
      h("dl", { class: "facts" },
        h("dt", { text: "PEs in use" }),
        h("dd", { id: "pes-in-use", text: runner ? `${runner.status.pes_in_use} of ${runner.status.user_pes} (${runner.status.chips} chip${runner.status.chips === 1 ? "" : "s"})` : "no board (CPU twin)" }),
        h("dt", { text: "Board" }), h("dd", { text: runner ? runner.status.board : "–" }),
        h("dt", { text: "Queued" }), h("dd", { id: "queued-count", text: view.service.queued }),
        h("dt", { text: "Running" }), h("dd", { text: view.service.running }),
        h("dt", { text: "Faults in a row" }),
        h("dd", { text: `${view.service.admin.consecutive_faults} (quarantine at ${view.service.admin.quarantine_after})` })),
      view.service.admin.quarantine_reason ? h("p", { class: "field-error", text: view.service.admin.quarantine_reason }) : null);
    const mean = view.utilisation.length ? view.utilisation.reduce((a, b) => a + b, 0) / view.utilisation.length : 0;
    const spark = h("canvas", { class: "spark", role: "img", "aria-label": `Board utilisation per minute over the last hour, mean ${(100 * mean).toFixed(1)} %` });
    fill(usage, h("h2", { text: "Utilisation, last hour" }),
      view.utilisation.length
        ? [h("p", { class: "big", text: `${(100 * mean).toFixed(1)} %` }), spark, h("p", { class: "muted", text: "one bar per minute, oldest left" })]
        : h("p", { class: "muted", text: "This service has no board." }));
    if (view.utilisation.length) requestAnimationFrame(() => drawBars(spark, view.utilisation));
    fill(members, h("h2", { text: "Services of the lab" }), (view.members || []).length === 0
      ? h("p", { class: "muted", text: "This service shares its job store with no other." })
      : h("div", { class: "table-wrap" }, h("table", { id: "members-table" },
        h("thead", {}, h("tr", {}, ["Service", "Program", "State", "Running", "Takes", "Board", "Heard from"].map((t) => h("th", { scope: "col", text: t })))),
        h("tbody", {}, view.members.map((m) => h("tr", {},
          h("td", { text: m.name }), h("td", { text: m.service }), h("td", {}, badge(m.state)),
          h("td", { text: m.running }), h("td", { text: m.serves.join(", ") }), h("td", { text: m.board || "–" }),
          h("td", { text: `${duration(m.seen_ms_ago)} ago` })))))));
    fill(queue, h("h2", { text: "Queue" }), view.queue.length === 0
      ? h("p", { class: "muted", text: "Nothing is waiting." })
      : h("div", { class: "table-wrap" }, h("table", { id: "queue-table" },
        h("thead", {}, h("tr", {}, ["Runner", "Place", "Job", "Priority", "Kind", "Starts in"].map((t) => h("th", { scope: "col", text: t })))),
        h("tbody", {}, view.queue.map((q) => h("tr", { class: q.mine ? "mine" : "" },
          h("td", { text: q.runner }), h("td", { text: q.position }),
          h("td", {}, q.id ? h("a", { href: `#/job/${encodeURIComponent(q.id)}`, text: q.id }) : h("span", { class: "muted", text: "another user's job" }),
            q.mine ? h("span", { class: "muted", text: " (yours)" }) : q.owner ? h("span", { class: "muted", text: ` (${q.owner})` }) : null),
          h("td", { text: q.priority }), h("td", { text: q.live ? "live" : "batch" }),
          h("td", { text: q.eta_ms === null ? "–" : duration(q.eta_ms) })))))));
    fill(faults, h("h2", { text: "Recent board faults" }), view.faults.length === 0
      ? h("p", { class: "muted", text: "None since the service started." })
      : h("ul", {}, view.faults.map((f) => h("li", {}, h("time", { text: localTime(f.at_ms) }), " — ", f.message))));
  };
  show(await api("/v1/lab", { signal }));
  // Then live, for as long as the page is open.
  while (!signal.aborted) {
    try {
      const response = await api("/v1/lab/events", { raw: true, accept: "text/event-stream", signal });
      live.textContent = "Live: updates as the lab changes.";
      for await (const message of events(response)) {
        if (message.event === "lab") show(JSON.parse(message.data));
      }
    } catch (error) {
      if (error.name === "AbortError") return;
    }
    if (signal.aborted) return;
    live.textContent = "Reconnecting…";
    await new Promise((resolve) => setTimeout(resolve, 2000));
  }
}

// ---- my jobs ------------------------------------------------------------------------------

async function pageJobs(main, _, signal) {
  main.append(h("h1", { text: app.admin ? "Jobs (all users)" : "My jobs" }));
  const stateSelect = h("select", { id: "filter-state", name: "state" },
    h("option", { value: "", text: "any state" }), STATES.map((s) => h("option", { value: s, text: s })));
  const targetSelect = h("select", { id: "filter-target", name: "target" },
    ["", "board", "sim", "any"].map((t) => h("option", { value: t, text: t || "any target" })));
  const search = h("input", { id: "filter-id", name: "id", type: "search", placeholder: "job id" });
  const table = h("div", { class: "table-wrap", id: "jobs-list" });
  main.append(h("form", { class: "card", role: "search", onsubmit: (e) => e.preventDefault() },
    h("div", { class: "row" },
      h("div", { class: "field" }, h("label", { for: "filter-state", text: "State" }), stateSelect),
      h("div", { class: "field" }, h("label", { for: "filter-target", text: "Target" }), targetSelect),
      h("div", { class: "field" }, h("label", { for: "filter-id", text: "Search by id" }), search))), h("div", { class: "card" }, table));
  let jobs = [];
  const show = () => {
    const wanted = jobs.filter((j) => (!targetSelect.value || j.target === targetSelect.value)
      && (!search.value || j.id.includes(search.value.trim()))).reverse();
    fill(table, wanted.length === 0 ? h("p", { class: "muted", text: "No jobs match." }) : h("table", {},
      h("thead", {}, h("tr", {}, ["Job", "Name", "Target", "Ran on", "State", "Steps", "Submitted"].map((t) => h("th", { scope: "col", text: t })))),
      h("tbody", {}, wanted.map((j) => h("tr", { "data-id": j.id },
        h("td", {}, h("a", { href: `#/job/${encodeURIComponent(j.id)}`, text: j.id })),
        h("td", { text: j.name }), h("td", { text: j.target }), h("td", { text: j.runs_on || "–" }),
        h("td", {}, badge(j.state)), h("td", { text: j.steps }),
        h("td", { text: localTime(j.history[0] && j.history[0].at_ms) }))))));
  };
  // The service filters by state; target and id are filtered here, as the user types.
  const refresh = async () => {
    const query = stateSelect.value ? `?state=${encodeURIComponent(stateSelect.value)}` : "";
    jobs = await api(`/v1/jobs${query}`, { signal });
    show();
  };
  stateSelect.addEventListener("change", () => refresh().catch(quietly));
  targetSelect.addEventListener("change", show);
  search.addEventListener("input", show);
  await refresh();
  every(3000, () => refresh().catch(quietly), signal);
}

// ---- one job ------------------------------------------------------------------------------

function timeline(status) {
  const rows = status.history.map((t, i) => {
    const next = status.history[i + 1];
    const took = next ? next.at_ms - t.at_ms : TERMINAL.has(t.state) ? null : Date.now() - t.at_ms;
    return h("tr", {}, h("td", {}, badge(t.state)), h("td", { text: localTime(t.at_ms) }), h("td", { text: duration(took) }));
  });
  return h("table", { id: "timeline" },
    h("thead", {}, h("tr", {}, ["State", "Entered", "Lasted"].map((t) => h("th", { scope: "col", text: t })))),
    h("tbody", {}, rows));
}

// A spike raster drawn into one ImageData: spikes are plotted as they stream in, and the canvas
// is updated at most once per animation frame, so the page stays smooth at a million spikes.
class Raster {
  constructor(canvas, spec) {
    this.canvas = canvas;
    this.steps = Math.max(1, spec.run.steps);
    this.offsets = [];
    let total = 0;
    for (const p of spec.network.populations) {
      this.offsets.push(total);
      total += p.size;
    }
    this.total = Math.max(1, total);
    const ratio = window.devicePixelRatio || 1;
    this.width = Math.min(2400, Math.max(200, Math.round(canvas.clientWidth * ratio)));
    this.height = Math.round(Math.min(600, Math.max(160, this.total * 3)) * ratio);
    canvas.width = this.width;
    canvas.height = this.height;
    this.context = canvas.getContext("2d");
    this.image = this.context.createImageData(this.width, this.height);
    this.pixels = new Uint32Array(this.image.data.buffer);
    this.pixels.fill(0xff17110d); // the background, ABGR
    this.colours = COLOURS.map((c) => {
      const n = parseInt(c.slice(1), 16);
      return (0xff000000 | ((n & 0xff) << 16) | (n & 0xff00) | (n >> 16)) >>> 0;
    });
    this.pending = [];
    this.received = 0;
    this.spikes = 0;
    this.dirty = true;
    this.frames = { count: 0, longest_ms: 0, total_ms: 0, last: null, over_17ms: 0 };
    window.s2gate.raster = this;
    window.s2gate.frames = this.frames;
    const frame = (now) => {
      if (this.stopped) return;
      const f = this.frames;
      if (f.last !== null && this.pending.length + (this.streaming ? 1 : 0) > 0) {
        const gap = now - f.last;
        f.count += 1;
        f.total_ms += gap;
        f.longest_ms = Math.max(f.longest_ms, gap);
        if (gap > 17.5) f.over_17ms += 1;
      }
      f.last = now;
      this.draw(now);
      requestAnimationFrame(frame);
    };
    requestAnimationFrame(frame);
  }

  add(batch) {
    if (batch.spikes.length) this.pending.push(batch.spikes);
  }

  // Plot what came, within a few milliseconds of the frame, then show it.
  draw(started) {
    const { pixels, width, height, offsets, colours } = this;
    const sx = width / this.steps;
    const sy = height / this.total;
    // A spike is a cell of at least one pixel: the size of its step and neuron when they are wider.
    const [cw, ch] = [Math.max(1, Math.floor(sx)), Math.max(1, Math.floor(sy) - (sy >= 3 ? 1 : 0))];
    while (this.pending.length && performance.now() - started < 6) {
      for (const s of this.pending.shift()) {
        const x = Math.min(width - cw, (s.step * sx) | 0);
        const y = Math.min(height - ch, ((offsets[s.population] + s.neuron) * sy) | 0);
        const colour = colours[s.population % colours.length];
        for (let dy = 0; dy < ch; dy++) pixels.fill(colour, (y + dy) * width + x, (y + dy) * width + x + cw);
      }
      this.dirty = true;
    }
    this.spikes = this.countDrawn();
    if (this.dirty) {
      this.context.putImageData(this.image, 0, 0);
      this.dirty = false;
      this.canvas.dataset.spikes = String(this.spikes);
    }
  }

  countDrawn() {
    let waiting = 0;
    for (const p of this.pending) waiting += p.length;
    return this.received - waiting;
  }

  stop() {
    this.stopped = true;
  }
}

function legend(spec) {
  return h("div", { class: "legend" }, spec.network.populations.map((p, i) =>
    h("span", { "data-colour": COLOURS[i % COLOURS.length], text: `${p.name} (${p.size})` })));
}

function colourLegend(node) {
  // Swatch colours through the CSS custom property, set from script (no inline style attribute).
  for (const item of node.querySelectorAll("[data-colour]")) item.style.setProperty("--swatch", item.dataset.colour);
  return node;
}

async function streamRaster(id, raster, signal) {
  raster.received = 0;
  raster.streaming = true;
  try {
    const response = await api(`/v1/jobs/${encodeURIComponent(id)}/spikes`, { raw: true, accept: "application/x-ndjson", signal });
    // Reading and parsing yield to the page every few milliseconds, so that a fast stream
    // never holds a frame back.
    let slice = performance.now();
    for await (const line of lines(response)) {
      if (!line) continue;
      const record = JSON.parse(line);
      if (record.type === "batch") {
        raster.received += record.spikes.length;
        raster.add(record);
      }
      if (performance.now() - slice > 4) {
        await new Promise((resolve) => setTimeout(resolve, 0));
        slice = performance.now();
      }
    }
  } finally {
    raster.streaming = false;
  }
}

function drawPolar(canvas, trajectory, targets) {
  const size = Math.round(canvas.clientWidth * (window.devicePixelRatio || 1)) || 400;
  canvas.width = canvas.height = size;
  const g = canvas.getContext("2d");
  const c = size / 2;
  const scale = size * 0.45;
  g.clearRect(0, 0, size, size);
  g.strokeStyle = "#c8ced6";
  g.lineWidth = 1;
  for (const r of [0.5, 1]) {
    g.beginPath();
    g.arc(c, c, r * scale, 0, 2 * Math.PI);
    g.stroke();
  }
  const at = (phi, r) => [c + r * scale * Math.cos(phi), c - r * scale * Math.sin(phi)];
  if (targets && targets.length) {
    g.setLineDash([6, 5]);
    g.strokeStyle = "#4a5362";
    g.lineWidth = 2;
    g.beginPath();
    targets.forEach((r, i) => {
      const [x, y] = at((2 * Math.PI * i) / targets.length, r);
      if (i === 0) g.moveTo(x, y);
      else g.lineTo(x, y);
    });
    g.closePath();
    g.stroke();
    g.setLineDash([]);
  }
  const points = trajectory.points;
  const last = points.length ? points[points.length - 1].step_end : 1;
  g.lineWidth = 2.5;
  for (let i = 1; i < points.length; i++) {
    const [a, b] = [points[i - 1], points[i]];
    g.strokeStyle = `hsl(${240 - (240 * b.step_start) / last}, 80%, 45%)`;
    g.beginPath();
    g.moveTo(...at(a.phi, a.r));
    g.lineTo(...at(b.phi, b.r));
    g.stroke();
  }
}

function exactFloat(v) {
  if (typeof v === "number") return v;
  const bits = parseInt(v, 16);
  return new Float32Array(new Uint32Array([bits]).buffer)[0];
}

function drawTraces(canvas, traces) {
  const ratio = window.devicePixelRatio || 1;
  canvas.width = canvas.clientWidth * ratio;
  canvas.height = canvas.clientHeight * ratio;
  const g = canvas.getContext("2d");
  // At most about two values per pixel of each trace.
  const stride = Math.max(1, Math.floor(traces[0] ? traces[0].values.length / (2 * canvas.width) : 1));
  const values = traces.map((t) => t.values.filter((_, i) => i % stride === 0).map(exactFloat));
  let [lo, hi] = [Infinity, -Infinity];
  for (const trace of values) {
    for (const v of trace) {
      if (Number.isFinite(v)) [lo, hi] = [Math.min(lo, v), Math.max(hi, v)];
    }
  }
  if (lo > hi) [lo, hi] = [0, 1];
  const span = hi - lo || 1;
  values.forEach((trace, k) => {
    g.strokeStyle = COLOURS[k % COLOURS.length];
    g.lineWidth = 1.5;
    g.beginPath();
    trace.forEach((v, i) => {
      const x = (i / Math.max(1, trace.length - 1)) * canvas.width;
      const y = canvas.height - ((Number.isFinite(v) ? v - lo : 0) / span) * (canvas.height - 4) - 2;
      if (i === 0) g.moveTo(x, y);
      else g.lineTo(x, y);
    });
    g.stroke();
  });
}

async function download(id, kind) {
  const ndjson = kind === "ndjson";
  const response = await api(`/v1/jobs/${encodeURIComponent(id)}/result`, {
    raw: true, accept: ndjson ? "application/x-ndjson" : "application/json",
  });
  const url = URL.createObjectURL(await response.blob());
  const link = h("a", { href: url, download: `${id}.${ndjson ? "ndjson" : "json"}` });
  document.body.append(link);
  link.click();
  link.remove();
  setTimeout(() => URL.revokeObjectURL(url), 60000);
}

function livePanel(id, status, signal) {
  let seq = 0;
  const send = (input) => api(`/v1/jobs/${encodeURIComponent(id)}/input`, { method: "POST", body: { seq: seq++, input } });
  const direction = h("select", { id: "live-direction" }, ["ascending", "descending", "hold"].map((d) => h("option", { value: d, text: d })));
  const speed = h("input", { id: "live-speed", type: "range", min: 5, max: 49, value: 20, "aria-describedby": "live-speed-value" });
  const radius = h("input", { id: "live-radius", type: "range", min: 0, max: 100, value: 100, "aria-describedby": "live-radius-value" });
  const speedValue = h("output", { id: "live-speed-value", for: "live-speed", text: speed.value });
  const radiusValue = h("output", { id: "live-radius-value", for: "live-radius", text: `${radius.value} %` });
  speed.addEventListener("input", () => { speedValue.textContent = speed.value; });
  radius.addEventListener("input", () => { radiusValue.textContent = `${radius.value} %`; });
  const counters = h("dl", { class: "facts", id: "live-counters" });
  const panel = h("section", { class: "card", "aria-labelledby": "live-title" },
    h("h2", { id: "live-title", text: "Steer the live job" }),
    h("form", { onsubmit: (e) => {
      e.preventDefault();
      send({ seq_gen: { direction: direction.value, speed: { isi: Number(speed.value) }, radius: { relative: Number(radius.value) / 100 } } })
        .then(() => notice("Sent."), quietly);
    } },
    h("div", { class: "row" },
      h("div", { class: "field" }, h("label", { for: "live-direction", text: "Direction" }), direction),
      h("div", { class: "field" }, h("label", { for: "live-speed", text: "Speed: drive ISI (5 fast … 49 slow)" }), speed, speedValue),
      h("div", { class: "field" }, h("label", { for: "live-radius", text: "Radius (% of the largest)" }), radius, radiusValue)),
    h("div", { class: "actions" }, h("button", { type: "submit", id: "live-send", text: "Send" }))),
    h("h2", { text: "Counters" }), counters);
  const showCounters = (live) => fill(counters, Object.entries(live || {}).flatMap(([k, v]) =>
    [h("dt", { text: k.replace(/_/g, " ") }), h("dd", { text: v })]));
  showCounters(status.live);
  // The page keeps the job's lease while it is open and the job has not ended: the service
  // counts only the owner's keep-alives (an admin looking on holds nothing).
  const stopKeeping = every(1000, () => send("keep_alive").catch(() => {}), signal);
  return { panel, showCounters, stopKeeping };
}

async function pageJob(main, id, signal) {
  const jobPath = `/v1/jobs/${encodeURIComponent(id)}`;
  let status;
  try {
    status = await api(jobPath, { signal });
  } catch (error) {
    if (error.code !== "not_found") throw error;
    main.append(h("h1", { text: "No such job" }),
      h("p", { id: "job-missing", text: `There is no job ${id} among yours.` }),
      h("p", {}, h("a", { href: "#/jobs", text: "Your jobs" })));
    return;
  }
  const spec = await api(`${jobPath}/spec`, { signal });
  const title = h("h1", {}, `${status.name || "job"} `, h("span", { id: "job-state" }, badge(status.state)));
  const facts = h("dl", { class: "facts", id: "job-facts" });
  const times = h("div", { class: "table-wrap" });
  const actions = h("div", { class: "actions" });
  const rasterCanvas = h("canvas", { id: "raster", role: "img", "aria-label": "Spike raster: time left to right, neurons top to bottom" });
  const rasterNote = h("p", { class: "muted", id: "raster-note" });
  const extra = h("div", { id: "job-extra" });
  main.append(title, h("div", { class: "grid" },
    h("section", { class: "card" }, h("h2", { text: "Job" }), facts),
    h("section", { class: "card" }, h("h2", { text: "Timeline" }), times, actions)),
  h("section", { class: "card" }, h("h2", { text: "Spikes" }), rasterCanvas, colourLegend(legend(spec)), rasterNote), extra);
  let live = null;
  if (status.live) {
    live = livePanel(id, status, signal);
    extra.before(live.panel);
  }
  const show = () => {
    fill(title.lastChild, badge(status.state));
    const rows = [
      ["Id", status.id], ["Owner", status.owner], ["Target", status.target], ["Runs on", status.runs_on || "–"],
      ["Priority", status.priority], ["Steps", status.steps], ["Attempts", status.attempts], ["Batches", status.batches],
    ];
    if (status.queue_position) rows.push(["Place in queue", status.queue_position], ["Starts in", duration(status.eta_ms)]);
    if (status.reason) rows.push(["Reason", status.reason]);
    if (status.message) rows.push(["Message", status.message]);
    fill(facts, rows.flatMap(([k, v]) => [h("dt", { text: k }), h("dd", { text: v })]));
    fill(times, timeline(status));
    if (live) {
      live.showCounters(status.live);
      if (TERMINAL.has(status.state)) live.stopKeeping();
    }
    // The buttons change only with the state (redrawn each second, they would lose the focus).
    if (actions.dataset.state === status.state) return;
    actions.dataset.state = status.state;
    fill(actions, [
      TERMINAL.has(status.state) ? null : h("button", { type: "button", class: "danger", id: "cancel", text: "Cancel job", onclick: async () => {
        try {
          status = await api(jobPath, { method: "DELETE" });
          show();
          notice("Cancelled.");
        } catch (error) {
          quietly(error);
        }
      } }),
      status.state === "completed" ? [
        h("button", { type: "button", class: "secondary", id: "download-json", text: "Download result (JSON)", onclick: () => download(id, "json").catch(quietly) }),
        h("button", { type: "button", class: "secondary", id: "download-ndjson", text: "Download result (NDJSON)", onclick: () => download(id, "ndjson").catch(quietly) }),
      ] : null]);
  };
  show();
  const raster = new Raster(rasterCanvas, spec);
  signal.addEventListener("abort", () => raster.stop());
  const streamed = streamRaster(id, raster, signal).catch(quietly);
  // Until the job ends, its status each second; then what only a completed job has.
  while (!TERMINAL.has(status.state)) {
    await new Promise((resolve) => setTimeout(resolve, 1000));
    if (signal.aborted) return;
    try {
      status = await api(jobPath, { signal });
      show();
    } catch (error) {
      quietly(error);
    }
  }
  await streamed;
  if (signal.aborted) return;
  rasterNote.textContent = `${raster.received} spikes over ${raster.steps} steps.`;
  if (status.state !== "completed") return;
  const populations = spec.network.populations.map((p) => p.name);
  if (populations.includes("wta") && populations.includes("readout")) {
    const trajectory = await api(`${jobPath}/trajectory`, { signal });
    const targets = JSON.parse(sessionStorage.getItem(TARGETS_KEY + id) || "null");
    const canvas = h("canvas", { class: "polar", id: "trajectory", role: "img",
      "aria-label": `Polar trajectory: ${trajectory.points.length} dwells, rotation ${trajectory.rotation}` });
    extra.append(h("section", { class: "card" }, h("h2", { text: "Trajectory" }), canvas,
      h("p", { class: "muted", text: `${targets ? "Target dashed; " : ""}achieved solid, blue early to red late. Rotation: ${trajectory.rotation}, ${trajectory.points.length} dwells.` })));
    requestAnimationFrame(() => drawPolar(canvas, trajectory, targets));
  }
  if (spec.network.populations.some((p) => p.record && p.record.voltages && p.record.voltages !== "none")) {
    const result = await api(`${jobPath}/result`, { signal });
    const traces = result.voltages.slice(0, 8);
    const canvas = h("canvas", { class: "traces", id: "voltages", role: "img", "aria-label": `Membrane voltages of ${traces.length} neurons` });
    extra.append(h("section", { class: "card" }, h("h2", { text: "Voltages" }), canvas,
      colourLegend(h("div", { class: "legend" }, traces.map((t, k) => h("span", { "data-colour": COLOURS[k % COLOURS.length], text: `${t.population}[${t.neuron}]` }))))));
    requestAnimationFrame(() => drawTraces(canvas, traces));
  }
}

// ---- submit -------------------------------------------------------------------------------

function fieldError(id) {
  return h("p", { id: `${id}-error`, class: "field-error", role: "alert" });
}

function clearErrors(form) {
  for (const node of form.querySelectorAll(".field-error")) node.textContent = "";
  for (const node of form.querySelectorAll("[aria-invalid]")) node.removeAttribute("aria-invalid");
}

// Show a refusal at the field it names: `fields` maps a field path's first part to an input id.
function showRefusal(error, fields, fallback) {
  const path = error.field || "";
  const key = Object.keys(fields).find((k) => path === k || path.startsWith(`${k}.`) || path.startsWith(`${k}[`));
  const id = key ? fields[key] : fallback;
  const input = $(id);
  input.setAttribute("aria-invalid", "true");
  // Messages name their field already, mostly without the `job.` of the submission's path.
  const named = !path || error.message.includes(path.replace(/^job\./, ""));
  $(`${id}-error`).textContent = named ? error.message : `${path}: ${error.message}`;
  input.focus();
  return input;
}

// In the job's text, select the last named part of `path` (e.g. `size` of
// `job.network.populations[1].size`) near its population, so the user sees where it is.
function selectField(textarea, path) {
  const parts = path.replace(/^job\./, "").split(/[.[\]]+/).filter(Boolean);
  const name = [...parts].reverse().find((p) => !/^\d+$/.test(p));
  if (!name) return;
  const text = textarea.value;
  let from = 0;
  for (const part of parts) {
    if (/^\d+$/.test(part)) continue;
    const at = text.indexOf(`"${part}"`, from);
    if (at >= 0) from = at;
  }
  const at = text.indexOf(`"${name}"`, from);
  if (at >= 0) textarea.setSelectionRange(at, at + name.length + 2);
}

async function pageSubmit(main, _, signal) {
  main.append(h("h1", { text: "Submit a job" }));
  const description = await api("/v1/board", { signal });
  const examples = await (await fetch("/ui/examples.json", { signal })).json();
  let designed = null;

  // A labelled control with its error right below it.
  const field = (id, label, control) => h("div", { class: "field" }, h("label", { for: id, text: label }), control, fieldError(id));
  const number = (id, label, value, step) => field(id, label,
    h("input", { id, name: id, type: "number", value, step: step || 1, "aria-describedby": `${id}-error` }));

  // The design form. The service checks every value and names the one it refuses: no second
  // set of rules here (and no browser-side limits).
  const shape = h("select", { id: "seqgen-shape", "aria-describedby": "seqgen-shape-error" },
    h("option", { value: "", text: "none: the readout at its ISI" }),
    h("option", { value: "circle", text: "circle" }), h("option", { value: "rose", text: "rose (petals)" }),
    h("option", { value: "harmonic", text: "harmonic circle (k, depth)" }));
  const design = h("form", { class: "card", id: "design-form", "aria-labelledby": "design-title", novalidate: true },
    h("h2", { id: "design-title", text: "Design a sequence generator" }),
    h("p", { class: "muted", text: "The paper's tuning rules make every weight and decay from these; with a shape, the readout is fitted to it in one batch." }),
    h("div", { class: "row" },
      number("seqgen-nodes", "Nodes (N)", 16), number("seqgen-t_isi", "T_ISI (steps)", 10),
      number("seqgen-steps", "Steps", 2000), number("seqgen-speed_isi", "Speed: drive ISI", 20, 0.25),
      number("seqgen-radius_isi", "Radius: readout ISI", 10)),
    h("div", { class: "row" },
      field("seqgen-direction", "Direction", h("select", { id: "seqgen-direction" },
        h("option", { value: "ascending", text: "ascending" }), h("option", { value: "descending", text: "descending" }))),
      field("seqgen-shape", "Shape to fit", shape),
      number("seqgen-shape-k", "Petals or k", 5), number("seqgen-shape-a", "Depth (harmonic)", 0.5, 0.05)),
    h("div", { class: "actions" }, h("button", { type: "submit", id: "design", text: "Design" })),
    h("p", { id: "design-outcome", class: "muted", role: "status" }));

  // The submission form.
  const jobText = h("textarea", { id: "job", name: "job", spellcheck: "false", "aria-describedby": "job-error" });
  const file = h("input", { id: "job-file", type: "file", accept: ".json,application/json" });
  const example = h("select", { id: "example" }, h("option", { value: "", text: "choose an example…" }),
    examples.map((e, i) => h("option", { value: i, text: e.name })));
  const target = h("select", { id: "target", "aria-describedby": "target-error" },
    description.targets.map((t) => h("option", { value: t, text: t })));
  const priority = h("input", { id: "priority", type: "number", value: 0, step: 1, "aria-describedby": "priority-error" });
  const liveBox = h("input", { id: "live", type: "checkbox" });
  const tick = h("input", { id: "live-tick", type: "number", value: 1000, "aria-describedby": "live-tick-error" });
  const submit = h("form", { class: "card", id: "submit-form", "aria-labelledby": "submit-title", novalidate: true },
    h("h2", { id: "submit-title", text: "The job" }),
    h("div", { class: "row" },
      field("example", "Start from an example", example),
      field("job-file", "Or upload a job file", file)),
    field("job", "Job (JSON)", jobText),
    h("div", { class: "row" },
      field("target", "Target", target), field("priority", "Priority", priority),
      field("live", "Live (steer it while it runs)", liveBox),
      field("live-tick", "Tick period (µs)", tick)),
    h("div", { class: "actions" }, h("button", { type: "submit", id: "submit", text: "Submit" })));
  main.append(submit, design);

  example.addEventListener("change", () => {
    if (example.value === "") return;
    jobText.value = JSON.stringify(examples[Number(example.value)], null, 2);
    designed = null;
  });
  file.addEventListener("change", async () => {
    if (file.files.length) {
      jobText.value = await file.files[0].text();
      designed = null;
    }
  });

  design.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(design);
    const value = (id) => Number($(id).value);
    const request = {
      seqgen: {
        nodes: value("seqgen-nodes"), t_isi: value("seqgen-t_isi"), steps: value("seqgen-steps"),
        speed_isi: value("seqgen-speed_isi"), radius_isi: value("seqgen-radius_isi"), direction: $("seqgen-direction").value,
      },
    };
    if (shape.value === "circle") request.shape = "circle";
    if (shape.value === "rose") request.shape = `rose:${value("seqgen-shape-k")}`;
    if (shape.value === "harmonic") request.shape = `harmonic:${value("seqgen-shape-k")},${value("seqgen-shape-a")}`;
    $("design-outcome").textContent = "Designing…";
    try {
      designed = await api("/v1/seqgen", { method: "POST", body: request });
      jobText.value = JSON.stringify(designed.job, null, 2);
      $("design-outcome").textContent = designed.mse === null
        ? `Designed: ${designed.job.network.populations.length} populations. Review the job above and submit it.`
        : `Designed and fitted to the ${shape.value}: MSE ${designed.mse.toFixed(4)}. Review the job above and submit it.`;
      jobText.focus();
    } catch (error) {
      $("design-outcome").textContent = "";
      const fields = {};
      for (const f of ["nodes", "t_isi", "steps", "speed_isi", "radius_isi"]) fields[`seqgen.${f}`] = `seqgen-${f}`;
      fields.shape = "seqgen-shape";
      showRefusal(error, fields, "seqgen-nodes");
    }
  });

  submit.addEventListener("submit", async (event) => {
    event.preventDefault();
    clearErrors(submit);
    let job;
    try {
      job = JSON.parse(jobText.value);
    } catch (error) {
      showRefusal({ field: null, message: `the job is not JSON: ${error.message}` }, {}, "job");
      return;
    }
    const submission = { target: target.value, priority: Number(priority.value), job };
    if (liveBox.checked) {
      // The job page sends a keep-alive each second, but a browser may slow a hidden tab's
      // timers to one a minute: the lease outlasts that.
      submission.live = { tick_us: Number(tick.value), lease_ms: 120000 };
      if (designed && JSON.stringify(designed.job) === JSON.stringify(job)) submission.live.seqgen = designed.seqgen;
    }
    try {
      const status = await api("/v1/jobs", { method: "POST", body: submission });
      if (designed && designed.targets) sessionStorage.setItem(TARGETS_KEY + status.id, JSON.stringify(designed.targets));
      location.hash = `#/job/${encodeURIComponent(status.id)}`;
    } catch (error) {
      const input = showRefusal(error, { job: "job", target: "target", priority: "priority", "live.tick_us": "live-tick", live: "live-tick" }, "job");
      if (input === jobText && error.field) selectField(jobText, error.field);
    }
  });
}

// ---- admin --------------------------------------------------------------------------------

async function pageAdmin(main, _, signal) {
  main.append(h("h1", { text: "Admin" }));
  const stateCard = h("section", { class: "card", id: "admin-state" });
  const usageCard = h("section", { class: "card", id: "admin-usage" });
  main.append(stateCard, usageCard);
  const showState = (state) => {
    const flags = [["paused", state.paused], ["draining", state.draining], ["quarantined", state.quarantined]];
    fill(stateCard, h("h2", { text: "The service" }),
      h("dl", { class: "facts" }, flags.flatMap(([k, v]) => [h("dt", { text: k }), h("dd", { id: `admin-${k}`, text: v ? "yes" : "no" })]),
        h("dt", { text: "faults in a row" }), h("dd", { text: `${state.consecutive_faults} of ${state.quarantine_after}` })),
      state.quarantine_reason ? h("p", { class: "field-error", text: state.quarantine_reason }) : null,
      h("div", { class: "actions" }, ["pause", "resume", "drain", "quarantine", "release"].map((action) =>
        h("button", { type: "button", id: `admin-${action}`, class: action === "quarantine" ? "danger" : "secondary", text: action, onclick: async () => {
          try {
            showState(await api(`/v1/admin/${action}`, { method: "POST" }));
            notice(`Done: ${action}.`);
          } catch (error) {
            quietly(error);
          }
        } }))));
  };
  const refresh = async () => {
    showState(await api("/v1/admin", { signal }));
    const usage = await api("/v1/admin/usage", { signal });
    fill(usageCard, h("h2", { text: "Use per owner" }), usage.length === 0 ? h("p", { class: "muted", text: "No use yet." })
      : h("div", { class: "table-wrap" }, h("table", { id: "usage-table" },
        h("thead", {}, h("tr", {}, ["Owner", "Board, last hour", "Board, last day", "Queued"].map((t) => h("th", { scope: "col", text: t })))),
        h("tbody", {}, usage.map((u) => h("tr", {}, h("td", { text: u.owner }), h("td", { text: duration(u.board_ms_hour) }),
          h("td", { text: duration(u.board_ms_day) }), h("td", { text: u.queued })))))));
  };
  await refresh();
  every(3000, () => refresh().catch(quietly), signal);
}

// ---- start --------------------------------------------------------------------------------

$("sign-out").addEventListener("click", () => signOut());
window.addEventListener("hashchange", route);
(async () => {
  if (app.token) await learnRole();
  route();
})();
