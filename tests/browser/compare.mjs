// The compare page, registered by dashboard.test.mjs (same server, same browser): two runs and
// two campaigns, their deltas judged with the gate's statistics and tolerances, the legends,
// the length warning, and the picker.

import { test } from "node:test";
import assert from "node:assert/strict";

export function compareTests({ page: getPage, ids, open, apiJson, waitCampaign, plotData, shot, assertNoPageErrors }) {
  // The page is made in dashboard.test.mjs's before(); the tests reach it through this.
  const page = new Proxy({}, {
    get(_, key) {
      const p = getPage();
      const v = p[key];
      return typeof v === "function" ? v.bind(p) : v;
    },
  });
  test("compare: two runs, deltas marked as regressions and improvements; two campaigns by label", async () => {
    await open(`#/compare?a=run:${ids.runOff}&b=run:${ids.runOn}`);
    const summary = await page.textContent("#compare-summary");
    const api = (await apiJson(`/api/compare?a=run:${ids.runOff}&b=run:${ids.runOn}`)).body;
    assert.match(summary, new RegExp(`${api.regressions} regression`));
    assert.match(summary, new RegExp(`${api.improvements} improvement`));
    const regress = await page.$$eval('tr[data-change="regression"]', (r) => r.length);
    const improve = await page.$$eval('tr[data-change="improvement"]', (r) => r.length);
    assert.equal(regress, api.regressions);
    assert.equal(improve, api.improvements);
    assert.ok(improve > 0);
    // Highlighted: a regression row has a red background, an improvement row a green one.
    const colors = await page.evaluate(() => [
      getComputedStyle(document.querySelector('tr[data-change="improvement"] td')).backgroundColor,
      document.querySelector('tr[data-change="regression"] td')
        ? getComputedStyle(document.querySelector('tr[data-change="regression"] td')).backgroundColor : null,
    ]);
    assert.notEqual(colors[0], "rgba(0, 0, 0, 0)");
    const pd = await plotData();
    assert.ok(pd["compare-theta"].points[1] > 100 && pd["compare-theta"].points[2] > 100, "A and B overlaid");
    // Legends in words and units, not channel names.
    assert.ok(pd["compare-theta"].series.includes("A: pitch θ [rad]") && pd["compare-theta"].series.includes("B: pitch θ [rad]"), pd["compare-theta"].series.join());
    assert.ok(pd["compare-td"].series.includes("B: torque estimate T̂_d [N·m]"), pd["compare-td"].series.join());
    // hfmc-off runs 10 s, hfmc-on 60 s: compared, with a warning.
    assert.ok(api.warnings.some((w) => /runs of different lengths/.test(w)), JSON.stringify(api.warnings));
    assert.match(await page.textContent("#compare-warnings"), /runs of different lengths: baseline 10 s, candidate 60 s/);
    await shot("compare-runs");

    // A rerun of paper-b from the list, then campaign vs campaign: same seeds, identical metrics.
    await open("#/");
    await page.click(`#rerun-${ids.paperB}`);
    await page.waitForFunction((old) => /^#\/campaign\/\d+$/.test(location.hash) && !location.hash.endsWith(`/${old}`), ids.paperB);
    ids.rerun = Number((await page.evaluate(() => location.hash)).split("/").pop());
    await waitCampaign(ids.rerun);
    // From the form, with the keyboard.
    await open(`#/compare?a=campaign:${ids.paperB}`);
    await page.selectOption("#b-kind", "campaign");
    await page.fill("#b-id", String(ids.rerun));
    await page.focus("#b-id");
    await page.keyboard.press("Enter");
    await page.waitForFunction((h) => window.wiprig.ready === h, `/compare?a=campaign%3A${ids.paperB}&b=campaign%3A${ids.rerun}`);
    assert.equal(await page.$$eval(".pair", (p) => p.length), 2, "runs matched by label");
    assert.match(await page.textContent("#compare-summary"), /0 regressions.*0 improvements/);
    await shot("compare-campaigns");
    assertNoPageErrors("compare");
  });

  test("compare: the picker lists campaigns and their runs; a change within the tolerance is the same", async () => {
    // paper-b again under another noise seed: the tilt moves by a little, well within 0.5 deg.
    const spec = (await apiJson(`/api/campaigns/${ids.paperB}`)).body.campaign.spec;
    const r = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ spec: { ...spec, name: "paper-b-seed-3", seed: 3 } }) });
    assert.equal(r.status, 202, JSON.stringify(r.body));
    const other = (await waitCampaign(r.body.id)).runs.find((x) => x.label === "hfmc-on").id;
    await open("#/compare");
    // A campaign picked fills the id; a run is picked from that campaign's runs.
    await page.selectOption("#a-kind", "campaign");
    await page.selectOption("#a-campaign", String(ids.paperB));
    assert.equal(await page.inputValue("#a-id"), String(ids.paperB));
    await page.selectOption("#a-kind", "run");
    await page.waitForSelector(`#a-run option[value="${ids.runOn}"]`, { state: "attached" });
    await page.selectOption("#a-run", String(ids.runOn));
    assert.equal(await page.inputValue("#a-id"), String(ids.runOn));
    await page.selectOption("#b-campaign", String(r.body.id));
    await page.waitForSelector(`#b-run option[value="${other}"]`, { state: "attached" });
    assert.equal(await page.$$eval("#b-run option[value]:not([value=''])", (o) => o.length), 2, "the campaign's two runs");
    await page.selectOption("#b-run", String(other));
    await page.click("#compare-go");
    await page.waitForFunction((h) => window.wiprig.ready === h, `/compare?a=run%3A${ids.runOn}&b=run%3A${other}`);
    const api = (await apiJson(`/api/compare?a=run:${ids.runOn}&b=run:${other}`)).body;
    const tilt = api.pairs[0].metrics.find((m) => m.metric === "max_tilt_deg");
    assert.ok(tilt.delta !== 0 && Math.abs(tilt.delta) < tilt.tolerance, JSON.stringify(tilt));
    assert.equal(tilt.change, "same");
    assert.deepEqual(api.warnings, [], "same scenario, same length");
    assert.equal(await page.$("#compare-warnings"), null);
    // Hidden with the unchanged ones, then shown as the same, with its tolerance.
    assert.equal(await page.$('tr[data-metric="max_tilt_deg"]'), null);
    await page.check("#show-same");
    const row = 'tr[data-metric="max_tilt_deg"]';
    assert.equal(await page.getAttribute(row, "data-change"), "same");
    assert.match(await page.textContent(`${row} td:last-child`), /same \(within ±0\.5 °\)/);
    assert.match(await page.textContent("#compare-summary"), new RegExp(`${api.regressions} regression`));
    await shot("compare-picker");
    assertNoPageErrors("compare picker");
  });

  test("compare: paper-b-uart shows what the UART's delay costs; the UART run's timing page names its line", async () => {
    const r = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ preset: "paper-b-uart" }) });
    assert.equal(r.status, 202, JSON.stringify(r.body));
    const done = await waitCampaign(r.body.id);
    assert.ok(done.runs.every((x) => x.passed), JSON.stringify(done.runs));
    const direct = done.runs.find((x) => x.label === "direct").id;
    const uart = done.runs.find((x) => x.label === "uart-446429").id;
    await open(`#/compare?a=run:${direct}&b=run:${uart}`);
    await page.check("#show-same");
    const api = (await apiJson(`/api/compare?a=run:${direct}&b=run:${uart}`)).body;
    const fd = api.pairs[0].metrics.find((m) => m.metric === "fd_error_rms_n");
    assert.ok(fd.b > fd.a, JSON.stringify(fd));
    // The rows cannot show a delay the baseline has none of: the warnings say it.
    assert.match(await page.textContent("#compare-warnings"), /different loop delays: baseline none, candidate 1\.40 periods/);
    const row = 'tr[data-metric="fd_error_rms_n"]';
    assert.ok(await page.$(row), "the estimate error's row");
    assert.match(await page.textContent(row), new RegExp(fd.b.toPrecision(3).slice(0, 4)));
    await shot("compare-uart");
    await open(`#/timing/${uart}`);
    const body = await page.textContent("body");
    assert.match(body, /446429 baud at 1 kHz: 37 % margin per direction; round trip >= 1\.40 ms/);
    assert.match(body, /emulated loop delay mean 1\.40/);
    await open(`#/timing/${direct}`);
    assert.match(await page.textContent("body"), /Line\s*none emulated/);
    assertNoPageErrors("compare uart");
  });
}
