// #/campaign/ID: a campaign's header (progress, verdict counts, firmware, spec) and its runs with
// their sweep point, verdict (an invalid run with its reason), headline metrics and the rig each
// ran on; the runs waiting for a rig no one has, with why; a search's plots and cases (see
// search.js); polled while the campaign is not over.

import { api, h, num, date, elapsed, badge, runVerdictBadge, verdictCounts, campaignStatusBadge, noVerdictNote, withUnit, headlineMetrics, TERMINAL_CAMPAIGN, ERRORED_RUN } from "../util.js";
import { section, metaList, messageBox, firmwareText, firmwareListText, cancelCampaign, rerunCampaign } from "./common.js";
import { searchPanel } from "./search.js";

export async function campaignView(root, [id], ctx) {
  const msg = messageBox();
  const head = h("div");
  const tbody = h("tbody");
  // Runs no rig online can take (`waiting`: one reason each); empty, it is hidden.
  const waiting = h("div", { class: "message message-info", id: "waiting", role: "status", "aria-live": "polite" });
  // The headline metrics' columns: the campaign record's `summary` of each run has them.
  const headline = headlineMetrics();
  // A search's section (made on the first load, when the campaign's kind is known).
  const searchSlot = h("div");
  let search = null;
  root.append(
    head,
    msg.el,
    searchSlot,
    section(
      "Runs",
      waiting,
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "data", id: "runs" },
          h(
            "thead",
            {},
            h("tr", {}, ["#", "Label", "Sweep point", "Status", "Verdict", ...headline.map((m) => m.title), "Firmware", "Rig", "Links"].map((c) =>
              h("th", { scope: "col" }, c))),
          ),
          tbody,
        ),
      ),
    ),
  );
  // Rows are rebuilt only for runs that changed (and nothing at all on a poll where nothing
  // did): a campaign whose runs stand still (a long real-time run, a finished sweep's
  // neighbours) keeps the table's nodes, and so a selection or a hover in it.
  const rows = keyedRows(tbody, (r) => runRow(r, headline));
  let lastKey = "";
  let lastWaitKey = "[]";
  async function refresh() {
    const { campaign: c, runs, waiting: reasons, search: progress } = await api(`/api/campaigns/${id}`, { signal: ctx.signal });
    if (c.kind === "search") {
      if (!search) {
        search = searchPanel(c, msg, ctx);
        searchSlot.append(search.el);
      }
      search.update(c, progress, runs);
    }
    // (an older server sends no `waiting`; the live region is rewritten only when it changes)
    const waits = Array.isArray(reasons) ? reasons.map(String) : [];
    const waitKey = JSON.stringify(waits);
    if (waitKey !== lastWaitKey) {
      lastWaitKey = waitKey;
      waiting.replaceChildren(
        ...(waits.length
          ? [
            h("strong", {}, `Waiting for a rig: ${waits.length} run${waits.length === 1 ? "" : "s"}. `),
            h("a", { href: "#/rigs" }, "See the rigs"),
            h("ul", { class: "waiting" }, waits.map((w) => h("li", {}, w))),
          ]
          : []),
      );
    }
    const key = JSON.stringify([c, runs]);
    if (key !== lastKey) {
      lastKey = key;
      const actions = h("div", { class: "row" });
      if (!TERMINAL_CAMPAIGN.has(c.status)) {
        actions.append(h("button", { type: "button", class: "danger", id: "cancel", onclick: () => cancelCampaign(c.id, msg) }, "Cancel campaign"));
      } else {
        actions.append(h("button", { type: "button", id: "rerun", onclick: () => rerunCampaign(c.id, msg) }, "Rerun"));
      }
      actions.append(h("a", { class: "button-link", href: `#/compare?a=campaign:${c.id}` }, "Compare with another campaign…"));
      head.replaceChildren(
        h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", `campaign ${c.id}`),
        h("h1", {}, `Campaign ${c.id}: ${c.name} `, campaignStatusBadge(c)),
        erroredBanner(c, runs),
        // (replaceChildren would write a null as the text "null")
        c.spec && c.spec.description ? h("p", { class: "lead" }, c.spec.description) : "",
        metaList([
          ["Preset", c.preset || "— (pasted spec)"],
          ["Progress", h("span", {}, h("progress", { max: Math.max(1, c.runs_total), value: c.runs_finished }), ` ${c.runs_finished}/${c.runs_total} runs`)],
          ["Verdicts", h("span", { id: "verdict-counts" }, verdictCounts(c),
            c.runs_invalid ? h("span", { class: "muted" }, " (invalid: the rig broke its timing budget, so the controller was not judged)") : null)],
          ["Firmware", firmwareListText(c.firmware)],
          ["Link / timing", `${c.spec.link} · ${c.spec.timing.mode} at ${c.spec.timing.rate_hz} Hz`],
          ["Seed", String(c.seed)],
          ["Created", date(c.created_at)],
          ["Ran for", elapsed(c.started_at, c.finished_at)],
          c.error ? ["Error", h("span", { class: "fail-text" }, c.error)] : null,
        ]),
        actions,
      );
      rows.sync(runs);
    }
    return !TERMINAL_CAMPAIGN.has(c.status);
  }
  await refresh();
  ctx.every(1000, refresh);
}

