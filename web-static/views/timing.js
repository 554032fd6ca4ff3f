// #/timing/ID: the loop timing of a run: jitter percentiles, overruns, round trips and link
// counters, the rig's timing budget (its stalls, the breach if any), the timing verdicts, the
// period jitter histogram with the overrun threshold, and the host's real-time check.

import { api, h, num, badge, metricDefs } from "../util.js";
import { histogramPlot } from "../plots.js";
import { section, metaList, criterionCard, budgetBanner, breachText, lateText, isInvalid, ON_BUDGET } from "./common.js";


/** Bin edges (µs) for the jitter histogram: 1-2-5 per decade. */
const JITTER_EDGES = [1, 2, 5, 10, 20, 50, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000, 100000, 200000, 500000];

/**
 * Regroups the stored `(bucket_upper_us, count)` pairs into 1-2-5 bins. Bin 0 is "≤ 1 µs", bin
 * `i` holds the buckets with `JITTER_EDGES[i-1] < upper <= JITTER_EDGES[i]`, a last bin the rest.
 * The bins reach at least the one holding `reach_us` (the period: the overrun threshold stays on
 * the axis even when every period was on time).
 */
export function jitterBins(buckets, reach_us = 0) {
  if (!buckets.length) return { labels: [], counts: [] };
  const max = Math.max(...buckets.map(([u]) => u));
  let n = JITTER_EDGES.findIndex((e) => e >= max);
  if (n < 0) n = JITTER_EDGES.length - 1;
  const reach = JITTER_EDGES.findIndex((e) => reach_us < e);
  if (reach > n) n = reach;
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

/**
 * Where a jitter of `us` sits on the histogram's x axis (bin `i` spans `i - 0.5 .. i + 0.5`),
 * log-interpolated within its 1-2-5 bin; null past the bins drawn.
 */
export function jitterPosition(us, nBins) {
  const i = JITTER_EDGES.findIndex((e) => us < e);
  if (i < 0) return null;
  const x = i === 0
    ? -0.5 + us / JITTER_EDGES[0]
    : i - 0.5 + Math.log(us / JITTER_EDGES[i - 1]) / Math.log(JITTER_EDGES[i] / JITTER_EDGES[i - 1]);
  return x <= nBins - 0.5 ? x : null;
}

export async function timingView(root, [id], ctx) {
  // The host check is the server's, not the run's: a server without one (or an older one)
  // leaves it out, and so does this page.
  const [{ run, criteria }, health] = await Promise.all([
    api(`/api/runs/${id}`, { signal: ctx.signal }),
    api("/api/health", { signal: ctx.signal }).catch(() => null),
  ]);
  const spec = run.run_spec || {};
  const mode = (spec.timing && spec.timing.mode) || "lockstep";
  const rate = (spec.timing && spec.timing.rate_hz) || 1000;
  const t = run.timing;
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", h("a", { href: `#/run/${id}` }, `run ${id}`), " › timing"),
    h("h1", {}, `Timing: run ${id} (${run.label})`),
    budgetBanner(run, null) || "",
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
  // An emulated UART (rig/src/line.rs): its budget, the delay it gave, and (lockstep) the
  // whole periods after which each command was applied.
  const lineWords = (l) => {
    if (!l) return "none emulated";
    const periods = (n) => `${n} ${n === 1 ? "period" : "periods"}`;
    const applied = l.applied_delay_max_periods == null ? "" : ` · each command applied at most ${periods(l.applied_delay_max_periods)} after its frame`;
    return `${l.budget} · emulated loop delay mean ${l.transport_delay_mean_periods.toFixed(2)}, max ${l.transport_delay_max_periods.toFixed(2)} periods${applied}`;
  };
  const card = (label, value, extra) => h("div", { class: "stat" }, h("div", { class: "stat-label" }, label), h("div", { class: "stat-value" }, value), extra ? h("div", { class: "muted" }, extra) : null);
  const us = (v) => (v === null || v === undefined ? "—" : `${num(v, 4)} µs`);
  root.append(
    section(
      "Loop timing",
      metaList([
        ["Mode", `${mode} at ${rate} Hz (period ${num(period)} µs)`],
        ["Link", run.link],
        ["Line", lineWords(t.line)],
        ["Real-time setup", mode === "realtime"
          ? `SCHED_FIFO ${rt.sched_fifo ? "yes" : "no"} · memory locked ${rt.memory_locked ? "yes" : "no"} · CPU ${rt.cpu ?? "any"} · spin window ${rt.spin_window_us ?? "—"} µs${rt.dut_sched_fifo == null ? "" : ` · firmware process SCHED_FIFO ${rt.dut_sched_fifo ? "yes" : "no"}`} · ${rt.core_isolated ? "other threads kept off its core" : "core shared with the server's threads"} · idle CPUs ${rt.cpu_latency_us === 0 ? "poll (wake-up latency 0)" : rt.cpu_latency_us == null ? "may halt" : `wake within ${rt.cpu_latency_us} µs`}`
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
        run.budget ? card("stalls", String(run.budget.stalls_total ?? (run.budget.stalls || []).length), "whole periods missed in a row") : null,
      ),
    ),
  );
  if (run.budget) root.append(budgetSection(run));
  const timingNames = new Set(metricDefs().filter((d) => d.group === "timing").map((d) => d.name));
  const tc = criteria.filter((c) => timingNames.has(c.metric));
  if (tc.length) root.append(section("Timing verdicts", h("ul", { class: "criteria" }, tc.map(criterionCard))));
  const buckets = t.jitter_histogram || [];
  if (buckets.length) {
    const realtime = mode === "realtime";
    const { labels, counts } = jitterBins(buckets, realtime ? period : 0);
    // A period woken a whole period late is an overrun (rig/src/realtime.rs).
    const threshold = realtime ? jitterPosition(period, labels.length) : null;
    const box = h("div", { class: "plots" });
    root.append(
      section(
        "Period jitter histogram",
        h("p", { class: "muted" }, `|period − ${num(period)} µs| of every control period, in 1-2-5 bins; counts on a log axis.`,
          threshold === null ? null : ` The dashed line is the overrun threshold: one period (${num(period)} µs) late.`),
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
      markers: threshold === null ? [] : [{ at: threshold, value: period, label: `overrun: ${num(period)} µs` }],
    });
    ctx.onCleanup(() => p.destroy());
  } else if (mode === "realtime") {
    root.append(h("p", { class: "muted" }, "No jitter histogram was stored for this run."));
  }
  if (run.host && typeof run.host === "object") {
    root.append(section("The host at this run", h("details", {}, h("summary", {}, "Kernel, CPUs and real-time rights the run met"), metaList(flatFacts(run.host)))));
  }
  const check = health && health.host;
  if (check && typeof check === "object") root.append(hostCheckSection(check));
}

/** The budget the run was held to, whether the rig kept it, and its stalls one by one. */
function budgetSection(run) {
  const report = run.budget;
  const b = report.budget || {};
  const stalls = Array.isArray(report.stalls) ? report.stalls : [];
  const total = typeof report.stalls_total === "number" ? report.stalls_total : stalls.length;
  const breach = breachText(report.breach);
  const state = isInvalid(run)
    ? h("span", {}, badge("invalid", "invalid"), " broken: the controller was not judged")
    : breach
      ? h("span", {}, badge("breached", "invalid"), " broken, and judged anyway")
      : h("span", {}, badge("kept", "pass"), " the rig kept its budget: the verdict stands");
  const sec = section(
    "The rig's timing budget",
    h("p", { class: "muted" }, "A real-time run judges the controller only if the rig itself kept time: while the rig's loop stalls, the firmware's last command is held and the plant runs on."),
    h(
      "div",
      { id: "budget" },
      metaList([
        ["Budget", state],
        ["Longest stall allowed", b.max_stall_ms == null ? "—" : `${lateText(b.max_stall_ms)}${b.unstable_pole ? ` (the plant's unstable pole is ${num(b.unstable_pole, 4)} 1/s)` : ""}`],
        ["Overrun rate allowed", b.max_overrun_rate == null ? "—" : `${num(100 * b.max_overrun_rate, 3)} % of the periods`],
        ["On a breach", ON_BUDGET[b.on_budget] || b.on_budget || "—"],
        ["Breach", breach ? h("span", { class: "fail-text", id: "budget-breach" }, breach) : "none"],
        ["Stalls", `${total} in all`],
      ]),
    ),
  );
  if (!stalls.length) {
    sec.append(h("p", { class: "muted", id: "stalls-none" }, total
      ? `${total} stall(s) counted, none kept with the run.`
      : `No stalls: the rig's loop never missed a whole period${report.breach && report.breach.kind === "stall" ? " (the breach was a late wake shorter than a period)" : ""}.`));
    return sec;
  }
  sec.append(
    h("h3", {}, "Stalls"),
    total > stalls.length
      ? h("p", { class: "message message-info", id: "stalls-kept" }, `${total} stalls in all, the worst ${stalls.length} kept (listed in time order).`)
      : "",
    h(
      "div",
      { class: "table-wrap scroll-y" },
      h(
        "table",
        { class: "data compact", id: "stalls" },
        h("caption", { class: "sr-only" }, "The rig's stalls, in time order"),
        h("thead", {}, h("tr", {}, ["#", "At t [s]", "Woke late by", "Periods missed", "Over the budget"].map((c) => h("th", { scope: "col" }, c)))),
        h(
          "tbody",
          {},
          stalls.map((st, i) => {
            const over = typeof b.max_stall_ms === "number" && st.late_ms > b.max_stall_ms;
            return h(
              "tr",
              { class: over ? "stall-over" : null, dataset: { at: st.at_s } },
              h("td", { class: "num" }, String(i + 1)),
              h("td", { class: "num" }, num(st.at_s, 6)),
              h("td", { class: "num" }, lateText(st.late_ms)),
              h("td", { class: "num" }, String(st.missed)),
              h("td", {}, over ? badge("over", "invalid") : "no"),
            );
          }),
        ),
      ),
    ),
  );
  return sec;
}

/** Scalar facts of an object as `[term, value]` pairs, nested objects one level down. */
function flatFacts(obj, prefix = "") {
  const out = [];
  for (const [k, v] of Object.entries(obj)) {
    const key = prefix ? `${prefix}.${k}` : k;
    if (v === null || v === undefined) out.push([key, "—"]);
    else if (Array.isArray(v)) out.push([key, v.length ? v.map((x) => (typeof x === "object" ? JSON.stringify(x) : String(x))).join(", ") : "none"]);
    else if (typeof v === "object") {
      if (prefix) out.push([key, JSON.stringify(v)]);
      else out.push(...flatFacts(v, key));
    } else out.push([key, num(v)]);
  }
  return out;
}

/** The verdict of the host check, whatever its shape: a string, or `{max_rate_hz, reason}`. */
function hostVerdictText(v) {
  if (v === null || v === undefined) return "—";
  if (typeof v !== "object") return String(v);
  const parts = [];
  if ("max_rate_hz" in v) parts.push(v.max_rate_hz == null ? "no rate held" : `highest rate held: ${num(v.max_rate_hz)} Hz`);
  if (v.reason) parts.push(String(v.reason));
  return parts.length ? parts.join(" — ") : JSON.stringify(v);
}

/**
 * The host's real-time check at server start (`/api/health`'s `host`): its verdict and, per rate,
 * the bare timer's figures (every scalar field the entries have, rate first).
 */
function hostCheckSection(check) {
  const title = "The host's real-time check (at server start)";
  const pending = {
    off: "The server skipped it (host_check_s = 0). Run wiprig check-host on this machine.",
    checking: "Running: no run starts until it is done. Reload in a moment.",
    failed: `It could not run: ${check.error || "unknown error"}`,
  };
  if (check.status in pending) {
    return section(title, h("p", { id: "host-check", class: "muted" }, pending[check.status]));
  }
  const rates = Array.isArray(check.rates) ? check.rates.filter((r) => r && typeof r === "object") : [];
  const cols = [];
  for (const r of rates) {
    for (const [k, v] of Object.entries(r)) {
      if (!cols.includes(k) && (v === null || ["number", "boolean", "string"].includes(typeof v))) cols.push(k);
    }
  }
  // The rate first, then numbers and flags, words (a breach) last.
  const isWords = (k) => rates.some((r) => typeof r[k] === "string");
  cols.sort((x, y) => (x === "rate_hz" ? -1 : y === "rate_hz" ? 1 : isWords(x) - isWords(y)));
  const budget = check.budget && typeof check.budget === "object" ? check.budget : null;
  return section(
    title,
    h("div", { id: "host-check" },
      metaList([
        ["Verdict", h("strong", { id: "host-verdict" }, hostVerdictText(check.verdict))],
        budget && budget.max_stall_ms != null
          ? ["Held to", `stalls up to ${lateText(budget.max_stall_ms)}${budget.max_overrun_rate != null ? `, overruns up to ${num(100 * budget.max_overrun_rate, 3)} %` : ""}`]
          : null,
        typeof check.steal_ms === "number" ? ["Hypervisor steal", `${num(check.steal_ms)} ms over the check`] : null,
      ]),
      rates.length
        ? h("div", { class: "table-wrap" },
          h("table", { class: "data compact", id: "host-rates" },
            h("thead", {}, h("tr", {}, cols.map((c) => h("th", { scope: "col" }, c)))),
            h("tbody", {}, rates.map((r) => h("tr", { class: r.held === false ? "stall-over" : null },
              cols.map((c) => h("td", { class: typeof r[c] === "number" ? "num" : null }, num(r[c]))))))))
        : h("p", { class: "muted" }, "No per-rate figures in the check.")),
  );
}

