// #/run/ID: a run's verdicts (value against limit), the paper's plots sharing a cursor (a
// drag-select or the window form re-fetches that window's samples) with the rig's stalls shaded,
// the paper-a per-step bars, its metrics and the CSV link. A run whose rig broke its timing
// budget gets a banner (invalid: not judged; or judged anyway) and its figures marked as not
// counted. A run not over yet reloads the view when it ends.

import { api, h, num, date, elapsed, unitOf, metricDefs, badge, runVerdictBadge, TERMINAL_RUN, ERRORED_RUN } from "../util.js";
import { timePlot, barPlot, COLORS } from "../plots.js";
import { hook, section, metaList, firmwareText, criterionCard, budgetBanner, isInvalid, lateText } from "./common.js";
import { runLimits, runPlotSpecs, stallIntervals, PLOT_CHANNELS } from "./run-plots.js";

/**
 * Every scalar metric of the metrics table that the run's record holds, with its unit: run
 * metrics, then timing figures, each by name (the order the record's keys come in; the derived
 * `step_*` figures are not fields of the record, so not listed).
 */
function metricsTable(metrics, timing) {
  const rows = [];
  const byName = (a, b) => (a.name < b.name ? -1 : a.name > b.name ? 1 : 0);
  for (const [group, record] of [["run", metrics], ["timing", timing]]) {
    for (const d of metricDefs().filter((m) => m.group === group).sort(byName)) {
      const v = (record || {})[d.name];
      if (typeof v === "number" || (group === "run" && typeof v === "boolean")) rows.push([d.name, v]);
    }
  }
  return h(
    "table",
    { class: "data compact", id: "metrics" },
    h("thead", {}, h("tr", {}, h("th", { scope: "col" }, "Metric"), h("th", { scope: "col" }, "Value"), h("th", { scope: "col" }, "Unit"))),
    h("tbody", {}, rows.map(([k, v]) => h("tr", {}, h("td", {}, k), h("td", { class: "num" }, num(v, 5)), h("td", {}, unitOf(k))))),
  );
}

