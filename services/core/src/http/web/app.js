// The s2gate web interface: a page per hash route, drawn from the public /v1 API with the
// token the user signed in with (kept in this tab's session storage, sent as a bearer header).
// Everything is built with DOM calls and textContent: job names and messages are user data.
// Here: signing in and the routes; each page is a module of its own, on core.js's helpers.

import { $, TOKEN_KEY, api, app, h, quietly, signOut } from "./core.js";
import { pageAdmin } from "./admin.js";
import { pageJob } from "./job.js";
import { pageJobs } from "./jobs.js";
import { pageLab } from "./lab.js";
import { pageSubmit } from "./submit.js";

// ---- sign-in and routing --------------------------------------------------------------------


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

// ---- start --------------------------------------------------------------------------------

$("sign-out").addEventListener("click", () => signOut());
window.addEventListener("hashchange", route);
app.route = route;
(async () => {
  if (app.token) await learnRole();
  route();
})();
