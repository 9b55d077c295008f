// The lab page: the board's state, its last hour, the sessions holding runners, the queue and
// the lab's services, followed live.

import { api, badge, duration, events, fill, h, localTime, notice } from "./core.js";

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

export async function pageLab(main, _, signal) {
  main.append(h("h1", { text: "The lab" }));
  const live = h("p", { class: "muted", id: "lab-live", text: "Connecting…" });
  const board = h("div", { class: "card", id: "lab-board" });
  const usage = h("div", { class: "card", id: "lab-usage" });
  const queue = h("div", { class: "card", id: "lab-queue" });
  const faults = h("div", { class: "card", id: "lab-faults" });
  const members = h("div", { class: "card", id: "lab-members" });
  const sessions = h("div", { class: "card", id: "lab-sessions" });
  main.append(live, h("div", { class: "grid" }, board, usage), sessions, members, queue, faults);
  // Its owner closes a session, an admin ends anyone's: the id is shown to exactly those.
  const end = async (id, button) => {
    button.disabled = true;
    try {
      await api(`/v1/sessions/${encodeURIComponent(id)}`, { method: "DELETE" });
      notice(`Session ${id} is closing.`);
    } catch (error) {
      button.disabled = false;
      notice(`Session ${id}: ${error.message}`, true);
    }
  };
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
    const held = view.sessions || [];
    fill(sessions, h("h2", { text: "Sessions" }), held.length === 0
      ? h("p", { class: "muted", text: "No runner is held." })
      : h("div", { class: "table-wrap" }, h("table", { id: "sessions-table" },
        h("thead", {}, h("tr", {}, ["Runner", "State", "Session", "Holds", "Held for", "Time left", "Runs", ""].map((t) => h("th", { scope: "col", text: t })))),
        h("tbody", {}, held.map((s) => h("tr", { class: s.mine ? "mine" : "" },
          h("td", { text: s.runner }), h("td", {}, badge(s.state)),
          h("td", {}, s.id ? h("span", { text: s.id }) : h("span", { class: "muted", text: "another user's session" }),
            s.mine ? h("span", { class: "muted", text: " (yours)" }) : s.owner ? h("span", { class: "muted", text: ` (${s.owner})` }) : null),
          // A session holds its whole runner: on the board, every user PE of it.
          h("td", { text: s.runner === "board" && runner ? `all ${runner.status.user_pes} PEs` : "the whole runner" }),
          h("td", { text: s.opened_ms === null ? "waiting" : duration(view.at_ms - s.opened_ms) }),
          h("td", { text: s.ends_by_ms === null ? "–" : duration(Math.max(0, s.ends_by_ms - view.at_ms)) }),
          h("td", { text: s.runs }),
          h("td", {}, s.id ? h("button", {
            class: "end-session", type: "button", text: s.mine ? "Close" : "End",
            onclick: (event) => end(s.id, event.currentTarget),
          }) : null)))))));
    fill(queue, h("h2", { text: "Queue" }), view.queue.length === 0
      ? h("p", { class: "muted", text: "Nothing is waiting." })
      : h("div", { class: "table-wrap" }, h("table", { id: "queue-table" },
        h("thead", {}, h("tr", {}, ["Runner", "Place", "Job", "Priority", "Kind", "Starts in"].map((t) => h("th", { scope: "col", text: t })))),
        h("tbody", {}, view.queue.map((q) => h("tr", { class: q.mine ? "mine" : "" },
          h("td", { text: q.runner }), h("td", { text: q.position }),
          h("td", {}, q.id ? h("a", { href: `#/job/${encodeURIComponent(q.id)}`, text: q.id }) : h("span", { class: "muted", text: "another user's job" }),
            q.mine ? h("span", { class: "muted", text: " (yours)" }) : q.owner ? h("span", { class: "muted", text: ` (${q.owner})` }) : null),
          h("td", { text: q.priority }), h("td", { text: q.session ? "session" : q.live ? "live" : "batch" }),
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
