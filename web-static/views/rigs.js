// #/rigs: where runs run. The server's own workers (`local`) and every rig agent that registered
// (`GET /api/rigs`): its state (idle, running a run, offline since when), tags, devices,
// firmwares, last heartbeat and its host check's verdict. Polled, so heartbeats stay current.

import { api, h, num, date, badge } from "../util.js";
import { section } from "./common.js";

/** A list of names, or a dash. */
const listText = (list) => (Array.isArray(list) && list.length ? list.join(", ") : "—");

/** How long ago, for people: "3 s ago", "4 min ago", "2 h ago", "5 d ago". */
function agoText(ms) {
  if (typeof ms !== "number" || !Number.isFinite(ms)) return "—";
  const s = Math.max(0, Math.round(ms / 1000));
  if (s < 60) return `${s} s ago`;
  if (s < 3600) return `${Math.floor(s / 60)} min ago`;
  if (s < 86400) return `${Math.floor(s / 3600)} h ago`;
  return `${Math.floor(s / 86400)} d ago`;
}

/**
 * A rig's last heartbeat: relative, with the stored time in the title. The server's `silent_ms`
 * (its clock, not the browser's) when it sends one, else `last_seen` against this clock.
 */
function heartbeatCell(r) {
  if (!r.last_seen) return h("td", { class: "heartbeat" }, "—");
  const ms = typeof r.silent_ms === "number" ? r.silent_ms : Date.now() - new Date(r.last_seen).getTime();
  return h("td", { class: "heartbeat" }, h("time", { datetime: r.last_seen, title: r.last_seen }, agoText(ms)));
}

/** Idle, running run N (a link to it), offline since T, or whatever else the server says. */
function stateCell(r) {
  const state = r.state || "unknown";
  const out = [badge(state, ["idle", "running", "offline"].includes(state) ? state : "none")];
  if (state === "running" && r.run !== null && r.run !== undefined) {
    out.push(" run ", h("a", { href: `#/run/${r.run}`, id: `rig-run-${r.name}` }, String(r.run)));
  } else if (state === "offline" && r.offline_since) {
    out.push(" since ", h("time", { datetime: r.offline_since, title: r.offline_since }, date(r.offline_since)));
  }
  return h("td", { class: "state-cell" }, out);
}

/** The verdict of the rig's host check: its reason, or a dash. */
function hostText(host) {
  const v = host && typeof host === "object" ? host.verdict : null;
  return v && typeof v === "object" && v.reason ? String(v.reason) : "—";
}

function rigRow(r) {
  return h(
    "tr",
    { dataset: { rig: r.name, state: r.state || "" } },
    h("th", { scope: "row" }, r.name, r.version ? h("span", { class: "muted" }, ` v${r.version}`) : null),
    stateCell(r),
    h("td", {}, listText(r.tags)),
    h("td", {}, listText(r.devices)),
    h("td", {}, listText(r.firmwares)),
    heartbeatCell(r),
    h("td", { class: "host-verdict" }, hostText(r.host)),
  );
}

/** The server's own workers: they take any run no agent must take. */
function localRow(local) {
  const name = (local && local.rig) || "local";
  const workers = local && typeof local.workers === "number" ? local.workers : null;
  return h(
    "tr",
    { dataset: { rig: name, state: "local" }, class: "rig-local" },
    h("th", { scope: "row" }, name, h("span", { class: "muted" }, " (this server)")),
    h("td", { class: "state-cell" }, workers === null ? "—" : `${num(workers)} worker${workers === 1 ? "" : "s"}`),
    h("td", {}, "—"),
    h("td", {}, "—"),
    h("td", {}, "—"),
    h("td", { class: "heartbeat" }, "—"),
    h("td", { class: "host-verdict" }, "—"),
  );
}

export async function rigsView(root, _params, ctx) {
  const empty = h("div", { id: "rigs-empty" });
  const tbody = h("tbody");
  root.append(
    h("h1", {}, "Rigs"),
    h("p", { class: "lead" }, "Where runs run: this server's own workers, and the rig agents that registered with it."),
    section(
      "Rigs",
      empty,
      h(
        "div",
        { class: "table-wrap" },
        h(
          "table",
          { class: "data", id: "rigs" },
          h("caption", { class: "sr-only" }, "Rigs: the server's own workers, then each agent"),
          h(
            "thead",
            {},
            h("tr", {}, ["Rig", "State", "Tags", "Devices", "Firmwares", "Last heartbeat", "Host check"].map((c) =>
              h("th", { scope: "col" }, c))),
          ),
          tbody,
        ),
      ),
    ),
  );
  async function refresh() {
    let data;
    try {
      data = await api("/api/rigs", { signal: ctx.signal });
    } catch (e) {
      // An older server has no agents: its own workers run everything.
      if (e.status !== 404) throw e;
      empty.replaceChildren(h("p", { class: "message message-info", role: "status" }, "This server has no rig registry (GET /api/rigs: not found): its own workers run every run."));
      tbody.replaceChildren();
      return false;
    }
    const rigs = Array.isArray(data && data.rigs) ? data.rigs : [];
    const focused = document.activeElement && document.activeElement.id;
    empty.replaceChildren(
      rigs.length
        ? ""
        : h("p", { class: "message message-info", role: "status" },
          "No rig agent has registered. Start one with ",
          h("code", {}, "wiprig agent --server URL --token TOKEN --name NAME"),
          "."),
    );
    tbody.replaceChildren(localRow(data && data.local), ...rigs.map(rigRow));
    if (focused) document.getElementById(focused)?.focus();
    return true;
  }
  await refresh();
  ctx.every(2000, refresh);
}
