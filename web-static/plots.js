// uPlot wrappers: time plots (with limit lines, shaded bands and shaded time intervals), grouped
// bars and a histogram (with vertical markers).
// Every plot registers itself in `window.wiprig.plots` under a name, so a test (or a curious
// engineer in the console) can read what is drawn.

/* global uPlot */

export const COLORS = {
  blue: "#1f5fbf",
  orange: "#d9730d",
  green: "#2e7d32",
  red: "#c62828",
  purple: "#6a3d9a",
  grey: "#666",
  band: "rgba(198, 40, 40, 0.10)",
  stall: "rgba(214, 137, 16, 0.28)",
  stallEdge: "rgba(166, 100, 0, 0.85)",
};

const hook = () => (window.wiprig ||= { plots: {}, ready: null, events: [] });

export function register(name, u) {
  hook().plots[name] = u;
}

export function unregister(name, u) {
  if (hook().plots[name] === u) delete hook().plots[name];
}

/** Resizes a plot with its container (a laptop screen or a wide monitor). */
export function autosize(u, el, height) {
  const ro = new ResizeObserver(() => {
    const w = Math.max(320, Math.floor(el.clientWidth));
    if (Math.abs(w - u.width) > 1) u.setSize({ width: w, height });
  });
  ro.observe(el);
  return ro;
}

const axisFont = "12px system-ui, sans-serif";
const labelFont = "bold 12px system-ui, sans-serif";

export function axis(label, extra) {
  return {
    label,
    font: axisFont,
    labelFont,
    stroke: "#222",
    grid: { stroke: "#e3e3e3", width: 1 },
    ticks: { stroke: "#bbb", width: 1 },
    ...extra,
  };
}

/** The element a plot draws into, named (`data-plot`) for the tests and the styles. */
export function plotElement(container, name) {
  const el = document.createElement("div");
  el.className = "plot";
  el.dataset.plot = name;
  container.append(el);
  return el;
}

/** Undoes what mounting a plot did: its resize observer, its test registration, the plot. */
export function teardown(name, u, ro) {
  ro.disconnect();
  unregister(name, u);
  u.destroy();
}

/**
 * Shades time intervals (`[{from, to}]`, x-axis units) across the whole plot area, under the
 * series: the rig's stalls on a run's plots. An interval narrower than 2 px is drawn 2 px wide,
 * so that a 2 ms stall still shows on a minute-long plot. The plot element's `data-shaded` is
 * the number drawn in the last paint (those inside the visible window), for a test to read.
 */
function drawIntervals(u, intervals, el) {
  const pr = uPlot.pxRatio || window.devicePixelRatio || 1;
  const { left, top, width, height } = u.bbox;
  const xmin = u.scales.x.min;
  const xmax = u.scales.x.max;
  let drawn = 0;
  if (intervals.length && xmin != null && xmax != null) {
    const ctx = u.ctx;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    ctx.fillStyle = COLORS.stall;
    ctx.strokeStyle = COLORS.stallEdge;
    ctx.lineWidth = pr;
    for (const iv of intervals) {
      if (iv.to < xmin || iv.from > xmax) continue;
      const x0 = u.valToPos(Math.max(iv.from, xmin), "x", true);
      const x1 = u.valToPos(Math.min(iv.to, xmax), "x", true);
      const w = Math.max(2 * pr, x1 - x0);
      ctx.fillRect(x0, top, w, height);
      ctx.beginPath();
      ctx.moveTo(Math.round(x0) + 0.5, top);
      ctx.lineTo(Math.round(x0) + 0.5, top + height);
      ctx.stroke();
      drawn++;
    }
    ctx.restore();
  }
  el.dataset.shaded = String(drawn);
}

/**
 * Strokes series `indices` of a plot again, over every other series: a true trace stays visible
 * under a noisy estimate drawn after it (uPlot draws the series in order, and the order is the
 * legend's). Null points are spanned, as the series themselves do.
 */
