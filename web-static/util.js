// Small helpers shared by the views: the API client, a DOM builder (text only, never HTML from
// data), number/date/unit formatting.

/** An API failure, carrying the server's `{"error": {code, message, field}}`. */
export class ApiError extends Error {
  constructor(status, body) {
    const e = body && body.error;
    const text = e ? (e.field ? `${e.field}: ${e.message}` : e.message) : `HTTP ${status}`;
    super(text);
    this.status = status;
    this.code = e && e.code;
    this.field = e && e.field;
  }
}

const TOKEN_KEY = "wiprig.token";
/** The bearer token for requests that change something (a server with `token` configured). */
export const token = {
  get: () => sessionStorage.getItem(TOKEN_KEY) || "",
  set: (t) => (t ? sessionStorage.setItem(TOKEN_KEY, t) : sessionStorage.removeItem(TOKEN_KEY)),
};

/** GET (or `method`) a JSON endpoint; throws ApiError on a non-2xx answer. */
export async function api(path, { method = "GET", body, signal } = {}) {
  const init = { method, headers: { Accept: "application/json" }, signal };
  if (method !== "GET" && token.get()) init.headers.Authorization = `Bearer ${token.get()}`;
  if (body !== undefined) {
    init.headers["Content-Type"] = "application/json";
    init.body = typeof body === "string" ? body : JSON.stringify(body);
  }
  const res = await fetch(path, init);
  let data = null;
  const text = await res.text();
  if (text) {
    try {
      data = JSON.parse(text);
    } catch {
      data = null;
    }
  }
  if (!res.ok) throw new ApiError(res.status, data);
  return data;
}

/** Builds an element: h("a", {href: "#/"}, "text", child, ...). `on*` attributes are listeners. */
export function h(tag, attrs, ...children) {
  const el = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs || {})) {
    if (v === undefined || v === null || v === false) continue;
    if (k.startsWith("on") && typeof v === "function") el.addEventListener(k.slice(2), v);
    else if (k === "class") el.className = v;
    else if (k === "dataset") Object.assign(el.dataset, v);
    else if (v === true) el.setAttribute(k, "");
    else el.setAttribute(k, String(v));
  }
  for (const c of children.flat(Infinity)) {
    if (c === undefined || c === null || c === false) continue;
    el.append(c instanceof Node ? c : document.createTextNode(String(c)));
  }
  return el;
}

/** A number with `digits` significant figures, no exponent for everyday magnitudes. */
export function num(v, digits = 4) {
  if (v === null || v === undefined) return "—";
  if (typeof v === "boolean") return v ? "yes" : "no";
  if (typeof v !== "number") return String(v);
  if (!Number.isFinite(v)) return String(v);
  if (Number.isInteger(v) && Math.abs(v) < 1e9) return String(v);
  const a = Math.abs(v);
  if (a !== 0 && (a < 1e-3 || a >= 1e7)) return v.toExponential(digits - 1);
  return String(Number(v.toPrecision(digits)));
}

/** A stored RFC 3339 time in the reader's locale, or a dash. */
export function date(iso) {
  if (!iso) return "—";
  const d = new Date(iso);
  if (Number.isNaN(d.getTime())) return iso;
  return d.toLocaleString(undefined, {
    year: "numeric", month: "short", day: "2-digit",
    hour: "2-digit", minute: "2-digit", second: "2-digit",
  });
}

/** Seconds between two stored times, as text. */
export function elapsed(from, to) {
  if (!from || !to) return "—";
  const s = (new Date(to) - new Date(from)) / 1000;
  return Number.isFinite(s) ? `${num(s, 3)} s` : "—";
}

/**
 * The server's metrics table (`GET /api/metrics`: name, group, unit, better, headline,
 * headline_order, title, description), so no view keeps its own list of metric names or units.
 * Fetched once per page; the router awaits `loadMetrics()` before a view, so views read it
 * synchronously. A failed fetch leaves it empty (no units, no headline columns) and is retried by
 * the next view rather than breaking this one.
 */
const metricTable = { list: [], byName: new Map(), loading: null };

export function loadMetrics() {
  if (!metricTable.loading) {
    metricTable.loading = api("/api/metrics")
      .then((list) => {
        metricTable.list = list;
        metricTable.byName = new Map(list.map((m) => [m.name, m]));
      })
      .catch((e) => {
        metricTable.loading = null;
        console.warn("metrics table:", e.message);
      });
  }
  return metricTable.loading;
}

/** Every metric of the table, run metrics then timing metrics (see `loadMetrics`). */
export const metricDefs = () => metricTable.list;

/** The headline metrics (a run summary's columns), left to right. */
export const headlineMetrics = () =>
  metricTable.list.filter((m) => m.headline).sort((a, b) => a.headline_order - b.headline_order);

