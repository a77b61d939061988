// @ts-check
// Vehicle variants: presets and variants, a variant form over the preset's parameter tree
// (units, ranges, the API's 422 errors inline), side-by-side compare, headless matrix runs
// over chosen conditions with their predicted scores (also with stored panel refits of the
// transfer functions), the run history and two runs' predicted scores side by side.

import { ApiError } from "../common/api.js";
import { clear, errorBox, fmt, h, table } from "../common/dom.js";
import { api } from "./client.js";
import { conditionPicker } from "./sessions.js";

/** @typedef {import("./sessions.js").Matrix} Matrix */
/** @typedef {import("../common/api.js").FieldError} FieldError */

/**
 * A preset or stored variant (VehicleSummary); presets are named by their name, variants by id.
 * @typedef {object} Vehicle
 * @property {number | string} id
 * @property {"preset" | "variant"} kind
 * @property {string} name
 * @property {string} preset
 * @property {"fcv" | "conventional"} powertrain which parameter sections it has
 * @property {string} description
 * @property {Record<string, unknown>} overrides
 */

/**
 * One dotted parameter path of a vehicle (ParameterRow); an exclusive bound is not allowed
 * itself.
 * @typedef {{ path: string, value: unknown, unit: string, description: string, minimum: number | null, maximum: number | null, minimum_exclusive: boolean, maximum_exclusive: boolean, integer: boolean }} ParameterRow
 */

/** @typedef {Vehicle & { parameters: ParameterRow[] }} VehicleDetail */

/**
 * A transfer function (sim_core.ratings.TransferFunction as JSON).
 * @typedef {object} Transfer
 * @property {"logistic" | "piecewise"} kind
 * @property {number} [midpoint]
 * @property {number} [scale]
 * @property {[number, number][]} points
 * @property {string} better
 * @property {string} metric
 */

/**
 * A stored refit of one transfer term to a session's panel means.
 * @typedef {object} Refit
 * @property {number} id
 * @property {string} key category.indicator.metric
 * @property {string | null} session_name
 * @property {"drives" | "headless"} source
 * @property {string} created_at
 * @property {number} points
 * @property {number} rmse
 */

/**
 * A headless matrix run (RunOut); `results.results` when done.
 * @typedef {object} Run
 * @property {number} id
 * @property {"queued" | "running" | "done" | "failed"} status
 * @property {number} progress
 * @property {string} vehicle
 * @property {string | null} error
 * @property {{ name: string } | null} [reference] the vehicle its predicted scores are anchored to
 * @property {{ results: { condition: string, metrics: Record<string, unknown>, predicted_scores: Record<string, number | null>, predicted_scores_absolute?: Record<string, number | null> }[] } | null} results
 */

/**
 * A run of the history, without results (RunSummary).
 * @typedef {object} RunSummary
 * @property {number} id
 * @property {Run["status"]} status
 * @property {number} progress
 * @property {string} vehicle
 * @property {string | null} [reference] the vehicle its predicted scores are anchored to
 * @property {number} condition_count
 * @property {string | null} error
 * @property {string} created_at
 * @property {string | null} finished_at
 */

/**
 * Two runs' predicted scores side by side (GET /api/runs/compare).
 * @typedef {object} RunComparison
 * @property {RunSummary} a
 * @property {RunSummary} b
 * @property {{ condition: string, indicator: string, a: number | null, b: number | null, delta: number | null }[]} rows
 */

/**
 * A run's predicted scores with stored refits (GET /api/runs/{id}/predictions).
 * @typedef {object} Prediction
 * @property {{ refit: Refit, category: string, indicator: string, metric: string, packaged: Transfer, refitted: Transfer }[]} transfers
 * @property {{ condition: string, category: string, packaged: Record<string, number | null>, refitted: Record<string, number | null> }[]} results
 */

const POLL_MS = 500;

/** @param {unknown} value */
function valueText(value) {
  if (value === null || value === undefined) return "";
  return typeof value === "object" ? JSON.stringify(value) : String(value);
}

/**
 * `text` as a value of the type of `original`.
 * @param {string} text
 * @param {unknown} original
 */
