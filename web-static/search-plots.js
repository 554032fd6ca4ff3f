// A worst-case search's two plots: its convergence (best robustness so far against evaluations,
// for the method and its baseline), and its envelope as a survival map (every evaluated point
// of the envelope's axes, holding or failing, and the boundary found at each x value).
// Both register themselves in `window.wiprig.plots` like the other plots, so a test can read
// what is drawn.

/* global uPlot */

import { COLORS, axis, autosize, plotElement, register, teardown, unregister } from "./plots.js";

/**
 * Best robustness so far against evaluations: a stepped line per search (`[[evaluation, best],
 * ...]` each), and the line at 0 below which a run is falsified.
 *
 * opts: { name, title, series: [{label, history, stroke, dash}], height }
 * Returns { u, el, set(series), destroy() }.
 */
export function convergencePlot(container, opts) {
  const height = opts.height || 260;
  const el = plotElement(container, opts.name);
  const stepped = uPlot.paths.stepped({ align: 1 });
  const make = (list) => [
    { label: "evaluations", value: (u, v) => (v == null ? "—" : String(v)) },
    ...list.map((s) => ({
      label: s.label,
      stroke: s.stroke,
      width: 2,
      dash: s.dash,
      spanGaps: true,
      paths: stepped,
      points: { show: true, size: 4 },
    })),
    { label: "falsified below", stroke: COLORS.red, width: 1.5, dash: [6, 4], spanGaps: true, points: { show: false } },
  ];
  let u = null;
  let ro = null;
  const data = (list) => {
    const xs = [...new Set(list.flatMap((s) => s.history.map(([n]) => n)))].sort((a, b) => a - b);
    const at = new Map(xs.map((x, i) => [x, i]));
    const cols = list.map((s) => {
      const col = new Array(xs.length).fill(null);
      for (const [n, r] of s.history) col[at.get(n)] = r;
      return col;
    });
    const zero = new Array(xs.length).fill(null);
    if (xs.length) {
      zero[0] = 0;
      zero[xs.length - 1] = 0;
    }
    return [xs, ...cols, zero];
  };
  function build(list) {
    if (u) teardown(opts.name, u, ro);
    u = new uPlot(
      {
        title: opts.title,
        width: Math.max(320, container.clientWidth || 800),
        height,
        scales: { x: { time: false } },
        series: make(list),
        axes: [axis("evaluations"), axis("best robustness so far", { size: 60 })],
        legend: { live: true },
      },
      data(list),
      el,
    );
    register(opts.name, u);
    ro = autosize(u, container, height);
  }
  let labels = "";
  return {
    get u() {
      return u;
    },
    el,
    /** New histories; the plot is rebuilt only when the set of series changes. */
    set(list) {
      const key = JSON.stringify(list.map((s) => s.label));
      if (key !== labels || !u) {
        labels = key;
        build(list);
      } else {
        u.setData(data(list));
      }
    },
    destroy() {
      if (u) teardown(opts.name, u, ro);
    },
  };
}

const SVG = "http://www.w3.org/2000/svg";

function svg(tag, attrs, ...children) {
  const el = document.createElementNS(SVG, tag);
  for (const [k, v] of Object.entries(attrs || {})) el.setAttribute(k, String(v));
  for (const c of children) el.append(c);
  return el;
}

/** Round ticks across [lo, hi]: about `n` of them at 1, 2 or 5 times a power of ten. */
function ticks(lo, hi, n = 6) {
  const span = hi - lo || Math.abs(hi) || 1;
  const raw = span / n;
  const p = 10 ** Math.floor(Math.log10(raw));
  const step = [1, 2, 5, 10].map((m) => m * p).find((s) => s >= raw);
  const out = [];
  for (let v = Math.ceil(lo / step) * step; v <= hi + step * 1e-9; v += step) out.push(Number(v.toPrecision(12)));
  return out;
}

/**
 * The survival map: x against y, a point per evaluation (green holds, red fails) and the
 * boundary line through each x value's boundary (the smallest failing y found).
 *
 * opts: { name, title, xLabel, yLabel, points: [{x, y, holds, run}],
 *         boundary: [{x, y}] (y null where the range held or failed throughout), height }
 * Drawn as SVG (points link to their runs); the element registered for tests is
 * `{ points, boundary }` as drawn.
 */
