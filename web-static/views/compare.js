// #/compare?a=run:ID|campaign:ID&b=...: two runs, or two campaigns run by run (matched by
// label), metric by metric with regressions and improvements marked by `wiprig gate`'s rule (a
// change within the metric's tolerance is the same), sweeps as distributions, a warning for
// runs of different lengths, and the invalid runs it left out named with their reason; two
// runs also get their pitch, wheel angle and torque estimate overlaid. Each side is typed or
// picked from the campaigns and their runs.

import { api, h, num, date, unitOf, badge, runVerdictBadge, verdictCounts, hashQuery } from "../util.js";
import { timePlot, COLORS } from "../plots.js";
import { section, firmwareText, firmwareListText } from "./common.js";
import { runLimits } from "./run-plots.js";


/** A short description of one side of a comparison. */
async function describeSide(side, signal) {
  const [kind, id] = side.split(":");
  if (kind === "run") {
    const { run } = await api(`/api/runs/${id}`, { signal });
    return {
      title: h("a", { href: `#/run/${id}` }, `run ${id}: ${run.label}`),
      verdict: runVerdictBadge(run),
      firmware: firmwareText(run.firmware),
      when: date(run.started_at),
      run,
    };
  }
  // The campaign row carries its verdict counts and the firmware its runs met.
  const { campaign } = await api(`/api/campaigns/${id}`, { signal });
  return {
    title: h("a", { href: `#/campaign/${id}` }, `campaign ${id}: ${campaign.name}`),
    verdict: verdictCounts(campaign),
    firmware: firmwareListText(campaign.firmware),
    when: date(campaign.created_at),
  };
}

/**
 * The runs the comparison left out (`excluded`: invalid runs, whose controller was not judged),
 * each with its side and reason; null when none were.
 */
function excludedNote(excluded) {
  if (!excluded.length) return null;
  return h(
    "div",
    { class: "banner banner-invalid", id: "compare-excluded" },
    h("strong", {}, `Left out of the comparison: ${excluded.length} run${excluded.length === 1 ? "" : "s"}. `),
    "The rig broke its timing budget in them, so their controller was not judged and their metrics say nothing about it.",
    h(
      "ul",
      {},
      excluded.map((x) => h(
        "li",
        { dataset: { side: x.side, run: x.run } },
        `${x.side === "a" ? "A" : x.side === "b" ? "B" : x.side}: `,
        h("a", { href: `#/run/${x.run}` }, `run ${x.run}`),
        x.label ? ` (${x.label})` : "",
        " — ",
        x.reason || "invalid",
      )),
    ),
  );
}

/**
 * One side's kind (run or campaign) and id, as a fieldset: the id typed, or picked from the
 * campaigns (`/api/campaigns`) and, for a run, that campaign's runs. The id field stays the
 * one value the form submits; the pickers fill it.
 */
function sideInput(label, name, value, campaigns, signal) {
  const [kind, id] = (value || "run:").split(":");
  const kindSel = h("select", { id: `${name}-kind`, "aria-label": `${label}: kind` },
    h("option", { value: "run", selected: kind === "run" }, "run"),
    h("option", { value: "campaign", selected: kind === "campaign" }, "campaign"));
  const idInput = h("input", { id: `${name}-id`, type: "number", min: 1, value: id || "", required: true, "aria-label": `${label}: id`, size: 6 });
  const campaignSel = h("select", { id: `${name}-campaign`, "aria-label": `${label}: pick a campaign` },
    h("option", { value: "" }, "— pick a campaign —"),
    campaigns.map((c) => h("option", { value: String(c.id) }, `#${c.id} ${c.name} (${c.status}, ${c.runs_total} run${c.runs_total === 1 ? "" : "s"})`)));
  const runSel = h("select", { id: `${name}-run`, "aria-label": `${label}: pick a run of the campaign`, disabled: true },
    h("option", { value: "" }, "— then a run —"));
  const fillRuns = async () => {
    runSel.replaceChildren(h("option", { value: "" }, "— then a run —"));
    runSel.disabled = true;
    if (!campaignSel.value || kindSel.value !== "run") return;
    const { runs } = await api(`/api/campaigns/${campaignSel.value}`, { signal });
    runSel.append(...runs.map((r) => h("option", { value: String(r.id) }, `run ${r.id}: ${r.label}${r.verdict ? ` (${r.verdict})` : ""}`)));
    runSel.disabled = false;
  };
  campaignSel.addEventListener("change", async () => {
    if (kindSel.value === "campaign") idInput.value = campaignSel.value;
    await fillRuns();
    campaignSel.dataset.ready = campaignSel.value;
  });
  runSel.addEventListener("change", () => { if (runSel.value) idInput.value = runSel.value; });
  kindSel.addEventListener("change", () => {
    if (kindSel.value === "campaign" && campaignSel.value) idInput.value = campaignSel.value;
    fillRuns();
  });
  return {
    el: h("fieldset", { class: "side" }, h("legend", {}, label), kindSel, idInput, " or ", campaignSel, runSel),
    value: () => `${kindSel.value}:${idInput.value}`,
    set(v) {
      const [k, i] = v.split(":");
      kindSel.value = k;
      idInput.value = i;
    },
  };
}