function parseValue(text, original) {
  if (typeof original === "number") return Number(text);
  if (typeof original === "string") return text;
  return JSON.parse(text);
}

/**
 * The allowed range as the validator checks it: "(10, 1000000]" is greater than 10 and at
 * most 1000000; a round bracket excludes its bound, a square one includes it.
 * @param {ParameterRow} row
 */
function rangeText(row) {
  if (row.minimum === null && row.maximum === null) return "";
  const left = row.minimum === null || row.minimum_exclusive ? "(" : "[";
  const right = row.maximum === null || row.maximum_exclusive ? ")" : "]";
  return `${left}${row.minimum ?? "−∞"}, ${row.maximum ?? "∞"}${right}`;
}

/**
 * The range in words: "greater than 10 and at most 1000000".
 * @param {ParameterRow} row
 */
function rangeWords(row) {
  const parts = [];
  if (row.minimum !== null) parts.push(`${row.minimum_exclusive ? "greater than" : "at least"} ${row.minimum}`);
  if (row.maximum !== null) parts.push(`${row.maximum_exclusive ? "less than" : "at most"} ${row.maximum}`);
  return parts.join(" and ");
}

/** A powertrain in words, with the parameter sections it has. */
const POWERTRAIN_TEXT = {
  fcv: "fuel cell vehicle (reducer, motor, fuel cell, battery, DC/DC, VCU)",
  conventional: "conventional vehicle (engine, torque converter, automatic transmission)",
};

/** The section of a powertrain's tree shown open (the one a variant is most often about). */
const OPEN_SECTION = { fcv: "vcu", conventional: "transmission" };

/**
 * The parameter tree of `detail` as grouped inputs (its powertrain's sections only, as the API
 * lists them); `read()` gives the changed overrides.
 * @param {VehicleDetail} detail
 */
function parameterForm(detail) {
  /** @type {Map<string, { input: HTMLInputElement, error: HTMLElement, row: ParameterRow }>} */
  const inputs = new Map();
  /** @type {Map<string, ParameterRow[]>} */
  const sections = new Map();
  for (const row of detail.parameters) {
    const [section] = row.path.includes(".") ? row.path.split(".") : ["(general)"];
    const rows = sections.get(section) || [];
    rows.push(row);
    sections.set(section, rows);
  }
  const groups = [...sections.entries()].map(([section, rows]) =>
    h(
      "details",
      { class: "param-section", open: section === OPEN_SECTION[detail.powertrain], dataset: { section } },
      h("summary", {}, `${section} (${rows.length})`),
      h(
        "table",
        { class: "params" },
        h(
          "tbody",
          {},
          rows.map((row) => {
            const editable = row.path.includes(".");
            const input = h("input", {
              name: row.path,
              value: valueText(row.value),
              type: typeof row.value === "number" ? "number" : "text",
              step: row.integer ? "1" : "any",
              min: row.minimum ?? undefined,
              max: row.maximum ?? undefined,
              disabled: !editable,
              size: typeof row.value === "number" ? 12 : 40,
            });
            const error = h("div", { class: "field-error", dataset: { for: row.path } });
            inputs.set(row.path, { input, error, row });
            return h(
              "tr",
              { dataset: { path: row.path } },
              h("td", { title: row.description }, h("code", {}, row.path)),
              h("td", {}, input, error),
              h("td", { class: "unit" }, row.unit),
              h("td", { class: "muted range", title: rangeWords(row) }, rangeText(row)),
              h("td", { class: "muted" }, row.description),
            );
          }),
        ),
      ),
    ),
  );
  const read = () => {
    /** @type {Record<string, unknown>} */
    const overrides = {};
    for (const [path, { input, row, error }] of inputs) {
      if (input.disabled || input.value === valueText(row.value)) continue;
      try {
        overrides[path] = parseValue(input.value, row.value);
      } catch {
        error.textContent = "not valid JSON";
        throw new Error(`${path}: not valid JSON`);
      }
      if (row.integer && !Number.isInteger(overrides[path])) {
        error.textContent = "a whole number";
        throw new Error(`${path}: give a whole number, got ${input.value}`);
      }
    }
    return overrides;
  };
  /**
   * Show the 422 field errors beside their inputs; returns those of no input.
   * @param {FieldError[]} errors
   */
  const showErrors = (errors) => {
    for (const { error } of inputs.values()) error.textContent = "";
    const unmatched = [];
    for (const e of errors) {
      const path = e.field.replace(/^overrides\./, "");
      const target = inputs.get(path);
      if (target) {
        target.error.textContent = e.message;
        const details = target.input.closest("details");
        if (details) details.open = true;
      } else unmatched.push(e);
    }
    return unmatched;
  };
  const heading = h("p", { class: "powertrain", dataset: { powertrain: detail.powertrain } }, h("strong", {}, "Powertrain: "), POWERTRAIN_TEXT[detail.powertrain] || detail.powertrain);
  return { element: h("div", {}, heading, groups), read, showErrors };
}

