// The wiprig results dashboard: one page, hash routes, plain DOM, uPlot for the plots.
//
//   #/                      campaigns: list, start (preset or pasted spec), cancel, rerun
//   #/campaign/ID           a campaign's runs
//   #/run/ID                a run: verdicts, plots (zoom re-fetches the window), steps, metrics
//   #/live/ID               a running run's channels over SSE
//   #/compare?a=run:1&b=..  two runs or campaigns side by side
//   #/timing/ID             jitter histogram and overruns of a realtime run

import {
  api, h, num, date, elapsed, unitOf, withUnit, opSymbol, badge, verdictBadge,
  TERMINAL_CAMPAIGN, TERMINAL_RUN, hashQuery, token,
} from "./util.js";
import { timePlot, barPlot, histogramPlot, COLORS } from "./plots.js";

const hook = (window.wiprig ||= { plots: {}, ready: null, events: [] });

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

/** The text of a failure; a 401 says where the token goes. */
function failure(e) {
  return e.status === 401 ? `${e.message} (set the API token in the header bar)` : e.message;
}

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
window.addEventListener("DOMContentLoaded", () => document.querySelector("header.top")?.append(tokenForm()));

/** A message region; `show(text, kind)` replaces its content. */
function messageBox() {
  const el = h("div", { class: "message", role: "status", "aria-live": "polite" });
  return {
    el,
    show(text, kind = "info") {
      el.className = `message message-${kind}`;
      el.setAttribute("role", kind === "error" ? "alert" : "status");
      el.replaceChildren(...(Array.isArray(text) ? text : [text]));
    },
    clear() {
      el.className = "message";
      el.replaceChildren();
    },
  };
}

function section(title, ...children) {
  return h("section", { class: "card" }, h("h2", {}, title), ...children);
}

function metaList(pairs) {
  return h(
    "dl",
    { class: "meta" },
    pairs.filter(Boolean).map(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]),
  );
}

const firmwareText = (fw) => (fw ? `${fw.name} ${fw.version}` : "—");

// ---------------------------------------------------------------- campaigns

/** Per-campaign details the list does not carry (firmware, failed runs); final ones cached. */
const campaignExtras = new Map();

async function extrasOf(c, signal) {
  const cached = campaignExtras.get(c.id);
  if (cached && cached.final) return cached;
  const { runs } = await api(`/api/campaigns/${c.id}`, { signal });
  const failed = runs.filter((r) => r.passed === false).length;
  const errored = runs.filter((r) => TERMINAL_RUN.has(r.status) && r.status !== "cancelled" && r.passed === null).length;
  const cancelled = runs.filter((r) => r.status === "cancelled").length;
  let firmware = cached && cached.firmware;
  if (!firmware) {
    const done = runs.find((r) => r.status !== "queued" && r.status !== "cancelled" && r.status !== "running") ||
      runs.find((r) => r.status === "running");
    if (done) {
      const { run } = await api(`/api/runs/${done.id}`, { signal });
      firmware = run.firmware;
    }
  }
  const extras = { failed, errored, cancelled, firmware, runs, final: TERMINAL_CAMPAIGN.has(c.status) };
  campaignExtras.set(c.id, extras);
  return extras;
}

async function cancelCampaign(id, msg) {
  try {
    const r = await api(`/api/campaigns/${id}/cancel`, { method: "POST" });
    msg.show(`Campaign ${id}: cancelling (${r.runs_cancelled} queued run(s) cancelled).`, "ok");
  } catch (e) {
    msg.show(`Cannot cancel campaign ${id}: ${failure(e)}`, "error");
  }
}

async function rerunCampaign(id, msg) {
  try {
    const r = await api(`/api/campaigns/${id}/rerun`, { method: "POST" });
    location.hash = `#/campaign/${r.id}`;
  } catch (e) {
    msg.show(`Cannot rerun campaign ${id}: ${failure(e)}`, "error");
  }
}

function progressCell(c) {
  const total = c.runs_total || 0;
  return h(
    "td",
    { class: "progress-cell" },
    h("progress", { max: Math.max(total, 1), value: c.runs_finished, "aria-label": `campaign ${c.id} progress` }),
    ` ${c.runs_finished}/${total}`,
  );
}

