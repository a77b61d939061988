// @ts-check
// Panel performance of a rating session (GET /api/sessions/{id}/panel): PanelCheck's plots of
// each evaluator's discrimination (F and p plots), repeatability (MSE and p × MSE plots) and
// agreement (profile plots, Tucker-1 correlation loadings, the Manhattan plot), the panel's
// mixed-model table, the flags in plain words, and the results with and without the flagged
// evaluators.

import { errorBox, fmt, h, table } from "../common/dom.js";
import { conditionLabel, plotly } from "./charts.js";
import { api, download } from "./client.js";
import { drawInBackground, painted, splitOnScreen } from "./results.js";

/**
 * One evaluator's statistics of one indicator (EvaluatorIndicatorOut).
 * @typedef {object} Stat
 * @property {number} evaluator_id
 * @property {string} name
 * @property {string} indicator
 * @property {number | null} f
 * @property {number | null} p
 * @property {number | null} f_critical_05
 * @property {number | null} f_critical_01
 * @property {number | null} mse
 * @property {number | null} mse_ratio
 * @property {number} mean
 * @property {number | null} sd
 * @property {number | null} range
 * @property {number | null} agreement
 */

/**
 * @typedef {object} AnovaRow
 * @property {string} source
 * @property {number} df
 * @property {number | null} ms
 * @property {number | null} f
 * @property {number | null} p
 * @property {string | null} denominator
 */

/**
 * The panel's mixed model of one indicator (PanelAnovaOut).
 * @typedef {object} Anova
 * @property {string} indicator
 * @property {string} method
 * @property {number} n_products
 * @property {number} n_evaluators
 * @property {number | null} n_replicates
 * @property {AnovaRow[]} rows
 * @property {Record<string, number | null>} variance_components
 * @property {number | null} product_f
 * @property {number | null} product_p
 * @property {number | null} disagreement_f
 * @property {number | null} disagreement_p
 * @property {string[]} notes
 */

/**
 * GET /api/sessions/{id}/panel, as far as the page uses it.
 * @typedef {object} Panel
 * @property {number} session_id
 * @property {string} session_name
 * @property {string[]} conditions the session's conditions
 * @property {string | null} condition
 * @property {number} replicates
 * @property {number} n_scores
 * @property {string[]} products
 * @property {string[]} indicators
 * @property {{ evaluator_id: number, name: string, flags: string[] }[]} evaluators
 * @property {Stat[]} evaluator_stats
 * @property {Anova[]} anova
 * @property {{ indicator: string, explained: number[], loadings: { evaluator_id: number, name: string, pc1: number | null, pc2: number | null }[] }[]} tucker1
 * @property {{ indicators: string[], products: string[], evaluators: { evaluator_id: number, name: string, explained: (number | null)[][] }[] }[]} manhattan
 * @property {{ indicator: string, products: string[], panel_mean: (number | null)[], evaluators: { evaluator_id: number, name: string, means: (number | null)[] }[] }[]} profiles
 * @property {{ evaluator_id: number, name: string, kind: string, text: string }[]} flags
 * @property {{ alpha: number, mse_ratio: number, min_agreement: number, share: number }} rules
 * @property {{ excluded: number[], kept: number[], product_tests: { indicator: string, f_with: number | null, p_with: number | null, f_without: number | null, p_without: number | null }[] } | null} without_flagged
 * @property {string[]} notes
 */

/** @typedef {import("./results.js").Slot} Slot */

const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf"];
const CONFIG = { displaylogo: false, responsive: true };

/** @param {number} i */
const color = (i) => COLORS[i % COLORS.length];

/**
 * Grouped bars: x the indicators, one series per evaluator, `value` of each statistic; with
 * horizontal lines `lines` ([y, label]) or per-indicator markers `marks`.
 * @param {HTMLElement} el
 * @param {Panel} panel
 * @param {{ title: string, value: (s: Stat) => number | null, yTitle: string, lines?: [number, string][], marks?: { name: string, y: (ind: string) => number | null }[], yRange?: number[] }} spec
 */