/** The preset a new variant starts from unless the admin picks another. */
const DEFAULT_PRESET = "fcv_midsize";

/**
 * @param {Vehicle[]} presets
 * @param {() => void} onCreated
 */
async function variantForm(presets, onCreated) {
  const preset = h("select", { name: "preset" }, presets.map((p) => h("option", { value: p.name }, p.name)));
  // the studio's vehicle under study is the fuel cell car; presets are listed by name
  if (presets.some((p) => p.name === DEFAULT_PRESET)) preset.value = DEFAULT_PRESET;
  const name = h("input", { name: "name", required: true, size: 30, placeholder: "e.g. slow anti-jerk" });
  const description = h("input", { name: "description", size: 50 });
  const treeHolder = h("div");
  const messages = h("div");
  /** @type {ReturnType<typeof parameterForm>} set before the form is shown */
  let tree;
  const loadTree = async () => {
    tree = parameterForm(await api(`/api/vehicles/${encodeURIComponent(preset.value)}`));
    treeHolder.replaceChildren(tree.element);
  };
  preset.addEventListener("change", loadTree);
  await loadTree();
  const form = h(
    "form",
    { class: "card", id: "variant-form", novalidate: true },
    h("h2", {}, "New variant"),
    h("p", {}, "Change the values to override; only changed parameters are stored. SI units as shown. Ranges: a square bracket includes its bound, a round one excludes it ((10, 1000] is greater than 10 and at most 1000)."),
    h("label", {}, "Preset ", preset),
    h("label", {}, "Name ", name),
    h("label", {}, "Description ", description),
    treeHolder,
    messages,
    h("button", { type: "submit" }, "Create variant"),
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clear(messages);
    try {
      const body = { name: name.value, preset: preset.value, description: description.value, overrides: tree.read() };
      await api("/api/vehicles", { method: "POST", body });
      onCreated();
    } catch (error) {
      const rest = error instanceof ApiError ? tree.showErrors(error.errors) : [];
      messages.append(errorBox(error));
      for (const e of rest) messages.append(h("div", { class: "field-error" }, `${e.field}: ${e.message}`));
    }
  });
  return form;
}

/** A parameter the vehicle's powertrain does not have. */
const ABSENT = "—";

/** @param {Vehicle[]} vehicles */
function compareSection(vehicles) {
  const pick = (/** @type {string} */ id) => h("select", { id }, vehicles.map((v) => h("option", { value: String(v.id) }, `${v.name} (${v.kind})`)));
  const a = pick("compare-a");
  const b = pick("compare-b");
  if (vehicles.length > 1) b.selectedIndex = vehicles.length - 1;
  const only = h("input", { type: "checkbox", checked: true, id: "compare-only" });
  const out = h("div", { class: "scroll" });
  const run = async () => {
    try {
      /** @type {VehicleDetail[]} */
      const [left, right] = await Promise.all([a.value, b.value].map((id) => api(`/api/vehicles/${encodeURIComponent(id)}`)));
      // every path of either vehicle: a section the other's powertrain does not have is "—"
      const leftOf = new Map(left.parameters.map((r) => [r.path, r]));
      const rightOf = new Map(right.parameters.map((r) => [r.path, r]));
      const paths = [...left.parameters, ...right.parameters.filter((r) => !leftOf.has(r.path))];
      const shown = (/** @type {ParameterRow | undefined} */ r) => (r ? valueText(r.value) : ABSENT);
      const rows = paths
        .map((r) => ({ path: r.path, unit: r.unit, a: shown(leftOf.get(r.path)), b: shown(rightOf.get(r.path)) }))
        .filter((r) => !only.checked || r.a !== r.b);
      out.replaceChildren(
        table(
          ["Parameter", left.name, right.name, "Unit"],
          rows.map((r) => h("tr", { class: r.a !== r.b ? "differs" : "", dataset: { path: r.path } }, h("td", {}, h("code", {}, r.path)), h("td", { class: "num a" }, r.a), h("td", { class: "num b" }, r.b), h("td", {}, r.unit))),
          { id: "compare", class: "data" },
        ),
        rows.length ? "" : h("p", {}, "No differences."),
      );
    } catch (error) {
      out.replaceChildren(errorBox(error));
    }
  };
  return h(
    "section",
    { class: "card" },
    h("h2", {}, "Compare two vehicles"),
    h("p", {}, a, " vs ", b, " ", h("label", {}, only, " differences only"), " ", h("button", { type: "button", id: "compare-run", onclick: run }, "Compare")),
    out,
  );
}