/** The unit of a metric, from the metrics table; "" for a name it does not know. */
export function unitOf(metric) {
  const m = metricTable.byName.get(String(metric));
  return m ? m.unit : "";
}

/** "value unit" for a metric, `digits` significant figures. */
export function withUnit(metric, v, digits = 4) {
  const u = unitOf(metric);
  const text = num(v, digits);
  if (!u || u.startsWith("(") || text === "—") return text;
  return u === "°" ? `${text}°` : `${text} ${u}`;
}

const OPS = { "<=": "≤", ">=": "≥", "==": "=", "!=": "≠", "<": "<", ">": ">" };
/** The criterion operator as a reader writes it. */
export const opSymbol = (op) => OPS[op] || op;

/** A status or verdict badge. */
export function badge(text, kind) {
  return h("span", { class: `badge badge-${kind || text}` }, text);
}

/**
 * The badge of a run's verdict (`passed`: true, false or null). `verdict` "invalid" (the rig
 * broke its own timing budget, so the controller was not judged) wins over `passed`; `reason`
 * becomes the badge's tooltip.
 */
export function verdictBadge(passed, status, verdict, reason) {
  if (verdict === "invalid") {
    const b = badge("invalid", "invalid");
    b.title = reason ? `Not judged: ${reason}` : "Not judged: the rig broke its timing budget";
    return b;
  }
  // A run that did not complete has no verdict, whatever its criteria made of its data so far
  // (the campaign counts it as errored, neither passed nor failed).
  if (ERRORED_RUN.has(status)) {
    const b = badge("no verdict", "none");
    b.title = `The run did not complete (${status}): neither a pass nor a fail`;
    return b;
  }
  if (passed === true) return badge("pass", "pass");
  if (passed === false) return badge("fail", "fail");
  return badge(status || "no verdict", status === "running" ? "running" : "none");
}

/** The verdict badge of a run record or a campaign's run entry. */
export const runVerdictBadge = (r) => verdictBadge(r.passed, r.status, r.verdict, r.invalid);

/**
 * A campaign's verdict counts as badges: passed, failed, and errored (runs that did not complete,
 * so got no verdict) and invalid when there are any.
 */
export function verdictCounts(c) {
  const failed = c.runs_failed || 0;
  const invalid = c.runs_invalid || 0;
  const errored = c.runs_errored || 0;
  const out = [badge(`${c.runs_passed} passed`, "pass"), " ", badge(`${failed} failed`, failed ? "fail" : "none")];
  if (errored) {
    const b = badge(`${errored} errored`, "error");
    b.title = "Runs that did not complete (an error, a lost link, a shutdown): no verdict";
    out.push(" ", b);
  }
  if (invalid) {
    const b = badge(`${invalid} invalid`, "invalid");
    b.title = "Runs whose rig broke its timing budget: the controller was not judged in them";
    out.push(" ", b);
  }
  return h("span", { class: "verdict-counts" }, out);
}

/**
 * A campaign's status badge. A campaign that completed without one run getting a verdict (every
 * run errored, or was invalid) is not a green "completed": it gets a warning look and says why.
 */
export function campaignStatusBadge(c) {
  const note = noVerdictNote(c);
  if (!note) return badge(c.status);
  const b = badge(c.status, "completed-warn");
  b.title = `Completed, but ${note}: no run got a verdict`;
  return h("span", { class: "status-warn" }, b, " ", h("span", { class: "warn-text no-verdict-note" }, note));
}

/** Why a completed campaign has no verdict at all ("all runs errored"), or null. */
export function noVerdictNote(c) {
  const total = c.runs_total || 0;
  if (c.status !== "completed" || !total || (c.runs_passed || 0) + (c.runs_failed || 0) > 0) return null;
  const errored = c.runs_errored || 0;
  const invalid = c.runs_invalid || 0;
  const cancelled = c.runs_cancelled || 0;
  if (errored === total) return total === 1 ? "its run errored" : "all runs errored";
  if (invalid === total) return total === 1 ? "its run was invalid" : "all runs invalid";
  if (cancelled === total) return "all runs cancelled";
  return "no run got a verdict";
}

export const TERMINAL_CAMPAIGN = new Set(["completed", "cancelled", "failed"]);
export const TERMINAL_RUN = new Set(["completed", "interrupted", "link_lost", "error", "cancelled"]);
/** Run statuses of a run that started but did not complete: no verdict (counted as errored). */
export const ERRORED_RUN = new Set(["error", "link_lost", "interrupted"]);

/** The query part of the location hash (`#/compare?a=run:1` -> URLSearchParams). */
export function hashQuery() {
  const i = location.hash.indexOf("?");
  return new URLSearchParams(i < 0 ? "" : location.hash.slice(i + 1));
}
