// @ts-check
// Plotly figures of the results: the paper's grouped bars, objective-vs-subjective scatter,
// and the recorded-drive traces of a replay. Plotly is the global of /api/assets/plotly.min.js,
// downloaded with the page and run on the first plotly() (a page that draws charts at once
// calls it first thing, so plotly.js is parsed while its data is fetched).

/** @typedef {NonNullable<Window["Plotly"]>} Plotly */

/**
 * One paper figure (Figs. 11–21) of the analysis: per (condition, indicator) on the x axis,
 * one series per vehicle variant.
 * @typedef {object} Figure
 * @property {number} number
 * @property {string} title
 * @property {string[]} x_conditions
 * @property {string[]} x_indicators
 * @property {FigureSeries[]} series
 */

/**
 * @typedef {object} FigureSeries
 * @property {number} session_variant_id
 * @property {string} label
 * @property {string} variant
 * @property {(number | null)[]} mean
 * @property {(number | null)[]} sd
 * @property {(number | null)[]} ci_low
 * @property {(number | null)[]} ci_high
 * @property {number[]} n
 * @property {(number | null)[]} paper_mean
 */

/**
 * One transfer term of the objective-vs-subjective analysis: its points, curves and refit.
 * @typedef {object} Term
 * @property {string} key
 * @property {string} metric
 * @property {string} unit
 * @property {{ label: string, condition: string, n: number, x: number, y: number }[]} points
 * @property {{ rho: number | null, p: number | null, n: number }} spearman
 * @property {{ x: number[], y: number[] } | null} curve
 * @property {{ x: number[], y: number[] } | null} refit_curve
 * @property {{ id: number, points: number, rmse: number } | null} refit
 */

/**
 * A recorded drive's downsampled signals (TraceOut.signals), SI units.
 * @typedef {Record<string, (number | null)[]> & { time_s: number[] }} Signals
 */

/**
 * A replay signal: its name, axis label, unit, the series of a trace and the unit scale.
 * @typedef {{ key: string, label: string, unit: string, from: (s: Signals) => (number | null)[] | undefined, scale: number }} ReplaySignal
 */

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2"];
const SCALE_LABELS = ["Severe", "Very poor", "Poor", "Fair", "Good", "Very good", "Excellent"];
const CONFIG = { displaylogo: false, responsive: true };
const REFERENCE_LABEL = "Reference";
const REFERENCE_COLOR = "#868e96";

/** @type {Promise<Plotly> | null} */
let plotlyLoaded = null;

/**
 * plotly.js, loaded once per page: the page's own `#plotly-js` script (the report), or, where
 * the page only preloads it (`<link rel=preload id=plotly-js>`, the dashboard), a script of
 * the preloaded, versioned URL added on the first call, so that plotly.js runs when a chart
 * is first drawn and never holds back the page before.
 * @returns {Promise<Plotly>}
 */
function loadPlotly() {
  return new Promise((resolve, reject) => {
    if (window.Plotly) return resolve(window.Plotly);
    const declared = document.getElementById("plotly-js");
    if (!declared) return reject(new Error("the page has no plotly.js script"));
    let script = declared;
    if (declared instanceof HTMLLinkElement) {
      script = document.createElement("script");
      /** @type {HTMLScriptElement} */ (script).src = declared.href;
      /** @type {HTMLScriptElement} */ (script).async = true;
    }
    script.addEventListener("load", () => resolve(/** @type {Plotly} */ (window.Plotly)));
    script.addEventListener("error", () => reject(new Error("plotly.js did not load (/api/assets/plotly.min.js)")));
    if (script !== declared) document.head.append(script);
  });
}

/** plotly.js, once loaded (started on the first call). */
export function plotly() {
  if (!plotlyLoaded) plotlyLoaded = loadPlotly();
  return plotlyLoaded;
}

/**
 * A condition id as an axis label: "accel_sudden_30_at_40" -> "sudden 30 at 40".
 * @param {string} id
 */
export function conditionLabel(id) {
  return id.replace(/^accel_/, "").replaceAll("_", " ");
}

/** @typedef {"bootstrap" | "t"} CiMethod */

/** @type {Record<CiMethod, string>} */
const CI_NAMES = { bootstrap: "bootstrap percentile CI", t: "Student's t CI" };

/**
 * "95 % bootstrap percentile CI": the interval the error bars show.
 * @param {number} confidence
 * @param {CiMethod} method
 */
export function ciLabel(confidence, method) {
  return `${Math.round(confidence * 100)} % ${CI_NAMES[method] || `${method} CI`}`;
}