async function campaignsView(root, _params, ctx) {
  const msg = messageBox();
  root.append(h("h1", {}, "Campaigns"), msg.el);

  // Start a campaign: a preset, or a pasted spec.
  const presets = await api("/api/presets", { signal: ctx.signal });
  const presetSelect = h(
    "select",
    { id: "preset", name: "preset" },
    presets.map((p) => h("option", { value: p.name }, `${p.name} — ${p.description}`)),
  );
  const linkSelect = (id) =>
    h(
      "select",
      { id, name: "link" },
      h("option", { value: "" }, "as in the spec"),
      h("option", { value: "wire" }, "wire (codec in the loop)"),
      h("option", { value: "in-process" }, "in-process"),
      h("option", { value: "pty" }, "pty (firmware process)"),
    );
  const presetLink = linkSelect("preset-link");
  const specLink = linkSelect("spec-link");
  const specText = h("textarea", {
    id: "spec", name: "spec", rows: 12, spellcheck: "false",
    placeholder: '{"name": "my-campaign", "scenarios": [...]}',
  });
  const start = async (body, button) => {
    button.disabled = true;
    msg.show("Starting…");
    try {
      const r = await api("/api/campaigns", { method: "POST", body });
      msg.show(`Campaign ${r.id} started.`, "ok");
      location.hash = `#/campaign/${r.id}`;
    } catch (e) {
      msg.show(`Not started: ${failure(e)}`, "error");
    } finally {
      button.disabled = false;
    }
  };
  const presetForm = h(
    "form",
    {
      class: "inline-form",
      "aria-label": "start a campaign from a preset",
      onsubmit: (ev) => {
        ev.preventDefault();
        const body = { preset: presetSelect.value };
        if (presetLink.value) body.link = presetLink.value;
        start(body, ev.submitter || presetForm.querySelector("button"));
      },
    },
    h("label", { for: "preset" }, "Preset"),
    presetSelect,
    h("label", { for: "preset-link" }, "Link"),
    presetLink,
    h("button", { type: "submit", class: "primary", id: "start-preset" }, "Start preset"),
  );
  const specForm = h(
    "form",
    {
      "aria-label": "start a campaign from a spec",
      onsubmit: (ev) => {
        ev.preventDefault();
        let spec;
        try {
          spec = JSON.parse(specText.value);
        } catch (e) {
          msg.show(`The spec is not valid JSON: ${e.message}`, "error");
          specText.focus();
          return;
        }
        const body = { spec };
        if (specLink.value) body.link = specLink.value;
        start(body, ev.submitter || specForm.querySelector("button[type=submit]"));
      },
    },
    h("label", { for: "spec" }, "Campaign spec (JSON, see server/src/rig/spec.rs)"),
    specText,
    h(
      "div",
      { class: "row" },
      h(
        "button",
        {
          type: "button",
          onclick: () => {
            const p = presets.find((p) => p.name === presetSelect.value);
            if (p) specText.value = JSON.stringify(p.spec, null, 2);
          },
        },
        "Fill with the selected preset",
      ),
      h("label", { for: "spec-link" }, "Link"),
      specLink,
      h("button", { type: "submit", class: "primary", id: "start-spec" }, "Start from spec"),
    ),
  );
  root.append(
    section("Start a campaign", presetForm, h("details", {}, h("summary", {}, "Paste a spec"), specForm)),
  );

  // The list, with filters and paging.
  const statusFilter = h(
    "select",
    { id: "status-filter" },
    h("option", { value: "" }, "any"),
    ["queued", "running", "completed", "cancelled", "failed"].map((s) => h("option", { value: s }, s)),
  );
  const firmwareFilter = h("input", { id: "firmware-filter", type: "search", placeholder: "name or version" });
  let page = 1;
  const perPage = 25;
  const tbody = h("tbody");
  const pager = h("div", { class: "row pager" });
  const table = h(
    "table",
    { class: "data", id: "campaigns" },
    h("caption", { class: "sr-only" }, "Campaigns, newest first"),
    h(
      "thead",
      {},
      h(
        "tr",
        {},
        ["#", "Name", "Status", "Progress", "Passed", "Failed", "Firmware", "Created", "Actions"].map((c) =>
          h("th", { scope: "col" }, c),
        ),
      ),
    ),
    tbody,
  );
  const filters = h(
    "form",
    {
      class: "inline-form",
      "aria-label": "filter campaigns",
      onsubmit: (ev) => {
        ev.preventDefault();
        page = 1;
        refresh(true);
      },
    },
    h("label", { for: "status-filter" }, "Status"),
    statusFilter,
    h("label", { for: "firmware-filter" }, "Firmware"),
    firmwareFilter,
    h("button", { type: "submit" }, "Filter"),
  );
  statusFilter.addEventListener("change", () => {
    page = 1;
    refresh(true);
  });
  root.append(section("All campaigns", filters, h("div", { class: "table-wrap" }, table), pager));

  let lastKey = "";
  let anyActive = false;
  async function refresh(force) {
    const q = new URLSearchParams({ page, per_page: perPage });
    if (statusFilter.value) q.set("status", statusFilter.value);
    if (firmwareFilter.value.trim()) q.set("firmware", firmwareFilter.value.trim());
    const list = await api(`/api/campaigns?${q}`, { signal: ctx.signal });
    const extras = await Promise.all(list.items.map((c) => extrasOf(c, ctx.signal).catch(() => null)));
    anyActive = list.items.some((c) => !TERMINAL_CAMPAIGN.has(c.status));
    const key = JSON.stringify([list, extras.map((e) => e && [e.failed, e.errored, e.cancelled, e.firmware])]);
    if (!force && key === lastKey) return;
    lastKey = key;
    const focused = document.activeElement && document.activeElement.id;
    tbody.replaceChildren(
      ...(list.items.length === 0
        ? [h("tr", {}, h("td", { colspan: 9, class: "empty" }, "No campaigns yet: start one above."))]
        : list.items.map((c, i) => campaignRow(c, extras[i], msg))),
    );
    const pages = Math.max(1, Math.ceil(list.total / perPage));
    pager.replaceChildren(
      h("span", {}, `${list.total} campaign(s) · page ${list.page} of ${pages}`),
      h("button", { type: "button", disabled: page <= 1, onclick: () => { page--; refresh(true); } }, "Newer"),
      h("button", { type: "button", disabled: page >= pages, onclick: () => { page++; refresh(true); } }, "Older"),
    );
    if (focused) document.getElementById(focused)?.focus();
  }
  await refresh(true);
  let slow = 0;
  ctx.every(1000, async () => {
    // Quick while something runs; every 5 s otherwise (campaigns started elsewhere show up).
    if (anyActive || ++slow % 5 === 0) await refresh(false);
  });
}

function campaignRow(c, extras, msg) {
  const actions = h("td", { class: "actions" });
  if (!TERMINAL_CAMPAIGN.has(c.status)) {
    actions.append(
      h("button", { type: "button", id: `cancel-${c.id}`, class: "danger", onclick: () => cancelCampaign(c.id, msg) }, "Cancel"),
    );
  } else {
    actions.append(h("button", { type: "button", id: `rerun-${c.id}`, onclick: () => rerunCampaign(c.id, msg) }, "Rerun"));
  }
  actions.append(h("a", { href: `#/compare?a=campaign:${c.id}`, class: "button-link" }, "Compare…"));
  const failed = extras ? extras.failed : c.runs_finished - c.runs_passed;
  return h(
    "tr",
    { dataset: { campaign: c.id, status: c.status } },
    h("td", {}, h("a", { href: `#/campaign/${c.id}` }, String(c.id))),
    h("td", {}, h("a", { href: `#/campaign/${c.id}` }, c.name), c.preset ? h("span", { class: "muted" }, ` (${c.preset})`) : null),
    h("td", {}, badge(c.status)),
    progressCell(c),
    h("td", { class: "num pass-count" }, String(c.runs_passed)),
    h("td", { class: `num fail-count${failed ? " has-fail" : ""}` }, String(failed),
      extras && extras.errored ? h("span", { class: "muted" }, ` +${extras.errored} no verdict`) : null,
      extras && extras.cancelled ? h("span", { class: "muted" }, ` +${extras.cancelled} cancelled`) : null),
    h("td", {}, firmwareText(extras && extras.firmware)),
    h("td", {}, h("time", { datetime: c.created_at }, date(c.created_at))),
    actions,
  );
}