/**
 * What a run's predicted scores are: "anchored to X" (4 = X) or the packaged, absolute ones.
 * @param {string | null | undefined} reference
 */
function scoresKind(reference) {
  return reference ? `anchored to ${reference} (4 = ${reference})` : "packaged transfer functions";
}

/** @param {Run} run a done run */
function runResults(run) {
  const results = run.results?.results || [];
  const anchor = run.reference ? run.reference.name : null;
  return table(
    ["Condition", "Metrics", `Predicted scores (1–7), ${scoresKind(anchor)}`],
    results.map((r) =>
      h(
        "tr",
        { dataset: { condition: r.condition } },
        h("td", {}, r.condition),
        h(
          "td",
          { class: "small" },
          Object.entries(r.metrics)
            .filter(([, v]) => typeof v === "number")
            .map(([k, v]) => h("div", { class: "metric", dataset: { metric: k } }, h("code", {}, k), " ", h("span", { class: "value" }, fmt(/** @type {number} */ (v), 3)))),
        ),
        h(
          "td",
          {},
          Object.entries(r.predicted_scores).map(([k, v]) =>
            h(
              "div",
              { class: "predicted", dataset: { indicator: k } },
              `${k}: `,
              h("span", { class: "value" }, fmt(v, 1)),
              anchor && r.predicted_scores_absolute ? h("span", { class: "muted small absolute" }, ` (absolute ${fmt(r.predicted_scores_absolute[k], 1)})`) : "",
            ),
          ),
        ),
      ),
    ),
    { id: "run-results", class: "data", dataset: anchor ? { anchored: anchor } : {} },
  );
}

/**
 * "2025-03-01 14:05 UTC" of an ISO timestamp.
 * @param {string | null} iso
 */
function when(iso) {
  return iso ? `${iso.replace("T", " ").slice(0, 16)} UTC` : "–";
}

/**
 * A transfer function in one line.
 * @param {Transfer} t
 */
function transferText(t) {
  const shape =
    t.kind === "logistic"
      ? `logistic, score 4 at ${fmt(t.midpoint, 3)}, scale ${fmt(t.scale, 3)}`
      : `piecewise linear ${t.points.map(([x, y]) => `(${fmt(x, 3)} → ${fmt(y, 2)})`).join(" ")}`;
  return `${shape}; ${t.better} ${t.metric} is better`;
}

/** @param {Refit} refit */
function refitLabel(refit) {
  const session = refit.session_name ? `session “${refit.session_name}”` : "a deleted session";
  const source = refit.source === "drives" ? "recorded drives" : "headless runs";
  return `#${refit.id} ${refit.key} — ${session}, ${when(refit.created_at)}, ${source}, n = ${refit.points}, RMSE ${fmt(refit.rmse, 3)}`;
}

/**
 * The transfer functions behind a prediction: each refit and the packaged one it replaces.
 * @param {Prediction["transfers"]} transfers
 */