async function evaluatorBars(el, panel, spec) {
  /** @type {object[]} */
  const traces = panel.evaluators.map((e, i) => {
    const own = new Map(panel.evaluator_stats.filter((s) => s.evaluator_id === e.evaluator_id).map((s) => [s.indicator, s]));
    return {
      type: "bar",
      name: e.name,
      x: panel.indicators,
      y: panel.indicators.map((ind) => {
        const s = own.get(ind);
        return s ? spec.value(s) : null;
      }),
      marker: { color: color(i) },
      hovertemplate: `${e.name}<br>%{x}: %{y:.3g}<extra></extra>`,
    };
  });
  for (const mark of spec.marks || []) {
    traces.push({ type: "scatter", mode: "markers", name: mark.name, x: panel.indicators, y: panel.indicators.map(mark.y), marker: { symbol: "line-ew-open", size: 40, color: "#333", line: { width: 2 } } });
  }
  const layout = {
    title: { text: spec.title, font: { size: 14 } },
    barmode: "group",
    height: 340,
    margin: { l: 60, r: 10, t: 40, b: 60 },
    yaxis: { title: { text: spec.yTitle }, range: spec.yRange },
    legend: { orientation: "h", y: -0.2, font: { size: 10 } },
    shapes: (spec.lines || []).map(([y]) => ({ type: "line", xref: "paper", x0: 0, x1: 1, y0: y, y1: y, line: { dash: "dash", color: "#555", width: 1 } })),
    annotations: (spec.lines || []).map(([y, text]) => ({ xref: "paper", x: 1, y, xanchor: "right", yanchor: "bottom", text, showarrow: false, font: { size: 10 } })),
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * The median of the non-null values (the per-indicator significance line of the F plot).
 * @param {(number | null)[]} values
 */
function median(values) {
  const xs = /** @type {number[]} */ (values.filter((v) => v !== null)).sort((a, b) => a - b);
  if (!xs.length) return null;
  const mid = Math.floor(xs.length / 2);
  return xs.length % 2 ? xs[mid] : (xs[mid - 1] + xs[mid]) / 2;
}

/**
 * p (x) against MSE (y), one marker per evaluator × indicator: evaluators who discriminate and
 * repeat sit at the bottom left.
 * @param {HTMLElement} el
 * @param {Panel} panel
 */
async function pMsePlot(el, panel) {
  const traces = panel.evaluators.map((e, i) => {
    const own = panel.evaluator_stats.filter((s) => s.evaluator_id === e.evaluator_id && s.p !== null && s.mse !== null);
    return {
      type: "scatter",
      mode: "markers+text",
      name: e.name,
      x: own.map((s) => s.p),
      y: own.map((s) => s.mse),
      text: own.map((s) => s.indicator),
      textposition: "top center",
      textfont: { size: 9 },
      marker: { size: 9, color: color(i) },
      hovertemplate: `${e.name} · %{text}<br>p %{x:.3g}<br>MSE %{y:.3g}<extra></extra>`,
    };
  });
  const layout = {
    title: { text: "p × MSE: discrimination against repeatability", font: { size: 14 } },
    height: 380,
    margin: { l: 60, r: 10, t: 40, b: 60 },
    xaxis: { title: { text: "p of the evaluator's F test" }, range: [-0.02, 1.02] },
    yaxis: { title: { text: "MSE (variance between replicates)" }, rangemode: "tozero" },
    legend: { orientation: "h", y: -0.2, font: { size: 10 } },
    shapes: [{ type: "line", x0: panel.rules.alpha, x1: panel.rules.alpha, yref: "paper", y0: 0, y1: 1, line: { dash: "dash", color: "#555", width: 1 } }],
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * A chooser of the indicators of `items` and the chart of the chosen one.
 * @template {{ indicator: string }} T
 * @param {string} id
 * @param {T[]} items
 * @param {(el: HTMLElement, item: T) => Promise<unknown>} drawOne
 * @param {number} height the chart's height, reserved before it is drawn
 */
function perIndicator(id, items, drawOne, height) {
  const chart = h("div", { class: "plot", id, style: `min-height:${height}px` });
  const picker = h("select", { id: `${id}-indicator` }, items.map((t) => h("option", { value: t.indicator }, t.indicator)));
  const draw = () => {
    const item = items.find((t) => t.indicator === picker.value) || items[0];
    return item ? drawOne(chart, item) : null;
  };
  picker.addEventListener("change", draw);
  return { chart, picker, draw };
}

/**
 * @param {HTMLElement} el
 * @param {Panel["profiles"][number]} profile
 */
async function profilePlot(el, profile) {
  const x = profile.products.map((p) => p.split(" | ").map((part, i) => (i ? conditionLabel(part) : part.replace("Vehicle ", ""))).join(" · "));
  const traces = profile.evaluators.map((e, i) => ({ type: "scatter", mode: "lines+markers", name: e.name, x, y: e.means, line: { color: color(i), width: 1.2 }, marker: { size: 5 } }));
  traces.push({ type: "scatter", mode: "lines", name: "panel mean", x, y: profile.panel_mean, line: { color: "#000", width: 4 }, marker: { size: 0 } });
  const layout = {
    title: { text: `Profiles: ${profile.indicator} (products by increasing panel mean)`, font: { size: 14 } },
    height: 380,
    margin: { l: 50, r: 10, t: 40, b: 110 },
    yaxis: { title: { text: "mean over replicates" }, range: [0.8, 7.2] },
    xaxis: { tickfont: { size: 9 } },
    legend: { orientation: "h", y: -0.45, font: { size: 10 } },
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * Tucker-1 correlation loadings with the 50 % and 100 % explained-variance circles.
 * @param {HTMLElement} el
 * @param {Panel["tucker1"][number]} tucker
 */
async function tuckerPlot(el, tucker) {
  const circle = (/** @type {number} */ r) => ({ type: "circle", xref: "x", yref: "y", x0: -r, y0: -r, x1: r, y1: r, line: { color: "#999", width: 1, dash: r < 1 ? "dot" : "solid" } });
  const traces = tucker.loadings.map((l, i) => ({ type: "scatter", mode: "markers+text", name: l.name, x: [l.pc1], y: [l.pc2], text: [l.name], textposition: "top center", textfont: { size: 9 }, marker: { size: 10, color: color(i) } }));
  const pct = (/** @type {number | undefined} */ v) => (v === undefined ? "–" : `${Math.round(v * 100)} %`);
  const layout = {
    title: { text: `Tucker-1: ${tucker.indicator} (correlation loadings)`, font: { size: 14 } },
    height: 420,
    width: 460,
    margin: { l: 50, r: 10, t: 40, b: 50 },
    xaxis: { title: { text: `PC1 (${pct(tucker.explained[0])})` }, range: [-1.1, 1.1], zeroline: true },
    yaxis: { title: { text: `PC2 (${pct(tucker.explained[1])})` }, range: [-1.1, 1.1], scaleanchor: "x", zeroline: true },
    showlegend: false,
    shapes: [circle(1), circle(Math.SQRT1_2)],
  };
  return (await plotly()).newPlot(el, traces, layout, { ...CONFIG, responsive: false });
}

/**
 * The Manhattan plot of one block: evaluators × indicators, one square per cell shaded by the
 * share of the indicator's variance the evaluator's first `k` components explain (dark:
 * little, the indicator is scored unlike the evaluator's others).
 * @param {HTMLElement} el
 * @param {Panel["manhattan"][number]} block
 * @param {number} k
 */
async function manhattanPlot(el, block, k) {
  /** @type {string[]} */
  const x = [];
  /** @type {string[]} */
  const y = [];
  /** @type {(number | null)[]} */
  const z = [];
  for (const e of block.evaluators) {
    e.explained.forEach((column, j) => {
      x.push(block.indicators[j]);
      y.push(e.name);
      z.push(column[Math.min(k, column.length) - 1] ?? null);
    });
  }
  const traces = [
    {
      type: "scatter",
      mode: "markers",
      x,
      y,
      marker: { symbol: "square", size: 26, color: z, cmin: 0, cmax: 1, colorscale: "Greys", reversescale: false, showscale: true, colorbar: { title: { text: "explained" } }, line: { color: "#ccc", width: 1 } },
      hovertemplate: "%{y} · %{x}: %{marker.color:.2f}<extra></extra>",
    },
  ];
  const layout = {
    title: { text: `Manhattan: variance explained by each evaluator's first ${k} PC${k > 1 ? "s" : ""}`, font: { size: 14 } },
    height: 110 + 30 * block.evaluators.length,
    margin: { l: 90, r: 10, t: 40, b: 50 },
    xaxis: { type: "category" },
    yaxis: { type: "category", autorange: "reversed" },
    showlegend: false,
  };
  return (await plotly()).newPlot(el, traces, layout, CONFIG);
}

/**
 * @param {number | null} p
 */
function pText(p) {
  if (p === null) return "–";
  return p < 0.001 ? p.toExponential(1) : p.toFixed(3);
}

/**
 * An F statistic; the API sends an infinite F (no variation within the products) as null with
 * p = 0, shown as ∞ rather than as a missing value.
 * @param {number | null} f
 * @param {number | null} p
 */
function fText(f, p) {
  return f === null && p === 0 ? "∞" : fmt(f);
}

/** @param {Panel} panel */
function anovaTable(panel) {
  return table(
    ["Indicator", "Method", "Products", "Evaluators", "Replicates", "Vehicle F", "p", "Evaluator F", "p", "Disagreement (vehicle × evaluator) F", "p", "σ² evaluator", "σ² interaction", "σ² error"],
    panel.anova.map((a) => {
      const evaluator = a.rows.find((r) => r.source === "evaluator");
      const v = a.variance_components;
      return h(
        "tr",
        { dataset: { indicator: a.indicator } },
        h("td", {}, a.indicator),
        h("td", {}, a.method),
        h("td", { class: "num" }, a.n_products),
        h("td", { class: "num" }, a.n_evaluators),
        h("td", { class: "num" }, a.n_replicates ?? "–"),
        h("td", { class: "num product-f" }, fmt(a.product_f)),
        h("td", { class: "num product-p" }, pText(a.product_p)),
        h("td", { class: "num" }, fmt(evaluator ? evaluator.f : null)),
        h("td", { class: "num" }, pText(evaluator ? evaluator.p : null)),
        h("td", { class: "num disagreement-f" }, fmt(a.disagreement_f)),
        h("td", { class: "num" }, pText(a.disagreement_p)),
        h("td", { class: "num" }, fmt(v.evaluator, 3)),
        h("td", { class: "num" }, fmt(v["product:evaluator"], 3)),
        h("td", { class: "num" }, fmt(v.error, 3)),
      );
    }),
    { id: "panel-anova", class: "data" },
  );
}

/** @param {Panel} panel */
function statsTable(panel) {
  const flagged = new Map(panel.evaluators.map((e) => [e.evaluator_id, e.flags]));
  return table(
    ["Evaluator", "Indicator", "F", "p", "MSE", "MSE / median", "Mean", "SD", "Range", "r with others", "Tucker-1 PC1"],
    panel.evaluator_stats.map((s) =>
      h(
        "tr",
        { class: (flagged.get(s.evaluator_id) || []).length ? "outlier" : "", dataset: { evaluator: s.evaluator_id, indicator: s.indicator } },
        h("td", {}, s.name),
        h("td", {}, s.indicator),
        h("td", { class: "num" }, fmt(s.f)),
        h("td", { class: "num" }, pText(s.p)),
        h("td", { class: "num" }, fmt(s.mse, 3)),
        h("td", { class: "num" }, fmt(s.mse_ratio)),
        h("td", { class: "num" }, fmt(s.mean)),
        h("td", { class: "num" }, fmt(s.sd)),
        h("td", { class: "num" }, fmt(s.range)),
        h("td", { class: "num" }, fmt(s.agreement)),
        h("td", { class: "num" }, fmt(/** @type {Stat & { tucker1_pc1: number | null }} */ (s).tucker1_pc1)),
      ),
    ),
    { id: "panel-stats", class: "data" },
  );
}

/**
 * The flags, and the results with and without the flagged evaluators.
 * @param {number} id
 * @param {Panel} panel
 */
function flagsSection(id, panel) {
  const without = panel.without_flagged;
  const rules = panel.rules;
  return h(
    "section",
    { class: "card", id: "flags-section" },
    h("h2", {}, "Flags"),
    h("p", { class: "muted" }, `An evaluator is flagged on a criterion when they fail it in more than ${Math.round(rules.share * 100)} % of the indicators where it can be assessed: p > ${rules.alpha} (discrimination), MSE > ${rules.mse_ratio} × the panel's median (repeatability), correlation with the others' mean < ${rules.min_agreement} (agreement). Flagged evaluators' scores are kept.`),
    panel.flags.length
      ? h("ul", { id: "flags" }, panel.flags.map((f) => h("li", { class: "flag", dataset: { evaluator: f.evaluator_id, kind: f.kind } }, f.text)))
      : h("p", { id: "flags", class: "ok" }, "No evaluator is flagged."),
    without
      ? [
          h(
            "p",
            { class: "actions" },
            h("a", { href: `#/sessions/${id}/results`, id: "results-with" }, "Results with every evaluator"),
            h("a", { href: `#/sessions/${id}/results?evaluators=${without.kept.join(",")}`, id: "results-without" }, "Results without the flagged evaluators"),
          ),
          h("h3", {}, "The vehicle effect with and without the flagged evaluators"),
          table(
            ["Indicator", "F (all)", "p (all)", "F (without flagged)", "p (without flagged)"],
            without.product_tests.map((t) => h("tr", { dataset: { indicator: t.indicator } }, h("td", {}, t.indicator), h("td", { class: "num" }, fText(t.f_with, t.p_with)), h("td", { class: "num" }, pText(t.p_with)), h("td", { class: "num" }, fText(t.f_without, t.p_without)), h("td", { class: "num" }, pText(t.p_without)))),
            { id: "with-without", class: "data" },
          ),
        ]
      : null,
  );
}

/**
 * The panel-performance page of session `id`. The first view does not wait for plotly.js: the
 * header, the flags and the panel's mixed-model table come first and are shown as soon as the
 * data is here (`#main[data-ready=panel]`, performance mark `panel-ready`, once painted); the
 * charts below them are drawn once plotly.js is loaded (loaded once per page, cached under
 * its versioned URL), those on screen first (`#panel-charts[data-shown]`, mark
 * `panel-charts`), the others one per task (`[data-drawn=all]` on `#panel-charts`).
 * `#main[data-timings]` has the phases of the load.
 * @param {HTMLElement} main
 * @param {number} id
 * @param {string} [query] "condition=start_30"
 */
export async function panelPage(main, id, query = "") {
  const started = performance.now();
  const condition = new URLSearchParams(query).get("condition");
  const path = `/api/sessions/${id}/panel${condition ? `?condition=${encodeURIComponent(condition)}` : ""}`;
  /** @type {Panel} */
  const panel = await api(path); // with the session's name and conditions: one request
  const fetched = performance.now();
  const picker = h("select", { id: "panel-condition" }, h("option", { value: "" }, "every condition (products: vehicle × condition)"), panel.conditions.map((c) => h("option", { value: c }, c)));
  picker.value = condition || "";
  picker.addEventListener("change", () => {
    location.hash = `#/sessions/${id}/panel${picker.value ? `?condition=${picker.value}` : ""}`;
  });
  const message = h("span");
  const header = h(
    "section",
    { class: "card" },
    h("h1", {}, `Panel performance — ${panel.session_name}`),
    h("p", {}, h("a", { href: `#/sessions/${id}` }, "← session"), " · ", h("a", { href: `#/sessions/${id}/results` }, "results"), ` · ${panel.evaluators.length} evaluators · ${panel.replicates} replicate${panel.replicates === 1 ? "" : "s"} · ${panel.n_scores} scores`),
    h("p", {}, h("label", {}, "Products from ", picker), " ", h("button", { type: "button", onclick: () => download(`${path}${path.includes("?") ? "&" : "?"}format=csv`, `session-${id}-panel.csv`).catch((e) => message.replaceChildren(errorBox(e))) }, "CSV: per evaluator × indicator"), message),
    panel.notes.map((n) => h("p", { class: "muted note" }, n)),
  );
  if (!panel.n_scores) {
    main.replaceChildren(header);
    main.dataset.ready = "panel";
    return null;
  }
  /** @type {Slot[]} */
  const slots = [];
  const slot = (/** @type {string} */ elId, /** @type {(el: HTMLElement) => Promise<unknown>} */ draw, height = 340) => {
    // the chart's height reserved before plotly.js draws it: nothing moves when it does
    const el = h("div", { class: "plot", id: elId, style: `min-height:${height}px` });
    slots.push({ el, draw: () => draw(el) });
    return el;
  };
  const fLines = (/** @type {"f_critical_05" | "f_critical_01"} */ key) => (/** @type {string} */ ind) => median(panel.evaluator_stats.filter((s) => s.indicator === ind).map((s) => s[key]));
  const discrimination = h(
    "section",
    { class: "card", id: "discrimination-section" },
    h("h2", {}, "Discrimination: does each evaluator tell the products apart?"),
    h("p", { class: "muted" }, "One-way ANOVA of each evaluator's scores across the products, per indicator. Bars above the 5 % line (F plot), below it (p plot), discriminate."),
    slot("f-plot", (el) => evaluatorBars(el, panel, { title: "F plot", value: (s) => s.f, yTitle: "F", marks: [{ name: "F at p = 0.05", y: fLines("f_critical_05") }, { name: "F at p = 0.01", y: fLines("f_critical_01") }] })),
    slot("p-plot", (el) => evaluatorBars(el, panel, { title: "p plot", value: (s) => s.p, yTitle: "p", yRange: [0, 1], lines: [[0.05, "p = 0.05"], [0.01, "p = 0.01"]] })),
  );
  const repeatability = h(
    "section",
    { class: "card", id: "repeatability-section" },
    h("h2", {}, "Repeatability: does each evaluator give the same scores again?"),
    slot("mse-plot", (el) => evaluatorBars(el, panel, { title: "MSE plot (variance between replicates)", value: (s) => s.mse, yTitle: "MSE" })),
    slot("p-mse-plot", (el) => pMsePlot(el, panel), 380),
  );
  const profile = perIndicator("profile-plot", panel.profiles, profilePlot, 380);
  const tucker = perIndicator("tucker-plot", panel.tucker1, tuckerPlot, 420);
  slots.push({ el: profile.chart, draw: profile.draw }, { el: tucker.chart, draw: tucker.draw });
  const manhattanEl = h("div", { class: "plot", id: "manhattan-plot" });
  const blockPicker = h("select", { id: "manhattan-block" }, panel.manhattan.map((b, i) => h("option", { value: String(i) }, b.indicators.join(", "))));
  const pcs = h("input", { type: "number", id: "manhattan-pcs", min: 1, max: 6, value: 1, size: 3 });
  const drawManhattan = () => {
    const block = panel.manhattan[Number(blockPicker.value) || 0];
    return block ? manhattanPlot(manhattanEl, block, Math.max(1, Number(pcs.value) || 1)) : null;
  };
  blockPicker.addEventListener("change", drawManhattan);
  pcs.addEventListener("change", drawManhattan);
  if (panel.manhattan.length) slots.push({ el: manhattanEl, draw: drawManhattan });
  const agreement = h(
    "section",
    { class: "card", id: "agreement-section" },
    h("h2", {}, "Agreement with the panel"),
    h("p", {}, h("label", {}, "Profile of ", profile.picker)),
    profile.chart,
    h("p", {}, h("label", {}, "Tucker-1 of ", tucker.picker), h("span", { class: "muted" }, " Evaluators near the outer circle agree with the panel's main dimension; inside the dotted circle (50 % explained) is noise or disagreement.")),
    tucker.chart,
    panel.manhattan.length ? h("p", {}, h("label", {}, "Manhattan of ", blockPicker), " ", h("label", {}, "components ", pcs)) : h("p", { class: "muted" }, "No Manhattan plot: it needs two indicators scored on three products of one set."),
    manhattanEl,
  );
  const charts = h("div", { id: "panel-charts" }, discrimination, repeatability, agreement);
  // the tables first: the flags and the panel as a whole, then the charts
  main.replaceChildren(
    header,
    flagsSection(id, panel),
    h("section", { class: "card", id: "anova-section" }, h("h2", {}, "The panel as a whole: mixed-model ANOVA per indicator"), h("p", { class: "muted" }, "Vehicle (product) fixed, evaluator and vehicle × evaluator random, replicates as error. The vehicle F test asks whether the panel tells the products apart; the interaction is the panel's disagreement."), h("div", { class: "scroll" }, anovaTable(panel))),
    charts,
    h("section", { class: "card" }, h("details", {}, h("summary", {}, "Per evaluator and indicator: discrimination, repeatability, scale use, agreement"), h("div", { class: "scroll" }, statsTable(panel)))),
  );
  const built = performance.now();
  await painted();
  const shown = performance.now();
  performance.mark("panel-ready");
  main.dataset.ready = "panel";
  /** @param {Record<string, number>} more */
  const timings = (more) => {
    main.dataset.timings = JSON.stringify({
      navigation_to_script_ms: Math.round(started),
      fetch_ms: Math.round(fetched - started),
      build_ms: Math.round(built - fetched),
      paint_ms: Math.round(shown - built),
      ...more,
    });
  };
  timings({});
  try {
    await plotly();
    const plotlyReady = performance.now();
    const [first, rest] = splitOnScreen(slots);
    for (const s of first) await s.draw();
    await painted();
    performance.mark("panel-charts");
    timings({ plotly_wait_ms: Math.round(plotlyReady - shown), charts_draw_and_paint_ms: Math.round(performance.now() - plotlyReady), charts_on_screen: first.length });
    charts.dataset.shown = "true";
    let cancelled = false;
    drawInBackground(rest, () => cancelled)
      .then((all) => {
        if (all) charts.dataset.drawn = "all";
      })
      .catch((error) => charts.append(errorBox(error)));
    return () => {
      cancelled = true;
    };
  } catch (error) {
    charts.prepend(errorBox(error));
    charts.dataset.shown = "error";
    return null;
  }
}