export function survivalMap(container, opts) {
  const el = plotElement(container, opts.name);
  const width = Math.max(420, Math.min(900, container.clientWidth || 800));
  const height = opts.height || 320;
  const m = { left: 64, right: 16, top: 28, bottom: 44 };
  const xs = [...opts.points.map((p) => p.x), ...opts.boundary.map((b) => b.x)];
  const ys = [...opts.points.map((p) => p.y), ...opts.boundary.filter((b) => b.y != null).map((b) => b.y)];
  const range = (v) => {
    let lo = Math.min(...v);
    let hi = Math.max(...v);
    if (!v.length) [lo, hi] = [0, 1];
    if (lo === hi) [lo, hi] = [lo - 1, hi + 1];
    const pad = (hi - lo) * 0.05;
    return [lo - pad, hi + pad];
  };
  const [x0, x1] = range(xs);
  const [y0, y1] = range(ys);
  const px = (x) => m.left + ((x - x0) / (x1 - x0)) * (width - m.left - m.right);
  const py = (y) => height - m.bottom - ((y - y0) / (y1 - y0)) * (height - m.top - m.bottom);
  const root = svg("svg", {
    viewBox: `0 0 ${width} ${height}`, width, height, role: "img",
    "aria-label": `${opts.title}: ${opts.points.length} evaluated points, the boundary at ${opts.boundary.length} x values`,
    class: "survival-map",
  });
  root.append(svg("text", { x: width / 2, y: 16, "text-anchor": "middle", class: "svg-title" }, opts.title));
  for (const t of ticks(x0, x1)) {
    root.append(svg("line", { x1: px(t), x2: px(t), y1: m.top, y2: height - m.bottom, class: "svg-grid" }));
    root.append(svg("text", { x: px(t), y: height - m.bottom + 16, "text-anchor": "middle", class: "svg-tick" }, String(t)));
  }
  for (const t of ticks(y0, y1)) {
    root.append(svg("line", { x1: m.left, x2: width - m.right, y1: py(t), y2: py(t), class: "svg-grid" }));
    root.append(svg("text", { x: m.left - 6, y: py(t) + 4, "text-anchor": "end", class: "svg-tick" }, String(t)));
  }
  root.append(svg("text", { x: (m.left + width - m.right) / 2, y: height - 6, "text-anchor": "middle", class: "svg-label" }, opts.xLabel));
  root.append(svg("text", { x: 14, y: (m.top + height - m.bottom) / 2, "text-anchor": "middle", class: "svg-label",
    transform: `rotate(-90 14 ${(m.top + height - m.bottom) / 2})` }, opts.yLabel));
  for (const p of opts.points) {
    const dot = svg("circle", { cx: px(p.x), cy: py(p.y), r: 4, class: p.holds ? "holds" : "fails",
      fill: p.holds ? COLORS.green : COLORS.red });
    dot.append(svg("title", {}, `${opts.xLabel} = ${p.x}, ${opts.yLabel} = ${p.y}: ${p.holds ? "holds" : "fails"}`));
    root.append(p.run != null ? svg("a", { href: `#/run/${p.run}` }, dot) : dot);
  }
  const line = opts.boundary.filter((b) => b.y != null).sort((a, b) => a.x - b.x);
  if (line.length) {
    root.append(svg("polyline", { points: line.map((b) => `${px(b.x)},${py(b.y)}`).join(" "),
      class: "boundary", fill: "none", stroke: COLORS.purple, "stroke-width": 2 }));
    for (const b of line) root.append(svg("rect", { x: px(b.x) - 4, y: py(b.y) - 4, width: 8, height: 8, class: "boundary-mark", fill: COLORS.purple }));
  }
  el.append(root);
  const drawn = { points: opts.points.map((p) => ({ ...p })), boundary: line.map((b) => ({ ...b })) };
  register(opts.name, drawn);
  return { el, destroy: () => { unregister(opts.name, drawn); el.remove(); } };
}
