// The dashboard in a real browser: the real `wiprig serve` binary on an ephemeral port with a
// temporary SQLite file, Debian's Chromium driven by playwright-core. Runs the paper presets and
// a short real-time run, then checks every view: the campaign list, a run's verdicts and plots
// (with data), zoom re-fetching the window, the per-step bars, compare, timing, live SSE,
// cancel, keyboard focus, the rigs page (the server's own workers, no agent; agents from a
// fixture) and where each run ran, and that the page logs no errors. Runs held to a 1 ns stall budget
// check what an invalid run (the rig broke its timing budget) looks like: its badge, banner,
// stalls shaded on the plots (fixture stalls served over the real record) and listed on the
// timing page, the host check, and compare leaving it out. Some views' tests live in their own
// modules, registered below in this file's order: rigs.mjs, compare.mjs, budget.mjs,
// rough-edges.mjs (errored runs and campaigns, expectations in words, axes, legends, the token
// box) and search.mjs (a worst-case search's page). Screenshots go to target/browser/.
//
//   WIPRIG_BIN       the server binary (default target/debug/wiprig)
//   CHROMIUM         the browser (default /usr/bin/chromium)

import { test, before, after } from "node:test";
import assert from "node:assert/strict";
import { spawn } from "node:child_process";
import { readFileSync, mkdirSync, mkdtempSync, rmSync, existsSync } from "node:fs";
import { tmpdir } from "node:os";
import path from "node:path";
import { fileURLToPath } from "node:url";
import { chromium } from "playwright-core";
import { budgetTests } from "./budget.mjs";
import { roughEdgeTests } from "./rough-edges.mjs";
import { searchTests } from "./search.mjs";
import { rigsTests } from "./rigs.mjs";
import { compareTests } from "./compare.mjs";

const here = path.dirname(fileURLToPath(import.meta.url));
const root = path.resolve(here, "../..");
const bin = process.env.WIPRIG_BIN || path.join(root, "target/debug/wiprig");
const browserPath = process.env.CHROMIUM || "/usr/bin/chromium";
const shots = path.join(root, "target/browser");
const webStatic = path.join(root, "web-static");

let server;
let base;
let tmp;
let browser;
let page;
const pageErrors = [];
const ids = {};

// ------------------------------------------------------------------------------- helpers

function startServer(db) {
  return new Promise((resolve, reject) => {
    const child = spawn(bin, ["serve", "--bind", "127.0.0.1:0", "--db", db], {
      stdio: ["ignore", "ignore", "pipe"],
    });
    let err = "";
    const timer = setTimeout(() => reject(new Error(`server did not start: ${err}`)), 30000);
    child.stderr.setEncoding("utf8");
    child.stderr.on("data", (chunk) => {
      err += chunk;
      const m = err.match(/listening on (http:\/\/[0-9.:]+)/);
      if (m && !base) {
        clearTimeout(timer);
        resolve({ child, url: m[1] });
      }
    });
    child.on("exit", (code) => {
      clearTimeout(timer);
      if (!base) reject(new Error(`server exited (${code}): ${err}`));
    });
  });
}

async function apiJson(p, init) {
  const res = await fetch(base + p, {
    ...init,
    headers: { "content-type": "application/json", ...(init && init.headers) },
  });
  const body = await res.json().catch(() => null);
  return { status: res.status, body };
}

async function waitCampaign(id, timeoutMs = 120000) {
  const deadline = Date.now() + timeoutMs;
  for (;;) {
    const { body } = await apiJson(`/api/campaigns/${id}`);
    if (["completed", "cancelled", "failed"].includes(body.campaign.status)) return body;
    if (Date.now() > deadline) throw new Error(`campaign ${id} still ${body.campaign.status}`);
    await new Promise((r) => setTimeout(r, 200));
  }
}

/** Opens a dashboard route and waits until its view reports itself loaded. */
async function open(hash) {
  await page.goto(`${base}/${hash}`);
  await page.waitForFunction((h) => window.wiprig && window.wiprig.ready === h.replace(/^#/, ""), hash, {
    timeout: 30000,
  });
}

