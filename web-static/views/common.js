// Pieces the views share: the test hook, message boxes, cards, definition lists, firmware text,
// verdict cards, the timing budget's words and banners, and the campaign actions (cancel, rerun)
// of the list and the campaign page.

import { api, h, num, withUnit, unitOf, opSymbol, badge } from "../util.js";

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

/** A criterion's operator and limit in words ("at most", "exactly"). */
const OP_WORDS = { "<=": "at most", ">=": "at least", "<": "below", ">": "above", "==": "exactly", "!=": "not" };

/**
 * Whether a 0/1 criterion asks for the flag set: `== 1`, `>= 1`, `> 0`, `!= 0` (true), for it
 * clear: `== 0`, `<= 0`, `< 1`, `!= 1` (false); null for another comparison.
 */
function wantsFlag(op, limit) {
  if ((op === "==" && limit === 1) || (op === ">=" && limit === 1) || (op === ">" && limit === 0) || (op === "!=" && limit === 0)) return true;
  if ((op === "==" && limit === 0) || (op === "<=" && limit === 0) || (op === "<" && limit === 1) || (op === "!=" && limit === 1)) return false;
  return null;
}

/**
 * What a criterion expected, in words: "expected: max tilt < 20°" or "expected: exceeds the 20°
 * bound" for the tilt bound (a preset may expect it broken: the robot falling without HFMC),
 * "expected: at most 0.35 rad" for a figure. `cx`: { tiltDeg } (the run's tilt bound).
 */
export function expectedText(v, cx = {}) {
  const bound = typeof cx.tiltDeg === "number" ? `${num(cx.tiltDeg, 3)}°` : null;
  const flag = wantsFlag(v.op, v.limit);
  if (v.metric === "tilt_bound_held" && flag !== null) {
    if (flag) return bound ? `expected: max tilt < ${bound} (the bound held)` : "expected: the tilt bound held";
    return bound ? `expected: exceeds the ${bound} bound (the bound not held)` : "expected: exceeds the tilt bound";
  }
  if (v.metric === "fell" && flag !== null) return flag ? "expected: the robot falls" : "expected: the robot stays up";
  if (unitOf(v.metric) === "(0/1)" && flag !== null) return `expected: ${flag ? "yes (1)" : "no (0)"}`;
  return `expected: ${OP_WORDS[v.op] || opSymbol(v.op)} ${withUnit(v.metric, v.limit)}`;
}

/** What the value of a 0/1 criterion meant in this run ("max tilt 32.8°"), or "". */
function valueContext(v, cx) {
  const m = cx.metrics || {};
  if (v.metric === "tilt_bound_held" && typeof m.max_tilt_deg === "number") {
    return ` (${v.value === 1 ? "held" : "bound exceeded"}: max tilt ${num(m.max_tilt_deg, 3)}°)`;
  }
  return "";
}

/**
 * One criterion's verdict: value, operator, limit, window, what it expected in words, margin,
 * message. `context` (optional): { tiltDeg, metrics } of the run, for the words.
 */
export function criterionCard(v, context) {
  const cx = context && typeof context === "object" ? context : {};
  const window = v.window && (v.window.from_s !== undefined || v.window.to_s !== undefined)
    ? ` over [${v.window.from_s ?? "start"} s, ${v.window.to_s ?? "end"})`
    : "";
  const measured = v.value !== null && v.value !== undefined;
  return h(
    "li",
    { class: `criterion ${v.passed ? "criterion-pass" : "criterion-fail"}`, dataset: { metric: v.metric } },
    badge(v.passed ? "pass" : "fail"),
    h("span", { class: "criterion-metric" }, v.metric),
    h(
      "span",
      { class: "criterion-figures" },
      `value ${measured ? withUnit(v.metric, v.value) : "not measured"}${measured ? valueContext(v, cx) : ""} ${opSymbol(v.op)} limit ${withUnit(v.metric, v.limit)}${window}`,
      " — ",
      h("span", { class: "criterion-expected" }, expectedText(v, cx)),
    ),
    typeof v.robustness === "number" && Number.isFinite(v.robustness)
      ? h("span", { class: "criterion-margin", title: "robustness: the distance from failing, scaled by the limit (positive: held)" }, `margin ${v.robustness >= 0 ? "+" : ""}${v.robustness.toPrecision(3)}`)
      : null,
    v.message ? h("span", { class: "muted criterion-message" }, v.message) : null,
  );
}

// ------------------------------------------------------------------ the rig's timing budget

/** A lateness for people: ms to a tenth, below a millisecond in µs, below a µs in ns. */
export function lateText(ms) {
  if (typeof ms !== "number" || !Number.isFinite(ms)) return "—";
  if (ms >= 1) return `${ms.toFixed(1)} ms`;
  if (ms >= 0.001) return `${(ms * 1e3).toFixed(0)} µs`;
  return `${(ms * 1e6).toFixed(0)} ns`;
}

/** How the rig broke its budget (`budget.breach`), in words; null for none. */
export function breachText(b) {
  if (!b || typeof b !== "object") return null;
  if (b.kind === "stall") {
    return `the rig's loop woke ${lateText(b.late_ms)} late at t = ${num(b.at_s, 4)} s (budget ${lateText(b.budget_ms)})`;
  }
  if (b.kind === "overrun_rate") {
    const pct = b.periods ? (100 * b.overruns) / b.periods : null;
    return `the rig's loop overran ${b.overruns} of ${b.periods} periods (${pct === null ? "—" : pct.toFixed(2)} %, budget ${(100 * b.budget).toFixed(2)} %)`;
  }
  return JSON.stringify(b);
}

/** What a broken budget does to a run (`on_budget`), in words. */
export const ON_BUDGET = {
  invalidate: "invalidate: run to the end, the verdict is invalid",
  abort: "abort: stop at the breach, the verdict is invalid",
  continue: "continue: judge the controller anyway, the breach recorded",
};

/** Whether the run is invalid: the rig broke its own budget, the controller was not judged. */
export const isInvalid = (run) => run.verdict === "invalid" || (typeof run.invalid === "string" && run.invalid !== "");

/**
 * The banner of a run whose rig broke its timing budget: invalid (not judged), or judged anyway
 * (`on_budget: continue`, milder). Null for a run that kept its budget.
 */
export function budgetBanner(run, timingLink) {
  const report = run.budget || null;
  const link = timingLink ? [" ", h("a", { href: timingLink }, "See the stalls and the budget")] : [];
  if (isInvalid(run)) {
    const aborted = report && report.budget && report.budget.on_budget === "abort";
    return h(
      "div",
      { class: "banner banner-invalid", id: "invalid-banner" },
      h("strong", {}, "Invalid: "),
      "the rig broke its timing budget, so the controller was not judged — ",
      run.invalid || breachText(report && report.breach) || "no reason recorded",
      aborted ? " (the run was stopped there)." : ".",
      h("br"),
      h("span", { class: "banner-detail" }, "Its verdicts and metrics are shown below as recorded, but they do not count as a pass or a fail."),
      link,
    );
  }
  if (report && report.breach) {
    return h(
      "div",
      { class: "banner banner-judged", id: "budget-note" },
      h("strong", {}, "Judged despite a timing breach: "),
      breachText(report.breach),
      `. This run's budget says to judge the controller anyway (on_budget: ${(report.budget && report.budget.on_budget) || "continue"}); read its verdict with that in mind.`,
      link,
    );
  }
  return null;
}