async function campaignView(root, [id], ctx) {
  const msg = messageBox();
  const head = h("div");
  const tbody = h("tbody");
  root.append(
    head,
    msg.el,
    section(
      "Runs",
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "data", id: "runs" },
          h(
            "thead",
            {},
            h("tr", {}, ["#", "Label", "Sweep point", "Status", "Verdict", "Max tilt", "Final φ", "F̂d error RMS", "Firmware", "Links"].map((c) =>
              h("th", { scope: "col" }, c))),
          ),
          tbody,
        ),
      ),
    ),
  );
  const details = new Map();
  let lastKey = "";
  async function refresh() {
    const { campaign: c, runs } = await api(`/api/campaigns/${id}`, { signal: ctx.signal });
    // Run details (metrics, firmware) for the first 200 runs; finished ones are fetched once.
    await Promise.all(
      runs.slice(0, 200).map(async (r) => {
        const d = details.get(r.id);
        if (d && TERMINAL_RUN.has(d.run.status)) return;
        if (!TERMINAL_RUN.has(r.status) && d) return;
        details.set(r.id, await api(`/api/runs/${r.id}`, { signal: ctx.signal }));
      }),
    );
    const key = JSON.stringify([c, runs]);
    if (key !== lastKey) {
      lastKey = key;
      const failed = runs.filter((r) => r.passed === false).length;
      const actions = h("div", { class: "row" });
      if (!TERMINAL_CAMPAIGN.has(c.status)) {
        actions.append(h("button", { type: "button", class: "danger", id: "cancel", onclick: () => cancelCampaign(c.id, msg) }, "Cancel campaign"));
      } else {
        actions.append(h("button", { type: "button", id: "rerun", onclick: () => rerunCampaign(c.id, msg) }, "Rerun"));
      }
      actions.append(h("a", { class: "button-link", href: `#/compare?a=campaign:${c.id}` }, "Compare with another campaign…"));
      const fw = [...details.values()].map((d) => d.run.firmware).find(Boolean);
      head.replaceChildren(
        h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", `campaign ${c.id}`),
        h("h1", {}, `Campaign ${c.id}: ${c.name} `, badge(c.status)),
        c.spec && c.spec.description ? h("p", { class: "lead" }, c.spec.description) : null,
        metaList([
          ["Preset", c.preset || "— (pasted spec)"],
          ["Progress", h("span", {}, h("progress", { max: Math.max(1, c.runs_total), value: c.runs_finished }), ` ${c.runs_finished}/${c.runs_total} runs`)],
          ["Verdicts", h("span", {}, badge(`${c.runs_passed} passed`, "pass"), " ", badge(`${failed} failed`, failed ? "fail" : "none"))],
          ["Firmware", firmwareText(fw)],
          ["Link / timing", `${c.spec.link} · ${c.spec.timing.mode} at ${c.spec.timing.rate_hz} Hz`],
          ["Seed", String(c.seed)],
          ["Created", date(c.created_at)],
          ["Ran for", elapsed(c.started_at, c.finished_at)],
          c.error ? ["Error", h("span", { class: "fail-text" }, c.error)] : null,
        ]),
        actions,
      );
    }
    tbody.replaceChildren(
      ...runs.map((r) => {
        const d = details.get(r.id);
        const m = (d && d.run.metrics) || {};
        const sweep = d && Array.isArray(d.run.sweep_values) && d.run.sweep_values.length
          ? d.run.sweep_values.map(([k, v]) => `${k}=${num(v)}`).join(", ")
          : "—";
        const links = [h("a", { href: `#/run/${r.id}` }, "details")];
        if (r.status === "running") links.push(" · ", h("a", { href: `#/live/${r.id}` }, "live"));
        if (d && d.run.run_spec && d.run.run_spec.timing && d.run.run_spec.timing.mode === "realtime") {
          links.push(" · ", h("a", { href: `#/timing/${r.id}` }, "timing"));
        }
        return h(
          "tr",
          { dataset: { run: r.id } },
          h("td", {}, h("a", { href: `#/run/${r.id}` }, String(r.id))),
          h("td", {}, r.label),
          h("td", {}, sweep),
          h("td", {}, badge(r.status)),
          h("td", {}, verdictBadge(r.passed, r.status)),
          h("td", { class: "num" }, m.max_tilt_deg !== undefined ? `${num(m.max_tilt_deg, 3)}°` : "—"),
          h("td", { class: "num" }, m.final_phi_rad !== undefined ? `${num(m.final_phi_rad, 3)} rad` : "—"),
          h("td", { class: "num" }, m.fd_error_rms_n !== undefined ? `${num(m.fd_error_rms_n, 3)} N` : "—"),
          h("td", {}, firmwareText(d && d.run.firmware)),
          h("td", {}, links),
        );
      }),
    );
    return !TERMINAL_CAMPAIGN.has(c.status);
  }
  await refresh();
  ctx.every(1000, refresh);
}

// ---------------------------------------------------------------- run

let modelParams = null;
async function referenceParams() {
  if (!modelParams) modelParams = api("/api/model").then((m) => m.params).catch(() => ({ V_max: 24 }));
  return modelParams;
}

/** The figures a run's plots need: tilt bound (rad) and the battery rail (V). */
async function runLimits(run) {
  const scenario = (run.run_spec && run.run_spec.scenarios && run.run_spec.scenarios[0]) || {};
  const tiltDeg = (run.metrics && run.metrics.tilt_limit_deg) || scenario.tilt_limit_deg || 20;
  const params = (run.run_spec && run.run_spec.plant && run.run_spec.plant.params) || {};
  const vmax = typeof params.V_max === "number" ? params.V_max : (await referenceParams()).V_max || 24;
  return { tiltDeg, tiltRad: (tiltDeg * Math.PI) / 180, vmax };
}

