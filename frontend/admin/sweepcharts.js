// @ts-check
// Plotly figures of a parameter sweep: parallel coordinates of the varied parameters and
// chosen outputs, the Pareto scatter of two indicators, and the sensitivity bars. The page
// loads plotly.js's basic bundle (scatter and bar traces; charts.js), so the parallel
// coordinates are scatter lines over one normalized vertical axis per column.

import { plotly } from "./charts.js";
import { short } from "./sweepdata.js";

/**
 * A graph div once plotly.js drew into it: its click event (the points under the pointer).
 * @typedef {HTMLElement & { on(event: "plotly_click", handler: (event: { points: { customdata: unknown }[] }) => void): void }} GraphDiv
 */

/** @typedef {(variant: number) => void} OnVariant a variant clicked in a figure */

/**
 * One column of the parallel coordinates: its name, label and value per variant.
 * @typedef {{ name: string, label: string, values: (number | null)[] }} Axis
 */

/**
 * One row of a sweep's sensitivities: an output's sensitivity to one varied parameter.
 * @typedef {{ output: string, parameter: string, spearman: number | null, pawn?: number | null, S1?: number | null, S1_conf?: number | null, ST?: number | null, ST_conf?: number | null }} SensitivityRow
 */

const CONFIG = { displaylogo: false, responsive: true };
/** Line colours of the parallel coordinates from the lowest to the highest colouring value. */
const BINS = ["#d73027", "#fc8d59", "#e0c341", "#91cf60", "#1a9850"];
const NO_VALUE = "#adb5bd";
const PICKED = "#111";
const FRONT = "#d62728";
const SWEEP_SET = "#1f5fa8";

/**
 * Draw and, if asked, report clicks on points by their variant (each point's customdata is its
 * variant, or an array starting with it).
 * @param {HTMLElement} el
 * @param {object[]} traces
 * @param {object} layout
 * @param {OnVariant | undefined} onClick
 */
async function draw(el, traces, layout, onClick) {
  const gd = /** @type {GraphDiv} */ (await (await plotly()).newPlot(el, traces, layout, CONFIG));
  if (onClick) {
    gd.on("plotly_click", (event) => {
      const point = event.points[0];
      const data = point ? point.customdata : null;
      const variant = Array.isArray(data) ? data[0] : data;
      if (typeof variant === "number") onClick(variant);
    });
  }
  return gd;
}

/**
 * The smallest and largest finite value.
 * @param {(number | null)[]} values
 */
function extent(values) {
  let lo = Infinity;
  let hi = -Infinity;
  for (const v of values) {
    if (v === null || !Number.isFinite(v)) continue;
    if (v < lo) lo = v;
    if (v > hi) hi = v;
  }
  return { lo, hi, any: lo <= hi };
}

/**
 * Parallel coordinates: one vertical axis per column (scaled from its lowest to its highest
 * value, both written at the ends), one line per variant, coloured in five bands by `color`;
 * the picked variants drawn over them in black. Clicking a line reports its variant.
 * @param {HTMLElement} el
 * @param {{ ids: number[], axes: Axis[], color: Axis, picked: Set<number>, onClick?: OnVariant, height?: number }} options
 */
export async function parallelCoordinates(el, { ids, axes, color, picked, onClick, height = 440 }) {
  const scales = axes.map((axis) => extent(axis.values));
  const y = (/** @type {number} */ k, /** @type {number | null} */ v) => {
    const { lo, hi } = scales[k];
    if (v === null || !Number.isFinite(v)) return null;
    return hi > lo ? (v - lo) / (hi - lo) : 0.5;
  };
  const band = extent(color.values);
  const bandOf = (/** @type {number} */ i) => {
    const v = color.values[i];
    if (v === null || !band.any) return -1;
    return band.hi > band.lo ? Math.min(BINS.length - 1, Math.floor(((v - band.lo) / (band.hi - band.lo)) * BINS.length)) : BINS.length - 1;
  };
  /** @param {number[]} rows indices into ids */
  const lines = (rows) => {
    /** @type {(number | null)[]} */
    const xs = [];
    /** @type {(number | null)[]} */
    const ys = [];
    /** @type {([number, string, string] | null)[]} */
    const custom = [];
    for (const i of rows) {
      axes.forEach((axis, k) => {
        xs.push(k);
        ys.push(y(k, axis.values[i]));
        custom.push([ids[i], axis.label, short(axis.values[i], 5)]);
      });
      xs.push(null);
      ys.push(null);
      custom.push(null);
    }
    return { x: xs, y: ys, customdata: custom };
  };
  const hovertemplate = "variant %{customdata[0]}<br>%{customdata[1]} = %{customdata[2]}<extra></extra>";
  /** @type {object[]} */
  const traces = [];
  const width = (band.hi - band.lo) / BINS.length;
  for (let b = -1; b < BINS.length; b++) {
    const rows = ids.map((_, i) => i).filter((i) => bandOf(i) === b);
    if (!rows.length) continue;
    const name = b < 0 ? `${color.label}: no value` : `${color.label} ${short(band.lo + b * width, 3)}–${short(b === BINS.length - 1 ? band.hi : band.lo + (b + 1) * width, 3)}`;
    traces.push({ type: "scatter", mode: "lines", name, ...lines(rows), line: { color: b < 0 ? NO_VALUE : BINS[b], width: 1.5 }, opacity: 0.8, hovertemplate, connectgaps: false });
  }
  const chosen = ids.map((_, i) => i).filter((i) => picked.has(ids[i]));
  if (chosen.length) traces.push({ type: "scatter", mode: "lines+markers", name: "picked", ...lines(chosen), line: { color: PICKED, width: 3.5 }, marker: { size: 6, color: PICKED }, hovertemplate, connectgaps: false });
  const layout = {
    height,
    margin: { l: 30, r: 30, t: 30, b: 110 },
    hovermode: "closest",
    xaxis: { tickvals: axes.map((_, k) => k), ticktext: axes.map((a) => a.label.replaceAll(".", ".<br>")), range: [-0.35, axes.length - 0.65], showgrid: false, zeroline: false, fixedrange: true, tickfont: { size: 10 } },
    yaxis: { visible: false, range: [-0.12, 1.12], fixedrange: true },
    legend: { orientation: "h", y: 1.12, font: { size: 10 } },
    shapes: axes.map((_, k) => ({ type: "line", x0: k, x1: k, y0: 0, y1: 1, line: { color: "#555", width: 1 } })),
    annotations: axes.flatMap((_, k) =>
      scales[k].any
        ? [
            { x: k, y: 1, yanchor: "bottom", text: short(scales[k].hi), showarrow: false, font: { size: 10 } },
            { x: k, y: 0, yanchor: "top", text: short(scales[k].lo), showarrow: false, font: { size: 10 } },
          ]
        : [],
    ),
  };
  return draw(el, traces, layout, onClick);
}

