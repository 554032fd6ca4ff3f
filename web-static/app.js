// The wiprig results dashboard: one page, hash routes, plain DOM, uPlot for the plots. This file
// is the router and the page's chrome (the token form, the skip link); the views are in views/.
//
//   #/                      campaigns: list, start (preset or pasted spec), cancel, rerun
//   #/campaign/ID           a campaign's runs
//   #/run/ID                a run: verdicts, plots (zoom re-fetches the window), steps, metrics
//   #/live/ID               a running run's channels over SSE
//   #/compare?a=run:1&b=..  two runs or campaigns side by side
//   #/timing/ID             jitter histogram and overruns of a realtime run
//   #/rigs                  where runs run: the server's own workers and the rig agents
//
// A view is `async (root, params, ctx)`: it fills `root` and resolves once loaded (the route is
// then in `window.wiprig.ready`); `ctx` (a ViewContext) holds its cleanups, polling and abort
// signal, and goes away with the view.

import { api, h, token, loadMetrics } from "./util.js";
import { hook } from "./views/common.js";
import { campaignsView } from "./views/campaigns.js";
import { campaignView } from "./views/campaign.js";
import { runView } from "./views/run.js";
import { liveView } from "./views/live.js";
import { compareView } from "./views/compare.js";
import { timingView } from "./views/timing.js";
import { rigsView } from "./views/rigs.js";

// ---------------------------------------------------------------- routing and view lifecycle

/** What a view may use: cleanups, polling, an abort signal for its requests. */
class ViewContext {
  constructor() {
    this.cleanups = [];
    this.controller = new AbortController();
    this.alive = true;
  }
  get signal() {
    return this.controller.signal;
  }
  /** Loads the current route again (a fresh view replaces this one). */
  reload() {
    if (this.alive) route();
  }
  onCleanup(fn) {
    this.cleanups.push(fn);
  }
  /** Calls `fn` every `ms` (after it settles) until the view goes away or `fn` returns false. */
  every(ms, fn) {
    let timer;
    const tick = async () => {
      if (!this.alive) return;
      let again = true;
      try {
        again = (await fn()) !== false;
      } catch (e) {
        if (e.name !== "AbortError") console.warn("poll:", e.message);
      }
      if (again && this.alive) timer = setTimeout(tick, ms);
    };
    timer = setTimeout(tick, ms);
    this.onCleanup(() => clearTimeout(timer));
  }
  destroy() {
    this.alive = false;
    this.controller.abort();
    for (const f of this.cleanups.reverse()) {
      try {
        f();
      } catch (e) {
        console.warn("cleanup:", e);
      }
    }
  }
}

const routes = [
  [/^\/?$/, campaignsView, "campaigns"],
  [/^\/campaigns\/?$/, campaignsView, "campaigns"],
  [/^\/campaign\/(\d+)$/, campaignView, "campaigns"],
  [/^\/run\/(\d+)$/, runView, "campaigns"],
  [/^\/live\/(\d+)$/, liveView, "campaigns"],
  [/^\/timing\/(\d+)$/, timingView, "campaigns"],
  [/^\/compare$/, compareView, "compare"],
  [/^\/rigs\/?$/, rigsView, "rigs"],
];

let current = null;

async function route() {
  const raw = location.hash.replace(/^#/, "") || "/";
  const path = raw.split("?")[0];
  if (current) current.destroy();
  const ctx = (current = new ViewContext());
  const root = document.getElementById("view");
  root.replaceChildren();
  hook.ready = null;
  let found = false;
  for (const [re, view, nav] of routes) {
    const m = path.match(re);
    if (!m) continue;
    found = true;
    for (const a of document.querySelectorAll("nav a[data-nav]")) {
      a.toggleAttribute("aria-current", a.dataset.nav === nav);
      if (a.dataset.nav === nav) a.setAttribute("aria-current", "page");
    }
    try {
      // Units and headline columns come from the server's metrics table (fetched once).
      await loadMetrics();
      if (!ctx.alive) return;
      await view(root, m.slice(1), ctx);
      if (ctx.alive) hook.ready = raw;
    } catch (e) {
      if (e.name === "AbortError" || !ctx.alive) return;
      root.append(h("p", { class: "alert", role: "alert" }, `Could not load this view: ${e.message}`));
      hook.ready = raw;
    }
    break;
  }
  if (!found) {
    root.append(h("h1", {}, "Not found"), h("p", {}, "No such view. ", h("a", { href: "#/" }, "Back to the campaigns")));
    hook.ready = raw;
  }
  // Move focus to the new view's heading, so keyboard and screen reader users land on it.
  const h1 = root.querySelector("h1");
  if (h1 && ctx.alive) {
    h1.setAttribute("tabindex", "-1");
    h1.focus({ preventScroll: true });
  }
}

window.addEventListener("hashchange", route);
window.addEventListener("DOMContentLoaded", route);

/** The header bar's token form: kept for this browser tab only (sessionStorage). */
function tokenForm() {
  const input = h("input", { id: "api-token", type: "password", autocomplete: "off", placeholder: "bearer token", size: 14, value: token.get() });
  const state = h("span", { class: "token-state", "aria-live": "polite" }, token.get() ? "set" : "");
  return h(
    "form",
    {
      class: "token-form",
      "aria-label": "API token",
      onsubmit: (ev) => {
        ev.preventDefault();
        token.set(input.value.trim());
        state.textContent = token.get() ? "set" : "cleared";
      },
    },
    h("label", { for: "api-token" }, "API token"),
    input,
    h("button", { type: "submit" }, "Save"),
    state,
  );
}
/**
 * The token form goes in the header only when the server wants a token for writes (`/api/health`
 * says `auth.token_required`), or when it cannot tell (the health call failed, an older server):
 * hidden until then. Its `data-auth` says which: `required`, `none` or `unknown`.
 */
async function mountTokenForm() {
  const form = tokenForm();
  form.hidden = true;
  document.querySelector("header.top")?.append(form);
  let required = null;
  try {
    const health = await api("/api/health");
    if (health && health.auth && typeof health.auth.token_required === "boolean") required = health.auth.token_required;
  } catch (e) {
    console.warn("health:", e.message);
  }
  form.dataset.auth = required === null ? "unknown" : required ? "required" : "none";
  form.hidden = required === false;
}
window.addEventListener("DOMContentLoaded", mountTokenForm);

// The skip link focuses the view without touching the hash (the hash is the route).
document.addEventListener("click", (ev) => {
  const a = ev.target.closest && ev.target.closest("a.skip");
  if (!a) return;
  ev.preventDefault();
  const main = document.getElementById("view");
  (main.querySelector("h1") || main).focus();
});