/** The paper's plots of a run, as plot specs (channels, labels, units, limit lines). */
function runPlotSpecs(limits, prefix) {
  const deg = num(limits.tiltDeg, 3);
  return [
    {
      name: `${prefix}theta`,
      title: "Pitch θ and its estimate θ̂, with the tilt bound",
      yLabel: "pitch [rad]",
      series: [
        { channel: "theta", label: "θ true [rad]", stroke: COLORS.blue },
        { channel: "theta_hat", label: "θ̂ estimated [rad]", stroke: COLORS.orange, dash: [4, 2] },
      ],
      limits: [
        { label: `+${deg}° bound [rad]`, value: limits.tiltRad },
        { label: `−${deg}° bound [rad]`, value: -limits.tiltRad },
      ],
    },
    {
      name: `${prefix}phi`,
      title: "Wheel angle φ and reference φ_ref (paper Fig. 10)",
      yLabel: "wheel angle [rad]",
      series: [
        { channel: "phi", label: "φ [rad]", stroke: COLORS.blue },
        { channel: "phi_ref", label: "φ_ref [rad]", stroke: COLORS.green, dash: [6, 3] },
      ],
    },
    {
      name: `${prefix}td`,
      title: "Disturbance torque: true vs estimated (paper Fig. 8)",
      yLabel: "torque [N·m]",
      series: [
        { channel: "td_true", label: "T_d true [N·m]", stroke: COLORS.blue },
        { channel: "td_hat", label: "T̂_d estimated [N·m]", stroke: COLORS.orange },
      ],
    },
    {
      name: `${prefix}voltage`,
      title: "Motor voltage, with the saturation band beyond ±V_max",
      yLabel: "voltage [V]",
      series: [{ channel: "voltage", label: "V applied [V]", stroke: COLORS.purple }],
      limits: [
        { label: `+V_max ${num(limits.vmax)} V`, value: limits.vmax, shade: "above" },
        { label: `−V_max ${num(limits.vmax)} V`, value: -limits.vmax, shade: "below" },
      ],
    },
  ];
}

const PLOT_CHANNELS = ["theta", "theta_hat", "phi", "phi_ref", "td_true", "td_hat", "voltage"];

function criterionCard(v) {
  const window = v.window && (v.window.from_s !== undefined || v.window.to_s !== undefined)
    ? ` over [${v.window.from_s ?? "start"} s, ${v.window.to_s ?? "end"})`
    : "";
  return h(
    "li",
    { class: `criterion ${v.passed ? "criterion-pass" : "criterion-fail"}`, dataset: { metric: v.metric } },
    badge(v.passed ? "pass" : "fail"),
    h("span", { class: "criterion-metric" }, v.metric),
    h(
      "span",
      { class: "criterion-figures" },
      `value ${v.value === null || v.value === undefined ? "not measured" : withUnit(v.metric, v.value)} ${opSymbol(v.op)} limit ${withUnit(v.metric, v.limit)}${window}`,
    ),
    v.message ? h("span", { class: "muted criterion-message" }, v.message) : null,
  );
}

function metricsTable(metrics, timing) {
  const rows = [];
  for (const [k, v] of Object.entries(metrics || {})) {
    if (typeof v === "number" || typeof v === "boolean") rows.push([k, v]);
  }
  for (const [k, v] of Object.entries(timing || {})) {
    if (typeof v === "number") rows.push([k, v]);
  }
  return h(
    "table",
    { class: "data compact", id: "metrics" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Metric"), h("th", { scope: "col" }, "Value"), h("th", { scope: "col" }, "Unit"))),
    h("tbody", {}, rows.map(([k, v]) => h("tr", {}, h("td", {}, k), h("td", { class: "num" }, num(v, 5)), h("td", {}, unitOf(k))))),
  );
}

async function runView(root, [id], ctx) {
  const { run, criteria } = await api(`/api/runs/${id}`, { signal: ctx.signal });
  const terminal = TERMINAL_RUN.has(run.status);
  const spec = run.run_spec || {};
  const timing = spec.timing || {};
  const links = h("div", { class: "row" });
  links.append(h("a", { class: "button-link", href: `/api/runs/${id}/series.csv`, download: `run-${id}.csv`, id: "csv" }, "Download CSV (full rate)"));
  if (!terminal) links.append(h("a", { class: "button-link primary", href: `#/live/${id}` }, "Watch live"));
  if (timing.mode === "realtime") links.append(h("a", { class: "button-link", href: `#/timing/${id}` }, "Timing"));
  links.append(h("a", { class: "button-link", href: `#/compare?a=run:${id}` }, "Compare with another run…"));
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", `run ${id}`),
    h("h1", {}, `Run ${id}: ${run.label} `, verdictBadge(run.passed, run.status), " ", badge(run.status)),
    metaList([
      ["Firmware", firmwareText(run.firmware)],
      ["Link / timing", `${run.link} · ${timing.mode || "lockstep"} at ${timing.rate_hz || 1000} Hz`],
      ["Seed", String(run.seed)],
      ["Sweep point", Array.isArray(run.sweep_values) && run.sweep_values.length ? run.sweep_values.map(([k, v]) => `${k} = ${num(v)}`).join(", ") : "—"],
      ["Duration", run.metrics ? `${num(run.metrics.duration_s)} s (${run.metrics.samples} samples)` : "—"],
      ["Started", date(run.started_at)],
      ["Wall time", elapsed(run.started_at, run.finished_at)],
      run.end && run.end.status !== "completed" ? ["Ended", JSON.stringify(run.end)] : null,
      run.error ? ["Error", h("span", { class: "fail-text" }, run.error)] : null,
    ]),
    links,
  );
  if (!terminal) {
    root.append(h("p", { class: "message message-info", role: "status" }, `This run is ${run.status}; this page reloads when it is over.`));
    ctx.every(1500, async () => {
      const r = await api(`/api/runs/${id}`, { signal: ctx.signal });
      if (TERMINAL_RUN.has(r.run.status)) {
        route();
        return false;
      }
      return true;
    });
    return;
  }

  root.append(
    section(
      "Verdicts",
      criteria.length
        ? h("ul", { class: "criteria", id: "verdicts" }, criteria.map(criterionCard))
        : h("p", { class: "muted" }, "This scenario has no criteria."),
    ),
  );

  // Plots, sharing a cursor; a drag-select on any of them zooms all to that window, asking the
  // server for the window's decimated samples (peaks kept).
  const limits = await runLimits(run);
  const plotBox = h("div", { class: "plots" });
  const fromInput = h("input", { id: "zoom-from", type: "number", step: "any", inputmode: "decimal", size: 7 });
  const toInput = h("input", { id: "zoom-to", type: "number", step: "any", inputmode: "decimal", size: 7 });
  const zoomInfo = h("span", { class: "muted", id: "zoom-info", "aria-live": "polite" });
  const duration = (run.metrics && run.metrics.duration_s) || null;
  const zoomForm = h(
    "form",
    {
      class: "inline-form",
      "aria-label": "time window",
      onsubmit: (ev) => {
        ev.preventDefault();
        const a = parseFloat(fromInput.value);
        const b = parseFloat(toInput.value);
        if (Number.isFinite(a) && Number.isFinite(b) && a < b) zoomTo(a, b);
        else zoomInfo.textContent = "Give a window with from < to (seconds).";
      },
    },
    h("label", { for: "zoom-from" }, "From [s]"),
    fromInput,
    h("label", { for: "zoom-to" }, "to [s]"),
    toInput,
    h("button", { type: "submit" }, "Zoom"),
    h("button", {
      type: "button",
      id: "zoom-out",
      onclick: () => {
        if (!view.from && view.from !== 0) return;
        const mid = (view.from + view.to) / 2;
        const half = view.to - view.from;
        const lo = Math.max(0, mid - half);
        const hi = duration ? Math.min(duration, mid + half) : mid + half;
        if (duration && lo <= 0 && hi >= duration) zoomTo(null, null);
        else zoomTo(lo, hi);
      },
    }, "Zoom out ×2"),
    h("button", { type: "button", id: "zoom-reset", onclick: () => zoomTo(null, null) }, "Whole run"),
    zoomInfo,
  );
  root.append(
    section(
      "Plots",
      h("p", { class: "muted" }, "Drag across a plot to zoom into a time window (the server sends that window's samples); double-click or “Whole run” to go back."),
      zoomForm,
      plotBox,
    ),
  );
  const specs = runPlotSpecs(limits, "run-");
  const view = { from: null, to: null, token: 0 };
  const plots = specs.map((s) => timePlot(plotBox, { ...s, syncKey: `run-${id}`, onZoom: (a, b) => zoomTo(a, b) }));
  ctx.onCleanup(() => plots.forEach((p) => p.destroy()));

  async function zoomTo(from, to) {
    const token = ++view.token;
    const width = plotBox.clientWidth || 1000;
    const q = new URLSearchParams({
      max_points: String(Math.min(4000, Math.max(500, Math.round(width * 2)))),
      channels: PLOT_CHANNELS.join(","),
    });
    if (from !== null && to !== null) {
      q.set("from", String(Math.max(0, from)));
      q.set("to", String(to));
    }
    zoomInfo.textContent = "Loading…";
    const data = await api(`/api/runs/${id}/series?${q}`, { signal: ctx.signal });
    if (token !== view.token || !ctx.alive) return;
    view.from = from;
    view.to = to;
    for (const p of plots) p.setSeries(data.channels);
    const t = data.channels.theta ? data.channels.theta.t : [];
    fromInput.value = from === null ? (t.length ? num(t[0]) : "") : num(from, 6);
    toInput.value = to === null ? (t.length ? num(t[t.length - 1]) : "") : num(to, 6);
    zoomInfo.textContent = from === null
      ? `whole run: ${data.samples} samples${data.decimated ? " (decimated, peaks kept)" : ""}`
      : `window ${num(from, 4)}–${num(to, 4)} s: ${data.samples} samples${data.decimated ? " (decimated, peaks kept)" : ""}`;
    hook.events.push({ type: "series", run: Number(id), from, to, samples: data.samples });
    if (!data.samples) plotBox.dataset.empty = "true";
  }
  await zoomTo(null, null);

  // Paper Fig. 9: per-step true torque vs the estimate's mean and spread.
  const steps = (run.metrics && run.metrics.steps) || [];
  if (steps.length) root.append(stepsSection(steps, ctx));

  root.append(section("Metrics", h("div", { class: "table-wrap" }, metricsTable(run.metrics, run.timing))));
  if (Array.isArray(run.faults) && run.faults.length) {
    root.append(section("Faults injected", h("pre", { class: "json" }, JSON.stringify(run.faults, null, 2))));
  }
}