function transfersList(transfers) {
  return h(
    "ul",
    { id: "refit-transfers" },
    transfers.map((t) =>
      h(
        "li",
        { dataset: { refit: t.refit.id, key: t.refit.key } },
        h("strong", {}, `${t.category} · ${t.indicator} · `, h("code", {}, t.metric)),
        ": refit ",
        refitLabel(t.refit),
        h("div", { class: "small" }, "refitted: ", h("span", { class: "transfer-refitted" }, transferText(t.refitted))),
        h("div", { class: "small muted" }, "packaged (replaced): ", h("span", { class: "transfer-packaged" }, transferText(t.packaged))),
      ),
    ),
    h("li", { class: "muted" }, "every other term: the packaged transfer functions (sim_core/data/ratings.toml)"),
  );
}

/**
 * Predicted scores of a run, packaged beside refitted, for the indicators a refit touches.
 * @param {Prediction} prediction
 */
function comparedPredictions(prediction) {
  const touched = new Set(prediction.transfers.map((t) => `${t.category}.${t.indicator}`));
  const rows = [];
  for (const r of prediction.results) {
    for (const [indicator, packaged] of Object.entries(r.packaged)) {
      if (!touched.has(`${r.category}.${indicator}`)) continue;
      const refitted = r.refitted[indicator];
      const delta = packaged === null || refitted === null ? null : refitted - packaged;
      rows.push(
        h(
          "tr",
          { class: delta ? "differs" : "", dataset: { condition: r.condition, indicator } },
          h("td", {}, r.condition),
          h("td", {}, indicator),
          h("td", { class: "num packaged" }, fmt(packaged, 1)),
          h("td", { class: "num refitted" }, fmt(refitted, 1)),
          h("td", { class: "num delta" }, delta === null ? "–" : `${delta > 0 ? "+" : ""}${fmt(delta, 1)}`),
        ),
      );
    }
  }
  if (!rows.length) {
    const terms = prediction.transfers.map((t) => t.refit.key).join(", ");
    return h("p", { id: "refit-none" }, `No condition of this run has an indicator the chosen refits change (${terms}).`);
  }
  return table(["Condition", "Indicator", "Predicted, packaged", "Predicted, with refit", "Δ"], rows, { id: "refit-predictions", class: "data" });
}

/**
 * Choose stored refits and show the run's predicted scores with them beside the packaged.
 * @param {Run} run a done run
 */
function refitSection(run) {
  const holder = h("div");
  const out = h("div");
  const section = h(
    "section",
    { id: "refit-section" },
    h("h3", {}, "Predicted scores with a stored panel refit"),
    h(
      "p",
      { class: "muted" },
      "Predicted scores are model estimates from this run's objective metrics, not panel scores. A refit is one transfer function fitted to a session's panel means (results page → Objective vs subjective → Refit); it replaces the packaged one for its term. At most one refit per term.",
    ),
    holder,
    out,
  );
  const predict = async (/** @type {number[]} */ ids) => {
    out.replaceChildren(h("p", { class: "muted" }, "predicting…"));
    try {
      const query = ids.map((id) => `refit=${id}`).join("&");
      /** @type {Prediction} */
      const prediction = await api(`/api/runs/${run.id}/predictions?${query}`);
      out.replaceChildren(
        h("h4", {}, `Run ${run.id} (${run.vehicle}): predicted scores, packaged and with ${ids.length === 1 ? "the refit" : `${ids.length} refits`}`),
        h("p", {}, "Transfer functions used:"),
        transfersList(prediction.transfers),
        h("p", { class: "muted" }, "Only the indicators a refit changes are listed; every other predicted score equals the packaged one in the table above."),
        h("div", { class: "scroll" }, comparedPredictions(prediction)),
      );
    } catch (error) {
      const fields = error instanceof ApiError ? error.errors : [];
      out.replaceChildren(errorBox(error), ...fields.map((e) => h("div", { class: "field-error" }, `${e.field}: ${e.message}`)));
    }
  };
  api("/api/refits")
    .then((/** @type {Refit[]} */ refits) => {
      if (!refits.length) {
        holder.replaceChildren(h("p", { id: "no-refits" }, "No stored refits yet: refit a transfer function on a session's results page (Objective vs subjective)."));
        return;
      }
      const boxes = refits.map((r) => h("input", { type: "checkbox", name: "refit", value: String(r.id) }));
      const apply = h("button", { type: "button", id: "refit-apply" }, "Predict with the selected refits");
      apply.addEventListener("click", () => {
        const ids = boxes.filter((b) => b.checked).map((b) => Number(b.value));
        if (!ids.length) out.replaceChildren(errorBox(new Error("Choose at least one stored refit.")));
        else predict(ids);
      });
      holder.replaceChildren(
        h("ul", { id: "refits", class: "plain" }, refits.map((r, i) => h("li", { dataset: { refit: r.id } }, h("label", {}, boxes[i], " ", refitLabel(r))))),
        apply,
      );
    })
    .catch((error) => holder.replaceChildren(errorBox(error)));
  return section;
}

