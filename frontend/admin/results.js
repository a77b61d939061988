// @ts-check
// Results of a session: the paper's figures, the per-indicator table with objective metrics,
// agreement with rater-vs-rest flags, objective vs subjective with refits, and exports.
// The figure and table builders are shared with the printable report (report.js).

import { ci, errorBox, fmt, h, table } from "../common/dom.js";
import { ciLabel, objectiveScatter, paperFigure, plotly } from "./charts.js";
import { api, download } from "./client.js";

/** @typedef {import("./charts.js").Figure} Figure */
/** @typedef {import("./charts.js").Term} Term */
/** @typedef {import("./charts.js").CiMethod} CiMethod */

/**
 * The evaluators a set of statistics uses, and who was left out why (EvaluatorSelection).
 * @typedef {object} Selection
 * @property {"all" | "request" | "rule"} chosen_by
 * @property {number[]} evaluator_ids
 * @property {{ evaluator_id: number, name: string, reason: string }[]} left_out
 * @property {string} rule
 */

/**
 * One evaluator of the session (RosterEntry).
 * @typedef {{ evaluator_id: number, name: string, position: number, scored: number, experience_years: number | null, gender: string | null }} RosterEntry
 */

/**
 * The paper figures of a session with the scale they are drawn on.
 * @typedef {object} Figures
 * @property {Figure[]} figures
 * @property {number} confidence
 * @property {CiMethod} ci_method
 * @property {string} ci_description
 * @property {number} reference_score
 * @property {{ note: string, names: string[] }} paper_panel
 * @property {Selection} selection
 */

/**
 * One objective metric of an indicator row: the recorded drives' mean and the headless run's.
 * @typedef {object} ObjectiveMetric
 * @property {string} metric
 * @property {string} unit
 * @property {number | null} drives_mean
 * @property {number} drives_n
 * @property {number | null} headless
 * @property {number | null} run_id
 */

/**
 * Statistics of one variant × condition × indicator with the paper panel's mean.
 * @typedef {object} IndicatorRow
 * @property {number} session_variant_id
 * @property {string} label
 * @property {string} condition
 * @property {string} indicator
 * @property {number | null} mean
 * @property {number | null} sd
 * @property {number} n
 * @property {number | null} ci_low
 * @property {number | null} ci_high
 * @property {number | null} minimum
 * @property {number | null} maximum
 * @property {number | null} paper_mean
 * @property {boolean} complete
 * @property {ObjectiveMetric[]} objective
 */

/** @typedef {{ value: number | null, ci_low: number | null, ci_high: number | null }} Icc */

/**
 * Agreement of one category (or overall).
 * @typedef {object} AgreementStats
 * @property {Icc | null} icc_average
 * @property {Icc | null} icc_single
 * @property {{ w: number, p: number } | null} kendall_w
 * @property {number | null} alpha_ordinal
 * @property {number} items_complete
 * @property {number} items_total
 * @property {number} alpha_pairable_items
 */

/**
 * The panel's agreement, each rater against the rest, and the missing-score policy.
 * @typedef {object} Agreement
 * @property {number} confidence
 * @property {number} threshold
 * @property {(AgreementStats & { category: string })[]} categories
 * @property {AgreementStats} overall
 * @property {{ evaluator_id: number, name: string, scored: number, rho: number | null, n: number, p: number | null, outlier: boolean }[]} raters
 * @property {Record<string, string>} missing
 * @property {Selection} selection
 */

/** @typedef {{ source: "drives" | "headless", terms: Term[] }} Objective */

/**
 * GET /api/sessions/{id}/analysis.
 * @typedef {object} Analysis
 * @property {string} name
 * @property {string} status
 * @property {number} evaluators
 * @property {CiMethod} ci_method
 * @property {boolean} include_nonconforming the drives off their condition are counted
 * @property {number} nonconforming_drives stored drives that did not follow their condition
 * @property {RosterEntry[]} roster
 * @property {{ text: string, evaluators: number }} panel
 * @property {IndicatorRow[]} indicators
 * @property {Figures} figures
 * @property {Agreement} agreement
 * @property {Objective} objective
 * @property {{ session_variant_id: number, label: string, variant: string } | null} [reference]
 *   the session's reference vehicle (null: none)
 * @property {boolean} [score_reference] the reference is scored (its bars are in the figures)
 */