/** Non-null points per series of every registered plot. */
function plotData() {
  return page.evaluate(() =>
    Object.fromEntries(
      Object.entries(window.wiprig.plots).map(([name, u]) => [
        name,
        {
          series: u.series.map((s) => s.label),
          points: u.data.map((col) => Array.from(col).filter((v) => v !== null && v !== undefined).length),
          xmin: u.data[0].length ? u.data[0][0] : null,
          xmax: u.data[0].length ? u.data[0][u.data[0].length - 1] : null,
          canvas: !!u.root.querySelector("canvas") && u.root.querySelector("canvas").width > 0,
          axes: u.axes.map((a) => a.label),
        },
      ]),
    ),
  );
}

async function shot(name) {
  await page.screenshot({ path: path.join(shots, `${name}.png`), fullPage: true });
}

function assertNoPageErrors(where) {
  assert.deepEqual(pageErrors, [], `console errors on ${where}`);
}

// ------------------------------------------------------------------------------- setup

before(async () => {
  assert.ok(existsSync(bin), `no server binary at ${bin} (cargo build --bin wiprig)`);
  assert.ok(existsSync(browserPath), `no Chromium at ${browserPath} (apt-get install chromium)`);
  mkdirSync(shots, { recursive: true });
  tmp = mkdtempSync(path.join(tmpdir(), "wiprig-browser-"));
  const s = await startServer(path.join(tmp, "dash.db"));
  server = s.child;
  base = s.url;
  browser = await chromium.launch({
    executablePath: browserPath,
    headless: true,
    args: [
      "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
      "--disable-background-networking", "--disable-component-update", "--disable-sync",
    ],
  });
  // A laptop screen.
  const context = await browser.newContext({ viewport: { width: 1366, height: 768 } });
  page = await context.newPage();
  page.on("console", (m) => {
    if (m.type() === "error") pageErrors.push(`console: ${m.text()}`);
  });
  page.on("pageerror", (e) => pageErrors.push(`page: ${e.message}`));
  page.on("requestfailed", (r) => {
    // A stream the page closed on purpose (SSE, a superseded fetch) is not a failure.
    const why = r.failure() && r.failure().errorText;
    if (why !== "net::ERR_ABORTED") pageErrors.push(`request: ${r.url()} ${why}`);
  });
  page.on("response", (r) => {
    if (r.status() >= 400) pageErrors.push(`HTTP ${r.status()} ${r.url()}`);
  });
});

after(async () => {
  if (browser) await browser.close();
  if (server) server.kill("SIGTERM");
  if (tmp) rmSync(tmp, { recursive: true, force: true });
});

// ------------------------------------------------------------------------------- tests

test("vendored uPlot is the pinned npm package's dist, byte for byte, and is what the server serves", async () => {
  const pinned = JSON.parse(readFileSync(path.join(webStatic, "package.json"), "utf8")).dependencies.uplot;
  const installed = JSON.parse(readFileSync(path.join(webStatic, "node_modules/uplot/package.json"), "utf8")).version;
  assert.equal(installed, pinned, "web-static/node_modules has another uplot than package.json pins (npm ci)");
  for (const f of ["uPlot.iife.min.js", "uPlot.min.css"]) {
    const vendored = readFileSync(path.join(webStatic, "vendor", f));
    const npm = readFileSync(path.join(webStatic, "node_modules/uplot/dist", f));
    assert.ok(vendored.equals(npm), `web-static/vendor/${f} differs from uplot ${pinned} (npm run vendor)`);
    const served = Buffer.from(await (await fetch(`${base}/vendor/${f}`)).arrayBuffer());
    assert.ok(served.equals(vendored), `the server's /vendor/${f} is not web-static's (rebuild the binary)`);
  }
});