export async function runView(root, [id], ctx) {
  const { run, criteria } = await api(`/api/runs/${id}`, { signal: ctx.signal });
  const terminal = TERMINAL_RUN.has(run.status);
  const spec = run.run_spec || {};
  const timing = spec.timing || {};
  // A run that started but did not complete (an error, a lost link, a shutdown): no verdict.
  const errored = terminal && ERRORED_RUN.has(run.status) && !isInvalid(run);
  // Downloads and plots only for a run with samples (a lost link keeps its data up to the loss;
  // a link that never opened has none).
  const hasSamples = !terminal || (await sampleCount(run, id, ctx)) > 0;
  const links = h("div", { class: "row" });
  if (hasSamples) links.append(h("a", { class: "button-link", href: `/api/runs/${id}/series.csv`, download: `run-${id}.csv`, id: "csv" }, "Download CSV (full rate)"));
  links.append(h("a", { class: "button-link", href: `/api/runs/${id}/series.mcap`, download: `run-${id}.mcap`, id: "mcap", title: "For Foxglove, Lichtblick, PlotJuggler, Rerun" }, "Download MCAP"));
  if (!hasSamples) links.querySelector("#mcap")?.remove();
  if (!terminal) links.append(h("a", { class: "button-link primary", href: `#/live/${id}` }, "Watch live"));
  if (timing.mode === "realtime" && hasSamples) links.append(h("a", { class: "button-link", href: `#/timing/${id}` }, "Timing"));
  links.append(h("a", { class: "button-link", href: `#/compare?a=run:${id}` }, "Compare with another run…"));
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", `run ${id}`),
    h("h1", {}, `Run ${id}: ${run.label} `, runVerdictBadge(run), " ", badge(run.status)),
    budgetBanner(run, timing.mode === "realtime" ? `#/timing/${id}` : null) || "",
    errored ? runErrorBanner(run, hasSamples) : "",
    metaList([
      ["Firmware", firmwareText(run.firmware)],
      ["Link / timing", `${run.link} · ${timing.mode || "lockstep"} at ${timing.rate_hz || 1000} Hz`],
      ["Rig", rigText(run)],
      Array.isArray(run.requires) && run.requires.length ? ["Needs tags", run.requires.map(String).join(", ")] : null,
      ["Seed", String(run.seed)],
      ["Sweep point", Array.isArray(run.sweep_values) && run.sweep_values.length ? run.sweep_values.map(([k, v]) => `${k} = ${num(v)}`).join(", ") : "—"],
      ["Duration", run.metrics ? `${num(run.metrics.duration_s)} s (${run.metrics.samples} samples)` : "—"],
      ["Started", date(run.started_at)],
      ["Wall time", elapsed(run.started_at, run.finished_at)],
      run.end && run.end.status !== "completed" ? ["Ended", endText(run.end)] : null,
      run.error && !errored ? ["Error", h("span", { class: "fail-text" }, run.error)] : null,
    ]),
    links,
  );
  if (!terminal) {
    root.append(h("p", { class: "message message-info", role: "status" }, `This run is ${run.status}; this page reloads when it is over.`));
    ctx.every(1500, async () => {
      const r = await api(`/api/runs/${id}`, { signal: ctx.signal });
      if (TERMINAL_RUN.has(r.run.status)) {
        ctx.reload();
        return false;
      }
      return true;
    });
    return;
  }

  // An invalid run's figures are kept and shown, marked as counting for nothing.
  const invalid = isInvalid(run);
  const counted = (sec) => {
    if (!invalid) return sec;
    sec.classList.add("not-counted");
    sec.dataset.notCounted = "true";
    sec.querySelector("h2").append(" ", badge("not counted", "invalid"));
    return sec;
  };
  const limits = await runLimits(run);
  const cards = () => h("ul", { class: "criteria", id: "verdicts" }, criteria.map((v) => criterionCard(v, { tiltDeg: limits.tiltDeg, metrics: run.metrics })));
  if (errored) {
    // Criteria evaluated over the data up to the end are shown for what they are; none: no card.
    if (criteria.length) {
      const sec = section("Verdicts", h("p", { class: "muted", id: "verdicts-partial" }, "The run did not complete: these criteria were evaluated over its data up to the end, but the run is neither a pass nor a fail."), cards());
      sec.classList.add("not-counted");
      sec.dataset.notCounted = "true";
      sec.querySelector("h2").append(" ", badge("not counted", "none"));
      root.append(sec);
    }
  } else {
    root.append(
      counted(section(
        "Verdicts",
        invalid ? h("p", { class: "muted" }, "The rig broke its timing budget: these criteria were evaluated, but the run is neither a pass nor a fail.") : null,
        criteria.length ? cards() : h("p", { class: "muted" }, "This scenario has no criteria."),
      )),
    );
  }
  // No samples: no plots, no steps, no metrics to show.
  if (!hasSamples) return;

  // Plots, sharing a cursor; a drag-select on any of them zooms all to that window, asking the
  // server for the window's decimated samples (peaks kept).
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
  const intervals = stallIntervals(run);
  root.append(
    section(
      "Plots",
      h("p", { class: "muted" }, "Drag across a plot to zoom into a time window (the server sends that window's samples); double-click or “Whole run” to go back."),
      stallNote(run, intervals, timing.mode === "realtime" ? `#/timing/${id}` : null),
      zoomForm,
      plotBox,
    ),
  );
  const specs = runPlotSpecs(limits, "run-");
  const view = { from: null, to: null, token: 0 };
  const plots = specs.map((s) => timePlot(plotBox, { ...s, intervals, syncKey: `run-${id}`, onZoom: (a, b) => zoomTo(a, b) }));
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
  if (steps.length) root.append(counted(stepsSection(steps, ctx)));

  root.append(counted(section("Metrics", h("div", { class: "table-wrap" }, metricsTable(run.metrics, run.timing)))));
  if (Array.isArray(run.dut_reports) && run.dut_reports.length) {
    root.append(section("Fault frames the DUT sent", h("pre", { class: "json" }, JSON.stringify(run.dut_reports, null, 2))));
  }
}

/** How many samples a finished run stored: its metrics say; a run without metrics is asked. */
async function sampleCount(run, id, ctx) {
  if (run.metrics && typeof run.metrics.samples === "number") return run.metrics.samples;
  try {
    const d = await api(`/api/runs/${id}/series?max_points=2&channels=theta`, { signal: ctx.signal });
    return d.samples || 0;
  } catch (e) {
    if (e.name === "AbortError") throw e;
    return 0;
  }
}

/** A run's end record (`{status, at_s, message}`) in words. */
function endText(end) {
  const at = typeof end.at_s === "number" ? ` at t = ${num(end.at_s, 4)} s` : "";
  return `${end.status}${at}${end.message ? `: ${end.message}` : ""}`;
}