/**
 * One objective metric of a vehicle × condition beside the reference's (ReferenceMetricRow).
 * @typedef {object} ReferenceRow
 * @property {string} label
 * @property {string} variant
 * @property {string} condition
 * @property {string} metric
 * @property {string} unit
 * @property {number | null} vehicle
 * @property {number} vehicle_n
 * @property {number | null} reference
 * @property {number} reference_n
 * @property {number | null} difference
 * @property {number | null} ratio
 */

/**
 * A chart's element and what draws it.
 * @typedef {{ el: HTMLElement, draw: () => Promise<unknown> | null }} Slot
 */

/** @typedef {{ height?: number, confidence?: number, reference?: number }} FigureOptions */

/**
 * What the results page was asked for: `evaluators` (ids, or null for the default choice),
 * the interval `ci` (null: the API's default) and whether the drives that did not follow their
 * condition count (`nonconforming`), from the route's query.
 * @typedef {{ evaluators: number[] | null, ci: CiMethod | null, nonconforming: boolean }} Choice
 */

/**
 * The choice in a route's query ("evaluators=1,2&ci=t&include_nonconforming=true"); unknown
 * parts are ignored.
 * @param {string} query
 * @returns {Choice}
 */
export function parseChoice(query) {
  const params = new URLSearchParams(query);
  const ids = (params.get("evaluators") || "").split(",").filter((x) => /^\d+$/.test(x)).map(Number);
  const ci = params.get("ci");
  return {
    evaluators: ids.length ? ids : null,
    ci: ci === "t" || ci === "bootstrap" ? ci : null,
    nonconforming: params.get("include_nonconforming") === "true",
  };
}

/**
 * The query of `choice` with `extra` parameters ("" when nothing is asked for).
 * @param {Choice} choice
 * @param {{ ci?: boolean, extra?: Record<string, string> }} [options] ci: include the interval
 */
export function choiceQuery(choice, { ci = true, extra = {} } = {}) {
  const params = new URLSearchParams(extra);
  if (choice.evaluators) params.set("evaluators", choice.evaluators.join(","));
  if (ci && choice.ci) params.set("ci", choice.ci);
  if (choice.nonconforming) params.set("include_nonconforming", "true");
  const text = params.toString().replaceAll("%2C", ",");
  return text ? `?${text}` : "";
}

/** @param {Element} el */
function onScreen(el) {
  const box = el.getBoundingClientRect();
  return box.top < window.innerHeight && box.bottom > 0;
}

/**
 * Resolves once the browser has painted what is in the DOM now (the task after the next
 * animation frame); in a hidden tab, which paints nothing, after a plain task.
 * @returns {Promise<void>}
 */
export function painted() {
  return new Promise((resolve) => {
    if (document.visibilityState === "hidden") setTimeout(resolve, 0);
    else requestAnimationFrame(() => setTimeout(resolve, 0));
  });
}

/**
 * One chart slot per paper figure of `figures`, appended to `container`: `{ el, draw }`,
 * `draw()` draws the figure into `el` (a plotly promise).
 * @param {HTMLElement} container
 * @param {Figures} figures
 * @param {FigureOptions} [options]
 * @returns {Slot[]}
 */
export function figureSlots(container, figures, options = {}) {
  const height = options.height || 380;
  return figures.figures.map((figure) => {
    const el = h("div", { class: "plot figure", id: `fig-${figure.number}`, style: `min-height:${height}px`, dataset: { figure: figure.number } });
    container.append(el);
    return { el, draw: () => paperFigure(el, figure, { confidence: figures.confidence, ciMethod: figures.ci_method, reference: figures.reference_score, height, ...options }) };
  });
}

/**
 * Draw every paper figure of `figures` into `container`, then mark it `data-drawn="all"`.
 * @param {HTMLElement} container
 * @param {Figures} figures
 * @param {FigureOptions} [options]
 */
