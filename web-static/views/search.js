// A search campaign's part of its page: what the search is and how far it got (live while it
// runs), its convergence against the random baseline when one was run, the envelope as a
// survival map, and the worst and minimal cases, each with its run and a "Replay on…" form
// that queues the case as a new campaign on another link, firmware or timing mode.

import { api, h, num, badge } from "../util.js";
import { COLORS } from "../plots.js";
import { convergencePlot, survivalMap } from "../search-plots.js";
import { section, metaList, failure } from "./common.js";

const pointText = (p) => Object.entries(p || {}).map(([k, v]) => `${k} = ${num(v, 6)}`).join(", ") || "—";

/**
 * The search section of campaign `c`'s page. `update(campaign, search, runs)` redraws it from
 * the campaign record (`search` is its progress or report); the plots are made once and fed.
 */
export function searchPanel(c, msg, ctx) {
  const spec = c.spec.search || {};
  const env = spec.envelope || null;
  const envX = env ? Object.keys(env.x)[0] : null;
  const summary = h("div", { id: "search-summary" });
  const convergence = h("div", { class: "plot-box" });
  const map = h("div", { class: "plot-box" });
  const boundaries = h("div");
  const cases = h("div", { id: "search-cases", class: "cases" });
  const el = section(
    "Search",
    summary,
    h("h3", {}, "Convergence"),
    h("p", { class: "muted" }, "Best robustness so far against the runs spent. Below 0 a run failed its criteria: the search falsified the controller."),
    convergence,
    env ? h("h3", {}, "Survival envelope") : "",
    env ? h("p", { class: "muted" }, `Every run of the envelope's grid and bisection at each ${envX}: green held, red failed; the line joins the boundary found at each ${envX}.`) : "",
    map,
    boundaries,
    h("h3", {}, "Cases found"),
    cases,
  );
  const plot = convergencePlot(convergence, { name: "search-convergence", title: "Convergence" });
  ctx.onCleanup(() => plot.destroy());
  let drawnMap = null;
  ctx.onCleanup(() => drawnMap && drawnMap.destroy());
  let lastKey = "";
  let lastCases = "";

  function update(campaign, search, runs) {
    const s = search || {};
    const key = JSON.stringify([campaign.status, s, runs.length]);
    if (key === lastKey) return;
    lastKey = key;
    const evaluations = s.evaluations || 0;
    const budget = s.budget || spec.budget || 0;
    const falsified = !!s.falsified;
    summary.replaceChildren(
      metaList([
        ["Method", `${spec.method}${spec.baseline ? ` (baseline: ${spec.baseline})` : ""}, seed ${spec.seed ?? 0}`],
        ["Varies", Object.entries(spec.vary || {}).map(([k, [lo, hi]]) => `${k} in [${num(lo)}, ${num(hi)}]`).join("; ")],
        ["Phase", h("span", { id: "search-phase" }, badge(s.phase || "queued", s.phase === "done" ? "completed" : s.phase))],
        ["Runs", h("span", {}, h("progress", { max: Math.max(1, budget), value: Math.min(evaluations, budget) }),
          ` ${evaluations} run${evaluations === 1 ? "" : "s"} (budget ${budget}${evaluations > budget ? "; the rest: shrink, envelope and baseline" : ""})`)],
        ["Falsified", h("span", { id: "search-falsified" }, falsified ? badge("falsified", "fail") : badge("not falsified", "pass"),
          s.first_falsified_at ? ` first at run ${s.first_falsified_at}` : "")],
        ["Worst robustness", s.worst ? num(s.worst.robustness, 4) : "—"],
      ]),
    );
    const series = [{ label: spec.method || "search", history: s.history || [], stroke: COLORS.blue }];
    if (s.baseline) {
      series.push({ label: `${s.baseline.method} (baseline)`, history: s.baseline.history || [], stroke: COLORS.orange, dash: [5, 4] });
    }
    plot.set(series);
    if (env) drawEnvelope(s, runs);
    // The cases (and their half-filled "Replay on…" forms) are redrawn only when they change.
    const casesKey = JSON.stringify([s.worst, s.minimal]);
    if (casesKey !== lastCases) {
      lastCases = casesKey;
      drawCases(campaign, s);
    }
  }

  function drawEnvelope(s, runs) {
    const points = [];
    for (const r of runs) {
      if (r.passed == null || !Array.isArray(r.sweep_values)) continue;
      const v = Object.fromEntries(r.sweep_values);
      // Runs at a point of exactly the envelope's two axes (the envelope's grid and bisection).
      if (r.sweep_values.length !== 2 || v[envX] == null || v[env.y] == null) continue;
      points.push({ x: v[envX], y: v[env.y], holds: r.passed === true, run: r.id });
    }
    const found = Array.isArray(s.envelope) ? s.envelope : [];
    if (drawnMap) drawnMap.destroy();
    drawnMap = survivalMap(map, {
      name: "search-envelope",
      title: "Survival map",
      xLabel: envX,
      yLabel: env.y,
      points,
      boundary: found.map((b) => ({ x: b.x, y: b.boundary })),
    });
    boundaries.replaceChildren(
      found.length
        ? h("table", { class: "data", id: "search-boundaries" },
          h("thead", {}, h("tr", {}, [envX, `boundary in ${env.y}`, "monotone on the grid"].map((t) => h("th", { scope: "col" }, t)))),
          h("tbody", {}, found.map((b) => h("tr", {},
            h("td", { class: "num" }, num(b.x)),
            h("td", { class: "num" }, b.boundary == null ? (b.fails_from_start ? "fails from the range's start" : "holds throughout") : num(b.boundary, 6)),
            h("td", {}, b.monotone ? "yes" : badge("no", "fail"))))))
        : h("p", { class: "muted" }, "The boundary is found once the search is done."),
    );
  }

  function drawCases(campaign, s) {
    const rows = [
      ["worst", "Worst", "the least robust point the search found"],
      ["minimal", "Minimal", `the smallest ${spec.shrink || "value"} that still fails (to a relative ${spec.tolerance ?? 0.002})`],
    ].filter(([k]) => s[k]);
    cases.replaceChildren(
      ...(rows.length
        ? rows.map(([k, title, what]) => caseCard(campaign, k, title, what, s[k]))
        : [h("p", { class: "muted" }, "No case yet.")]),
    );
  }

  function caseCard(campaign, pick, title, what, e) {
    const link = h("input", { name: "link", list: "replay-links", value: "pty", size: 14, "aria-label": "Link" });
    const firmware = h("select", { name: "firmware", "aria-label": "Firmware" },
      h("option", { value: "" }, "the search's"), h("option", { value: "rust" }, "rust"), h("option", { value: "c" }, "c (fixed point)"));
    const mode = h("select", { name: "mode", "aria-label": "Timing" },
      h("option", { value: "lockstep" }, "lockstep"), h("option", { value: "realtime" }, "real time"));
    const form = h("form", { class: "row replay", dataset: { pick } },
      h("label", {}, "Link ", link),
      h("label", {}, "Firmware ", firmware),
      h("label", {}, "Timing ", mode),
      h("button", { type: "submit" }, "Replay"));
    form.addEventListener("submit", async (ev) => {
      ev.preventDefault();
      const body = { pick, link: link.value.trim() || undefined, mode: mode.value };
      if (firmware.value) body.firmware = firmware.value;
      try {
        const r = await api(`/api/campaigns/${campaign.id}/replay`, { method: "POST", body });
        location.hash = `#/campaign/${r.id}`;
      } catch (e) {
        msg.show(`Cannot replay the ${pick} case: ${failure(e)}`, "error");
      }
    });
    return h("div", { class: "case", dataset: { case: pick } },
      h("h4", {}, `${title}: `, e.robustness < 0 ? badge("fails", "fail") : badge("holds", "pass")),
      h("p", { class: "muted" }, what),
      metaList([
        ["Point", pointText(e.point)],
        ["Robustness", num(e.robustness, 6)],
        ["Run", e.run != null ? h("a", { href: `#/run/${e.run}`, class: "case-run" }, `run ${e.run}`) : "—"],
      ]),
      h("details", {}, h("summary", {}, "Replay on…"), form),
    );
  }

  return {
    el: h("div", {}, el, h("datalist", { id: "replay-links" }, ["pty", "wire", "in-process"].map((l) => h("option", { value: l })))),
    update,
  };
}
