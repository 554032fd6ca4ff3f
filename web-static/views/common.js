// Pieces the views share: the test hook, message boxes, cards, definition lists, firmware text,
// verdict cards, and the campaign actions (cancel, rerun) of the list and the campaign page.

import { api, h, withUnit, opSymbol, badge } from "../util.js";

/** What the browser test reads: plots (plots.js), the loaded route, series fetches, live state. */
export const hook = (window.wiprig ||= { plots: {}, ready: null, events: [] });

/** The text of a failure; a 401 says where the token goes. */
export function failure(e) {
  return e.status === 401 ? `${e.message} (set the API token in the header bar)` : e.message;
}

/** A message region; `show(text, kind)` replaces its content. */
export function messageBox() {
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

/** A card: a titled `<section>`. */
export function section(title, ...children) {
  return h("section", { class: "card" }, h("h2", {}, title), ...children);
}

/** A definition list of `[term, value]` pairs (falsy pairs are skipped). */
export function metaList(pairs) {
  return h(
    "dl",
    { class: "meta" },
    pairs.filter(Boolean).map(([k, v]) => [h("dt", {}, k), h("dd", {}, v)]),
  );
}

/** A run's firmware (`{name, version}`), or a dash. */
export const firmwareText = (fw) => (fw ? `${fw.name} ${fw.version}` : "—");

/** A campaign's firmware (its rows carry `["name version", ...]`), or a dash. */
export const firmwareListText = (list) => (Array.isArray(list) && list.length ? list.join(", ") : "—");

export async function cancelCampaign(id, msg) {
  try {
    const r = await api(`/api/campaigns/${id}/cancel`, { method: "POST" });
    msg.show(`Campaign ${id}: cancelling (${r.runs_cancelled} queued run(s) cancelled).`, "ok");
  } catch (e) {
    msg.show(`Cannot cancel campaign ${id}: ${failure(e)}`, "error");
  }
}

export async function rerunCampaign(id, msg) {
  try {
    const r = await api(`/api/campaigns/${id}/rerun`, { method: "POST" });
    location.hash = `#/campaign/${r.id}`;
  } catch (e) {
    msg.show(`Cannot rerun campaign ${id}: ${failure(e)}`, "error");
  }
}

/** One criterion's verdict: value, operator, limit, window, message. */
export function criterionCard(v) {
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