/**
 * The campaign's runs that did not complete, with the first one's error (the others often say
 * the same); null when every run completed.
 */
function erroredBanner(c, runs) {
  const bad = runs.filter((r) => ERRORED_RUN.has(r.status) && !r.invalid);
  if (!bad.length) return null;
  const first = bad[0];
  const none = noVerdictNote(c);
  return h(
    "div",
    { class: "banner banner-error", id: "campaign-errors", role: "alert" },
    h("strong", {}, none ? `No verdict: ${none}. ` : `${bad.length} of ${runs.length} runs did not complete. `),
    none ? `${bad.length} of ${runs.length} run${runs.length === 1 ? "" : "s"} did not complete, so the campaign passed or failed nothing.` : "They have no verdict and are counted apart.",
    h("br"),
    "The first error (",
    h("a", { href: `#/run/${first.id}` }, `run ${first.id}, ${first.label}`),
    `, ${first.status}): `,
    h("span", { class: "run-error-text", id: "first-error" }, first.error || "no error recorded"),
  );
}

/** Where a run ran (or runs): `local` or an agent's name, and its attempt when not the first. */
function rigCell(r) {
  if (!r.rig) return h("td", { class: "rig-cell" }, "—");
  return h(
    "td",
    { class: "rig-cell" },
    h("a", { href: "#/rigs" }, r.rig),
    r.attempts > 1 ? h("span", { class: "muted" }, ` (attempt ${r.attempts})`) : null,
  );
}

/** One run's row of the runs table. */
function runRow(r, headline) {
  const m = r.summary || {};
  const sweep = Array.isArray(r.sweep_values) && r.sweep_values.length
    ? r.sweep_values.map(([k, v]) => `${k}=${num(v)}`).join(", ")
    : "—";
  const links = [h("a", { href: `#/run/${r.id}` }, "details")];
  if (r.status === "running") links.push(" · ", h("a", { href: `#/live/${r.id}` }, "live"));
  if (r.mode === "realtime") {
    links.push(" · ", h("a", { href: `#/timing/${r.id}` }, "timing"));
  }
  return h(
    "tr",
    { dataset: { run: r.id, verdict: r.verdict || "" } },
    h("td", {}, h("a", { href: `#/run/${r.id}` }, String(r.id))),
    h("td", {}, r.label),
    h("td", {}, sweep),
    h("td", {}, badge(r.status)),
    h("td", { class: "verdict-cell" }, runVerdictBadge(r),
      r.verdict === "invalid" && r.invalid ? h("div", { class: "invalid-reason" }, r.invalid) : null),
    headline.map((d) => h("td", { class: "num" }, m[d.name] != null ? withUnit(d.name, m[d.name], 3) : "—")),
    h("td", {}, firmwareText(r.firmware)),
    rigCell(r),
    h("td", {}, links),
  );
}

/**
 * A tbody whose rows follow a list of records with ids: `sync(records)` builds a row only for a
 * record that is new or changed, and touches the tbody only where its rows differ.
 */
function keyedRows(tbody, build) {
  let held = new Map();
  let order = "";
  return {
    sync(records) {
      const next = new Map();
      const trs = records.map((r) => {
        const key = JSON.stringify(r);
        const had = held.get(r.id);
        const row = had && had.key === key ? had : { key, tr: build(r) };
        next.set(r.id, row);
        return row.tr;
      });
      held = next;
      const nextOrder = records.map((r) => r.id).join(",");
      if (nextOrder === order && tbody.children.length === trs.length) {
        // The same runs in the same places: only a changed run's row is swapped in.
        const now = Array.from(tbody.children);
        trs.forEach((tr, i) => { if (now[i] !== tr) now[i].replaceWith(tr); });
      } else {
        tbody.replaceChildren(...trs);
      }
      order = nextOrder;
    },
  };
}