function stepsSection(steps, ctx) {
  const box = h("div", { class: "plots" });
  const sec = section(
    "Force staircase: per step (paper Fig. 9)",
    h("p", { class: "muted" }, "Each step: the true disturbance torque, the mean of the estimate over the step (after the observer settles), and its standard deviation (right axis)."),
    box,
  );
  const categories = steps.map((s, i) => `step ${i + 1}`);
  queueMicrotask(() => {
    const p = barPlot(box, {
      name: "run-steps",
      title: "Per-step torque: true, estimated mean, estimated std",
      categories,
      xLabel: `staircase step [#] (+${num(steps[0].true_force_n, 4)} N each)`,
      yLabel: "torque [N·m]",
      y2Label: "std of estimate [N·m]",
      groups: [
        { label: "T_d true [N·m]", values: steps.map((s) => s.true_torque_nm), stroke: COLORS.blue, fill: "rgba(31, 95, 191, 0.55)" },
        { label: "T̂_d mean [N·m]", values: steps.map((s) => s.mean_td_hat_nm), stroke: COLORS.orange, fill: "rgba(217, 115, 13, 0.55)" },
        { label: "T̂_d std [N·m]", values: steps.map((s) => s.std_td_hat_nm), stroke: COLORS.green, fill: "rgba(46, 125, 50, 0.55)", scale: "y2" },
      ],
    });
    ctx.onCleanup(() => p.destroy());
  });
  sec.append(
    h(
      "div",
      { class: "table-wrap" },
      h(
        "table",
        { class: "data compact", id: "steps" },
        h("thead", {}, h("tr", {}, ["Step", "Window [s]", "True F [N]", "True T [N·m]", "Mean T̂ [N·m]", "Error [%]", "Std T̂ [N·m]", "Samples"].map((c) => h("th", { scope: "col" }, c)))),
        h(
          "tbody",
          {},
          steps.map((s, i) => {
            const err = s.true_torque_nm ? (100 * (s.mean_td_hat_nm - s.true_torque_nm)) / s.true_torque_nm : null;
            return h(
              "tr",
              {},
              h("td", {}, String(i + 1)),
              h("td", {}, `${num(s.start_s)}–${s.end_s === null || s.end_s === undefined ? "end" : num(s.end_s)}`),
              h("td", { class: "num" }, num(s.true_force_n)),
              h("td", { class: "num" }, num(s.true_torque_nm)),
              h("td", { class: "num" }, num(s.mean_td_hat_nm)),
              h("td", { class: "num" }, err === null ? "—" : num(err, 3)),
              h("td", { class: "num" }, num(s.std_td_hat_nm, 3)),
              h("td", { class: "num" }, String(s.samples)),
            );
          }),
        ),
      ),
    ),
  );
  return sec;
}