/** A change and its tolerance, as the row's last cell: within the tolerance is "same". */
function changeCell(m) {
  const tol = m.tolerance === null || m.tolerance === undefined ? null : `±${num(m.tolerance, 4)} ${unitOf(m.metric)}`;
  if (m.change === "same") return h("span", { class: "muted", title: tol ? `within the tolerance ${tol}` : "unchanged" }, tol ? `same (within ${tol})` : "same");
  return badge(m.change === "regression" ? "regression ▼" : m.change === "improvement" ? "improvement ▲" : "changed", m.change);
}

/** What makes the comparison doubtful (runs of different lengths); null when nothing does. */
function warningsNote(warnings) {
  if (!warnings.length) return null;
  return h("div", { class: "banner banner-invalid", id: "compare-warnings", role: "note" },
    h("strong", {}, "Compared with a warning: "),
    h("ul", {}, warnings.map((w) => h("li", {}, w))));
}

/** The gate's per-scenario comparison of distributions (sweeps): medians, p95s and CIs. */
function distributions(groups, confidence) {
  const dist = groups.filter((g) => g.kind === "distribution");
  if (!dist.length) return null;
  const ci = (s) => (s.ci ? ` [${num(s.ci[0], 3)}, ${num(s.ci[1], 3)}]` : "");
  return h("div", { id: "compare-distributions" }, dist.map((g) => h(
    "div",
    { class: "table-wrap", dataset: { scenario: g.scenario } },
    h("h3", {}, `${g.scenario}: ${g.baseline_runs} vs ${g.candidate_runs} runs (median and p95, ${num(100 * confidence, 3)} % bootstrap CI of B − A)`),
    h("table", { class: "data compact compare" },
      h("thead", {}, h("tr", {}, ["Metric", "A median / p95", "B median / p95", "Δ median [CI]", "Δ p95 [CI]", "Tolerance", ""].map((c) => h("th", { scope: "col" }, c)))),
      h("tbody", {}, g.metrics.map((m) => h(
        "tr",
        { class: `change-${m.verdict}`, dataset: { metric: m.metric, verdict: m.verdict } },
        h("td", {}, `${m.metric} [${m.unit}]`),
        h("td", { class: "num" }, `${num(m.baseline.median, 4)} / ${num(m.baseline.p95, 4)}`),
        h("td", { class: "num" }, `${num(m.candidate.median, 4)} / ${num(m.candidate.p95, 4)}`),
        h("td", { class: "num" }, `${num(m.median.delta, 3)}${ci(m.median)}`),
        h("td", { class: "num" }, m.p95 ? `${num(m.p95.delta, 3)}${ci(m.p95)}` : "—"),
        h("td", { class: "num" }, m.median.tolerance ? num(m.median.tolerance.value, 4) : "—"),
        h("td", {}, changeCell({ metric: m.metric, change: m.verdict, tolerance: m.median.tolerance && m.median.tolerance.value })),
      )))),
  )));
}