test("the server serves the page and assets with their content types, and /api keeps JSON 404s", async () => {
  const types = {
    "/": "text/html", "/app.js": "text/javascript", "/plots.js": "text/javascript", "/util.js": "text/javascript",
    "/app.css": "text/css", "/vendor/uPlot.iife.min.js": "text/javascript", "/vendor/uPlot.min.css": "text/css",
    "/favicon.svg": "image/svg+xml",
  };
  // The views: ES modules app.js imports (a module missing from web.rs's table breaks the page).
  for (const v of ["campaigns", "campaign", "run", "run-plots", "live", "compare", "timing", "rigs", "common"]) {
    types[`/views/${v}.js`] = "text/javascript";
  }
  for (const [p, t] of Object.entries(types)) {
    const res = await fetch(base + p);
    assert.equal(res.status, 200, p);
    assert.ok(res.headers.get("content-type").startsWith(t), `${p}: ${res.headers.get("content-type")}`);
  }
  const missing = await apiJson("/api/runs/999999");
  assert.equal(missing.status, 404);
  assert.equal(missing.body.error.code, "not_found");
  const unknown = await fetch(`${base}/api/no-such-thing`);
  assert.equal(unknown.status, 404);
  assert.ok(!(unknown.headers.get("content-type") || "").includes("text/html"), "an unknown /api path served the page");
});

test("start paper-b from the dashboard's preset form; run paper-a and a short real-time run", async () => {
  await open("#/");
  await page.selectOption("#preset", "paper-b");
  await page.click("#start-preset");
  await page.waitForFunction(() => /^#\/campaign\/\d+$/.test(location.hash), null, { timeout: 15000 });
  ids.paperB = Number((await page.evaluate(() => location.hash)).split("/").pop());
  const b = await waitCampaign(ids.paperB);
  assert.equal(b.campaign.status, "completed");
  ids.runOff = b.runs.find((r) => r.label === "hfmc-off").id;
  ids.runOn = b.runs.find((r) => r.label === "hfmc-on").id;

  const a = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ preset: "paper-a" }) });
  assert.equal(a.status, 202);
  ids.paperA = a.body.id;
  const ad = await waitCampaign(ids.paperA);
  ids.runStair = ad.runs[0].id;

  // A 4 s real-time run over the PTY link (the firmware as a process), pasted as a spec.
  const spec = {
    name: "rt-browser",
    seed: 5,
    link: "pty",
    timing: { mode: "realtime", rate_hz: 1000 },
    controller: { hfmc: true, h: -0.4, dead_zone_n: [5, 15] },
    scenarios: [{
      name: "push-rt",
      duration_s: 4.0,
      disturbance: { segments: [{ type: "half_sine", start_s: 0.3, duration_s: 0.8, peak_n: 40 }] },
      criteria: [{ metric: "tilt_bound_held", op: "==", limit: 1 }],
    }],
  };
  await open("#/");
  await page.click("details summary");
  await page.fill("#spec", JSON.stringify(spec, null, 2));
  await page.click("#start-spec");
  await page.waitForFunction(() => /^#\/campaign\/\d+$/.test(location.hash), null, { timeout: 15000 });
  ids.rt = Number((await page.evaluate(() => location.hash)).split("/").pop());
  const rt = (await apiJson(`/api/campaigns/${ids.rt}`)).body;
  ids.runRt = rt.runs[0].id;

  // Live view of the real-time run while it runs: samples over SSE, then `end`.
  await open(`#/live/${ids.runRt}`);
  await page.waitForFunction(() => window.wiprig.live && window.wiprig.live.end, null, { timeout: 60000 });
  const live = await page.evaluate(() => window.wiprig.live);
  assert.equal(live.end, "completed");
  // The view opened while the run was queued or running (4 s of real time leave room), so the
  // samples must have streamed; a run already over would answer `end` alone.
  assert.ok(["queued", "running"].includes(live.status), `the run was ${live.status} when the live view opened`);
  assert.ok(live.rows > 50, `the live view got ${live.rows} rows`);
  const pd = await plotData();
  assert.ok(pd["live-theta"].points[1] > 50, "live pitch plot has data");
  assert.ok(pd["live-td"].points[2] > 50, "live torque estimate has data");
  await shot("live");
  const rtDone = await waitCampaign(ids.rt);
  assert.equal(rtDone.runs[0].status, "completed");

  // Two 1 s real-time runs held to a 1 ns stall budget: any lateness breaks it. One is invalid
  // (the controller not judged), the other judged anyway (`on_budget: continue`). Same label,
  // for compare.
  const budgetSpec = (name, onBudget) => ({
    name,
    seed: 9,
    link: "in-process",
    timing: { mode: "realtime", rate_hz: 1000, max_stall_ms: 0.000001, on_budget: onBudget },
    scenarios: [{ name: "rt-budget", duration_s: 1.0, criteria: [{ metric: "tilt_bound_held", op: "==", limit: 1 }] }],
  });
  for (const [key, name, on] of [["inv", "budget-invalid", "invalidate"], ["cont", "budget-continue", "continue"]]) {
    const r = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ spec: budgetSpec(name, on) }) });
    assert.equal(r.status, 202, JSON.stringify(r.body));
    ids[key] = r.body.id;
    const done = await waitCampaign(ids[key]);
    assert.equal(done.runs[0].status, "completed");
    ids[`run${key[0].toUpperCase()}${key.slice(1)}`] = done.runs[0].id;
  }
  assertNoPageErrors("start and live");
});