/**
 * Two runs' predicted scores per condition × indicator with b − a.
 * @param {RunComparison} comparison
 */
function comparisonTable(comparison) {
  const head = (/** @type {RunSummary} */ run, /** @type {string} */ side) => `${side}: run ${run.id} (${run.vehicle}${run.reference ? `, anchored to ${run.reference}` : ""})`;
  return table(
    ["Condition", "Indicator", head(comparison.a, "A"), head(comparison.b, "B"), "Δ = B − A"],
    comparison.rows.map((r) =>
      h(
        "tr",
        { class: r.delta ? "differs" : "", dataset: { condition: r.condition, indicator: r.indicator } },
        h("td", {}, r.condition),
        h("td", {}, r.indicator),
        h("td", { class: "num a" }, fmt(r.a, 1)),
        h("td", { class: "num b" }, fmt(r.b, 1)),
        h("td", { class: "num delta" }, r.delta === null ? "–" : `${r.delta > 0 ? "+" : ""}${fmt(r.delta, 1)}`),
      ),
    ),
    { id: "runs-compare", class: "data" },
  );
}

const HISTORY_PAGE = 20;

/**
 * The run history a page at a time (open a done run's results), and two done runs of the
 * page compared.
 * @param {(id: number) => Promise<void>} open shows a run's results in the run section
 */