export async function renderFigures(container, figures, options = {}) {
  for (const slot of figureSlots(container, figures, options)) await slot.draw();
  container.dataset.drawn = "all";
}

/**
 * The charts of `slots` ({ el, draw }) with an element on screen, and the others.
 * @param {Slot[]} slots
 */
export function splitOnScreen(slots) {
  const first = slots.filter((s) => onScreen(s.el));
  return [first, slots.filter((s) => !first.includes(s))];
}

/** Draw `slots` one per task (each after a paint, so the page stays responsive); false if
 * `cancelled()` or a chart's element left the page before all were drawn.
 * @param {Slot[]} slots
 * @param {() => boolean} [cancelled]
 */
export async function drawInBackground(slots, cancelled = () => false) {
  for (const slot of slots) {
    await painted();
    if (cancelled() || !slot.el.isConnected) return false;
    await slot.draw();
  }
  return true;
}

/** @param {ObjectiveMetric[]} objective */
function objectiveCell(objective) {
  if (!objective.length) return "–";
  return objective.map((o) =>
    h(
      "div",
      { class: "metric", dataset: { metric: o.metric } },
      h("code", {}, o.metric),
      ` [${o.unit}]: `,
      h("span", { class: "drives" }, fmt(o.drives_mean, 3)),
      h("span", { class: "muted" }, ` (${o.drives_n} drives)`),
      " | ",
      h("span", { class: "headless" }, fmt(o.headless, 3)),
      o.run_id ? h("span", { class: "muted" }, ` (run ${o.run_id})`) : null,
    ),
  );
}

/**
 * The per-indicator table: mean, SD, n, CI, min/max, paper panel mean, objective metrics.
 * @param {IndicatorRow[]} rows
 * @param {{ objective?: boolean, ciHeader?: string }} [options] ciHeader: which interval
 */
export function indicatorTable(rows, { objective = true, ciHeader = "95 % CI" } = {}) {
  const headers = ["Vehicle", "Condition", "Indicator", "Mean", "SD", "n", ciHeader, "Min", "Max", "Paper panel"];
  if (objective) headers.push("Objective metric: recorded drives | headless run");
  return table(
    headers,
    rows.map((r) =>
      h(
        "tr",
        { class: r.complete ? "" : "incomplete", dataset: { variant: r.session_variant_id, condition: r.condition, indicator: r.indicator } },
        h("td", {}, r.label),
        h("td", {}, r.condition),
        h("td", {}, r.indicator),
        h("td", { class: "num mean" }, fmt(r.mean)),
        h("td", { class: "num sd" }, fmt(r.sd)),
        h("td", { class: "num n" }, r.n),
        h("td", { class: "num ci" }, ci(r.ci_low, r.ci_high)),
        h("td", { class: "num" }, fmt(r.minimum, 0)),
        h("td", { class: "num" }, fmt(r.maximum, 0)),
        h("td", { class: "num paper" }, fmt(r.paper_mean)),
        objective ? h("td", { class: "objective" }, objectiveCell(r.objective)) : null,
      ),
    ),
    { id: "indicators", class: "data" },
  );
}

/** @param {Icc | null} icc */
function iccText(icc) {
  return icc ? `${fmt(icc.value, 3)} ${ci(icc.ci_low, icc.ci_high, 3)}` : "–";
}

/**
 * Agreement per category and overall.
 * @param {Agreement} agreement
 */
export function agreementTable(agreement) {
  /** @param {string} name @param {AgreementStats} a */
  const row = (name, a) =>
    h(
      "tr",
      { dataset: { category: name } },
      h("td", {}, name),
      h("td", { class: "num icc-k" }, iccText(a.icc_average)),
      h("td", { class: "num icc-1" }, iccText(a.icc_single)),
      h("td", { class: "num kendall" }, a.kendall_w ? `${fmt(a.kendall_w.w, 3)} (p ${a.kendall_w.p.toExponential(1)})` : "–"),
      h("td", { class: "num alpha" }, fmt(a.alpha_ordinal, 3)),
      h("td", { class: "num" }, `${a.items_complete}/${a.items_total}`),
      h("td", { class: "num" }, a.alpha_pairable_items),
    );
  const pct = Math.round(agreement.confidence * 100);
  return table(
    ["Category", `ICC(2,k) [${pct} % CI]`, `ICC(2,1) [${pct} % CI]`, "Kendall's W", "Krippendorff's α (ordinal)", "Complete items", "Pairable items"],
    [...agreement.categories.map((c) => row(c.category, c)), row("all", agreement.overall)],
    { id: "agreement", class: "data" },
  );
}