test("campaign list: status, progress, pass/fail counts, firmware, date", async () => {
  // The list rows carry their counts and firmware: no request per campaign or run.
  const requests = [];
  const onRequest = (r) => requests.push(new URL(r.url()).pathname);
  page.on("request", onRequest);
  await open("#/");
  await page.waitForSelector(`#campaigns tr[data-campaign="${ids.paperB}"] td:nth-child(8):not(:empty)`);
  page.off("request", onRequest);
  const perItem = requests.filter((p) => /^\/api\/(campaigns|runs)\/\d+/.test(p));
  assert.deepEqual(perItem, [], "the list fetched per-campaign details");
  assert.ok(requests.includes("/api/campaigns"), "the list was fetched");
  const rows = await page.$$eval("#campaigns tbody tr", (trs) =>
    trs.map((tr) => ({
      id: Number(tr.dataset.campaign),
      cells: [...tr.querySelectorAll("td")].map((td) => td.textContent.trim()),
    })),
  );
  assert.equal(rows.length, 5);
  const b = rows.find((r) => r.id === ids.paperB).cells;
  assert.match(b[1], /paper-b/);
  assert.equal(b[2], "completed");
  assert.match(b[3], /2\/2/);
  assert.equal(b[4], "2");
  assert.equal(b[5], "0");
  assert.equal(b[6], "0", "no invalid runs");
  assert.match(b[7], /wiprig-rs \d/);
  assert.match(b[8], /\d{4}/);
  const progress = await page.$eval(`#campaigns tr[data-campaign="${ids.paperB}"] progress`, (p) => [p.value, p.max]);
  assert.deepEqual(progress, [2, 2]);
  await shot("campaigns");

  // The campaign's own page: its runs with verdicts and headline metrics, from the campaign's
  // one record (no request per run).
  const pageRequests = [];
  const onPageRequest = (r) => pageRequests.push(new URL(r.url()).pathname);
  page.on("request", onPageRequest);
  await open(`#/campaign/${ids.paperB}`);
  page.off("request", onPageRequest);
  assert.deepEqual(pageRequests.filter((p) => /^\/api\/runs\/\d+/.test(p)), [], "the campaign page fetched runs one by one");
  const runs = await page.$$eval("#runs tbody tr", (trs) => trs.map((tr) => [...tr.querySelectorAll("td")].map((td) => td.textContent.trim())));
  assert.match(runs.find((r) => r[1] === "hfmc-on")[8], /wiprig-rs \d/);
  assert.equal(runs.length, 2);
  assert.ok(runs.every((r) => r[4] === "pass"));
  assert.match(runs.find((r) => r[1] === "hfmc-on")[5], /14\.\d°/);
  // Where each run ran: the server's own workers ("local"; no agent registered here).
  const heads = await page.$$eval("#runs thead th", (ths) => ths.map((th) => th.textContent.trim()));
  const rigCol = heads.indexOf("Rig");
  assert.ok(rigCol > 0, `a Rig column: ${heads.join(" | ")}`);
  const apiRuns = (await apiJson(`/api/campaigns/${ids.paperB}`)).body.runs;
  assert.ok(apiRuns.every((r) => r.rig === "local"), `the API's rigs: ${apiRuns.map((r) => r.rig)}`);
  assert.deepEqual(runs.map((r) => r[rigCol]), ["local", "local"], "a completed run's rig cell");
  assert.equal(await page.textContent("#waiting"), "", "no run waits for a rig");
  assert.equal(await page.isVisible("#waiting"), false, "the waiting notice is hidden when empty");
  await shot("campaign");
  assertNoPageErrors("campaign list");
});