// ---------------------------------------------------------------- live

/** Most rows the live view keeps; past that it keeps every other one (the shape survives). */
const LIVE_MAX_ROWS = 40000;

async function liveView(root, [id], ctx) {
  const { run } = await api(`/api/runs/${id}`, { signal: ctx.signal });
  const status = h("p", { class: "message message-info", id: "live-status", role: "status" }, "Connecting…");
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", h("a", { href: `#/run/${id}` }, `run ${id}`), " › live"),
    h("h1", {}, `Live: run ${id} (${run.label})`),
    status,
  );
  const limits = await runLimits(run);
  const box = h("div", { class: "plots" });
  root.append(section("Channels", box));
  const plots = runPlotSpecs(limits, "live-").map((s) => timePlot(box, { ...s, syncKey: `live-${id}`, height: 220 }));
  ctx.onCleanup(() => plots.forEach((p) => p.destroy()));

  const t = [];
  const cols = Object.fromEntries(PLOT_CHANNELS.map((c) => [c, []]));
  let received = 0;
  let pending = false;
  const redraw = () => {
    pending = false;
    if (!ctx.alive) return;
    for (const p of plots) p.setRows(t, cols);
  };
  const es = new EventSource(`/api/runs/${id}/live`);
  ctx.onCleanup(() => es.close());
  hook.live = { state: "connecting", rows: 0, end: null };
  es.addEventListener("open", () => {
    hook.live.state = "open";
    status.textContent = "Streaming…";
  });
  let lagged = 0;
  es.addEventListener("status", (ev) => {
    // Sent first (the contract's extra): the run's state when the stream opened.
    try {
      const st = JSON.parse(ev.data).status;
      hook.live.status = st;
      if (!received) status.textContent = st === "queued" ? "The run is queued; waiting for it to start…" : `Run ${st}; streaming…`;
    } catch {
      /* not ours to judge */
    }
  });
  es.addEventListener("lagged", (ev) => {
    try {
      lagged += JSON.parse(ev.data).skipped || 0;
    } catch {
      lagged += 1;
    }
  });
  es.addEventListener("samples", (ev) => {
    const d = JSON.parse(ev.data);
    const ti = d.channels.indexOf("t");
    if (ti < 0) return;
    const idx = PLOT_CHANNELS.map((c) => [c, d.channels.indexOf(c)]);
    for (const row of d.rows) {
      const tt = row[ti];
      // After a reconnect the stream may repeat itself: keep time increasing.
      if (t.length && tt <= t[t.length - 1]) continue;
      t.push(tt);
      for (const [c, i] of idx) cols[c].push(i < 0 ? null : row[i]);
      received++;
    }
    if (t.length > LIVE_MAX_ROWS) {
      const keep = (a) => a.filter((_, i) => i % 2 === 0);
      t.splice(0, t.length, ...keep(t));
      for (const c of PLOT_CHANNELS) cols[c] = keep(cols[c]);
    }
    hook.live.rows = received;
    status.textContent = `Streaming: ${received} samples received, t = ${num(t[t.length - 1] ?? 0, 4)} s${lagged ? ` (${lagged} batch(es) skipped: this view fell behind)` : ""}`;
    if (!pending) {
      pending = true;
      requestAnimationFrame(redraw);
    }
  });
  es.addEventListener("end", (ev) => {
    let end = {};
    try {
      end = JSON.parse(ev.data);
    } catch {
      end = { status: "unknown" };
    }
    es.close();
    hook.live.state = "ended";
    hook.live.end = end.status;
    redraw();
    status.className = `message message-${end.status === "completed" ? "ok" : "error"}`;
    status.replaceChildren(
      `The run is over: ${end.status}${received ? ` (${received} samples streamed)` : ""}. `,
      h("a", { href: `#/run/${id}` }, "See its results"),
    );
  });
  es.addEventListener("error", () => {
    if (es.readyState === EventSource.CLOSED) {
      if (hook.live.state === "ended") return;
      hook.live.state = "unavailable";
      status.className = "message message-error";
      status.replaceChildren("The live stream is unavailable. ", h("a", { href: `#/run/${id}` }, "See the run"));
    } else {
      hook.live.state = "reconnecting";
      status.textContent = "Connection lost; reconnecting…";
    }
  });
}

// ---------------------------------------------------------------- compare

/** A short description of one side of a comparison. */
async function describeSide(side, signal) {
  const [kind, id] = side.split(":");
  if (kind === "run") {
    const { run } = await api(`/api/runs/${id}`, { signal });
    return {
      title: h("a", { href: `#/run/${id}` }, `run ${id}: ${run.label}`),
      verdict: verdictBadge(run.passed, run.status),
      firmware: firmwareText(run.firmware),
      when: date(run.started_at),
      run,
    };
  }
  const { campaign, runs } = await api(`/api/campaigns/${id}`, { signal });
  const first = runs.find((r) => r.status === "completed");
  const fw = first ? (await api(`/api/runs/${first.id}`, { signal })).run.firmware : null;
  const failed = runs.filter((r) => r.passed === false).length;
  return {
    title: h("a", { href: `#/campaign/${id}` }, `campaign ${id}: ${campaign.name}`),
    verdict: h("span", {}, badge(`${campaign.runs_passed} passed`, "pass"), " ", badge(`${failed} failed`, failed ? "fail" : "none")),
    firmware: firmwareText(fw),
    when: date(campaign.created_at),
  };
}

function sideInput(label, name, value) {
  const [kind, id] = (value || "run:").split(":");
  const kindSel = h("select", { id: `${name}-kind`, "aria-label": `${label}: kind` },
    h("option", { value: "run", selected: kind === "run" }, "run"),
    h("option", { value: "campaign", selected: kind === "campaign" }, "campaign"));
  const idInput = h("input", { id: `${name}-id`, type: "number", min: 1, value: id || "", required: true, "aria-label": `${label}: id`, size: 6 });
  return {
    el: h("fieldset", { class: "side" }, h("legend", {}, label), kindSel, idInput),
    value: () => `${kindSel.value}:${idInput.value}`,
    set(v) {
      const [k, i] = v.split(":");
      kindSel.value = k;
      idInput.value = i;
    },
  };
}