function historySection(open) {
  const body = h("div");
  const pager = h("span", { class: "muted", id: "run-history-page" });
  const older = h("button", { type: "button", id: "run-history-older", class: "secondary" }, "Older");
  const newer = h("button", { type: "button", id: "run-history-newer", class: "secondary" }, "Newer");
  const pickA = h("select", { id: "compare-run-a" });
  const pickB = h("select", { id: "compare-run-b" });
  const compared = h("div", { class: "scroll" });
  const noCompare = h("p", { class: "muted", id: "compare-runs-none" }, "Two done runs on this page of the history are needed to compare them.");
  const comparer = h(
    "div",
    { id: "compare-runs-form" },
    h("p", {}, h("label", {}, "A ", pickA), " ", h("label", {}, "B ", pickB), " ", h("button", { type: "button", id: "compare-runs", onclick: () => compare() }, "Compare predicted scores")),
    h("p", { class: "muted small" }, "Predicted 1–7 scores from each run's objective metrics with the packaged transfer functions, anchored to the run's reference vehicle where it has one (named in the header); Δ = B − A, – where a run lacks the condition or the score."),
    compared,
  );
  let offset = 0;
  const compare = async () => {
    if (!pickA.value || !pickB.value) {
      compared.replaceChildren(errorBox(new Error("Choose two done runs.")));
      return;
    }
    try {
      compared.replaceChildren(comparisonTable(await api(`/api/runs/compare?a=${pickA.value}&b=${pickB.value}`)));
    } catch (error) {
      compared.replaceChildren(errorBox(error));
    }
  };
  const load = async () => {
    /** @type {{ total: number, runs: RunSummary[] }} */
    const page = await api(`/api/runs?limit=${HISTORY_PAGE}&offset=${offset}`);
    const last = Math.min(offset + page.runs.length, page.total);
    pager.textContent = page.total ? ` runs ${offset + 1}–${last} of ${page.total} (newest first)` : "";
    older.disabled = last >= page.total;
    newer.disabled = offset === 0;
    body.replaceChildren(
      page.runs.length
        ? table(
            ["Run", "Vehicle", "Predicted scores", "Status", "Progress", "Conditions", "Started", "Finished", ""],
            page.runs.map((r) =>
              h(
                "tr",
                { dataset: { run: r.id, status: r.status } },
                h("td", { class: "num" }, r.id),
                h("td", {}, r.vehicle),
                h("td", { class: "anchor" }, r.reference ? `anchored to ${r.reference}` : "absolute"),
                h("td", { class: "status-cell", title: r.error || "" }, r.status),
                h("td", { class: "num" }, `${Math.round(r.progress * 100)} %`),
                h("td", { class: "num conditions" }, r.condition_count),
                h("td", {}, when(r.created_at)),
                h("td", {}, when(r.finished_at)),
                h("td", {}, r.status === "done" ? h("button", { type: "button", class: "open-run", onclick: () => open(r.id) }, "Open results") : r.error ? h("span", { class: "muted small" }, r.error) : ""),
              ),
            ),
            { id: "run-history", class: "data" },
          )
        : h("p", { id: "run-history-empty" }, "No runs yet."),
    );
    const done = page.runs.filter((r) => r.status === "done");
    comparer.hidden = done.length < 2;
    noCompare.hidden = done.length >= 2;
    const options = () => done.map((r) => h("option", { value: String(r.id) }, `run ${r.id}: ${r.vehicle}${r.reference ? ` anchored to ${r.reference}` : ""}, ${r.condition_count} conditions, ${when(r.finished_at)}`));
    const keep = [pickA.value, pickB.value];
    pickA.replaceChildren(...options());
    pickB.replaceChildren(...options());
    if (done.some((r) => String(r.id) === keep[0])) pickA.value = keep[0];
    else if (done.length > 1) pickA.value = String(done[1].id);
    if (done.some((r) => String(r.id) === keep[1])) pickB.value = keep[1];
  };
  const reload = () => load().catch((error) => body.replaceChildren(errorBox(error)));
  older.addEventListener("click", () => {
    offset += HISTORY_PAGE;
    reload();
  });
  newer.addEventListener("click", () => {
    offset = Math.max(0, offset - HISTORY_PAGE);
    reload();
  });
  const section = h(
    "section",
    { class: "card", id: "run-history-section" },
    h("h2", {}, "Run history"),
    h("p", { class: "actions" }, newer, older, pager),
    body,
    h("h3", {}, "Two runs' predicted scores side by side"),
    noCompare,
    comparer,
  );
  reload();
  return { section, reload };
}

/**
 * @param {Vehicle[]} vehicles
 * @param {Matrix} matrix
 */
