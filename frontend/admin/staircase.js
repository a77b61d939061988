// @ts-check
// The result of a staircase session (GET /api/sessions/{id}/staircase): each evaluator's track
// (the comparison's difference from the standard per pair, right and wrong answers, the
// reversals), the psychometric fits with the JND and the point of subjective equality and
// their confidence intervals, per evaluator and for the panel pooled.

import { fmt, h, table } from "../common/dom.js";
import { plotly } from "./charts.js";
import { api } from "./client.js";

/** @typedef {{ value: number, se: number, ci_low: number | null, ci_high: number | null }} Estimate Fieller's interval; null: open on that side */

/**
 * @typedef {object} Fit
 * @property {string} link
 * @property {number} intercept
 * @property {number} slope
 * @property {number} n_trials
 * @property {Estimate} pse
 * @property {Estimate} jnd
 * @property {Estimate} x75
 */

/**
 * @typedef {object} Track
 * @property {number} evaluator_id
 * @property {string} name
 * @property {{ pair: number, level: number, value: number, difference: number, correct: boolean | null }[]} pairs
 * @property {number} answered
 * @property {boolean} finished
 * @property {number[]} reversal_levels
 * @property {number | null} threshold_difference
 * @property {Fit | null} fit
 * @property {string | null} fit_error
 */

/**
 * @typedef {object} Staircase
 * @property {string} parameter
 * @property {number} standard
 * @property {number} comparison
 * @property {string} more
 * @property {string} question
 * @property {number} target
 * @property {Track[]} evaluators
 * @property {Fit | null} panel_fit
 * @property {string | null} panel_fit_error
 * @property {string[]} notes
 */

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f"];

/** @param {Estimate | undefined} e */
function estimate(e) {
  if (!e) return "–";
  const low = e.ci_low === null ? "(−∞" : `[${fmt(e.ci_low, 4)}`;
  const high = e.ci_high === null ? "∞)" : `${fmt(e.ci_high, 4)}]`;
  return `${fmt(e.value, 4)} ${low}, ${high}`;
}

/**
 * Each evaluator's track: the difference per pair, filled markers for right answers.
 * @param {HTMLElement} el
 * @param {Staircase} data
 */
async function tracksPlot(el, data) {
  const traces = data.evaluators.map((t, i) => {
    const answered = t.pairs.filter((p) => p.correct !== null);
    return {
      type: "scatter",
      mode: "lines+markers",
      name: t.name,
      x: answered.map((p) => p.pair),
      y: answered.map((p) => p.difference),
      line: { color: COLORS[i % COLORS.length], width: 1 },
      marker: { color: COLORS[i % COLORS.length], size: 7, symbol: answered.map((p) => (p.correct ? "circle" : "circle-open")) },
      hovertemplate: "pair %{x}: difference %{y:.4g}<extra>%{fullData.name}</extra>",
    };
  });
  const layout = {
    title: { text: "Tracks (filled: right answer, open: wrong)", font: { size: 14 } },
    height: 360,
    margin: { l: 70, r: 10, t: 40, b: 50 },
    xaxis: { title: { text: "pair" } },
    yaxis: { title: { text: `|${data.parameter} − standard|` }, rangemode: "tozero" },
    legend: { orientation: "h", y: -0.2 },
  };
  return (await plotly()).newPlot(el, traces, layout, { displaylogo: false, responsive: true });
}

/**
 * The panel's fitted psychometric function over the pooled proportions right per difference.
 * @param {HTMLElement} el
 * @param {Staircase} data
 */
