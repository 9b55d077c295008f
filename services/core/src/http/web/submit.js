// The submit page: a job written or taken from the examples, checked by the service, submitted.

import { $, TARGETS_KEY, api, h } from "./core.js";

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

export async function pageSubmit(main, _, signal) {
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