/**
 * Each rater's correlation with the rest; raters below the threshold are flagged.
 * @param {Agreement} agreement
 */
export function ratersTable(agreement) {
  return table(
    ["Evaluator", "Scores", "ρ with rest (Spearman)", "Items", "p", "Flag"],
    agreement.raters.map((r) =>
      h(
        "tr",
        { class: r.outlier ? "outlier" : "", dataset: { evaluator: r.evaluator_id } },
        h("td", {}, r.name),
        h("td", { class: "num" }, r.scored),
        h("td", { class: "num rho" }, fmt(r.rho, 3)),
        h("td", { class: "num" }, r.n),
        h("td", { class: "num" }, r.p === null ? "–" : r.p.toExponential(1)),
        h("td", { class: "flag" }, r.outlier ? `possible outlier (ρ < ${agreement.threshold})` : r.rho === null ? "not computable" : ""),
      ),
    ),
    { id: "raters", class: "data" },
  );
}

/**
 * How missing scores are handled, as stated to the reader.
 * @param {Agreement} agreement
 */
export function missingNote(agreement) {
  return h(
    "ul",
    { class: "missing-policy", id: "missing-policy" },
    Object.entries(agreement.missing).map(([k, text]) => h("li", {}, h("strong", {}, k.replaceAll("_", "-")), ": ", text)),
  );
}

/**
 * Which evaluators a set of statistics uses and who was left out why.
 * @param {Selection} selection
 * @param {string} what "the means", "the agreement"
 * @param {number} total evaluators in the session
 */
export function selectionNote(selection, what, total) {
  const how = { all: "every evaluator", request: "the evaluators chosen", rule: "the largest complete subset" }[selection.chosen_by];
  return h(
    "div",
    { class: "selection", dataset: { for: what.replace(/^the /, ""), chosenBy: selection.chosen_by } },
    h("p", {}, `${what[0].toUpperCase()}${what.slice(1)} ${what.endsWith("s") ? "use" : "uses"} ${selection.evaluator_ids.length} of ${total} evaluators: ${how}`, selection.chosen_by === "rule" ? h("span", { class: "muted" }, ` (${selection.rule})`) : null, selection.left_out.length ? ". Left out:" : "."),
    selection.left_out.length
      ? h(
          "ul",
          { class: "left-out" },
          selection.left_out.map((x) => h("li", { dataset: { evaluator: x.evaluator_id } }, h("strong", {}, x.name), ` — ${x.reason}`)),
        )
      : null,
  );
}

/**
 * The evaluators and the interval the page's statistics use, with a chooser of both.
 * @param {number} sessionId
 * @param {Analysis} analysis
 * @param {Choice} choice
 */