/** The rows of the rigs table: the rig's name and every cell's text. */
// The rigs page (tests/browser/rigs.mjs).
rigsTests({ page: () => page, ids, open, apiJson, shot, assertNoPageErrors });

test("run view: verdicts with value vs limit, the paper's plots with data, CSV link", async () => {
  await open(`#/run/${ids.runOn}`);
  const verdicts = await page.$$eval("#verdicts li", (lis) => lis.map((li) => ({ cls: li.className, text: li.textContent })));
  assert.equal(verdicts.length, 4);
  assert.ok(verdicts.every((v) => v.cls.includes("criterion-pass")));
  const tilt = verdicts.find((v) => v.text.includes("max_tilt_rad"));
  assert.match(tilt.text, /value 0\.25\d* rad ≤ limit 0\.35 rad/);
  assert.equal((await page.textContent("#run-rig")).trim(), "local", "the rig it ran on (first attempt: no attempt shown)");
  const pd = await plotData();
  for (const name of ["run-theta", "run-phi", "run-td", "run-voltage"]) {
    assert.ok(pd[name], `plot ${name} exists`);
    assert.ok(pd[name].canvas, `${name} has a canvas`);
    assert.ok(pd[name].points[0] > 500, `${name} has x data`);
    assert.ok(pd[name].points[1] > 500, `${name} has its first series (${pd[name].points[1]})`);
    assert.ok(pd[name].axes.every((l) => /\[.+\]/.test(l)), `${name} axes have units: ${pd[name].axes}`);
  }
  assert.ok(pd["run-theta"].points[2] > 500, "theta_hat drawn");
  assert.equal(pd["run-theta"].points[3], 2, "the +tilt bound line");
  assert.ok(pd["run-phi"].points[2] > 500, "phi_ref drawn");
  assert.ok(pd["run-td"].points[2] > 500, "td_hat drawn");
  assert.match(pd["run-voltage"].series.join(" "), /V_max/);
  assert.ok(pd["run-theta"].xmax > 59, "the whole 60 s run is shown");
  const csv = await page.$eval("#csv", (a) => a.getAttribute("href"));
  const res = await fetch(base + csv);
  assert.equal(res.status, 200);
  assert.match(res.headers.get("content-type"), /text\/csv/);
  assert.match((await res.text()).split("\n")[0], /^t,phi,/);
  await shot("run-paper-b-hfmc-on");

  // hfmc-off exceeds the bound: its verdict "tilt_bound_held == 0" passes (the expected failure).
  await open(`#/run/${ids.runOff}`);
  const off = await page.$$eval("#verdicts li", (lis) => lis.map((li) => li.textContent));
  assert.equal(off.length, 1);
  assert.match(off[0], /tilt_bound_held/);
  assertNoPageErrors("run view");
});

