// A worst-case search in the dashboard, registered by dashboard.test.mjs (same server, same
// browser): a search submitted over the API shows its live progress, then its convergence plot
// (the method and the random baseline, as the report has them), its envelope as a survival map
// (every envelope run a green or red point linking to its run, the boundary line through the
// boundaries the report gives), its worst and minimal cases linking to their runs, and a
// "Replay on…" form that queues a case on the pty link as a new campaign, which runs.

import { test } from "node:test";
import assert from "node:assert/strict";

/** paper-b's HFMC-on push (6 s) on the tilt bound, searched over its push scale. */
async function searchSpec(apiJson, budget, envelope) {
  const spec = (await apiJson("/api/presets")).body.find((p) => p.name === "paper-b").spec;
  const on = spec.scenarios.find((s) => s.name.includes("on"));
  on.duration_s = 6;
  on.criteria = [{ metric: "tilt_bound_held", op: "==", limit: 1 }];
  spec.name = "worst-push";
  spec.scenarios = [on];
  spec.link = "in-process";
  spec.search = {
    scenario: on.name, vary: { push_scale: [0.2, 4.0] }, method: "cmaes", budget, seed: 3,
    shrink: "push_scale", tolerance: 0.004, baseline: "random",
  };
  if (envelope) spec.search.envelope = { x: { upper_weight_kg: [0, 5] }, y: "push_scale", grid: 5 };
  return spec;
}

export function searchTests({ page, ids, open, apiJson, waitCampaign, shot, assertNoPageErrors }) {
  test("a search's page: progress while it runs, then convergence with its baseline, the survival map and the cases", async () => {
    const p = page();
    const spec = await searchSpec(apiJson, 16, true);
    const c = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ spec }) });
    assert.equal(c.status, 202, JSON.stringify(c.body));
    const id = c.body.id;
    ids.search = id;
    await open(`#/campaign/${id}`);
    assert.match(await p.textContent("h1"), /worst-push/);
    // Polled: the phase ends "done" without a reload.
    await p.waitForFunction(() => /done/.test(document.querySelector("#search-phase")?.textContent || ""), null, { timeout: 120000 });
    const done = await waitCampaign(id);
    assert.equal(done.campaign.status, "completed");
    const report = (await apiJson(`/api/campaigns/${id}/search`)).body;
    assert.equal(report.falsified, true, JSON.stringify(report));

    // Convergence: the method and the baseline, each exactly its history.
    const conv = await p.evaluate(() => {
      const u = window.wiprig.plots["search-convergence"];
      return { labels: u.series.map((s) => s.label), data: u.data.map((c) => Array.from(c)) };
    });
    assert.deepEqual(conv.labels, ["evaluations", "cmaes", "random (baseline)", "falsified below"]);
    const drawn = (k) => conv.data[0].map((x, i) => [x, conv.data[k][i]]).filter(([, v]) => v != null);
    assert.deepEqual(drawn(1), report.history);
    assert.deepEqual(drawn(2), report.baseline.history);

    // The survival map: a point per envelope run, coloured by its verdict; the boundary line.
    const map = await p.evaluate(() => window.wiprig.plots["search-envelope"]);
    const envelopeRuns = done.runs.filter((r) => r.sweep_values.length === 2);
    assert.equal(map.points.length, envelopeRuns.length);
    for (const pt of map.points) {
      const run = done.runs.find((r) => r.id === pt.run);
      assert.equal(pt.holds, run.passed, `run ${pt.run}`);
    }
    assert.deepEqual(map.boundary, report.envelope.filter((b) => b.boundary != null).map((b) => ({ x: b.x, y: b.boundary })));
    assert.equal(await p.locator(".survival-map circle.fails").count(), map.points.filter((x) => !x.holds).length);
    assert.equal(await p.locator(".survival-map polyline.boundary").count(), 1);
    assert.equal(await p.locator("#search-boundaries tbody tr").count(), report.envelope.length);

    // The cases link to their runs.
    for (const pick of ["worst", "minimal"]) {
      const href = await p.getAttribute(`[data-case="${pick}"] a.case-run`, "href");
      assert.equal(href, `#/run/${report[pick].run}`);
    }
    assert.match(await p.textContent("#search-falsified"), new RegExp(`first at run ${report.first_falsified_at}`));
    await shot("search");
    assertNoPageErrors("search page");
  });

  test("replay on…: the worst case on the firmware process over the pty link, as a new campaign that runs and fails", async () => {
    const p = page();
    await open(`#/campaign/${ids.search}`);
    await p.click('[data-case="worst"] summary');
    await p.fill('[data-case="worst"] input[name="link"]', "pty");
    await p.selectOption('[data-case="worst"] select[name="firmware"]', "rust");
    await p.click('[data-case="worst"] button[type="submit"]');
    await p.waitForFunction((from) => /^#\/campaign\/\d+$/.test(location.hash) && location.hash !== `#/campaign/${from}`, ids.search);
    const replayId = Number((await p.evaluate(() => location.hash)).split("/").pop());
    const replay = await waitCampaign(replayId);
    assert.equal(replay.campaign.status, "completed");
    assert.equal(replay.campaign.spec.link, "pty");
    assert.equal(replay.runs.length, 1);
    assert.equal(replay.runs[0].firmware.name, "wiprig-rs");
    assert.equal(replay.runs[0].verdict, "fail", "the worst push fails on the firmware process too");
    assertNoPageErrors("replay");
  });

  test("a search's list row is marked as a search", async () => {
    const p = page();
    await open("#/");
    const row = p.locator(`#campaigns tr[data-campaign="${ids.search}"]`);
    assert.match(await row.textContent(), /search/);
    assertNoPageErrors("list with a search");
  });
}