function panelSection(sessionId, analysis, choice) {
  const used = new Set(analysis.figures.selection.evaluator_ids);
  const boxes = analysis.roster.map((r) => h("input", { type: "checkbox", name: "evaluator", value: String(r.evaluator_id), checked: used.has(r.evaluator_id) }));
  const method = h("select", { id: "ci-method" }, h("option", { value: "bootstrap" }, "bootstrap percentile (within 1–7)"), h("option", { value: "t" }, "Student's t"));
  method.value = analysis.ci_method;
  const message = h("div");
  const go = (/** @type {Choice} */ next) => {
    location.hash = `#/sessions/${sessionId}/results${choiceQuery(next)}`;
  };
  const apply = () => {
    const ids = boxes.filter((b) => b.checked).map((b) => Number(b.value));
    if (!ids.length) {
      message.replaceChildren(errorBox(new Error("Choose at least one evaluator.")));
      return;
    }
    go({ evaluators: ids, ci: /** @type {CiMethod} */ (method.value), nonconforming: choice.nonconforming });
  };
  const nonconforming = h("input", { type: "checkbox", id: "include-nonconforming", checked: analysis.include_nonconforming });
  nonconforming.addEventListener("change", () => go({ ...choice, nonconforming: nonconforming.checked }));
  const off = analysis.nonconforming_drives;
  return h(
    "section",
    { class: "card", id: "panel-section" },
    h("h2", {}, "Panel and intervals"),
    h("p", { id: "panel-text" }, "Evaluators behind the means: ", h("strong", {}, analysis.panel.text), "."),
    h("p", { id: "ci-note" }, `Error bars and CI columns: ${ciLabel(analysis.figures.confidence, analysis.ci_method)} — ${analysis.figures.ci_description}.`),
    h(
      "p",
      { id: "nonconforming-note" },
      h("label", {}, nonconforming, ` Count the drives that did not follow their condition (${off} stored), with the scores given for them`),
      h("span", { class: "muted" }, analysis.include_nonconforming ? " — counted in every statistic on this page." : off ? " — left out of every statistic on this page." : " — none so far."),
    ),
    selectionNote(analysis.figures.selection, "the means", analysis.evaluators),
    selectionNote(analysis.agreement.selection, "the agreement", analysis.evaluators),
    h(
      "details",
      { id: "panel-chooser", open: choice.evaluators !== null },
      h("summary", {}, "Choose the evaluators and the interval"),
      h(
        "fieldset",
        {},
        h("legend", {}, "Evaluators every statistic uses"),
        analysis.roster.map((r, i) => h("label", { class: "evaluator", dataset: { evaluator: r.evaluator_id } }, boxes[i], ` ${r.name} `, h("span", { class: "muted" }, `(${r.scored} scores)`))),
      ),
      h("label", {}, "Interval ", method),
      " ",
      h("button", { type: "button", id: "panel-apply", onclick: apply }, "Apply"),
      " ",
      h("button", { type: "button", id: "panel-default", class: "secondary", onclick: () => go({ evaluators: null, ci: /** @type {CiMethod} */ (method.value), nonconforming: choice.nonconforming }) }, "Default choice"),
      h("p", { class: "muted small" }, "Default: every evaluator for the means; for the agreement the largest complete subset (as stated above). A choice applies to every statistic on this page."),
      message,
    ),
  );
}

/**
 * @param {number} sessionId
 * @param {Analysis} analysis
 * @param {Choice} choice
 */
function agreementSection(sessionId, analysis, choice) {
  const holder = h("div");
  const threshold = h("input", { type: "number", step: 0.05, min: -1, max: 1, value: analysis.agreement.threshold, id: "threshold" });
  const render = (/** @type {Agreement} */ agreement) =>
    holder.replaceChildren(
      selectionNote(agreement.selection, "the agreement", analysis.evaluators),
      agreementTable(agreement),
      h("h3", {}, "Each evaluator against the rest of the panel"),
      h("p", {}, "Flagged evaluators are shown, never dropped: every statistic above includes them."),
      ratersTable(agreement),
      h("h3", {}, "Missing scores"),
      missingNote(agreement),
    );
  threshold.addEventListener("change", async () => {
    try {
      render(await api(`/api/sessions/${sessionId}/analysis/agreement${choiceQuery(choice, { ci: false, extra: { threshold: threshold.value } })}`));
    } catch (error) {
      holder.prepend(errorBox(error));
    }
  });
  render(analysis.agreement);
  return h("section", { class: "card", id: "agreement-section" }, h("h2", {}, "Agreement"), h("label", {}, "Outlier threshold (ρ) ", threshold), holder);
}

/**
 * @param {number} sessionId
 * @param {Objective} initial
 * @param {Choice} choice
 */