async function fitPlot(el, data) {
  const fit = data.panel_fit;
  /** @type {Map<number, [number, number]>} */
  const counts = new Map();
  for (const t of data.evaluators) {
    for (const p of t.pairs) {
      if (p.correct === null) continue;
      const key = Math.round(p.difference * 1e9) / 1e9;
      const [right, all] = counts.get(key) || [0, 0];
      counts.set(key, [right + (p.correct ? 1 : 0), all + 1]);
    }
  }
  const xs = [...counts.keys()].sort((a, b) => a - b);
  /** @type {object[]} */
  const traces = [
    {
      type: "scatter",
      mode: "markers",
      name: "proportion right",
      x: xs,
      y: xs.map((x) => { const c = /** @type {[number, number]} */ (counts.get(x)); return c[0] / c[1]; }),
      marker: { size: xs.map((x) => 4 + 2 * Math.sqrt(/** @type {[number, number]} */ (counts.get(x))[1])), color: "#555" },
      text: xs.map((x) => `n=${/** @type {[number, number]} */ (counts.get(x))[1]}`),
      hovertemplate: "difference %{x:.4g}: %{y:.2f} (%{text})<extra></extra>",
    },
  ];
  if (fit && xs.length) {
    const top = xs[xs.length - 1];
    const grid = Array.from({ length: 101 }, (_, i) => (top * i) / 100);
    const cdf = (/** @type {number} */ z) => (fit.link === "logit" ? 1 / (1 + Math.exp(-z)) : 0.5 * (1 + erf(z / Math.SQRT2)));
    traces.push({ type: "scatter", mode: "lines", name: `${fit.link} fit`, x: grid, y: grid.map((x) => cdf(fit.intercept + fit.slope * x)), line: { color: "#d62728", width: 2 } });
  }
  const layout = {
    title: { text: "Panel: psychometric function", font: { size: 14 } },
    height: 360,
    margin: { l: 60, r: 10, t: 40, b: 50 },
    xaxis: { title: { text: "difference from the standard" }, rangemode: "tozero" },
    yaxis: { title: { text: "P(right)" }, range: [0, 1.05] },
    shapes: fit ? [{ type: "line", x0: fit.x75.value, x1: fit.x75.value, yref: "paper", y0: 0, y1: 1, line: { dash: "dot", color: "#d62728" } }] : [],
  };
  return (await plotly()).newPlot(el, traces, layout, { displaylogo: false, responsive: true });
}

/**
 * The error function (Abramowitz and Stegun 7.1.26, |error| < 1.5e-7), for the probit curve.
 * @param {number} x
 */
function erf(x) {
  const sign = x < 0 ? -1 : 1;
  const t = 1 / (1 + 0.3275911 * Math.abs(x));
  const y = 1 - ((((1.061405429 * t - 1.453152027) * t + 1.421413741) * t - 0.284496736) * t + 0.254829592) * t * Math.exp(-x * x);
  return sign * y;
}

/**
 * The staircase result page of session `id`.
 * @param {HTMLElement} main
 * @param {number} id
 */
export async function staircasePage(main, id) {
  /** @type {[Staircase, { name: string }]} */
  const [data, session] = await Promise.all([api(`/api/sessions/${id}/staircase`), api(`/api/sessions/${id}`)]);
  const rows = [...data.evaluators.map((t) => ({ name: t.name, t })), { name: "panel (pooled)", t: null }];
  const tracks = h("div", { class: "plot", id: "staircase-tracks" });
  const curve = h("div", { class: "plot", id: "staircase-fit" });
  main.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h1", {}, `Staircase — ${session.name}`),
      h("p", {}, h("a", { href: `#/sessions/${id}` }, "← session"), " · ", h("a", { href: `#/sessions/${id}/progress` }, "progress")),
      h("p", {}, `${data.parameter}: standard ${data.standard}, comparison up to ${data.comparison}; the right answer is the ${data.more}. Question: `, h("em", {}, data.question)),
      h("div", { class: "scroll" },
        table(
          ["Evaluator", "Pairs answered", "Finished", "Threshold (reversals)", "JND [95 % CI]", "PSE [95 % CI]", `x${Math.round(data.target * 100)} [95 % CI]`, "Note"],
          rows.map(({ name, t }) => {
            const fit = t ? t.fit : data.panel_fit;
            const error = t ? t.fit_error : data.panel_fit_error;
            return h(
              "tr",
              { dataset: { evaluator: t ? t.evaluator_id : "panel" } },
              h("td", {}, name),
              h("td", { class: "num" }, t ? t.answered : data.evaluators.reduce((n, x) => n + x.answered, 0)),
              h("td", {}, t ? (t.finished ? "yes" : "no") : "–"),
              h("td", { class: "num" }, t ? fmt(t.threshold_difference, 4) : "–"),
              h("td", { class: "num jnd" }, estimate(fit?.jnd)),
              h("td", { class: "num pse" }, estimate(fit?.pse)),
              h("td", { class: "num" }, estimate(fit?.x75)),
              h("td", { class: "muted" }, error || ""),
            );
          }),
          { id: "staircase-table", class: "data" },
        ),
      ),
      data.notes.map((n) => h("p", { class: "muted note" }, n)),
    ),
    h("section", { class: "card" }, tracks, curve),
  );
  await tracksPlot(tracks, data);
  await fitPlot(curve, data);
  return null;
}