async function compareView(root, _params, ctx) {
  const q = hashQuery();
  const a = q.get("a") || "";
  const b = q.get("b") || "";
  const sa = sideInput("A (baseline)", "a", a);
  const sb = sideInput("B (candidate)", "b", b || (a.startsWith("campaign:") ? "campaign:" : "run:"));
  const showSame = h("input", { type: "checkbox", id: "show-same" });
  const form = h(
    "form",
    {
      class: "inline-form",
      "aria-label": "choose what to compare",
      onsubmit: (ev) => {
        ev.preventDefault();
        location.hash = `#/compare?a=${encodeURIComponent(sa.value())}&b=${encodeURIComponent(sb.value())}`;
      },
    },
    sa.el,
    sb.el,
    h("button", { type: "button", id: "swap", onclick: () => { const x = sa.value(); sa.set(sb.value()); sb.set(x); } }, "Swap"),
    h("button", { type: "submit", class: "primary", id: "compare-go" }, "Compare"),
  );
  root.append(
    h("h1", {}, "Compare"),
    h("p", { class: "lead" }, "Metric by metric, B against A: two runs directly, or two campaigns run by run (matched by label). Lower is better for errors, tilt, saturation, jitter and link losses."),
    section("What to compare", form),
  );
  if (!a || !b || a.endsWith(":") || b.endsWith(":")) return;
  const [data, da, db] = await Promise.all([
    api(`/api/compare?a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`, { signal: ctx.signal }),
    describeSide(a, ctx.signal),
    describeSide(b, ctx.signal),
  ]);
  const sides = h(
    "table",
    { class: "data compact sides" },
    h("thead", {}, h("tr", {}, h("th", {}), h("th", { scope: "col" }, "A (baseline)"), h("th", { scope: "col" }, "B (candidate)"))),
    h(
      "tbody",
      {},
      [["", "title"], ["Verdict", "verdict"], ["Firmware", "firmware"], ["Started", "when"]].map(([k, f]) =>
        h("tr", {}, h("th", { scope: "row" }, k || "What"), h("td", {}, da[f]), h("td", {}, db[f]))),
    ),
  );
  const summary = h(
    "p",
    { class: "summary", id: "compare-summary" },
    badge(`${data.regressions} regression${data.regressions === 1 ? "" : "s"}`, data.regressions ? "regression" : "none"),
    " ",
    badge(`${data.improvements} improvement${data.improvements === 1 ? "" : "s"}`, data.improvements ? "improvement" : "none"),
    ` over ${data.pairs.length} matched run pair(s).`,
  );
  const pairsBox = h("div");
  const renderPairs = () => {
    pairsBox.replaceChildren(
      ...(data.pairs.length === 0
        ? [h("p", { class: "message message-error" }, "No runs matched by label.")]
        : data.pairs.map((p) => {
          const rows = p.metrics.filter((m) => showSame.checked || m.change !== "same");
          return h(
            "div",
            { class: "pair", dataset: { label: p.label } },
            h("h3", {}, `${p.label}: `, h("a", { href: `#/run/${p.a}` }, `run ${p.a}`), " → ", h("a", { href: `#/run/${p.b}` }, `run ${p.b}`), " ",
              p.regressions ? badge(`${p.regressions} worse`, "regression") : null, " ",
              p.improvements ? badge(`${p.improvements} better`, "improvement") : null),
            h(
              "div",
              { class: "table-wrap" },
              h(
                "table",
                { class: "data compact compare" },
                h("thead", {}, h("tr", {}, ["Metric", "Unit", "A", "B", "Δ (B − A)", "Change", ""].map((c) => h("th", { scope: "col" }, c)))),
                h(
                  "tbody",
                  {},
                  rows.length
                    ? rows.map((m) => {
                      const rel = m.a !== 0 ? (100 * m.delta) / Math.abs(m.a) : null;
                      return h(
                        "tr",
                        { class: `change-${m.change}`, dataset: { metric: m.metric, change: m.change } },
                        h("td", {}, m.metric),
                        h("td", {}, unitOf(m.metric)),
                        h("td", { class: "num" }, num(m.a, 5)),
                        h("td", { class: "num" }, num(m.b, 5)),
                        h("td", { class: "num" }, `${m.delta > 0 ? "+" : ""}${num(m.delta, 4)}`),
                        h("td", { class: "num" }, rel === null ? "—" : `${rel > 0 ? "+" : ""}${num(rel, 3)} %`),
                        h("td", {}, m.change === "same" ? h("span", { class: "muted" }, "same") : badge(m.change === "regression" ? "regression ▼" : m.change === "improvement" ? "improvement ▲" : "changed", m.change)),
                      );
                    })
                    : h("tr", {}, h("td", { colspan: 7, class: "empty" }, "Every metric is the same.")),
                ),
              ),
            ),
          );
        })),
    );
  };
  showSame.addEventListener("change", renderPairs);
  renderPairs();
  root.append(
    section("Side by side", sides, summary,
      h("p", {}, h("label", { for: "show-same", class: "check" }, showSame, " show unchanged metrics")),
      pairsBox),
  );

  // Two runs: their pitch and torque estimate overlaid.
  if (a.startsWith("run:") && b.startsWith("run:")) {
    const box = h("div", { class: "plots" });
    root.append(section("Overlay", box));
    const chans = "theta,td_hat,phi";
    const [ra, rb] = await Promise.all([a, b].map((s) => api(`/api/runs/${s.split(":")[1]}/series?max_points=2000&channels=${chans}`, { signal: ctx.signal })));
    if (!ctx.alive) return;
    const limits = await runLimits(da.run);
    const mk = (name, title, yLabel, ch, extra) => {
      const p = timePlot(box, {
        name, title, yLabel, syncKey: "compare", height: 220,
        series: [
          { channel: `A_${ch}`, label: `A ${ch} [${yLabel.match(/\[(.*)\]/)[1]}]`, stroke: COLORS.blue },
          { channel: `B_${ch}`, label: `B ${ch} [${yLabel.match(/\[(.*)\]/)[1]}]`, stroke: COLORS.orange },
        ],
        limits: extra,
      });
      p.setSeries({ [`A_${ch}`]: ra.channels[ch], [`B_${ch}`]: rb.channels[ch] });
      ctx.onCleanup(() => p.destroy());
    };
    mk("compare-theta", "Pitch θ: A vs B", "pitch [rad]", "theta", [
      { label: `+${num(limits.tiltDeg, 3)}° bound [rad]`, value: limits.tiltRad },
      { label: `−${num(limits.tiltDeg, 3)}° bound [rad]`, value: -limits.tiltRad },
    ]);
    mk("compare-phi", "Wheel angle φ: A vs B", "wheel angle [rad]", "phi");
    mk("compare-td", "Estimated disturbance torque T̂_d: A vs B", "torque [N·m]", "td_hat");
  }
}