function objectiveSection(sessionId, initial, choice) {
  const source = h("select", { id: "source" }, h("option", { value: "drives" }, "recorded drives"), h("option", { value: "headless" }, "headless run"));
  source.value = initial.source;
  const picker = h("select", { id: "term" });
  const chart = h("div", { class: "plot", id: "scatter" });
  const list = h("div");
  const message = h("div");
  let data = initial;

  const draw = () => {
    const term = data.terms.find((t) => t.key === picker.value) || data.terms[0];
    if (term) return objectiveScatter(chart, term);
    return null;
  };
  const refit = async (/** @type {string} */ key) => {
    message.replaceChildren();
    try {
      /** @type {Record<string, unknown>} */
      const body = { key, source: data.source };
      if (choice.evaluators) body.evaluators = choice.evaluators;
      const stored = await api(`/api/sessions/${sessionId}/analysis/refits`, { method: "POST", body });
      message.append(h("p", { class: "ok" }, `Stored refit #${stored.id} of ${key} (n = ${stored.points}, RMSE ${fmt(stored.rmse, 3)}); predict with it on the Vehicle variants page (headless matrix run) or with POST /api/predictions {"refits": [${stored.id}]}.`));
      await load(key);
    } catch (error) {
      message.append(errorBox(error));
    }
  };
  const renderList = () => {
    list.replaceChildren(
      table(
        ["Term", "Points", "Spearman ρ", "p", "Stored refit", ""],
        data.terms.map((t) =>
          h(
            "tr",
            { dataset: { key: t.key } },
            h("td", {}, h("a", { href: "#", onclick: (/** @type {MouseEvent} */ e) => { e.preventDefault(); picker.value = t.key; draw(); } }, t.key)),
            h("td", { class: "num" }, t.points.length),
            h("td", { class: "num rho" }, fmt(t.spearman.rho, 3)),
            h("td", { class: "num" }, t.spearman.p === null ? "–" : fmt(t.spearman.p, 3)),
            h("td", {}, t.refit ? `#${t.refit.id}, n = ${t.refit.points}, RMSE ${fmt(t.refit.rmse, 3)}` : "–"),
            h("td", {}, h("button", { type: "button", disabled: t.points.length < 3, onclick: () => refit(t.key) }, "Refit")),
          ),
        ),
        { id: "objective", class: "data" },
      ),
    );
  };
  /** @param {string} [keep] the term to keep chosen */
  const fill = (keep) => {
    picker.replaceChildren(...data.terms.map((t) => h("option", { value: t.key }, `${t.key} (${t.points.length})`)));
    const withPoints = data.terms.find((t) => t.points.length);
    picker.value = keep || (withPoints ? withPoints.key : data.terms[0]?.key || "");
    renderList();
  };
  /** @param {string} [keep] the term to keep chosen */
  const load = async (keep) => {
    data = await api(`/api/sessions/${sessionId}/analysis/objective${choiceQuery(choice, { ci: false, extra: { source: source.value } })}`);
    fill(keep);
    await draw();
  };
  source.addEventListener("change", () => load(picker.value).catch((e) => message.append(errorBox(e))));
  picker.addEventListener("change", draw);
  const section = h(
    "section",
    { class: "card", id: "objective-section" },
    h("h2", {}, "Objective vs subjective"),
    h("p", {}, "Each point is one vehicle × condition: its objective metric against the panel's mean score. Refit fits the predicted-score transfer function to this panel and stores it."),
    h("p", {}, h("label", {}, "Metric from ", source), " ", h("label", {}, "Term ", picker)),
    chart,
    message,
    list,
  );
  fill();
  return { section, chart, draw };
}

/**
 * Each vehicle's objective metrics against the reference vehicle's, per condition: the values,
 * vehicle − reference and vehicle / reference (GET …/analysis/reference), from the recorded
 * drives or the headless runs.
 * @param {number} sessionId
 * @param {NonNullable<Analysis["reference"]>} reference
 */
