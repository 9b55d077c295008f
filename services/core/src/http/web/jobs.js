// The caller's jobs, refreshed while the page is open.

import { STATES, api, app, badge, every, fill, h, localTime, quietly } from "./core.js";

// ---- my jobs ------------------------------------------------------------------------------

export async function pageJobs(main, _, signal) {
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