// ---------------------------------------------------------------- timing

/** Bin edges (µs) for the jitter histogram: 1-2-5 per decade. */
const JITTER_EDGES = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000, 100000, 200000, 500000];

/** Regroups the stored `(bucket_upper_us, count)` pairs into 1-2-5 bins. */
export function jitterBins(buckets) {
  if (!buckets.length) return { labels: [], counts: [] };
  const max = Math.max(...buckets.map(([u]) => u));
  let n = JITTER_EDGES.findIndex((e) => e >= max);
  if (n < 0) n = JITTER_EDGES.length - 1;
  const counts = new Array(n + 2).fill(0);
  for (const [upper, c] of buckets) {
    let i = JITTER_EDGES.findIndex((e) => upper <= e);
    if (i < 0) i = n + 1;
    counts[Math.min(i, n + 1)] += c;
  }
  const labels = counts.map((_, i) =>
    i === 0 ? `≤ ${JITTER_EDGES[0]}` : i <= n ? `${JITTER_EDGES[i - 1]}–${JITTER_EDGES[i]}` : `> ${JITTER_EDGES[n]}`);
  // Drop an empty overflow bin.
  if (counts[counts.length - 1] === 0) {
    counts.pop();
    labels.pop();
  }
  return { labels, counts };
}

async function timingView(root, [id], ctx) {
  const { run, criteria } = await api(`/api/runs/${id}`, { signal: ctx.signal });
  const spec = run.run_spec || {};
  const mode = (spec.timing && spec.timing.mode) || "lockstep";
  const rate = (spec.timing && spec.timing.rate_hz) || 1000;
  const t = run.timing;
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", h("a", { href: `#/run/${id}` }, `run ${id}`), " › timing"),
    h("h1", {}, `Timing: run ${id} (${run.label})`),
  );
  if (!t) {
    root.append(h("p", { class: "message message-info" }, `No timing recorded yet (the run is ${run.status}).`));
    return;
  }
  if (mode !== "realtime") {
    root.append(h("p", { class: "message message-info" }, "A lockstep run has no deadlines: no jitter and no overruns are measured. Link figures below."));
  }
  const period = 1e6 / rate;
  const samples = (run.metrics && run.metrics.samples) || null;
  const rt = run.realtime || {};
  const card = (label, value, extra) => h("div", { class: "stat" }, h("div", { class: "stat-label" }, label), h("div", { class: "stat-value" }, value), extra ? h("div", { class: "muted" }, extra) : null);
  const us = (v) => (v === null || v === undefined ? "—" : `${num(v, 4)} µs`);
  root.append(
    section(
      "Loop timing",
      metaList([
        ["Mode", `${mode} at ${rate} Hz (period ${num(period)} µs)`],
        ["Link", run.link],
        ["Real-time setup", mode === "realtime"
          ? `SCHED_FIFO ${rt.sched_fifo ? "yes" : "no"} · memory locked ${rt.memory_locked ? "yes" : "no"} · CPU ${rt.cpu ?? "any"} · spin window ${rt.spin_window_us ?? "—"} µs`
          : "—"],
      ]),
      h(
        "div",
        { class: "stats", id: "timing-stats" },
        card("jitter p50", us(t.period_jitter_p50_us)),
        card("jitter p99", us(t.period_jitter_p99_us), t.period_jitter_p99_us != null ? `${num((100 * t.period_jitter_p99_us) / period, 3)} % of the period` : null),
        card("jitter max", us(t.period_jitter_max_us)),
        card("overruns", t.overruns == null ? "—" : String(t.overruns), t.overruns != null && samples ? `${num((100 * t.overruns) / samples, 3)} % of ${samples} periods` : null),
        card("RTT p50", us(t.rtt_p50_us)),
        card("RTT p99", us(t.rtt_p99_us)),
        card("late replies", String(t.late_replies)),
        card("frames lost", String(t.frames_lost)),
        card("CRC errors", String(t.crc_errors)),
      ),
    ),
  );
  const timingNames = new Set(["period_jitter_p50_us", "period_jitter_p99_us", "period_jitter_max_us", "overruns", "rtt_p50_us", "rtt_p99_us", "frames_lost", "crc_errors", "late_replies"]);
  const tc = criteria.filter((c) => timingNames.has(c.metric));
  if (tc.length) root.append(section("Timing verdicts", h("ul", { class: "criteria" }, tc.map(criterionCard))));
  const buckets = t.jitter_histogram || [];
  if (buckets.length) {
    const { labels, counts } = jitterBins(buckets);
    const box = h("div", { class: "plots" });
    root.append(
      section(
        "Period jitter histogram",
        h("p", { class: "muted" }, `|period − ${num(period)} µs| of every control period, in 1-2-5 bins; counts on a log axis.`),
        box,
        h(
          "details",
          {},
          h("summary", {}, `Stored buckets (${buckets.length}, exact below 1024 µs)`),
          h("table", { class: "data compact", id: "jitter-buckets" },
            h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Up to [µs]"), h("th", { scope: "col" }, "Periods [count]"))),
            h("tbody", {}, buckets.map(([u, c]) => h("tr", {}, h("td", { class: "num" }, num(u, 6)), h("td", { class: "num" }, String(c)))))),
        ),
      ),
    );
    const p = histogramPlot(box, {
      name: "timing-jitter",
      title: "Period jitter",
      labels,
      counts,
      xLabel: "jitter |period − nominal| [µs]",
      yLabel: "periods [count]",
    });
    ctx.onCleanup(() => p.destroy());
  } else if (mode === "realtime") {
    root.append(h("p", { class: "muted" }, "No jitter histogram was stored for this run."));
  }
}

// The skip link focuses the view without touching the hash (the hash is the route).
document.addEventListener("click", (ev) => {
  const a = ev.target.closest && ev.target.closest("a.skip");
  if (!a) return;
  ev.preventDefault();
  const main = document.getElementById("view");
  (main.querySelector("h1") || main).focus();
});
