// The paper's plots of a run, shared by the run view, the live view and compare: which channels,
// with which labels, units and limit lines (the tilt bound, the battery rail), and the rig's
// stalls as shaded time intervals.

import { api, num } from "../util.js";
import { COLORS } from "../plots.js";

/** The model's reference parameters (fetched once): the battery rail when a spec leaves it out. */
let modelParams = null;
async function referenceParams() {
  if (!modelParams) modelParams = api("/api/model").then((m) => m.params).catch(() => ({ V_max: 24 }));
  return modelParams;
}

/** The figures a run's plots need: tilt bound (rad) and the battery rail (V). */
export async function runLimits(run) {
  const scenario = (run.run_spec && run.run_spec.scenarios && run.run_spec.scenarios[0]) || {};
  const tiltDeg = (run.metrics && run.metrics.tilt_limit_deg) || scenario.tilt_limit_deg || 20;
  const params = (run.run_spec && run.run_spec.plant && run.run_spec.plant.params) || {};
  const vmax = typeof params.V_max === "number" ? params.V_max : (await referenceParams()).V_max || 24;
  return { tiltDeg, tiltRad: (tiltDeg * Math.PI) / 180, vmax };
}

/**
 * The estimate's line: translucent and thinner than the true trace (thicker, opaque), which is
 * also stroked again over it (`onTop`, a thin line in the thick one's middle), so that a noisy
 * estimate does not hide the true trace where the two agree.
 */
const ESTIMATE = "rgba(217, 115, 13, 0.8)";

/**
 * The paper's plots of a run, as plot specs (channels, labels, units, limit lines). Each legend
 * is in its plot's unit: the tilt bound in rad on the pitch plot (its degrees in words), the
 * disturbance as the torque τ_d at the push height in N·m (the fd_* metrics give it as a force
 * in N).
 */
export function runPlotSpecs(limits, prefix) {
  const deg = num(limits.tiltDeg, 3);
  const rad = num(limits.tiltRad, 3);
  return [
    {
      name: `${prefix}theta`,
      title: "Pitch θ and its estimate θ̂, with the tilt bound",
      yLabel: "pitch [rad]",
      series: [
        { channel: "theta", label: "θ true [rad]", stroke: COLORS.blue, width: 3, onTop: true, topWidth: 1.25 },
        { channel: "theta_hat", label: "θ̂ estimated [rad]", stroke: ESTIMATE, width: 1.25, dash: [5, 3] },
      ],
      limits: [
        { label: `tilt bound +${rad} [rad] (+${deg}°)`, value: limits.tiltRad },
        { label: `tilt bound −${rad} [rad] (−${deg}°)`, value: -limits.tiltRad },
      ],
    },
    {
      name: `${prefix}phi`,
      title: "Wheel angle φ and reference φ_ref (paper Fig. 10)",
      yLabel: "wheel angle [rad]",
      series: [
        { channel: "phi", label: "φ [rad]", stroke: COLORS.blue },
        { channel: "phi_ref", label: "φ_ref [rad]", stroke: COLORS.green, dash: [6, 3] },
      ],
    },
    {
      name: `${prefix}td`,
      title: "Disturbance torque τ_d at the push height: true vs estimated (paper Fig. 8; the fd_* metrics give the push as a force in N)",
      yLabel: "torque τ_d [N·m]",
      series: [
        { channel: "td_true", label: "τ_d true [N·m]", stroke: COLORS.blue, width: 3, onTop: true, topWidth: 1.5 },
        { channel: "td_hat", label: "τ̂_d estimated [N·m]", stroke: ESTIMATE, width: 1 },
      ],
    },
    {
      name: `${prefix}voltage`,
      title: "Motor voltage, with the saturation band beyond ±V_max",
      yLabel: "voltage [V]",
      series: [{ channel: "voltage", label: "V applied [V]", stroke: COLORS.purple }],
      limits: [
        { label: `+V_max ${num(limits.vmax)} V`, value: limits.vmax, shade: "above" },
        { label: `−V_max ${num(limits.vmax)} V`, value: -limits.vmax, shade: "below" },
      ],
    },
  ];
}

/**
 * The rig's stalls of a run as time intervals for the plots' shading: each from the deadline it
 * woke late for (`at_s`) to the wake (`at_s + late_ms / 1000`). None for a run with no budget.
 */
export function stallIntervals(run) {
  const stalls = (run && run.budget && Array.isArray(run.budget.stalls)) ? run.budget.stalls : [];
  return stalls
    .filter((s) => Number.isFinite(s.at_s) && Number.isFinite(s.late_ms))
    .map((s) => ({ from: s.at_s, to: s.at_s + Math.max(0, s.late_ms) / 1000 }));
}

/** Every channel the run plots draw (one series request for all of them). */
export const PLOT_CHANNELS = ["theta", "theta_hat", "phi", "phi_ref", "td_true", "td_hat", "voltage"];