function drawOnTop(u, specs) {
  const pr = uPlot.pxRatio || window.devicePixelRatio || 1;
  const { left, top, width, height } = u.bbox;
  const ctx = u.ctx;
  const xs = u.data[0];
  for (const { index, stroke, width: w } of specs) {
    const ys = u.data[index];
    if (!u.series[index].show || !ys || !xs.length) continue;
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, width, height);
    ctx.clip();
    ctx.strokeStyle = stroke;
    ctx.lineWidth = w * pr;
    ctx.lineJoin = "round";
    ctx.beginPath();
    let pen = false;
    for (let k = 0; k < xs.length; k++) {
      const y = ys[k];
      if (y === null || y === undefined) continue;
      const px = u.valToPos(xs[k], "x", true);
      const py = u.valToPos(y, "y", true);
      if (pen) ctx.lineTo(px, py);
      else {
        ctx.moveTo(px, py);
        pen = true;
      }
    }
    ctx.stroke();
    ctx.restore();
  }
}

/**
 * A time plot of some channels, a series per channel, plus horizontal limit lines and shaded
 * time intervals.
 *
 * opts: { name, title, yLabel, series: [{channel, label, stroke, width, dash, onTop}]
 *         (`onTop`: stroked again over the later series, see drawOnTop),
 *         limits: [{label, value, stroke, shade: "above"|"below"}], height, onZoom(from, to),
 *         syncKey, intervals: [{from, to}] (shaded, see drawIntervals) }
 * Returns { u, el, setSeries(channels), setRows(t, columns), setIntervals(list), destroy() }.
 */
export function timePlot(container, opts) {
  const height = opts.height || 260;
  const el = plotElement(container, opts.name);
  const limits = opts.limits || [];
  let intervals = opts.intervals || [];
  el.dataset.intervals = String(intervals.length);
  const onTop = opts.series
    .map((s, i) => ({ index: i + 1, stroke: s.stroke, width: s.topWidth || s.width || 1.5, onTop: s.onTop }))
    .filter((s) => s.onTop);
  const series = [
    { label: "t [s]", value: (u, v) => (v == null ? "—" : v.toFixed(3)) },
    ...opts.series.map((s) => ({
      label: s.label,
      stroke: s.stroke,
      width: s.width || 1.5,
      dash: s.dash,
      spanGaps: true,
      points: { show: false },
    })),
    ...limits.map((l) => ({
      label: l.label,
      stroke: l.stroke || COLORS.red,
      width: 1.5,
      dash: [6, 4],
      spanGaps: true,
      points: { show: false },
      fill: l.shade ? COLORS.band : undefined,
      fillTo: l.shade === "above" ? (u) => u.scales.y.max : l.shade === "below" ? (u) => u.scales.y.min : undefined,
    })),
  ];
  const u = new uPlot(
    {
      title: opts.title,
      width: Math.max(320, container.clientWidth || 800),
      height,
      scales: { x: { time: false } },
      series,
      axes: [axis("time [s]"), axis(opts.yLabel, { size: 60 })],
      cursor: {
        drag: { x: true, y: false, setScale: !opts.onZoom },
        sync: opts.syncKey ? { key: opts.syncKey } : undefined,
      },
      legend: { live: true },
      hooks: {
        // After the canvas is cleared, before the grid and the series: the shading sits under them.
        drawClear: [(u) => drawIntervals(u, intervals, el)],
        draw: onTop.length ? [(u) => drawOnTop(u, onTop)] : [],
        setSelect: [
          (u) => {
            if (!opts.onZoom || u.select.width < 3) return;
            const from = u.posToVal(u.select.left, "x");
            const to = u.posToVal(u.select.left + u.select.width, "x");
            u.setSelect({ left: 0, top: 0, width: 0, height: 0 }, false);
            opts.onZoom(from, to);
          },
        ],
      },
    },
    [[], ...series.slice(1).map(() => [])],
    el,
  );
  if (opts.onZoom) {
    // uPlot's double-click resets to the data it holds; ours asks for the whole run again.
    u.over.addEventListener("dblclick", () => opts.onZoom(null, null));
  }
  register(opts.name, u);
  const ro = autosize(u, container, height);

  /** Adds the limit lines (a value at the first and last x: spanGaps draws the line). */
  function withLimits(aligned) {
    const n = aligned[0].length;
    for (const l of limits) {
      const col = new Array(n).fill(null);
      if (n > 0) {
        col[0] = l.value;
        col[n - 1] = l.value;
      }
      aligned.push(col);
    }
    return aligned;
  }

  return {
    u,
    el,
    /** From the series endpoint: {channel: {t: [...], v: [...]}} (each channel its own times). */
    setSeries(channels) {
      const tables = opts.series.map((s) => {
        const c = channels[s.channel] || { t: [], v: [] };
        return [c.t, c.v];
      });
      const aligned = tables.length === 1 ? [tables[0][0].slice(), tables[0][1].slice()] : uPlot.join(tables);
      u.setData(withLimits(aligned.map((a) => Array.from(a))));
    },
    /** From shared rows (the live stream): one time column and a column per series. */
    setRows(t, columns) {
      u.setData(withLimits([t, ...opts.series.map((s) => columns[s.channel] || [])]));
    },
    /** Replaces the shaded intervals and repaints. */
    setIntervals(list) {
      intervals = list || [];
      el.dataset.intervals = String(intervals.length);
      u.redraw(false, false);
    },
    destroy: () => teardown(opts.name, u, ro),
  };
}