function referenceSection(sessionId, reference) {
  const source = h("select", { id: "reference-source" }, h("option", { value: "drives" }, "recorded drives"), h("option", { value: "headless" }, "headless runs"));
  const holder = h("div", { class: "scroll" });
  const message = h("span");
  // the metrics are every recorded drive's: the evaluators chosen for the scores do not apply
  const path = (/** @type {Record<string, string>} */ extra) => `/api/sessions/${sessionId}/analysis/reference?${new URLSearchParams({ source: source.value, ...extra })}`;
  const load = async () => {
    /** @type {ReferenceRow[]} */
    const rows = await api(path({}));
    holder.replaceChildren(
      rows.length
        ? table(
            ["Condition", "Vehicle", "Metric", "Unit", "Vehicle", reference.label, "Δ = vehicle − reference", "Ratio vehicle / reference"],
            rows.map((r) =>
              h(
                "tr",
                { dataset: { condition: r.condition, metric: r.metric, label: r.label } },
                h("td", {}, r.condition),
                h("td", {}, `${r.label} · ${r.variant}`),
                h("td", {}, h("code", {}, r.metric)),
                h("td", {}, r.unit),
                h("td", { class: "num vehicle", title: `n = ${r.vehicle_n}` }, fmt(r.vehicle, 3)),
                h("td", { class: "num reference", title: `n = ${r.reference_n}` }, fmt(r.reference, 3)),
                h("td", { class: "num difference" }, r.difference === null ? "–" : `${r.difference > 0 ? "+" : ""}${fmt(r.difference, 3)}`),
                h("td", { class: "num ratio" }, fmt(r.ratio, 3)),
              ),
            ),
            { id: "reference-table", class: "data" },
          )
        : h("p", { id: "reference-none" }, source.value === "drives" ? "No recorded drives with metrics yet." : "No done headless runs of these vehicles yet."),
    );
  };
  const reload = () => load().catch((e) => holder.replaceChildren(errorBox(e)));
  source.addEventListener("change", reload);
  reload();
  return h(
    "section",
    { class: "card", id: "reference-section" },
    h("h2", {}, `Against the reference (${reference.variant})`),
    h("p", {}, "Per condition, each vehicle's objective metrics beside the reference vehicle's: the mean over the recorded drives (or the newest headless run), the difference and the ratio."),
    h(
      "p",
      {},
      h("label", {}, "Metrics from ", source),
      " ",
      h("button", { type: "button", id: "reference-csv", onclick: () => download(path({ format: "csv" }), `session-${sessionId}-reference.csv`).catch((e) => message.replaceChildren(errorBox(e))) }, "CSV"),
      message,
    ),
    holder,
  );
}

/**
 * @param {number} sessionId
 * @param {Choice} choice
 */
function exportSection(sessionId, choice) {
  const files = [
    ["Raw scores", `/api/sessions/${sessionId}/scores?format=csv`, `session-${sessionId}-scores.csv`],
    ["Aggregates", `/api/sessions/${sessionId}/results${choiceQuery(choice, { extra: { format: "csv" } })}`, `session-${sessionId}-results.csv`],
    ["Per-indicator table with metrics", `/api/sessions/${sessionId}/analysis/indicators${choiceQuery(choice, { extra: { format: "csv" } })}`, `session-${sessionId}-indicators.csv`],
    ["Objective metrics", `/api/sessions/${sessionId}/analysis/metrics?format=csv${choice.nonconforming ? "&include_nonconforming=true" : ""}`, `session-${sessionId}-metrics.csv`],
  ];
  const message = h("span");
  return h(
    "section",
    { class: "card", id: "export" },
    h("h2", {}, "Export"),
    h(
      "p",
      { class: "actions" },
      files.map(([label, path, name]) => h("button", { type: "button", onclick: () => download(path, name).catch((e) => message.replaceChildren(errorBox(e))) }, `CSV: ${label}`)),
      h("a", { href: `/static/admin-report.html${choiceQuery(choice, { extra: { session: String(sessionId) } })}`, id: "report-link" }, "Printable report (PDF)"),
    ),
    message,
  );
}

/**
 * @param {number} id
 * @param {Analysis} analysis
 * @param {ReturnType<typeof objectiveSection>} objective
 * @param {Choice} choice
 */
function detailSections(id, analysis, objective, choice) {
  const ciHeader = ciLabel(analysis.figures.confidence, analysis.ci_method);
  return [
    h("section", { class: "card" }, h("h2", {}, "Per indicator"), h("div", { class: "scroll" }, indicatorTable(analysis.indicators, { ciHeader }))),
    ...(analysis.reference ? [referenceSection(id, analysis.reference)] : []),
    agreementSection(id, analysis, choice),
    objective.section,
    exportSection(id, choice),
  ];
}