function runSection(vehicles, matrix) {
  const vehicle = h("select", { id: "run-vehicle" }, vehicles.map((v) => h("option", { value: String(v.id) }, `${v.name} (${v.kind})`)));
  // anchor the predicted scores to a reference vehicle (4 = it), driven through the same conditions
  const reference = h("select", { id: "run-reference", title: "predicted scores anchored to this vehicle: 4 = it" }, h("option", { value: "" }, "absolute scores"), vehicles.map((v) => h("option", { value: String(v.id) }, `anchored to ${v.name}`)));
  const conditions = h("select", { id: "run-conditions" }, h("option", { value: "" }, `all ${matrix.conditions.length} conditions`), matrix.categories.map((c) => h("option", { value: c.id }, `${c.title} only`)));
  const picker = conditionPicker(matrix);
  const chosen = h("span", { id: "run-chosen" });
  const count = () => {
    const n = picker.selected().length;
    chosen.textContent = `${n} of ${matrix.conditions.length} conditions chosen`;
  };
  picker.element.addEventListener("change", count);
  conditions.addEventListener("change", () => {
    picker.set(matrix.conditions.filter((c) => !conditions.value || c.category === conditions.value).map((c) => c.id));
    count();
  });
  count();
  const bar = h("progress", { max: 1, value: 0, id: "run-progress" });
  const status = h("span", { id: "run-status" });
  const out = h("div", { class: "scroll" });
  const refits = h("div");
  /** @type {ReturnType<typeof setTimeout> | undefined} */
  let timer;
  /** @type {() => void} */
  let finished = () => {};
  const poll = async (/** @type {number} */ id) => {
    /** @type {Run} */
    const run = await api(`/api/runs/${id}`);
    bar.value = run.progress;
    status.textContent = ` run ${run.id}: ${run.status} ${Math.round(run.progress * 100)} %`;
    if (run.status === "done") {
      out.replaceChildren(runResults(run));
      refits.replaceChildren(refitSection(run));
      finished();
    } else if (run.status === "failed") {
      out.replaceChildren(errorBox(new Error(run.error || "run failed")));
      finished();
    } else timer = setTimeout(() => poll(id).catch((e) => out.replaceChildren(errorBox(e))), POLL_MS);
  };
  /** Show run `id` (polled until it ends). */
  const show = async (/** @type {number} */ id) => {
    clearTimeout(timer);
    out.replaceChildren();
    refits.replaceChildren();
    try {
      await poll(id);
    } catch (error) {
      out.replaceChildren(errorBox(error));
    }
  };
  const start = async () => {
    clearTimeout(timer);
    out.replaceChildren();
    refits.replaceChildren();
    bar.value = 0;
    const selected = picker.selected();
    if (!selected.length) {
      out.replaceChildren(errorBox(new Error("Choose at least one condition.")));
      return;
    }
    const ids = selected.length === matrix.conditions.length ? undefined : selected;
    const asRef = (/** @type {string} */ value) => (/^\d+$/.test(value) ? Number(value) : value);
    try {
      const body = { vehicle: asRef(vehicle.value), conditions: ids, reference: reference.value ? asRef(reference.value) : null };
      const accepted = await api("/api/runs", { method: "POST", body });
      await poll(accepted.id);
    } catch (error) {
      out.replaceChildren(errorBox(error));
    }
  };
  const section = h(
    "section",
    { class: "card", id: "runs" },
    h("h2", {}, "Headless matrix run"),
    h("p", {}, vehicle, " ", conditions, " ", reference, " ", h("button", { type: "button", id: "run-start", onclick: start }, "Run"), " ", bar, status),
    h("details", { id: "run-picker" }, h("summary", {}, "Conditions one by one: ", chosen), picker.element),
    out,
    refits,
  );
  return {
    section,
    show,
    /** @param {() => void} callback called when a shown run ends */
    onFinished: (callback) => {
      finished = callback;
    },
    stop: () => clearTimeout(timer),
  };
}

/**
 * The vehicles page; returns a cleanup that stops run polling.
 * @param {HTMLElement} main
 */
export async function vehiclesPage(main) {
  /** @type {[Vehicle[], Matrix]} */
  const [vehicles, matrix] = await Promise.all([api("/api/vehicles"), api("/api/conditions")]);
  const presets = vehicles.filter((v) => v.kind === "preset");
  const reload = () => vehiclesPage(main);
  const list = h(
    "section",
    { class: "card" },
    h("h1", {}, "Vehicle variants"),
    table(
      ["Name", "Kind", "Preset", "Powertrain", "Overrides", ""],
      vehicles.map((v) =>
        h(
          "tr",
          { dataset: { vehicle: v.id } },
          h("td", {}, v.name),
          h("td", {}, v.kind),
          h("td", {}, v.preset),
          h("td", { class: "powertrain" }, v.powertrain),
          h("td", {}, h("code", {}, JSON.stringify(v.overrides))),
          h(
            "td",
            {},
            v.kind === "variant"
              ? h("button", {
                  type: "button",
                  class: "danger",
                  onclick: async (/** @type {MouseEvent} */ event) => {
                    if (!window.confirm(`Delete variant "${v.name}"?`)) return;
                    try {
                      await api(`/api/vehicles/${v.id}`, { method: "DELETE" });
                      reload();
                    } catch (error) {
                      /** @type {Element} */ (event.target).after(errorBox(error));
                    }
                  },
                }, "Delete")
              : "",
          ),
        ),
      ),
      { id: "vehicles", class: "data" },
    ),
  );
  const runs = runSection(vehicles, matrix);
  const history = historySection(runs.show);
  runs.onFinished(history.reload);
  main.replaceChildren(list, compareSection(vehicles), runs.section, history.section, await variantForm(presets, reload));
  return runs.stop;
}