/**
 * The Pareto scatter of two indicators: every variant, the Pareto front of these two (red, in
 * order along it), the sweep's own Pareto set over its indicators (blue diamonds) and the
 * picked variants (black rings). Clicking a point reports its variant.
 * @param {HTMLElement} el
 * @param {{ points: { id: number, x: number | null, y: number | null }[], xName: string, yName: string, front: number[], sweepSet: number[], sweepIndicators: string[], picked: Set<number>, onClick?: OnVariant, height?: number }} options
 */
export async function paretoScatter(el, { points, xName, yName, front, sweepSet, sweepIndicators, picked, onClick, height = 420 }) {
  const known = points.filter((p) => p.x !== null && p.y !== null);
  const byId = new Map(known.map((p) => [p.id, p]));
  const pick = (/** @type {number[]} */ ids) => ids.map((id) => byId.get(id)).filter((p) => p !== undefined);
  const hovertemplate = `variant %{customdata}<br>${xName} %{x:.2f}<br>${yName} %{y:.2f}<extra>%{fullData.name}</extra>`;
  const trace = (/** @type {typeof known} */ ps, /** @type {object} */ style) => ({ type: "scatter", x: ps.map((p) => p.x), y: ps.map((p) => p.y), customdata: ps.map((p) => p.id), hovertemplate, ...style });
  const along = pick(front).sort((a, b) => /** @type {number} */ (a.x) - /** @type {number} */ (b.x));
  const traces = [
    trace(known, { mode: "markers", name: "variants", marker: { size: 9, color: NO_VALUE, line: { color: "#495057", width: 1 } } }),
    trace(along, { mode: "lines+markers", name: `Pareto front of ${xName} and ${yName}`, line: { color: FRONT, width: 1.5, dash: "dot", shape: "vh" }, marker: { size: 10, color: FRONT } }),
    trace(pick(sweepSet), { mode: "markers", name: `the sweep's Pareto set (${sweepIndicators.join(", ")})`, marker: { size: 16, symbol: "diamond-open", color: SWEEP_SET, line: { width: 2 } } }),
    trace(pick([...picked]), { mode: "markers", name: "picked", marker: { size: 22, symbol: "circle-open", color: PICKED, line: { width: 2.5 } } }),
  ];
  const layout = {
    height,
    margin: { l: 60, r: 10, t: 20, b: 50 },
    hovermode: "closest",
    xaxis: { title: { text: `${xName} (predicted score, higher is better)` }, zeroline: false },
    yaxis: { title: { text: `${yName} (predicted score)` }, zeroline: false },
    legend: { orientation: "h", y: -0.2, font: { size: 10 } },
  };
  return draw(el, traces, layout, onClick);
}

/**
 * Sensitivity bars: per output (rows) one bar per varied parameter with the chosen index
 * (`pawn`, `S1`, `ST` with their 95 % confidence half-widths, or Spearman's `spearman`).
 * @param {HTMLElement} el
 * @param {{ outputs: string[], parameters: string[], rows: SensitivityRow[], index: "pawn" | "S1" | "ST" | "spearman", indexLabel: string }} options
 */
export async function sensitivityBars(el, { outputs, parameters, rows, index, indexLabel }) {
  const lookup = new Map(rows.map((r) => [`${r.output}\u0000${r.parameter}`, r]));
  const traces = parameters.map((parameter) => {
    const found = outputs.map((o) => lookup.get(`${o}\u0000${parameter}`));
    const value = found.map((r) => (r ? (r[index] ?? null) : null));
    /** @type {Record<string, unknown>} */
    const trace = { type: "bar", orientation: "h", name: parameter, y: outputs, x: value, hovertemplate: `%{y}<br>${parameter}: ${index} %{x:.3f}<extra></extra>` };
    if (index === "S1" || index === "ST") {
      const conf = found.map((r) => (r ? (r[`${index}_conf`] ?? 0) : 0));
      trace.error_x = { type: "data", array: conf, visible: true, color: "#333", thickness: 1 };
    }
    return trace;
  });
  const layout = {
    height: Math.max(260, 90 + outputs.length * (12 * parameters.length + 12)),
    barmode: "group",
    margin: { l: 230, r: 20, t: 40, b: 50 },
    xaxis: { title: { text: indexLabel }, range: index === "spearman" ? [-1, 1] : undefined, zeroline: true },
    yaxis: { automargin: true, autorange: "reversed", tickfont: { size: 10 } },
    legend: { orientation: "h", x: 0, y: 1.02, yanchor: "bottom", font: { size: 10 } },
  };
  return draw(el, traces, layout, undefined);
}