test("zoom: a drag-select and the keyboard window form re-fetch that window's samples", async () => {
  await open(`#/run/${ids.runOn}`);
  const before = (await plotData())["run-theta"];
  const over = await page.$('[data-plot="run-theta"] .u-over');
  await over.scrollIntoViewIfNeeded();
  const box = await over.boundingBox();
  const n0 = await page.evaluate(() => window.wiprig.events.length);
  await page.mouse.move(box.x + box.width * 0.1, box.y + box.height / 2);
  await page.mouse.down();
  await page.mouse.move(box.x + box.width * 0.2, box.y + box.height / 2, { steps: 5 });
  await page.mouse.up();
  await page.waitForFunction((n) => window.wiprig.events.length > n && window.wiprig.events.at(-1).from !== null, n0);
  const ev = await page.evaluate(() => window.wiprig.events.at(-1));
  assert.ok(ev.to - ev.from < 15 && ev.to - ev.from > 1, `window ${ev.from}..${ev.to}`);
  const zoomed = await plotData();
  for (const name of ["run-theta", "run-phi", "run-td", "run-voltage"]) {
    const p = zoomed[name];
    assert.ok(p.xmin >= ev.from - 1e-9 && p.xmax <= ev.to + 1e-9, `${name} shows only the window`);
    assert.ok(p.points[1] > 100, `${name} re-fetched data in the window`);
  }
  assert.ok(zoomed["run-theta"].xmax - zoomed["run-theta"].xmin < before.xmax - before.xmin);
  await shot("run-zoomed");

  // The same from the keyboard: type a window, press Enter.
  await page.fill("#zoom-from", "1");
  await page.fill("#zoom-to", "3");
  await page.focus("#zoom-to");
  await page.keyboard.press("Enter");
  await page.waitForFunction(() => window.wiprig.events.at(-1).from === 1 && window.wiprig.events.at(-1).to === 3);
  const k = (await plotData())["run-td"];
  assert.ok(k.xmin >= 1 && k.xmax < 3 && k.points[1] > 100);
  await page.click("#zoom-reset");
  await page.waitForFunction(() => window.wiprig.events.at(-1).from === null);
  assert.ok((await plotData())["run-theta"].xmax > 59);
  assertNoPageErrors("zoom");
});

test("paper-a run: per-step true / mean / std bars (Fig. 9) and their table", async () => {
  await open(`#/run/${ids.runStair}`);
  await page.waitForFunction(() => window.wiprig.plots["run-steps"]);
  const pd = await plotData();
  const steps = pd["run-steps"];
  assert.ok(steps.canvas);
  assert.deepEqual(steps.points.slice(1), [6, 6, 6], "true, mean and std for 6 steps");
  assert.equal(await page.$$eval("#steps tbody tr", (r) => r.length), 6);
  assert.ok(pd["run-td"].points[1] > 500);
  const verdicts = await page.$$eval("#verdicts li.criterion-pass", (l) => l.length);
  assert.equal(verdicts, 2);
  await shot("run-paper-a-staircase");
  assertNoPageErrors("paper-a run");
});

// Compare (tests/browser/compare.mjs).
compareTests({ page: () => page, ids, open, apiJson, waitCampaign, plotData, shot, assertNoPageErrors });

test("timing view: jitter histogram and overruns of the real-time run", async () => {
  await open(`#/timing/${ids.runRt}`);
  const run = (await apiJson(`/api/runs/${ids.runRt}`)).body.run;
  assert.ok(run.timing.jitter_histogram.length > 0);
  const pd = await plotData();
  const j = pd["timing-jitter"];
  assert.ok(j && j.canvas, "histogram drawn");
  assert.ok(j.points[1] > 0, "histogram has bins with counts");
  const total = await page.evaluate(() => window.wiprig.plots["timing-jitter"].data[1].reduce((a, b) => a + (b || 0), 0));
  assert.equal(total, run.timing.jitter_histogram.reduce((a, [, c]) => a + c, 0), "every period counted once");
  // The overrun threshold (one period at 1000 Hz) is marked, at the left edge of the 1000–2000 µs bin.
  const markers = JSON.parse(await page.$eval('[data-plot="timing-jitter"]', (el) => el.dataset.markers || "[]"));
  assert.equal(markers.length, 1, "one threshold marker");
  assert.equal(markers[0].value, 1000);
  // Bins: ≤ 1, 1–2, 2–5, …, 500–1000 (index 9), 1000–2000 (index 10, spanning 9.5..10.5).
  assert.equal(markers[0].at, 9.5);
  const bins = await page.evaluate(() => window.wiprig.plots["timing-jitter"].data[0].length);
  assert.ok(bins >= 11, `the bins reach the threshold (${bins})`);
  assert.ok(await page.$("#jitter-buckets"), "the exact buckets table stays");
  const stats = await page.textContent("#timing-stats");
  assert.match(stats, new RegExp(`overruns${run.timing.overruns}`));
  assert.match(stats, /jitter p99[\d.]+ µs/);
  await shot("timing");
  // A lockstep run says it has no deadlines.
  await open(`#/timing/${ids.runOn}`);
  assert.match(await page.textContent("main"), /no deadlines/);
  assertNoPageErrors("timing");
});

