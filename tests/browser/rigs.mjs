// The rigs page, registered by dashboard.test.mjs (same server, same browser): the server's own
// workers and the empty state with no agent registered, then agents from a fixture (idle,
// running a run, offline since), where each run ran, and the runs waiting for a rig; and on a
// campaign page whose runs stand still, that a poll rebuilds no row (a selection survives it).

import { test } from "node:test";
import assert from "node:assert/strict";
import { withFixture } from "./budget.mjs";

export function rigsTests({ page: getPage, ids, open, apiJson, shot, assertNoPageErrors }) {
  // The page is made in dashboard.test.mjs's before(); the tests reach it through this.
  const page = new Proxy({}, {
    get(_, key) {
      const p = getPage();
      const v = p[key];
      return typeof v === "function" ? v.bind(p) : v;
    },
  });
  function rigRows() {
    return page.$$eval("#rigs tbody tr", (trs) =>
      trs.map((tr) => ({ rig: tr.dataset.rig, state: tr.dataset.state, cells: [...tr.children].map((c) => c.textContent.replace(/\s+/g, " ").trim()) })));
  }

  test("rigs page: the nav link, the server's own workers, the empty state with no agent registered", async () => {
    const rigs = await apiJson("/api/rigs");
    assert.equal(rigs.status, 200, "GET /api/rigs");
    assert.deepEqual(rigs.body.rigs, [], "no agent registered with the test's server");
    assert.equal(rigs.body.local.rig, "local");
    const workers = rigs.body.local.workers;
    assert.ok(Number.isInteger(workers) && workers > 0, `local workers: ${workers}`);

    await open("#/");
    assert.deepEqual(await page.$$eval('nav a[href="#/rigs"]', (as) => as.map((a) => a.textContent.trim())), ["Rigs"], "the nav link");
    await page.click('nav a[href="#/rigs"]');
    await page.waitForFunction(() => window.wiprig.ready === "/rigs", null, { timeout: 30000 });
    assert.equal(await page.getAttribute('nav a[href="#/rigs"]', "aria-current"), "page");
    assert.equal((await page.textContent("h1")).trim(), "Rigs");
    const empty = (await page.textContent("#rigs-empty")).replace(/\s+/g, " ").trim();
    assert.equal(empty, "No rig agent has registered. Start one with wiprig agent --server URL --token TOKEN --name NAME.");
    assert.equal(await page.textContent("#rigs-empty code"), "wiprig agent --server URL --token TOKEN --name NAME");
    const rows = await rigRows();
    assert.equal(rows.length, 1, "the local row alone");
    assert.equal(rows[0].rig, "local");
    assert.match(rows[0].cells[0], /^local\b/);
    assert.equal(rows[0].cells[1], `${workers} worker${workers === 1 ? "" : "s"}`);
    assert.doesNotMatch(await page.textContent("#view"), /\b(null|undefined|NaN)\b/);
    // A poll later it is still there (the view refreshes every 2 s).
    await page.waitForTimeout(2500);
    assert.equal((await rigRows()).length, 1);
    await shot("rigs-empty");
    assertNoPageErrors("rigs");
  });

  test("rigs page with agents (fixture): idle, running a run (a link), offline since; heartbeat, host verdict; a run's rig and attempt; runs waiting for a rig", async () => {
    const now = Date.now();
    const iso = (ms) => new Date(ms).toISOString();
    const agents = [
      {
        name: "bench-a", tags: ["f2808", "lab-2"], devices: ["f2808"], links: ["in-process", "wire", "pty", "serial"],
        firmwares: ["rust", "c"], host: { verdict: { max_rate_hz: 1000, reason: "held 1000 Hz: no stall over 0.2 ms" } },
        version: "0.1.0", registered_at: iso(now - 60000), last_seen: iso(now - 3000), silent_ms: 3000,
        run: ids.runOn, state: "running", offline_since: null,
      },
      {
        name: "bench-b", tags: [], devices: [], links: ["in-process"], firmwares: ["rust"], host: null,
        version: "0.1.0", registered_at: iso(now - 60000), last_seen: iso(now - 1200), silent_ms: 1200,
        run: null, state: "idle", offline_since: null,
      },
      {
        name: "bench-c", tags: ["gpu"], devices: [], links: ["in-process"], firmwares: ["rust"], host: { verdict: "ok" },
        version: "0.1.0", registered_at: iso(now - 900000), last_seen: iso(now - 600000), silent_ms: 600000,
        run: null, state: "offline", offline_since: iso(now - 590000),
      },
    ];
    await page.goto("about:blank");
    await withFixture(page, "/api/rigs", (json) => { json.rigs = agents; }, async () => {
      await open("#/rigs");
      assert.equal((await page.textContent("#rigs-empty")).trim(), "", "no empty state with agents");
      const rows = await rigRows();
      assert.deepEqual(rows.map((r) => r.rig), ["local", "bench-a", "bench-b", "bench-c"]);
      const [, a, b, c] = rows;
      assert.match(a.cells[0], /^bench-a v0\.1\.0$/);
      assert.equal(a.cells[1], `running run ${ids.runOn}`);
      assert.deepEqual(a.cells.slice(2, 5), ["f2808, lab-2", "f2808", "rust, c"]);
      assert.equal(a.cells[5], "3 s ago");
      assert.equal(a.cells[6], "held 1000 Hz: no stall over 0.2 ms");
      assert.equal(await page.getAttribute('#rigs tr[data-rig="bench-a"] td.heartbeat time', "title"), agents[0].last_seen);
      assert.equal(b.cells[1], "idle");
      assert.deepEqual(b.cells.slice(2, 7), ["—", "—", "rust", "1 s ago", "—"]);
      assert.match(c.cells[1], /^offline since \S/);
      assert.equal(await page.getAttribute('#rigs tr[data-rig="bench-c"] td.state-cell time', "datetime"), agents[2].offline_since);
      assert.equal(c.cells[5], "10 min ago");
      assert.equal(c.cells[6], "—", "a verdict without a reason");
      assert.doesNotMatch(await page.textContent("#view"), /\b(null|undefined|NaN)\b/);
      await shot("rigs-agents");
      // The running rig's run is a link to its page.
      await page.click(`#rigs tr[data-rig="bench-a"] a[href="#/run/${ids.runOn}"]`);
      await page.waitForFunction((h) => window.wiprig.ready === h, `/run/${ids.runOn}`, { timeout: 30000 });
    });

    // A run handed to an agent twice, and one from an older server (no `rig`).
    await page.goto("about:blank");
    await withFixture(page, `/api/runs/${ids.runOn}`, (json) => { json.run.rig = "bench-a"; json.run.attempts = 2; json.run.requires = ["f2808"]; }, async () => {
      await open(`#/run/${ids.runOn}`);
      assert.equal((await page.textContent("#run-rig")).trim(), "bench-a, attempt 2");
    });
    await page.goto("about:blank");
    await withFixture(page, `/api/runs/${ids.runOff}`, (json) => { delete json.run.rig; delete json.run.attempts; delete json.run.requires; }, async () => {
      await open(`#/run/${ids.runOff}`);
      assert.equal((await page.textContent("#run-rig")).trim(), "—");
    });

    // The campaign page: its runs' rigs, and the runs no rig online can take, with why.
    const reasons = ["run 3 needs a rig with tags [gpu]: no rig online has them", "run 4 needs serial device f2808: no rig online owns it"];
    await page.goto("about:blank");
    await withFixture(page, `/api/campaigns/${ids.paperB}`, (json) => {
      json.waiting = reasons;
      json.runs[0].rig = "bench-a";
      json.runs[0].attempts = 2;
      delete json.runs[1].rig;
      delete json.runs[1].attempts;
    }, async () => {
      await open(`#/campaign/${ids.paperB}`);
      assert.equal(await page.getAttribute("#waiting", "role"), "status");
      assert.ok(await page.isVisible("#waiting"), "the waiting notice shows");
      assert.deepEqual(await page.$$eval("#waiting li", (lis) => lis.map((li) => li.textContent)), reasons);
      assert.match(await page.textContent("#waiting"), /^Waiting for a rig: 2 runs\./);
      // Above the table.
      assert.ok(await page.$eval("#waiting", (w) => !!(w.compareDocumentPosition(document.getElementById("runs")) & Node.DOCUMENT_POSITION_FOLLOWING)));
      const cells = await page.$$eval("#runs tbody td.rig-cell", (tds) => tds.map((td) => td.textContent.trim()));
      assert.deepEqual(cells, ["bench-a (attempt 2)", "—"]);
      await shot("campaign-waiting");
    });
    assertNoPageErrors("rigs with agents");
  });

  test("campaign page: a poll rebuilds only the rows of runs that changed (a run waiting for a rig keeps its row, and so a selection in it)", async () => {
    const scenario = (name, extra) => ({
      name, duration_s: 1.0,
      disturbance: { segments: [{ type: "half_sine", start_s: 0.2, duration_s: 0.3, peak_n: 20.0 }] },
      criteria: [{ metric: "max_tilt_rad", op: "<=", limit: 0.35 }],
      ...extra,
    });
    const spec = {
      name: "rows-stay", seed: 3, link: "in-process",
      scenarios: [scenario("here"), scenario("elsewhere", { requires: ["no-such-rig"] })],
    };
    const made = await apiJson("/api/campaigns", { method: "POST", body: JSON.stringify({ spec }) });
    assert.equal(made.status, 202, JSON.stringify(made.body));
    const id = made.body.id;
    await open(`#/campaign/${id}`);
    const statusOf = () => page.$$eval("#runs tbody tr", (trs) => trs.map((tr) => tr.children[3].textContent.trim()));
    await page.waitForFunction(() => {
      const trs = [...document.querySelectorAll("#runs tbody tr")];
      return trs.length === 2 && trs[0].children[3].textContent.trim() === "completed";
    }, null, { timeout: 60000 });
    assert.deepEqual(await statusOf(), ["completed", "queued"]);
    assert.match(await page.textContent("#waiting"), /no-such-rig/);
    // Mark both rows' nodes, and select the waiting run's label as a user would.
    await page.$$eval("#runs tbody tr", (trs) => trs.forEach((tr) => { tr.wiprigKept = true; }));
    await page.$eval("#runs tbody tr:nth-child(2) td:nth-child(2)", (td) => {
      const range = document.createRange();
      range.selectNodeContents(td);
      window.getSelection().removeAllRanges();
      window.getSelection().addRange(range);
    });
    let polls = 0;
    const count = (req) => { if (req.url().endsWith(`/api/campaigns/${id}`)) polls += 1; };
    page.on("request", count);
    await page.waitForTimeout(3500);
    page.off("request", count);
    assert.ok(polls >= 2, `the page polled the campaign (${polls} times)`);
    assert.deepEqual(await page.$$eval("#runs tbody tr", (trs) => trs.map((tr) => tr.wiprigKept === true)), [true, true], "neither row was rebuilt");
    assert.equal(await page.evaluate(() => window.getSelection().toString().trim()), "elsewhere", "the selection survived the polls");

    // Cancelled, the waiting run changes: its row alone is rebuilt.
    const cancelled = await apiJson(`/api/campaigns/${id}/cancel`, { method: "POST" });
    assert.equal(cancelled.status, 202, JSON.stringify(cancelled.body));
    await page.waitForFunction(() => {
      const trs = [...document.querySelectorAll("#runs tbody tr")];
      return trs.length === 2 && trs[1].children[3].textContent.trim() === "cancelled";
    }, null, { timeout: 30000 });
    assert.deepEqual(await page.$$eval("#runs tbody tr", (trs) => trs.map((tr) => tr.wiprigKept === true)), [true, false]);
    assertNoPageErrors("campaign rows");
  });

}
