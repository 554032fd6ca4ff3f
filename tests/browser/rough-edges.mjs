// The dashboard's rough edges a new user hit, registered by dashboard.test.mjs (same browser,
// after its runs are in): a campaign whose runs all errored (its status not a green
// "completed", the errored count, the first error), an errored run's page (its error, no
// criteria text, no empty plots; a lost link keeps its data), what a criterion expected in words
// (hfmc-off passes by exceeding the bound), the per-step bars' second axis, legends in their
// plot's unit, the true trace visible under its estimate, and the API-token box shown only when
// the server needs a token.
//
// The errored campaign runs on a second server of its own, with a token, whose `rust` firmware
// cannot start (WIPRIG_FIRMWARE points nowhere: the link never opens, no samples) and whose `c`
// firmware is the real firmware killed after 2 s (a lost link, with its data up to the loss).

import { test, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { mkdtempSync, rmSync, writeFileSync, chmodSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import { withFixture } from "./budget.mjs";

const here = path.dirname(fileURLToPath(import.meta.url));
const TOKEN = "rough-edges-token";

/** A second `wiprig serve` with `env` and `config` (TOML text); resolves { child, url }. */
function startServer(bin, dir, env, config) {
  const cfg = path.join(dir, "wiprig.toml");
  writeFileSync(cfg, config);
  return new Promise((resolve, reject) => {
    const child = spawn(bin, ["serve", "--bind", "127.0.0.1:0", "--db", path.join(dir, "errored.db"), "--config", cfg], {
      stdio: ["ignore", "ignore", "pipe"],
      env: { ...process.env, ...env },
    });
    let err = "";
    let done = false;
    const timer = setTimeout(() => reject(new Error(`server did not start: ${err}`)), 30000);
    child.stderr.setEncoding("utf8");
    child.stderr.on("data", (chunk) => {
      err += chunk;
      const m = err.match(/listening on (http:\/\/[0-9.:]+)/);
      if (m && !done) {
        done = true;
        clearTimeout(timer);
        resolve({ child, url: m[1] });
      }
    });
    child.on("exit", (code) => {
      clearTimeout(timer);
      if (!done) reject(new Error(`server exited (${code}): ${err}`));
    });
  });
}

/** The computed look of a badge class (background, border), from a throwaway element. */
function badgeStyle(page, cls) {
  return page.evaluate((cls) => {
    const el = document.createElement("span");
    el.className = `badge ${cls}`;
    document.body.append(el);
    const s = getComputedStyle(el);
    const out = { bg: s.backgroundColor, color: s.color };
    el.remove();
    return out;
  }, cls);
}

/**
 * The top and bottom rows (device pixels) of the green fill in a bar plot's canvas column at
 * category position `x`: the std bar's extent as drawn.
 */
function greenExtent(page, name, x) {
  return page.evaluate(([name, x]) => {
    const u = window.wiprig.plots[name];
    const px = Math.round(u.valToPos(x, "x", true));
    const { top, height } = u.bbox;
    const col = u.ctx.getImageData(px, Math.round(top), 1, Math.round(height)).data;
    let first = null;
    let last = null;
    for (let i = 0; i < col.length / 4; i++) {
      const [r, g, b, a] = [col[4 * i], col[4 * i + 1], col[4 * i + 2], col[4 * i + 3]];
      if (a > 60 && g > r + 40 && g > b + 40) {
        if (first === null) first = i;
        last = i;
      }
    }
    return first === null ? null : { top: Math.round(top) + first, bottom: Math.round(top) + last + 1 };
  }, [name, x]);
}

/** Opaque pixels of the true trace's blue in a time plot's area. */
function bluePixels(page, name) {
  return page.evaluate((name) => {
    const u = window.wiprig.plots[name];
    const { left, top, width, height } = u.bbox;
    const px = u.ctx.getImageData(Math.round(left), Math.round(top), Math.round(width), Math.round(height)).data;
    let n = 0;
    for (let i = 0; i < px.length; i += 4) {
      const [r, g, b, a] = [px[i], px[i + 1], px[i + 2], px[i + 3]];
      // COLORS.blue is #1f5fbf; the estimate is a translucent orange.
      if (a > 200 && r < 80 && g > 60 && g < 130 && b > 150) n++;
    }
    return { n, width: Math.round(width) };
  }, name);
}

/**
 * Registers the tests. `t`: { page() (the Playwright page), ids (dashboard.test.mjs's runs:
 * runOff, runOn, runStair), open(hash), apiJson(path, init), shot(name), assertNoPageErrors(where),
 * bin (the server binary) }.
 */
export function roughEdgeTests(t) {
  const { ids, apiJson, shot, assertNoPageErrors } = t;
  const bin = t.bin || process.env.WIPRIG_BIN || path.resolve(here, "../../target/debug/wiprig");
  const open = async (hash) => {
    await t.page().goto("about:blank");
    await t.open(hash);
  };
  let second = null;
  let dir = null;
  after(() => {
    if (second) second.child.kill("SIGTERM");
    if (dir) rmSync(dir, { recursive: true, force: true });
  });

  test("a campaign whose runs all errored: not a green completed, the errored count, the first error; its runs' pages", async () => {
    const page = t.page();
    dir = mkdtempSync(path.join(tmpdir(), "wiprig-rough-"));
    const killed = path.join(dir, "killed-firmware.sh");
    writeFileSync(killed, `#!/bin/sh\nexec timeout 2 "${bin}" firmware "$@"\n`);
    chmodSync(killed, 0o755);
    second = await startServer(bin, dir, { WIPRIG_FIRMWARE: path.join(dir, "no-such-firmware"), WIPRIG_FIRMWARE_C: killed }, `token = "${TOKEN}"\n`);
    const base = second.url;
    const api2 = async (p, init = {}) => {
      const res = await fetch(base + p, { ...init, headers: { "content-type": "application/json", authorization: `Bearer ${TOKEN}`, ...init.headers } });
      return { status: res.status, body: await res.json().catch(() => null) };
    };
    const open2 = async (hash) => {
      await page.goto("about:blank");
      await page.goto(`${base}/${hash}`);
      await page.waitForFunction((h) => window.wiprig && window.wiprig.ready === h.replace(/^#/, ""), hash, { timeout: 30000 });
    };
    const spec = {
      name: "all-errored",
      link: "pty",
      timing: { mode: "realtime", rate_hz: 1000 },
      scenarios: [
        { name: "no-firmware", duration_s: 2, criteria: [{ metric: "tilt_bound_held", op: "==", limit: 1 }] },
        { name: "killed", firmware: "c", duration_s: 5, criteria: [{ metric: "tilt_bound_held", op: "==", limit: 1 }] },
      ],
    };
    const created = await api2("/api/campaigns", { method: "POST", body: JSON.stringify({ spec }) });
    assert.equal(created.status, 202, JSON.stringify(created.body));
    const id = created.body.id;
    let done;
    for (const deadline = Date.now() + 60000; ;) {
      done = (await api2(`/api/campaigns/${id}`)).body;
      if (["completed", "cancelled", "failed"].includes(done.campaign.status)) break;
      assert.ok(Date.now() < deadline, `campaign still ${done.campaign.status}`);
      await new Promise((r) => setTimeout(r, 200));
    }
    const c = done.campaign;
    assert.equal(c.status, "completed");
    assert.deepEqual([c.runs_passed, c.runs_failed, c.runs_errored], [0, 0, 2], JSON.stringify(c));
    const [noFw, lost] = done.runs;
    assert.equal(noFw.status, "error");
    assert.match(noFw.error, /cannot start firmware/);
    assert.equal(lost.status, "link_lost", JSON.stringify(lost));
    const lostRun = (await api2(`/api/runs/${lost.id}`)).body.run;
    assert.ok(lostRun.metrics.samples > 200, `the lost link kept ${lostRun.metrics.samples} samples`);

    // The list: the status badge not green, says why; the errored count beside the failed one.
    const pass = await badgeStyle(page, "badge-pass");
    await open2("#/");
    const row = `#campaigns tr[data-campaign="${id}"]`;
    await page.waitForSelector(`${row} .badge-completed-warn`);
    const cells = await page.$$eval(`${row} td`, (tds) => tds.map((td) => td.textContent.trim()));
    assert.match(cells[2], /^completed\s+all runs errored$/);
    assert.equal(cells[4], "0");
    assert.match(cells[5], /^0\s+\+2 errored$/);
    const warn = await page.$eval(`${row} .badge-completed-warn`, (b) => ({ bg: getComputedStyle(b).backgroundColor, color: getComputedStyle(b).color, title: b.title }));
    assert.notEqual(warn.bg, pass.bg, "not the green of a pass");
    assert.notEqual(warn.color, pass.color);
    assert.match(warn.title, /no run got a verdict/);
    // This server needs a token: the box is there.
    await page.waitForSelector("form.token-form[data-auth]", { state: "attached" });
    assert.equal(await page.$eval("form.token-form", (f) => f.dataset.auth), "required");
    assert.ok(await page.isVisible("#api-token"), "the token box shows on a server that needs a token");
    const health = await (await fetch(`${base}/api/health`)).text();
    assert.equal(JSON.parse(health).auth.token_required, true);
    assert.ok(!health.includes(TOKEN), "health never tells the token");
    await shot("campaigns-all-errored");

    // The campaign page: the badge, the counts, the first error with its run.
    await open2(`#/campaign/${id}`);
    assert.ok(await page.$("h1 .badge-completed-warn"), "the heading's badge is not green");
    assert.equal(await page.$("h1 .badge-completed"), null);
    assert.match(await page.textContent("h1"), /all runs errored/);
    assert.match(await page.textContent("#verdict-counts"), /0 passed.*0 failed.*2 errored/);
    const banner = await page.textContent("#campaign-errors");
    assert.match(banner, /^No verdict: all runs errored\. 2 of 2 runs did not complete/);
    assert.equal(await page.textContent("#first-error"), noFw.error);
    assert.ok(await page.$(`#campaign-errors a[href="#/run/${noFw.id}"]`), "the first error links to its run");
    // Neither run reads as a fail (the lost link's criteria held on its data so far).
    const verdicts = await page.$$eval("#runs td.verdict-cell", (tds) => tds.map((td) => td.textContent.trim()));
    assert.deepEqual(verdicts, ["no verdict", "no verdict"]);
    await shot("campaign-all-errored");

    // The run whose link never opened: its error, no criteria text, no downloads, no plots.
    await open2(`#/run/${noFw.id}`);
    const err = await page.textContent("#run-error");
    assert.match(err, /^This run did not complete: it ended in an error, so it has no verdict\./);
    assert.ok(err.includes(noFw.error), err);
    assert.match(err, /No samples were recorded/);
    const view = await page.textContent("#view");
    assert.doesNotMatch(view, /no criteria/i);
    assert.equal(await page.$("#csv"), null, "no CSV of nothing");
    assert.equal(await page.$("#mcap"), null, "no MCAP of nothing");
    assert.equal(await page.$$eval("[data-plot]", (p) => p.length), 0, "no empty plots");
    assert.equal(await page.$("#verdicts"), null);
    assert.ok(await page.$("h1 .badge-none"), "no verdict");
    await shot("run-error");

    // The lost link: its error, its data up to the loss plotted and offered, criteria not counted.
    await open2(`#/run/${lost.id}`);
    const lostText = await page.textContent("#run-error");
    assert.match(lostText, /^This run did not complete: the link to the DUT was lost at t = [\d.]+ s, so it has no verdict\./);
    assert.ok(lostText.includes(lost.error), lostText);
    assert.ok(await page.$("#csv"), "its data can be downloaded");
    await page.waitForFunction(() => window.wiprig.plots["run-theta"] && window.wiprig.plots["run-theta"].data[0].length > 100);
    assert.ok(await page.$("section.not-counted #verdicts"), "its criteria are shown, not counted");
    assert.equal(await page.$("h1 .badge-fail"), null);
    assert.equal(await page.$("h1 .badge-pass"), null);
    await shot("run-link-lost");
    assertNoPageErrors("errored campaign");
  });

  test("the API-token box: hidden on a server that needs no token, shown when health cannot say", async () => {
    const page = t.page();
    const health = (await apiJson("/api/health")).body;
    assert.deepEqual(health.auth, { token_required: false });
    await open("#/");
    await page.waitForSelector("form.token-form[data-auth]", { state: "attached" });
    assert.equal(await page.$eval("form.token-form", (f) => f.dataset.auth), "none");
    assert.equal(await page.isVisible("#api-token"), false, "no token box on a server that needs none");
    // An older server's health (no `auth`): the box shows, in case.
    await withFixture(page, "/api/health", (j) => { delete j.auth; }, async () => {
      await open("#/");
      await page.waitForSelector("form.token-form[data-auth]", { state: "attached" });
      assert.equal(await page.$eval("form.token-form", (f) => f.dataset.auth), "unknown");
      assert.ok(await page.isVisible("#api-token"));
    });
    assertNoPageErrors("token box");
  });

  test("criteria say what they expected: hfmc-off passes by exceeding the bound, hfmc-on by keeping it", async () => {
    const page = t.page();
    const off = (await apiJson(`/api/runs/${ids.runOff}`)).body.run;
    assert.ok(off.metrics.max_tilt_deg > 20, `hfmc-off tilted ${off.metrics.max_tilt_deg}°`);
    await open(`#/run/${ids.runOff}`);
    const card = await page.$eval('#verdicts li[data-metric="tilt_bound_held"]', (li) => ({
      cls: li.className,
      figures: li.querySelector(".criterion-figures").textContent,
      expected: li.querySelector(".criterion-expected").textContent,
    }));
    assert.match(card.cls, /criterion-pass/);
    assert.equal(card.expected, "expected: exceeds the 20° bound (the bound not held)");
    const deg = Number(off.metrics.max_tilt_deg.toPrecision(3));
    assert.ok(card.figures.startsWith(`value 0 (bound exceeded: max tilt ${deg}°) = limit 0 — expected:`), card.figures);
    await shot("run-hfmc-off-expected");

    await open(`#/run/${ids.runOn}`);
    const on = await page.$$eval("#verdicts li", (lis) => lis.map((li) => [li.dataset.metric, li.querySelector(".criterion-expected").textContent]));
    assert.deepEqual(on, [
      ["tilt_bound_held", "expected: max tilt < 20° (the bound held)"],
      ["max_tilt_rad", "expected: at most 0.35 rad"],
      ["final_phi_rad", "expected: at most -5 rad"],
      ["final_phi_rad", "expected: at least -15 rad"],
    ]);
    assertNoPageErrors("criteria expected");
  });

  test("per-step bars: the std on a second axis of its own, each bar as tall as its own axis says", async () => {
    const page = t.page();
    const steps = (await apiJson(`/api/runs/${ids.runStair}`)).body.run.metrics.steps;
    await open(`#/run/${ids.runStair}`);
    await page.waitForFunction(() => window.wiprig.plots["run-steps"]);
    const scales = await page.evaluate(() => {
      const u = window.wiprig.plots["run-steps"];
      return {
        y: [u.scales.y.min, u.scales.y.max],
        y2: [u.scales.y2.min, u.scales.y2.max],
        series: u.series.map((s) => s.scale),
        axes: u.axes.map((a) => [a.scale, a.side, a.label]),
        xs: Array.from(u.data[0]),
      };
    });
    const maxStd = Math.max(...steps.map((s) => s.std_td_hat_nm));
    const maxTrue = Math.max(...steps.map((s) => s.true_torque_nm));
    assert.deepEqual(scales.series.slice(1), ["y", "y", "y2"]);
    assert.ok(scales.y[1] >= maxTrue && scales.y[1] < maxTrue * 1.5, `left axis ${scales.y}`);
    assert.ok(scales.y2[1] >= maxStd && scales.y2[1] < maxStd * 1.5, `right axis ${scales.y2}, std up to ${maxStd}`);
    assert.deepEqual(scales.axes[2].slice(0, 2), ["y2", 1], "the right axis is the std's");
    // Measured on the canvas: each std bar's height in pixels is its value on the right axis.
    for (const [i, s] of steps.entries()) {
      const x = scales.xs[3 * i + 2];
      const drawn = await greenExtent(page, "run-steps", x);
      assert.ok(drawn, `step ${i + 1}: a green bar at x = ${x}`);
      const want = await page.evaluate(([v]) => {
        const u = window.wiprig.plots["run-steps"];
        return { top: u.valToPos(v, "y2", true), zero: u.valToPos(0, "y2", true), left: u.valToPos(v, "y", true) };
      }, [s.std_td_hat_nm]);
      const height = drawn.bottom - drawn.top;
      const expected = want.zero - want.top;
      assert.ok(Math.abs(height - expected) <= 3, `step ${i + 1}: ${height} px drawn, ${expected.toFixed(1)} px on its axis`);
      assert.ok(Math.abs(drawn.top - want.top) <= 3, `step ${i + 1}: its top at ${drawn.top}, the axis says ${want.top.toFixed(1)}`);
      assert.ok(want.zero - want.left < height / 10, "not drawn against the left axis");
    }
    await page.locator('[data-plot="run-steps"]').scrollIntoViewIfNeeded();
    await shot("run-steps-two-axes");
    assertNoPageErrors("per-step bars");
  });

  test("legends in their plot's unit; the true trace visible under its estimate", async () => {
    const page = t.page();
    await open(`#/run/${ids.runStair}`);
    const plots = await page.evaluate(() => Object.fromEntries(["run-theta", "run-td"].map((n) => {
      const u = window.wiprig.plots[n];
      return [n, { labels: u.series.map((s) => s.label), axes: u.axes.map((a) => a.label), title: u.root.querySelector(".u-title").textContent, widths: u.series.map((s) => s.width), dash: u.series.map((s) => s.dash || null) }];
    })));
    const theta = plots["run-theta"];
    assert.deepEqual(theta.labels.slice(3), ["tilt bound +0.349 [rad] (+20°)", "tilt bound −0.349 [rad] (−20°)"]);
    assert.ok(theta.labels.every((l) => !/°\]|° bound \[rad\]/.test(l)), `no degree value with a rad unit: ${theta.labels}`);
    assert.match(theta.axes[1], /\[rad\]/);
    const td = plots["run-td"];
    assert.deepEqual(td.labels.slice(1), ["τ_d true [N·m]", "τ̂_d estimated [N·m]"]);
    assert.match(td.axes[1], /\[N·m\]/);
    assert.match(td.title, /force in N/, "the plot says the metrics are forces");
    const units = await page.$$eval("#metrics tbody tr", (trs) => Object.fromEntries(trs.map((tr) => [tr.children[0].textContent, tr.children[2].textContent])));
    assert.equal(units.fd_error_rms_n, "N");
    assert.equal(units.td_error_rms_nm, "N·m");
    // The true traces are thicker, the estimates thinner (the pitch estimate dashed)...
    assert.ok(theta.widths[1] > theta.widths[2] && td.widths[1] > td.widths[2], `widths ${theta.widths} / ${td.widths}`);
    assert.ok(theta.dash[2] && !theta.dash[1]);
    // ... and the true torque shows across the plot over the noisy estimate: its blue in every
    // column of the plot area, on average (hidden under the estimate, a third of that showed).
    const blue = await bluePixels(page, "run-td");
    assert.ok(blue.n > blue.width, `${blue.n} blue pixels across ${blue.width} columns`);
    await page.locator('[data-plot="run-td"]').scrollIntoViewIfNeeded();
    await shot("run-td-true-visible");
    assertNoPageErrors("legends");
  });
}