/**
 * Grouped bars over categories (paper Fig. 9: per step true / mean / std). Each group of bars
 * sits at a category index; the bars of a group are offset within it.
 *
 * opts: { name, title, categories: [label], xLabel,
 *         groups: [{label, values, stroke, fill, scale: "y"|"y2"}], yLabel, y2Label }
 * The groups on `y2` get a scale of their own: its range from their values alone, its axis on
 * the right in their colour, so a 0.3 bar on it is not read against the left axis.
 */
export function barPlot(container, opts) {
  const height = opts.height || 280;
  const el = plotElement(container, opts.name);
  const k = opts.groups.length;
  const spacing = 0.8 / k;
  const xs = [];
  const cols = opts.groups.map(() => []);
  opts.categories.forEach((_, i) => {
    opts.groups.forEach((g, j) => {
      xs.push(i + 1 + (j - (k - 1) / 2) * spacing);
      cols.forEach((c, jj) => c.push(jj === j ? g.values[i] : null));
    });
  });
  const bars = uPlot.paths.bars({ size: [0.9, 80], align: 0 });
  const hasY2 = opts.groups.some((g) => g.scale === "y2");
  // Each scale's range from its own groups' values (0 always in it: bars grow from 0).
  const valuesOn = (scale) => opts.groups.filter((g) => (g.scale || "y") === scale).flatMap((g) => g.values).filter(Number.isFinite);
  const rangeOf = (scale, headroom) => {
    const v = valuesOn(scale);
    const lo = Math.min(0, ...v);
    const hi = Math.max(0, ...v);
    return hi > lo ? [lo, hi + (hi - lo) * headroom] : [0, 1];
  };
  const y2Stroke = (opts.groups.find((g) => g.scale === "y2") || {}).stroke || "#222";
  const u = new uPlot(
    {
      title: opts.title,
      width: Math.max(320, container.clientWidth || 800),
      height,
      scales: {
        x: { time: false, range: [0.5, opts.categories.length + 0.5] },
        y: { auto: false, range: rangeOf("y", 0.1) },
        y2: { auto: false, range: rangeOf("y2", 0.2) },
      },
      series: [
        { label: opts.xLabel || "category", value: (u, v) => (v == null ? "—" : opts.categories[Math.round(v) - 1] ?? "") },
        ...opts.groups.map((g) => ({
          label: g.label,
          stroke: g.stroke,
          fill: g.fill,
          width: 1,
          scale: g.scale || "y",
          paths: bars,
          points: { show: false },
        })),
      ],
      axes: [
        axis(opts.xLabel, {
          splits: () => opts.categories.map((_, i) => i + 1),
          values: (u, splits) => splits.map((s) => opts.categories[s - 1] ?? ""),
          grid: { show: false },
        }),
        axis(opts.yLabel, { size: 60 }),
        ...(hasY2 ? [axis(opts.y2Label, { scale: "y2", side: 1, size: 60, stroke: y2Stroke, grid: { show: false } })] : []),
      ],
      cursor: { drag: { x: false, y: false } },
    },
    [xs, ...cols],
    el,
  );
  register(opts.name, u);
  const ro = autosize(u, container, height);
  return {
    u,
    el,
    destroy: () => teardown(opts.name, u, ro),
  };
}