/**
 * The results page of session `id`. What is on screen first: the header and the paper
 * figures in view are drawn, then `#main[data-ready=results]` (performance mark
 * `results-ready`) once painted. Then the sections below the figures are built and the other
 * charts drawn one per task; `.figures[data-drawn=all]` (mark `results-drawn`) when every
 * chart is. Returns a cleanup that stops the background work when the page is left.
 * `query` ("evaluators=1,2&ci=t") chooses the evaluators and the interval (parseChoice).
 * @param {HTMLElement} main
 * @param {number} id
 * @param {string} [query]
 */
export async function resultsPage(main, id, query = "") {
  const started = performance.now();
  // plotly.js runs while the data is fetched: the first view has charts (a failure is shown
  // where the charts are awaited below)
  plotly().catch(() => {});
  const choice = parseChoice(query);
  /** @type {Analysis} */
  const analysis = await api(`/api/sessions/${id}/analysis${choiceQuery(choice)}`);
  const fetched = performance.now();
  const complete = analysis.indicators.every((r) => r.complete);
  const figures = h("div", { class: "figures" });
  const details = h("div", { id: "details" });
  main.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h1", {}, `Results — ${analysis.name}`),
      h(
        "p",
        {},
        h("a", { href: `#/sessions/${id}` }, "← session"),
        " · ",
        h("a", { href: `#/sessions/${id}/progress` }, "progress"),
        " · ",
        h("a", { href: `#/sessions/${id}/replay` }, "trial replay"),
        " · ",
        h("a", { href: `#/sessions/${id}/panel` }, "panel performance"),
        ` · ${analysis.evaluators} evaluators · status ${analysis.status} · ${complete ? "all cells complete" : "some cells incomplete (n shown per bar)"}`,
      ),
      h("p", { class: "muted", id: "paper-note" }, analysis.figures.paper_panel.note, analysis.figures.paper_panel.names.length ? `: ${analysis.figures.paper_panel.names.join(", ")}` : ""),
    ),
    panelSection(id, analysis, choice),
    h("section", { class: "card", id: "figures" }, h("h2", {}, "Panel means (paper Figs. 11–21)"), figures),
    details,
  );
  const slots = figureSlots(figures, analysis.figures);
  let objective = null;
  const buildDetails = () => {
    objective = objectiveSection(id, analysis.objective, choice);
    details.replaceChildren(...detailSections(id, analysis, objective, choice));
    slots.push({ el: objective.chart, draw: objective.draw });
  };
  // the sections below the figures only count for the first view if they reach into it
  if (details.getBoundingClientRect().top < window.innerHeight) buildDetails();
  const built = performance.now();
  let plotlyReady = built;
  let rest = null;
  try {
    await plotly();
    plotlyReady = performance.now();
    const [first] = splitOnScreen(slots);
    for (const slot of first) await slot.draw();
    await painted();
    rest = { first };
  } catch (error) {
    figures.append(errorBox(error));
  }
  const ready = performance.now();
  performance.mark("results-ready");
  main.dataset.renderedMs = String(Math.round(ready - started));
  main.dataset.timings = JSON.stringify({
    navigation_to_script_ms: Math.round(started),
    fetch_ms: Math.round(fetched - started),
    build_ms: Math.round(built - fetched),
    plotly_wait_ms: Math.round(plotlyReady - built),
    draw_and_paint_ms: Math.round(ready - plotlyReady),
    charts_on_screen: rest ? rest.first.length : 0,
  });
  main.dataset.ready = "results";
  if (!objective) buildDetails();
  if (!rest) return null;
  let cancelled = false;
  const others = slots.filter((s) => !rest.first.includes(s));
  drawInBackground(others, () => cancelled)
    .then((all) => {
      if (!all) return;
      performance.mark("results-drawn");
      figures.dataset.drawn = "all";
    })
    .catch((error) => figures.append(errorBox(error)));
  return () => {
    cancelled = true;
  };
}