/** The banner of a run that did not complete: why (its error, prominently), and what is kept. */
function runErrorBanner(run, hasSamples) {
  const at = run.end && typeof run.end.at_s === "number" ? ` at t = ${num(run.end.at_s, 4)} s` : "";
  const what = { link_lost: `the link to the DUT was lost${at}`, interrupted: `it was interrupted${at}`, error: "it ended in an error" }[run.status] || run.status;
  return h(
    "div",
    { class: "banner banner-error", id: "run-error", role: "alert" },
    h("strong", {}, "This run did not complete: "),
    `${what}, so it has no verdict.`,
    h("br"),
    h("span", { class: "run-error-text" }, run.error || (run.end && run.end.message) || "no error recorded"),
    h("br"),
    h("span", { class: "banner-detail" }, hasSamples
      ? "Its data up to the end is kept: the plots, metrics and downloads below cover it."
      : "No samples were recorded: there is nothing to plot or download."),
  );
}

/** Where the run ran (`local` or an agent's name; a dash on an older server), and its attempt. */
function rigText(run) {
  if (!run.rig) return h("span", { id: "run-rig" }, "—");
  return h(
    "span",
    { id: "run-rig" },
    h("a", { href: "#/rigs" }, run.rig),
    run.attempts > 1 ? `, attempt ${run.attempts}` : "",
  );
}

/** The key to the plots' shading: how many stalls, the worst of them, how many not drawn. */
function stallNote(run, intervals, timingLink) {
  const b = run.budget;
  if (!b) return null;
  const total = typeof b.stalls_total === "number" ? b.stalls_total : intervals.length;
  if (!total && !intervals.length) {
    return h("p", { class: "stall-key muted", id: "stall-key" }, "The rig's loop never missed a whole period: no stalls to shade.");
  }
  const worst = (b.stalls || []).reduce((m, s) => (s.late_ms > m ? s.late_ms : m), 0);
  return h(
    "p",
    { class: "stall-key", id: "stall-key" },
    h("span", { class: "stall-swatch", "aria-hidden": "true" }),
    ` Shaded: the rig's loop stalled (${total} stall${total === 1 ? "" : "s"}${worst ? `, the worst ${lateText(worst)} late` : ""})`,
    total > intervals.length ? `; the worst ${intervals.length} are drawn` : "",
    ". The firmware's last command was held while the plant ran on.",
    timingLink ? [" ", h("a", { href: timingLink }, "The stalls, one by one")] : null,
  );
}

/** Paper Fig. 9: per-step true torque against the estimate's mean and spread, and a table. */
function stepsSection(steps, ctx) {
  const box = h("div", { class: "plots" });
  const sec = section(
    "Force staircase: per step (paper Fig. 9)",
    h("p", { class: "muted" }, "Each step: the true disturbance torque τ_d, the mean of the estimate over the step (after the observer settles) on the left axis, and the estimate's standard deviation on its own, right axis (green)."),
    box,
  );
  const categories = steps.map((s, i) => `step ${i + 1}`);
  queueMicrotask(() => {
    const p = barPlot(box, {
      name: "run-steps",
      title: "Per-step torque τ_d: true, estimated mean (left axis), estimated std (right axis)",
      categories,
      xLabel: `staircase step [#] (+${num(steps[0].true_force_n, 4)} N each)`,
      yLabel: "torque τ_d [N·m]",
      y2Label: "std of the estimate [N·m]",
      groups: [
        { label: "τ_d true [N·m]", values: steps.map((s) => s.true_torque_nm), stroke: COLORS.blue, fill: "rgba(31, 95, 191, 0.55)" },
        { label: "τ̂_d mean [N·m]", values: steps.map((s) => s.mean_td_hat_nm), stroke: COLORS.orange, fill: "rgba(217, 115, 13, 0.55)" },
        { label: "τ̂_d std [N·m] (right axis)", values: steps.map((s) => s.std_td_hat_nm), stroke: COLORS.green, fill: "rgba(46, 125, 50, 0.55)", scale: "y2" },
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
        h("thead", {}, h("tr", {}, ["Step", "Window [s]", "True F [N]", "True τ_d [N·m]", "Mean τ̂_d [N·m]", "Error [%]", "Std τ̂_d [N·m]", "Samples"].map((c) => h("th", { scope: "col" }, c)))),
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

