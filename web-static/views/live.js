// #/live/ID: a running run's channels over SSE (`/api/runs/ID/live`), drawn on the run's plots
// at most once a frame; the stream's state is in `window.wiprig.live` for the browser test.

import { api, h, num } from "../util.js";
import { timePlot } from "../plots.js";
import { hook, section } from "./common.js";
import { runLimits, runPlotSpecs, PLOT_CHANNELS } from "./run-plots.js";


/** Most rows the live view keeps; past that it keeps every other one (the shape survives). */
const LIVE_MAX_ROWS = 40000;

export async function liveView(root, [id], ctx) {
  const { run } = await api(`/api/runs/${id}`, { signal: ctx.signal });
  const status = h("p", { class: "message message-info", id: "live-status", role: "status" }, "Connecting…");
  root.append(
    h("p", { class: "crumbs" }, h("a", { href: "#/" }, "Campaigns"), " › ", h("a", { href: `#/campaign/${run.campaign_id}` }, `campaign ${run.campaign_id}`), " › ", h("a", { href: `#/run/${id}` }, `run ${id}`), " › live"),
    h("h1", {}, `Live: run ${id} (${run.label})`),
    status,
  );
  const limits = await runLimits(run);
  const box = h("div", { class: "plots" });
  root.append(section("Channels", box));
  const plots = runPlotSpecs(limits, "live-").map((s) => timePlot(box, { ...s, syncKey: `live-${id}`, height: 220 }));
  ctx.onCleanup(() => plots.forEach((p) => p.destroy()));

  const t = [];
  const cols = Object.fromEntries(PLOT_CHANNELS.map((c) => [c, []]));
  let received = 0;
  let pending = false;
  const redraw = () => {
    pending = false;
    if (!ctx.alive) return;
    for (const p of plots) p.setRows(t, cols);
  };
  const es = new EventSource(`/api/runs/${id}/live`);
  ctx.onCleanup(() => es.close());
  hook.live = { state: "connecting", rows: 0, end: null };
  es.addEventListener("open", () => {
    hook.live.state = "open";
    status.textContent = "Streaming…";
  });
  let lagged = 0;
  es.addEventListener("status", (ev) => {
    // Sent first (the contract's extra): the run's state when the stream opened.
    try {
      const st = JSON.parse(ev.data).status;
      hook.live.status = st;
      if (!received) status.textContent = st === "queued" ? "The run is queued; waiting for it to start…" : `Run ${st}; streaming…`;
    } catch {
      /* not ours to judge */
    }
  });
  es.addEventListener("lagged", (ev) => {
    try {
      lagged += JSON.parse(ev.data).skipped || 0;
    } catch {
      lagged += 1;
    }
  });
  es.addEventListener("samples", (ev) => {
    const d = JSON.parse(ev.data);
    const ti = d.channels.indexOf("t");
    if (ti < 0) return;
    const idx = PLOT_CHANNELS.map((c) => [c, d.channels.indexOf(c)]);
    for (const row of d.rows) {
      const tt = row[ti];
      // After a reconnect the stream may repeat itself: keep time increasing.
      if (t.length && tt <= t[t.length - 1]) continue;
      t.push(tt);
      for (const [c, i] of idx) cols[c].push(i < 0 ? null : row[i]);
      received++;
    }
    if (t.length > LIVE_MAX_ROWS) {
      const keep = (a) => a.filter((_, i) => i % 2 === 0);
      t.splice(0, t.length, ...keep(t));
      for (const c of PLOT_CHANNELS) cols[c] = keep(cols[c]);
    }
    hook.live.rows = received;
    status.textContent = `Streaming: ${received} samples received, t = ${num(t[t.length - 1] ?? 0, 4)} s${lagged ? ` (${lagged} batch(es) skipped: this view fell behind)` : ""}`;
    if (!pending) {
      pending = true;
      requestAnimationFrame(redraw);
    }
  });
  es.addEventListener("end", (ev) => {
    let end = {};
    try {
      end = JSON.parse(ev.data);
    } catch {
      end = { status: "unknown" };
    }
    es.close();
    hook.live.state = "ended";
    hook.live.end = end.status;
    redraw();
    status.className = `message message-${end.status === "completed" ? "ok" : "error"}`;
    status.replaceChildren(
      `The run is over: ${end.status}${received ? ` (${received} samples streamed)` : ""}. `,
      h("a", { href: `#/run/${id}` }, "See its results"),
    );
  });
  es.addEventListener("error", () => {
    if (es.readyState === EventSource.CLOSED) {
      if (hook.live.state === "ended") return;
      hook.live.state = "unavailable";
      status.className = "message message-error";
      status.replaceChildren("The live stream is unavailable. ", h("a", { href: `#/run/${id}` }, "See the run"));
    } else {
      hook.live.state = "reconnecting";
      status.textContent = "Connection lost; reconnecting…";
    }
  });
}