/** Draws vertical marker lines (dashed, labelled at the top) at x values of a plot. */
function drawMarkers(u, markers) {
  const pr = uPlot.pxRatio || window.devicePixelRatio || 1;
  const { left, top, width, height } = u.bbox;
  const ctx = u.ctx;
  for (const m of markers) {
    const x = Math.round(u.valToPos(m.at, "x", true));
    if (x < left || x > left + width) continue;
    ctx.save();
    ctx.strokeStyle = ctx.fillStyle = m.stroke || COLORS.red;
    ctx.lineWidth = 2 * pr;
    ctx.setLineDash([6 * pr, 4 * pr]);
    ctx.beginPath();
    ctx.moveTo(x, top);
    ctx.lineTo(x, top + height);
    ctx.stroke();
    if (m.label) {
      // Beside the line, on the side with room.
      const right = x > left + width * 0.7;
      ctx.font = `bold ${12 * pr}px system-ui, sans-serif`;
      ctx.textAlign = right ? "right" : "left";
      ctx.textBaseline = "top";
      ctx.fillText(m.label, x + (right ? -4 : 4) * pr, top + 4 * pr);
    }
    ctx.restore();
  }
}

/**
 * A histogram over labelled bins (counts on a log axis: the tail of a jitter distribution is a
 * few periods among thousands), with optional vertical markers (e.g. a threshold) at fractional
 * bin positions (bin `i` spans `i - 0.5 .. i + 0.5`).
 * opts: { name, title, labels: [bin label], counts: [n], xLabel, yLabel, stroke, fill,
 *         markers: [{at, label, stroke, value}] }
 * The markers are also in the plot element's `data-markers` (JSON), for a test to read.
 */
export function histogramPlot(container, opts) {
  const height = opts.height || 280;
  const el = plotElement(container, opts.name);
  const markers = opts.markers || [];
  if (markers.length) el.dataset.markers = JSON.stringify(markers);
  const xs = opts.labels.map((_, i) => i);
  const ys = opts.counts.map((c) => (c > 0 ? c : null));
  const u = new uPlot(
    {
      title: opts.title,
      width: Math.max(320, container.clientWidth || 800),
      height,
      scales: {
        x: { time: false, range: [-0.5, opts.labels.length - 0.5] },
        // From 0.5 so that a bin of one period still shows as a bar.
        y: { distr: 3, log: 10, range: (u, min, max) => [0.5, Math.max(10, max * 2)] },
      },
      series: [
        { label: opts.xLabel, value: (u, v) => (v == null ? "—" : opts.labels[Math.round(v)] ?? "") },
        {
          label: "periods",
          stroke: opts.stroke || COLORS.blue,
          fill: opts.fill || "rgba(31, 95, 191, 0.35)",
          width: 1,
          paths: uPlot.paths.bars({ size: [0.8, 100], align: 0 }),
          points: { show: false },
        },
      ],
      axes: [
        axis(opts.xLabel, {
          splits: () => xs,
          values: (u, splits) => splits.map((s) => opts.labels[s] ?? ""),
          grid: { show: false },
        }),
        axis(opts.yLabel, { size: 60 }),
      ],
      cursor: { drag: { x: false, y: false } },
      hooks: { draw: [(u) => drawMarkers(u, markers)] },
    },
    [xs, ys],
    el,
  );
  register(opts.name, u);
  const ro = autosize(u, container, height);
  return {
    u,
    el,
    destroy: () => teardown(opts.name, u, ro),
  };
}
