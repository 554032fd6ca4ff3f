// #/ and #/campaigns: the campaign list (filters, paging, polling while something runs; pass,
// fail and invalid counts per campaign), and starting a campaign from a preset or a pasted spec.
// Each list row carries its own counts and firmware (`GET /api/campaigns`), so the list costs one
// request per refresh.

import { api, h, date, badge, campaignStatusBadge, TERMINAL_CAMPAIGN } from "../util.js";
import { section, messageBox, failure, firmwareListText, cancelCampaign, rerunCampaign } from "./common.js";

function progressCell(c) {
  const total = c.runs_total || 0;
  return h(
    "td",
    { class: "progress-cell" },
    h("progress", { max: Math.max(total, 1), value: c.runs_finished, "aria-label": `campaign ${c.id} progress` }),
    ` ${c.runs_finished}/${total}`,
  );
}

export async function campaignsView(root, _params, ctx) {
  const msg = messageBox();
  root.append(h("h1", {}, "Campaigns"), msg.el);

  // Start a campaign: a preset, or a pasted spec.
  const presets = await api("/api/presets", { signal: ctx.signal });
  const presetSelect = h(
    "select",
    { id: "preset", name: "preset" },
    presets.map((p) => h("option", { value: p.name }, `${p.name} — ${p.description}`)),
  );
  // The link kinds and this server's serial devices, from the rig's link table.
  const links = await api("/api/links", { signal: ctx.signal });
  const linkOptions = () =>
    links.flatMap((l) =>
      l.devices.length || l.line_budget
        ? l.devices.map((d) => h("option", { value: `${l.name}:${d}` }, `${l.name}:${d} (${l.summary})`))
        : [h("option", { value: l.name }, `${l.name} (${l.summary})`)],
    );
  const linkSelect = (id) =>
    h("select", { id, name: "link" }, h("option", { value: "" }, "as in the spec"), linkOptions());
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
    h("label", { for: "spec" }, "Campaign spec (JSON, see rig/src/spec.rs)"),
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
        ["#", "Name", "Status", "Progress", "Passed", "Failed", "Invalid", "Firmware", "Created", "Actions"].map((c) =>
          h("th", { scope: "col", title: c === "Invalid" ? "Runs whose rig broke its timing budget: the controller was not judged" : undefined }, c),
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
    anyActive = list.items.some((c) => !TERMINAL_CAMPAIGN.has(c.status));
    const key = JSON.stringify(list);
    if (!force && key === lastKey) return;
    lastKey = key;
    const focused = document.activeElement && document.activeElement.id;
    tbody.replaceChildren(
      ...(list.items.length === 0
        ? [h("tr", {}, h("td", { colspan: 10, class: "empty" }, "No campaigns yet: start one above."))]
        : list.items.map((c) => campaignRow(c, msg))),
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

/** Runs of a campaign that never ran (cancelled, or cut off by a shutdown or crash). */
function cancelledRuns(c) {
  return c.runs_cancelled;
}

/** The runs of a campaign that did not complete (no verdict): counted apart from the fails. */
function erroredBadge(n) {
  const b = badge(`+${n} errored`, "error");
  b.classList.add("errored-count");
  b.title = `${n} run(s) did not complete (an error, a lost link, a shutdown): no verdict`;
  return b;
}

/** The invalid runs of a campaign: a badge when there are any (not a fail, not an error). */
function invalidCell(c) {
  const n = c.runs_invalid || 0;
  if (!n) return h("td", { class: "num invalid-count" }, "0");
  const b = badge(String(n), "invalid");
  b.title = `${n} run(s) whose rig broke its timing budget: the controller was not judged`;
  return h("td", { class: "num invalid-count has-invalid" }, b);
}

function campaignRow(c, msg) {
  const actions = h("td", { class: "actions" });
  if (!TERMINAL_CAMPAIGN.has(c.status)) {
    actions.append(
      h("button", { type: "button", id: `cancel-${c.id}`, class: "danger", onclick: () => cancelCampaign(c.id, msg) }, "Cancel"),
    );
  } else {
    actions.append(h("button", { type: "button", id: `rerun-${c.id}`, onclick: () => rerunCampaign(c.id, msg) }, "Rerun"));
  }
  actions.append(h("a", { href: `#/compare?a=campaign:${c.id}`, class: "button-link" }, "Compare…"));
  const failed = c.runs_failed;
  const cancelled = cancelledRuns(c);
  return h(
    "tr",
    { dataset: { campaign: c.id, status: c.status } },
    h("td", {}, h("a", { href: `#/campaign/${c.id}` }, String(c.id))),
    h("td", {}, h("a", { href: `#/campaign/${c.id}` }, c.name), c.preset ? h("span", { class: "muted" }, ` (${c.preset})`) : null,
      c.kind === "search" ? [" ", badge("search", "search")] : null),
    h("td", { class: "status-cell" }, campaignStatusBadge(c)),
    progressCell(c),
    h("td", { class: "num pass-count" }, String(c.runs_passed)),
    h("td", { class: `num fail-count${failed ? " has-fail" : ""}` }, String(failed),
      c.runs_errored ? [" ", erroredBadge(c.runs_errored)] : null,
      cancelled ? h("span", { class: "muted" }, ` +${cancelled} cancelled`) : null),
    invalidCell(c),
    h("td", {}, firmwareListText(c.firmware)),
    h("td", {}, h("time", { datetime: c.created_at }, date(c.created_at))),
    actions,
  );
}

