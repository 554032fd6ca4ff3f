// The rig's timing budget in the dashboard, registered by dashboard.test.mjs (same server, same
// browser, after its runs are in): two 1 s real-time runs held to a 1 ns stall budget, one
// invalid (the controller not judged), one judged anyway (`on_budget: continue`). Checks the
// invalid badge and counts (list, campaign), the run page's banner and "not counted" figures,
// the stalls shaded on every time plot (fixture stalls served over the real record: a 1 s run
// may have none) and listed on the timing page, the host check from /api/health (real, and
// fixture shapes), and compare leaving the invalid run out with its reason.

import { test } from "node:test";
import assert from "node:assert/strict";

/**
 * Serves `apiPath` (an API route) as the real server answers it, changed by `mutate(json)`, while
 * `fn` runs: fixture data on top of a real record (stalls a short run may not have had).
 */
export async function withFixture(page, apiPath, mutate, fn) {
  const match = (url) => url.pathname === apiPath;
  await page.route(match, async (route) => {
    const response = await route.fetch();
    const json = await response.json();
    mutate(json);
    await route.fulfill({ response, json });
  });
  try {
    return await fn();
  } finally {
    await page.unroute(match);
  }
}

/** Per plot: the intervals it was given and how many its draw hook shaded in the last paint. */
function shading(page, names) {
  return page.evaluate((names) => Object.fromEntries(names.map((n) => {
    const el = document.querySelector(`[data-plot="${n}"]`);
    return [n, el ? { intervals: Number(el.dataset.intervals), shaded: Number(el.dataset.shaded) } : null];
  })), names);
}

/** How many pixels of a plot's canvas column at time `t` have the stall shading's amber. */
function amberPixels(page, name, t) {
  return page.evaluate(([name, t]) => {
    const u = window.wiprig.plots[name];
    const x = Math.round(u.valToPos(t, "x", true));
    const { top, height } = u.bbox;
    const px = u.ctx.getImageData(x, Math.round(top), 1, Math.round(height)).data;
    let n = 0;
    for (let i = 0; i < px.length; i += 4) {
      const [r, g, b, a] = [px[i], px[i + 1], px[i + 2], px[i + 3]];
      // The canvas is transparent where nothing is drawn; the shading is rgba(214, 137, 16, 0.28).
      if (r > 180 && g > 100 && g < 170 && b < 70 && a > 40 && a < 120) n++;
    }
    return { n, of: Math.round(height) };
  }, [name, t]);
}

/** Fails when the view shows a bare "null" (a DOM append of a missing piece), JSON aside. */
async function assertNoNullText(page, where) {
  const text = await page.evaluate(() => {
    const main = document.getElementById("view").cloneNode(true);
    main.querySelectorAll("pre").forEach((p) => p.remove());
    return main.textContent;
  });
  assert.doesNotMatch(text, /\bnull\b/, `"null" on ${where}`);
}

/**
 * Registers the tests. `t`: { page() (the Playwright page), ids (the runs and campaigns
 * dashboard.test.mjs started: inv, cont, runInv, runCont, runRt, runOn, runOff), open(hash),
 * apiJson(path, init), shot(name), assertNoPageErrors(where) }.
 */