export async function compareView(root, _params, ctx) {
  const q = hashQuery();
  const a = q.get("a") || "";
  const b = q.get("b") || "";
  // The pickers' lists: the newest campaigns (a page of them; older ones by typing the id).
  const campaigns = await api("/api/campaigns?per_page=100", { signal: ctx.signal }).then((l) => l.items).catch(() => []);
  const sa = sideInput("A (baseline)", "a", a, campaigns, ctx.signal);
  const sb = sideInput("B (candidate)", "b", b || (a.startsWith("campaign:") ? "campaign:" : "run:"), campaigns, ctx.signal);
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
    h("p", { class: "lead" }, "Metric by metric, B against A: two runs directly, or two campaigns run by run (matched by label) and scenario by scenario (a sweep as distributions). A change within the metric's tolerance is the same; lower is better for errors, tilt, saturation, jitter and link losses. The same rule as `wiprig gate`."),
    section("What to compare", form),
  );
  if (!a || !b || a.endsWith(":") || b.endsWith(":")) return;
  const [data, da, db] = await Promise.all([
    api(`/api/compare?a=${encodeURIComponent(a)}&b=${encodeURIComponent(b)}`, { signal: ctx.signal }),
    describeSide(a, ctx.signal),
    describeSide(b, ctx.signal),
  ]);
  const excluded = Array.isArray(data.excluded) ? data.excluded : [];
  const warnings = Array.isArray(data.warnings) ? data.warnings : [];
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
    ` over ${data.pairs.length} matched run pair(s)`,
    excluded.length ? `; ${excluded.length} invalid run(s) left out.` : ".",
  );
  const pairsBox = h("div");
  const renderPairs = () => {
    pairsBox.replaceChildren(
      ...(data.pairs.length === 0
        ? [excluded.length
          ? h("p", { class: "message message-info" }, "Nothing left to compare: the runs that matched were left out as invalid (see above).")
          : h("p", { class: "message message-error" }, "No runs matched by label.")]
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
                h("thead", {}, h("tr", {}, ["Metric", "Unit", "A", "B", "Δ (B − A)", "Change", "Verdict"].map((c) => h("th", { scope: "col" }, c)))),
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
                        h("td", {}, changeCell(m)),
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
    section("Side by side", sides, excludedNote(excluded), warningsNote(warnings), summary,
      h("p", {}, h("label", { for: "show-same", class: "check" }, showSame, " show unchanged metrics")),
      pairsBox,
      distributions(Array.isArray(data.groups) ? data.groups : [], data.confidence || 0.95)),
  );

  // Two runs: their pitch and torque estimate overlaid.
  if (a.startsWith("run:") && b.startsWith("run:")) {
    const box = h("div", { class: "plots" });
    root.append(section("Overlay", box));
    const chans = "theta,td_hat,phi";
    const [ra, rb] = await Promise.all([a, b].map((s) => api(`/api/runs/${s.split(":")[1]}/series?max_points=2000&channels=${chans}`, { signal: ctx.signal })));
    if (!ctx.alive) return;
    const limits = await runLimits(da.run);
    // Legends in words and units ("A: pitch θ [rad]"), not channel names.
    const mk = (name, title, yLabel, ch, quantity, extra) => {
      const p = timePlot(box, {
        name, title, yLabel, syncKey: "compare", height: 220,
        series: [
          { channel: `A_${ch}`, label: `A: ${quantity}`, stroke: COLORS.blue },
          { channel: `B_${ch}`, label: `B: ${quantity}`, stroke: COLORS.orange },
        ],
        limits: extra,
      });
      p.setSeries({ [`A_${ch}`]: ra.channels[ch], [`B_${ch}`]: rb.channels[ch] });
      ctx.onCleanup(() => p.destroy());
    };
    mk("compare-theta", "Pitch θ: A vs B", "pitch [rad]", "theta", "pitch θ [rad]", [
      { label: `tilt bound +${num(limits.tiltRad, 3)} [rad] (+${num(limits.tiltDeg, 3)}°)`, value: limits.tiltRad },
      { label: `tilt bound −${num(limits.tiltRad, 3)} [rad] (−${num(limits.tiltDeg, 3)}°)`, value: -limits.tiltRad },
    ]);
    mk("compare-phi", "Wheel angle φ: A vs B", "wheel angle [rad]", "phi", "wheel angle φ [rad]");
    mk("compare-td", "Estimated disturbance torque T̂_d: A vs B", "torque [N·m]", "td_hat", "torque estimate T̂_d [N·m]");
  }
}