/**
 * One of the paper's Figs. 11–21: grouped bars of the panel mean per (condition, indicator),
 * one bar per vehicle variant, CI error bars (which interval is said under the title), n
 * inside each bar, the 1–7 axis with the line at 4 (the reference vehicle) and the paper
 * panel's average (first eight complete raters) as highlighted diamonds on the bars.
 * @param {HTMLElement} el
 * @param {Figure} figure
 * @param {{ confidence?: number, ciMethod?: CiMethod, reference?: number, height?: number }} [options]
 */
export async function paperFigure(el, figure, { confidence = 0.95, ciMethod = "bootstrap", reference = 4, height = 380 } = {}) {
  const interval = ciLabel(confidence, ciMethod);
  const x = [figure.x_conditions.map(conditionLabel), figure.x_indicators];
  /** @type {object[]} */
  const traces = [];
  figure.series.forEach((series, i) => {
    // a session's scored reference vehicle: grey, beside each vehicle
    const color = series.label === REFERENCE_LABEL ? REFERENCE_COLOR : COLORS[i % COLORS.length];
    const group = `v${series.session_variant_id}`;
    traces.push({
      type: "bar",
      name: `${series.label} · ${series.variant}`,
      x,
      y: series.mean,
      offsetgroup: group,
      marker: { color, opacity: 0.75 },
      error_y: {
        type: "data",
        symmetric: false,
        array: series.mean.map((m, k) => (m === null || series.ci_high[k] === null ? 0 : series.ci_high[k] - m)),
        arrayminus: series.mean.map((m, k) => (m === null || series.ci_low[k] === null ? 0 : m - series.ci_low[k])),
        color: "#333",
        thickness: 1.2,
        width: 3,
      },
      text: series.n.map((n) => `n=${n}`),
      textposition: "inside",
      insidetextanchor: "start",
      textfont: { size: 9, color: "#fff" },
      customdata: series.mean.map((m, k) => [series.ci_low[k], series.ci_high[k], series.n[k], series.sd[k]]),
      hovertemplate:
        "%{x}<br>mean %{y:.2f}<br>" +
        `${interval} [%{customdata[0]:.2f}, %{customdata[1]:.2f}]` +
        "<br>n %{customdata[2]}, SD %{customdata[3]:.2f}<extra>%{fullData.name}</extra>",
    });
    traces.push({
      type: "scatter",
      mode: "markers",
      name: `${series.label} · paper panel (first 8 complete)`,
      x,
      y: series.paper_mean,
      offsetgroup: group,
      marker: { symbol: "diamond", size: 9, color: "#ffd400", line: { color, width: 2 } },
      hovertemplate: "%{x}<br>paper panel mean %{y:.2f}<extra></extra>",
    });
  });
  const layout = {
    title: { text: `Fig. ${figure.number}. ${figure.title}<br><sup>bars: panel mean with ${interval}</sup>`, font: { size: 14 } },
    barmode: "group",
    scattermode: "group",
    height,
    margin: { l: 70, r: 10, t: 56, b: 90 },
    yaxis: {
      range: [1, 7.3],
      tickvals: [1, 2, 3, 4, 5, 6, 7],
      ticktext: SCALE_LABELS.map((label, i) => `${i + 1} ${label}`),
      title: { text: "panel mean score" },
      zeroline: false,
    },
    xaxis: { tickfont: { size: 10 } },
    legend: { orientation: "h", y: -0.28, font: { size: 10 } },
    shapes: [
      { type: "line", xref: "paper", x0: 0, x1: 1, y0: reference, y1: reference, line: { dash: "dash", color: "#555", width: 1.5 } },
    ],
    annotations: [
      { xref: "paper", x: 1, y: reference, yanchor: "bottom", xanchor: "right", text: `${reference} = reference vehicle`, showarrow: false, font: { size: 10, color: "#555" } },
    ],
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * Objective metric (x) against the panel mean (y) per variant × condition, with the current
 * and the refitted transfer functions (predicted score vs metric).
 * @param {HTMLElement} el
 * @param {Term} term
 * @param {{ height?: number }} [options]
 */
export async function objectiveScatter(el, term, { height = 360 } = {}) {
  /** @type {Map<string, Term["points"]>} */
  const byLabel = new Map();
  for (const point of term.points) {
    const points = byLabel.get(point.label) || [];
    points.push(point);
    byLabel.set(point.label, points);
  }
  /** @type {object[]} */
  const traces = [...byLabel.entries()].map(([label, points], i) => ({
    type: "scatter",
    mode: "markers",
    name: label,
    x: points.map((p) => p.x),
    y: points.map((p) => p.y),
    text: points.map((p) => `${p.condition} (n=${p.n})`),
    marker: { size: 9, color: COLORS[i % COLORS.length] },
    hovertemplate: "%{text}<br>metric %{x:.3g}<br>panel mean %{y:.2f}<extra>%{fullData.name}</extra>",
  }));
  if (term.curve) {
    traces.push({ type: "scatter", mode: "lines", name: "transfer function (packaged)", x: term.curve.x, y: term.curve.y, line: { color: "#777", dash: "dot" } });
  }
  if (term.refit_curve && term.refit) {
    traces.push({ type: "scatter", mode: "lines", name: `refit #${term.refit.id} (this panel)`, x: term.refit_curve.x, y: term.refit_curve.y, line: { color: "#e6550d", width: 2 } });
  }
  const rho = term.spearman.rho === null ? "–" : term.spearman.rho.toFixed(2);
  const layout = {
    title: { text: `${term.key} — Spearman ρ = ${rho} (n = ${term.spearman.n})`, font: { size: 13 } },
    height,
    margin: { l: 60, r: 10, t: 40, b: 50 },
    xaxis: { title: { text: `${term.metric} [${term.unit}]` } },
    yaxis: { range: [1, 7.2], title: { text: "panel mean / predicted score" }, tickvals: [1, 2, 3, 4, 5, 6, 7] },
    legend: { orientation: "h", y: -0.2, font: { size: 10 } },
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * The replay signals: name, unit, converter from the stored SI trace; a trace has the state of
 * its vehicle's powertrain only (engine speed and gear: a conventional car's).
 * @type {ReplaySignal[]}
 */
export const REPLAY_SIGNALS = [
  { key: "speed", label: "speed [km/h]", unit: "km/h", from: (s) => s.speed_mps, scale: 3.6 },
  { key: "accel", label: "acceleration [m/s²]", unit: "m/s²", from: (s) => s.accel_mps2, scale: 1 },
  { key: "jerk", label: "jerk [m/s³]", unit: "m/s³", from: (s) => s.jerk_mps3, scale: 1 },
  { key: "pitch", label: "pitch [deg] (+ nose up)", unit: "deg", from: (s) => s.pitch_rad, scale: 180 / Math.PI },
  { key: "rpm", label: "engine speed [rpm]", unit: "rpm", from: (s) => s.engine_speed_radps, scale: 30 / Math.PI },
  { key: "gear", label: "gear", unit: "", from: (s) => s.gear, scale: 1 },
  { key: "throttle", label: "throttle [%]", unit: "%", from: (s) => s.throttle, scale: 100 },
  { key: "brake", label: "brake [%]", unit: "%", from: (s) => s.brake, scale: 100 },
];

/**
 * Stacked charts of a recorded drive sharing the time axis; returns the converted series.
 * @param {HTMLElement} el
 * @param {Signals} signals
 * @param {{ height?: number }} [options]
 * @returns {Promise<(ReplaySignal & { y: (number | null)[] })[]>}
 */
export async function traceCharts(el, signals, { height = 620 } = {}) {
  const t = signals.time_s;
  const series = REPLAY_SIGNALS.flatMap((s) => {
    const values = s.from(signals); // signals the trace does not have are left out
    return values ? [{ ...s, y: values.map((v) => (v === null ? null : v * s.scale)) }] : [];
  });
  const rows = series.filter((s) => s.key !== "brake");
  const axisOf = (/** @type {typeof series[number]} */ s) => (s.key === "brake" ? rows.findIndex((r) => r.key === "throttle") + 1 : rows.indexOf(s) + 1);
  const traces = series.map((s) => ({
    type: "scatter",
    mode: "lines",
    name: s.label,
    x: t,
    y: s.y,
    xaxis: "x",
    yaxis: axisOf(s) === 1 ? "y" : `y${axisOf(s)}`,
    line: { width: 1.4 },
  }));
  /** @type {Record<string, unknown>} */
  const layout = {
    height,
    margin: { l: 60, r: 10, t: 10, b: 40 },
    grid: { rows: rows.length, columns: 1, shared_xaxes: true, pattern: "coupled" },
    showlegend: true,
    legend: { orientation: "h", y: -0.08 },
    xaxis: { title: { text: "time [s]" } },
    shapes: [{ type: "line", xref: "x", yref: "paper", x0: t[0], x1: t[0], y0: 0, y1: 1, line: { color: "#d62728", width: 1.5 } }],
  };
  rows.forEach((s, i) => {
    layout[i === 0 ? "yaxis" : `yaxis${i + 1}`] = { title: { text: s.key === "throttle" ? "pedals [%]" : s.label, font: { size: 10 } } };
  });
  await (await plotly()).newPlot(el, traces, layout, CONFIG);
  return series;
}

/**
 * Move the replay cursor to time `time_s`.
 * @param {HTMLElement} el
 * @param {number} time_s
 */
export async function moveCursor(el, time_s) {
  return (await plotly()).relayout(el, { "shapes[0].x0": time_s, "shapes[0].x1": time_s });
}