// The rig's timing budget: invalid runs, stalls, the host check (tests/browser/budget.mjs).
budgetTests({ page: () => page, ids, open, apiJson, shot, assertNoPageErrors });
roughEdgeTests({ page: () => page, ids, open, apiJson, shot, assertNoPageErrors, bin });

// A worst-case search's page (tests/browser/search.mjs).
searchTests({ page: () => page, ids, open, apiJson, waitCampaign, shot, assertNoPageErrors });

test("live view of a finished run ends at once with its status", async () => {
  await open(`#/live/${ids.runOn}`);
  await page.waitForFunction(() => window.wiprig.live && window.wiprig.live.end, null, { timeout: 15000 });
  assert.equal(await page.evaluate(() => window.wiprig.live.end), "completed");
  assert.match(await page.textContent("#live-status"), /over: completed/);
  assertNoPageErrors("live of a finished run");
});

test("cancel a running campaign from the list", async () => {
  const spec = (await apiJson("/api/presets")).body.find((p) => p.name === "paper-b").spec;
  spec.name = "many-pushes";
  spec.sweep = { cartesian: {}, monte_carlo: { runs: 150, seed: 1, ranges: { push_scale: [0.8, 1.2] } } };
  const c = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ spec }) });
  assert.equal(c.status, 202, JSON.stringify(c.body));
  await open("#/");
  await page.click(`#cancel-${c.body.id}`);
  const done = await waitCampaign(c.body.id);
  assert.equal(done.campaign.status, "cancelled");
  assert.ok(done.runs.some((r) => r.status === "cancelled"));
  await page.waitForSelector(`#campaigns tr[data-campaign="${c.body.id}"][data-status="cancelled"]`, { timeout: 15000 });
  await shot("campaigns-cancelled");
  assertNoPageErrors("cancel");
});

test("keyboard: links and buttons are reachable with Tab and show a focus outline", async () => {
  // From the top of the page (the skip link), not from where the last test left the focus: a
  // hash change keeps it, and a long campaign list would eat the presses.
  await open("#/");
  await page.focus("a.skip");
  const seen = [];
  for (let i = 0; i < 40; i++) {
    await page.keyboard.press("Tab");
    const f = await page.evaluate(() => {
      const el = document.activeElement;
      const s = getComputedStyle(el);
      return { tag: el.tagName, id: el.id, text: (el.textContent || "").trim().slice(0, 20), outline: s.outlineStyle, width: s.outlineWidth };
    });
    seen.push(f);
  }
  assert.ok(seen.some((f) => f.id === "start-preset"), "the start button is reachable");
  assert.ok(seen.some((f) => f.tag === "A" && f.text === "Compare"), "the nav is reachable");
  const styled = seen.filter((f) => ["A", "BUTTON", "SELECT", "INPUT"].includes(f.tag));
  assert.ok(styled.length > 5);
  assert.ok(styled.every((f) => f.outline !== "none" && f.width !== "0px"), "every focused control shows an outline");
  assertNoPageErrors("keyboard");
});