export function budgetTests(t) {
  const { ids, apiJson, shot, assertNoPageErrors } = t;
  // A fresh page load for every view: `page.goto` to the URL already shown (the hash alone) is
  // not a navigation, and a fixture must reach the view's own requests.
  const open = async (hash) => {
    await t.page().goto("about:blank");
    await t.open(hash);
  };

  test("invalid run: counted apart on the list and the campaign page, a banner on its page, figures marked not counted", async () => {
    const page = t.page();
    const inv = (await apiJson(`/api/runs/${ids.runInv}`)).body.run;
    assert.equal(inv.verdict, "invalid");
    assert.equal(inv.passed, null);
    assert.match(inv.invalid, /late/);
    const cont = (await apiJson(`/api/runs/${ids.runCont}`)).body.run;
    assert.ok(["pass", "fail"].includes(cont.verdict), `judged anyway: ${cont.verdict}`);
    assert.ok(cont.budget.breach, "the breach is recorded");

    // The list: an Invalid column, a badge where there are any, neither passed nor failed.
    await open("#/");
    await page.waitForSelector(`#campaigns tr[data-campaign="${ids.inv}"] td.invalid-count .badge-invalid`);
    const cells = (id) => page.$$eval(`#campaigns tr[data-campaign="${id}"] td`, (tds) => tds.map((td) => td.textContent.trim()));
    const invRow = await cells(ids.inv);
    assert.equal(invRow[4], "0", "not passed");
    assert.equal(invRow[5], "0", "not failed");
    assert.equal(invRow[6], "1", "one invalid");
    assert.equal((await cells(ids.cont))[6], "0");
    // Its own style: striped amber, not the red of a fail nor the grey of no verdict.
    const styles = await page.evaluate(() => {
      const style = (cls) => {
        const el = document.createElement("span");
        el.className = `badge ${cls}`;
        document.body.append(el);
        const s = getComputedStyle(el);
        const out = { bg: s.backgroundColor, image: s.backgroundImage, color: s.color };
        el.remove();
        return out;
      };
      return { invalid: style("badge-invalid"), fail: style("badge-fail"), none: style("badge-none"), cancelled: style("badge-cancelled") };
    });
    assert.match(styles.invalid.image, /repeating-linear-gradient/);
    for (const other of ["fail", "none", "cancelled"]) {
      assert.notEqual(styles.invalid.color, styles[other].color, `invalid looks like ${other}`);
    }

    // The campaign page: the count, and the run's badge with its reason.
    await open(`#/campaign/${ids.inv}`);
    assert.match(await page.textContent("#verdict-counts"), /0 passed.*0 failed.*1 invalid/);
    const run = await page.$eval(`#runs tr[data-run="${ids.runInv}"] td.verdict-cell`, (td) => ({
      badge: td.querySelector(".badge-invalid") && td.querySelector(".badge-invalid").textContent,
      title: td.querySelector(".badge-invalid") && td.querySelector(".badge-invalid").title,
      reason: td.querySelector(".invalid-reason") && td.querySelector(".invalid-reason").textContent,
    }));
    assert.equal(run.badge, "invalid");
    assert.ok(run.title.includes(inv.invalid), run.title);
    assert.equal(run.reason, inv.invalid);
    await assertNoNullText(page, "the campaign page");
    await shot("campaign-invalid");

    // The run page: the banner with the reason; verdicts and metrics still there, not counted.
    await open(`#/run/${ids.runInv}`);
    const banner = await page.textContent("#invalid-banner");
    assert.match(banner, /^Invalid: the rig broke its timing budget, so the controller was not judged — /);
    assert.ok(banner.includes(inv.invalid), banner);
    assert.ok(await page.$("h1 .badge-invalid"), "the heading's badge says invalid");
    assert.equal(await page.$("#budget-note"), null);
    const notCounted = await page.$$eval("section.not-counted", (s) => s.map((x) => x.querySelector("h2").textContent));
    assert.ok(notCounted.some((t) => /^Verdicts/.test(t)) && notCounted.some((t) => /^Metrics/.test(t)), `not counted: ${notCounted}`);
    assert.ok(notCounted.every((t) => /not counted/.test(t)));
    assert.ok((await page.$$eval("#metrics tbody tr", (r) => r.length)) > 5, "the metrics are still shown");
    assert.ok((await page.$$eval("#verdicts li", (l) => l.length)) === 1, "the criteria are still shown");
    await assertNoNullText(page, "the invalid run's page");
    await shot("run-invalid");

    // Judged anyway: a milder note, the verdict stands, nothing marked not counted.
    await open(`#/run/${ids.runCont}`);
    assert.equal(await page.$("#invalid-banner"), null);
    assert.match(await page.textContent("#budget-note"), /^Judged despite a timing breach: the rig's loop woke .* late/);
    assert.equal(await page.$$eval("section.not-counted", (s) => s.length), 0);
    assert.ok(await page.$(`h1 .badge-${cont.verdict}`));
    await assertNoNullText(page, "the judged-anyway run's page");
    // A run that kept its budget (lockstep has none) gets neither.
    await open(`#/run/${ids.runOn}`);
    assert.equal(await page.$("#invalid-banner"), null);
    assert.equal(await page.$("#budget-note"), null);
    await assertNoNullText(page, "a lockstep run's page");
    assertNoPageErrors("invalid run");
  });

  test("stalls: shaded on every time plot by the plots' draw hook, listed on the timing page", async () => {
    const page = t.page();
    const PLOTS = ["run-theta", "run-phi", "run-td", "run-voltage"];
    // The real record first: its stalls (a 1 s run may have none: the breach was a late wake).
    const inv = (await apiJson(`/api/runs/${ids.runInv}`)).body.run;
    await open(`#/run/${ids.runInv}`);
    const real = await shading(page, PLOTS);
    for (const n of PLOTS) assert.equal(real[n].intervals, inv.budget.stalls.length, `${n}: one interval per stall`);

    // Then fixture stalls on the same run: three, of 300 in all.
    const stalls = [{ at_s: 0.2, late_ms: 30, missed: 30 }, { at_s: 0.5, late_ms: 5.5, missed: 5 }, { at_s: 0.8, late_ms: 99.8, missed: 99 }];
    await withFixture(page, `/api/runs/${ids.runInv}`, (j) => {
      j.run.budget.stalls = stalls;
      j.run.budget.stalls_total = 300;
    }, async () => {
      await open(`#/run/${ids.runInv}`);
      const sh = await shading(page, PLOTS);
      for (const n of PLOTS) assert.deepEqual(sh[n], { intervals: 3, shaded: 3 }, `${n} shaded its stalls`);
      // Painted: amber inside a stall, none between them (the wheel plot: blue and green lines).
      const inside = await amberPixels(page, "run-phi", 0.215);
      assert.ok(inside.n > inside.of / 2, `amber inside the stall: ${inside.n}/${inside.of}`);
      assert.equal((await amberPixels(page, "run-phi", 0.65)).n, 0, "no amber between the stalls");
      assert.match(await page.textContent("#stall-key"), /300 stalls, the worst 99\.8 ms late\); the worst 3 are drawn/);
      await shot("run-stalls");
      // Zoomed to a window between stalls: none shaded; to one holding the first: one.
      await page.fill("#zoom-from", "0.3");
      await page.fill("#zoom-to", "0.45");
      await page.focus("#zoom-to");
      await page.keyboard.press("Enter");
      await page.waitForFunction(() => window.wiprig.events.at(-1).from === 0.3);
      for (const [n, v] of Object.entries(await shading(page, PLOTS))) assert.deepEqual(v, { intervals: 3, shaded: 0 }, n);
      await page.fill("#zoom-from", "0.1");
      await page.fill("#zoom-to", "0.3");
      await page.keyboard.press("Enter");
      await page.waitForFunction(() => window.wiprig.events.at(-1).from === 0.1);
      for (const [n, v] of Object.entries(await shading(page, PLOTS))) assert.deepEqual(v, { intervals: 3, shaded: 1 }, n);

      // The timing page: the budget, the breach, the stalls one by one, how many were not kept.
      await open(`#/timing/${ids.runInv}`);
      const rows = await page.$$eval("#stalls tbody tr", (trs) => trs.map((tr) => [...tr.querySelectorAll("td")].map((td) => td.textContent.trim())));
      assert.deepEqual(rows.map((r) => r.slice(0, 4)), [["1", "0.2", "30.0 ms", "30"], ["2", "0.5", "5.5 ms", "5"], ["3", "0.8", "99.8 ms", "99"]]);
      assert.match(await page.textContent("#stalls-kept"), /^300 stalls in all, the worst 3 kept/);
      await assertNoNullText(page, "the timing page");
      await shot("timing-stalls");
    });

    // The real timing page of the invalid run: its budget and breach (and stalls, if it had any).
    await open(`#/timing/${ids.runInv}`);
    const budget = await page.textContent("#budget");
    assert.match(budget, /Longest stall allowed1 ns/);
    assert.match(budget, /Overrun rate allowed1 % of the periods/);
    assert.match(budget, /On a breachinvalidate/);
    assert.match(await page.textContent("#budget-breach"), /^the rig's loop woke .* late at t = /);
    assert.match(await page.textContent("#invalid-banner"), /^Invalid: /);
    if (inv.budget.stalls.length) {
      assert.equal(await page.$$eval("#stalls tbody tr", (r) => r.length), inv.budget.stalls.length);
    } else {
      assert.match(await page.textContent("#stalls-none"), /^No stalls/);
    }
    await assertNoNullText(page, "the invalid run's timing page");
    // The 4 s run over the PTY link, held to the default budget derived from the plant.
    await open(`#/timing/${ids.runRt}`);
    assert.match(await page.textContent("#budget"), /Longest stall allowed20\.4 ms \(the plant's unstable pole is 3\.318 1\/s\)/);
    assertNoPageErrors("stalls");
  });

  test("timing page: the host's real-time check from /api/health, when the server has one", async () => {
    const page = t.page();
    const health = (await apiJson("/api/health")).body;
    await open(`#/timing/${ids.runRt}`);
    if (health.host) {
      assert.ok(await page.$("#host-check"), "the server reports a host check: the page shows it");
    } else {
      assert.equal(await page.$("#host-check"), null, "no host check, no section");
    }
    const report = {
      verdict: { max_rate_hz: 1000, reason: "1000 Hz held; 2000 Hz stalled 31.0 ms" },
      budget: { max_stall_ms: 20.4, max_overrun_rate: 0.01 },
      rates: [
        { rate_hz: 500, period_us: 2000, late_p99_us: 40.5, late_max_us: 180.2, overruns: 0, held: true, breach: null },
        { rate_hz: 1000, period_us: 1000, late_p99_us: 52.1, late_max_us: 410.9, overruns: 0, held: true, breach: null },
        { rate_hz: 2000, period_us: 500, late_p99_us: 61.0, late_max_us: 31000, overruns: 62, held: false, breach: "a 31.0 ms stall" },
      ],
    };
    await withFixture(page, "/api/health", (j) => { j.host = report; }, async () => {
      await open(`#/timing/${ids.runRt}`);
      assert.match(await page.textContent("#host-verdict"), /highest rate held: 1000 Hz — 1000 Hz held/);
      const head = await page.$$eval("#host-rates thead th", (th) => th.map((x) => x.textContent));
      assert.equal(head[0], "rate_hz");
      assert.equal(head.at(-1), "breach");
      const rows = await page.$$eval("#host-rates tbody tr", (trs) => trs.map((tr) => tr.querySelector("td").textContent));
      assert.deepEqual(rows, ["500", "1000", "2000"]);
      await shot("timing-host-check");
    });
    // Another shape (a verdict in words, no rates) still renders.
    await withFixture(page, "/api/health", (j) => { j.host = { verdict: "holds 1 kHz" }; }, async () => {
      await open(`#/timing/${ids.runRt}`);
      assert.equal(await page.textContent("#host-verdict"), "holds 1 kHz");
    });
    assertNoPageErrors("host check");
  });

  test("compare: invalid runs are left out, and the page says which and why", async () => {
    const page = t.page();
    const api = (await apiJson(`/api/compare?a=campaign:${ids.inv}&b=campaign:${ids.cont}`)).body;
    assert.deepEqual(api.excluded.map((x) => [x.side, x.run]), [["a", ids.runInv]]);
    await open(`#/compare?a=campaign:${ids.inv}&b=campaign:${ids.cont}`);
    const note = await page.textContent("#compare-excluded");
    assert.match(note, /^Left out of the comparison: 1 run\. /);
    const item = await page.$eval(`#compare-excluded li[data-side="a"][data-run="${ids.runInv}"]`, (li) => li.textContent);
    assert.match(item, new RegExp(`^A: run ${ids.runInv} \\(rt-budget\\) — invalid: `));
    assert.ok(item.includes(api.excluded[0].reason));
    assert.match(await page.textContent("#compare-summary"), /1 invalid run\(s\) left out/);
    assert.equal(await page.$$eval(".pair", (p) => p.length), api.pairs.length);
    await shot("compare-excluded");
    // Two runs, the invalid one as B.
    const runs = (await apiJson(`/api/compare?a=run:${ids.runCont}&b=run:${ids.runInv}`)).body;
    assert.deepEqual(runs.excluded.map((x) => [x.side, x.run]), [["b", ids.runInv]]);
    await open(`#/compare?a=run:${ids.runCont}&b=run:${ids.runInv}`);
    assert.ok(await page.$(`#compare-excluded li[data-side="b"][data-run="${ids.runInv}"]`));
    // A comparison that left nothing out has no note.
    await open(`#/compare?a=run:${ids.runOff}&b=run:${ids.runOn}`);
    assert.equal(await page.$("#compare-excluded"), null);
    assertNoPageErrors("compare excluded");
  });
}
