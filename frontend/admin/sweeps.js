// @ts-check
// Parameter sweeps (the REST form of `python -m sim_core sweep`): the sweep history and the
// definition form (a vehicle, the varied parameters picked from its parameter tree with their
// units and allowed ranges, the design, the conditions, a reference), one sweep's progress
// polled until it ends, and its results: the best variants, the Pareto scatter, parallel
// coordinates and sensitivity bars (sweepcharts.js), the variant table, picked rows saved as
// vehicle variants for a panel session, the table as CSV or Parquet, delete.

import { ApiError } from "../common/api.js";
import { clear, errorBox, h, table } from "../common/dom.js";
import { api, download, text } from "./client.js";
import { conditionPicker } from "./sessions.js";
import { parallelCoordinates, paretoScatter, sensitivityBars } from "./sweepcharts.js";
import {
  API_MAX_VARIANTS,
  DEFAULT_COUNT,
  defaultRange,
  duration,
  nProblem,
  outputColumns,
  paretoFront,
  rangeText,
  secondsLeft,
  short,
  sweepable,
  variantCount,
  variantTable,
  varyProblems,
} from "./sweepdata.js";

/** @typedef {import("./vehicles.js").Vehicle} Vehicle */
/** @typedef {import("./vehicles.js").VehicleDetail} VehicleDetail */
/** @typedef {import("./vehicles.js").ParameterRow} ParameterRow */
/** @typedef {import("./sessions.js").Matrix} Matrix */
/** @typedef {import("../common/api.js").FieldError} FieldError */
/** @typedef {import("./sweepdata.js").Sample} Sample */
/** @typedef {import("./sweepdata.js").VariantRow} VariantRow */
/** @typedef {import("./sweepcharts.js").SensitivityRow} SensitivityRow */

/**
 * A sweep of the history (SweepSummary).
 * @typedef {object} SweepSummary
 * @property {number} id
 * @property {"queued" | "running" | "done" | "failed"} status
 * @property {number} progress 0–1
 * @property {number | null} sim_s simulated seconds of the variants done so far
 * @property {number | null} sim_s_per_wall_s sim_s over the wall time run by then
 * @property {string} vehicle
 * @property {string} preset
 * @property {Record<string, unknown>} overrides
 * @property {number} variants
 * @property {string} sample
 * @property {string[]} paths the varied parameters
 * @property {number} condition_count
 * @property {string | null} error
 * @property {string} created_at
 * @property {string | null} started_at
 * @property {string | null} finished_at
 */

/** @typedef {{ indicator: string, variant: number | null, score: number | null, ties: number }} Best */
/** @typedef {{ indicators: string[], chosen_by: "asked" | "conflicts" | "all", conflicts: { a: string, b: string, spearman: number }[], variants: number[] }} Pareto */
/** @typedef {{ method: string, index: ("pawn" | "S1" | "ST")[], rows: SensitivityRow[], constant: string[], index_failed: Record<string, string> }} Sensitivity */

/**
 * The executor's record of a done sweep (the parts shown).
 * @typedef {object} Execution
 * @property {string} executor
 * @property {string | null} scheduler
 * @property {number} workers
 * @property {number} chunks
 * @property {number} chunk_variants
 * @property {number} wall_s
 * @property {number} sim_s
 * @property {number | null} sim_s_per_wall_s
 * @property {{ event: string, worker: string, t_s: number, chunks?: number[] }[]} events
 * @property {{ chunk: number, lost_workers: number }[]} rescheduled_chunks
 */

/**
 * One sweep with its summary once done (SweepOut).
 * @typedef {SweepSummary & {
 *   definition: { vary: { path: string, start: number, stop: number, count: number | null }[], n: number | null, seed: number, conditions: string[], reference: string | null, pareto: string[] | null },
 *   best: Best[], pareto: Pareto | null, sensitivity: Sensitivity | null, execution: Execution | null,
 * }} Sweep
 */

/**
 * A varied parameter of the form: its row of the parameter tree and its inputs.
 * @typedef {{ row: ParameterRow, tr: HTMLTableRowElement, start: HTMLInputElement, stop: HTMLInputElement, count: HTMLInputElement, error: HTMLElement }} VaryInput
 */

const POLL_MS = 1000;
const HISTORY_POLL_MS = 2000;
const HISTORY_PAGE = 50;

/** @type {Record<Sample, string>} */
const SAMPLES = {
  grid: "grid: COUNT evenly spaced levels per parameter, every combination",
  lhs: "lhs: n points of a seeded Latin hypercube",
  sobol: "sobol: Saltelli's scheme on n Sobol' base points (n·(D+2) variants)",
};

/** @type {Record<string, string>} */
const INDEX_LABELS = {
  pawn: "PAWN index (SALib; 0: no influence, 1: the parameter alone decides)",
  S1: "Sobol' first-order index S1 (SALib, ± 95 % confidence)",
  ST: "Sobol' total index ST (SALib, ± 95 % confidence)",
  spearman: "Spearman's rank correlation ρ (its sign: which way the output moves)",
};

/** @param {string | null} iso */
function when(iso) {
  return iso ? `${iso.replace("T", " ").slice(0, 19)} UTC` : "–";
}

/** @param {string} value a vehicle select's value: a variant id or a preset name */
function vehicleRef(value) {
  return /^\d+$/.test(value) ? Number(value) : value;
}

/**
 * The field error line of a form field, found by its API name (`data-field`).
 * @param {string} field
 */
function fieldError(field) {
  return h("div", { class: "field-error", dataset: { field }, role: "status" });
}

/** @param {SweepSummary} sweep */
function statusBadge(sweep) {
  return h("span", { class: `status ${sweep.status}`, title: sweep.error || "" }, sweep.status);
}

/** @param {SweepSummary} sweep */
function active(sweep) {
  return sweep.status === "queued" || sweep.status === "running";
}

/** @param {string} path "vcu.antijerk_time_constant_s" -> "antijerk_time_constant_s" */
function leaf(path) {
  return path.includes(".") ? path.slice(path.lastIndexOf(".") + 1) : path;
}

/**
 * Ask, then delete a finished sweep and its table (variants saved from it stay).
 * @param {SweepSummary} sweep
 * @returns {Promise<boolean>} whether it was deleted
 */
async function confirmDelete(sweep) {
  const ok = window.confirm(`Delete sweep ${sweep.id} (${sweep.vehicle}, ${sweep.variants} variants) and its variant table? Vehicle variants saved from it stay.`);
  if (!ok) return false;
  await api(`/api/sweeps/${sweep.id}`, { method: "DELETE" });
  return true;
}

/**
 * The vehicles as options: presets by name, stored variants by id.
 * @param {Vehicle[]} vehicles
 */
function vehicleOptions(vehicles) {
  const group = (/** @type {string} */ label, /** @type {Vehicle[]} */ list) =>
    list.length ? h("optgroup", { label }, list.map((v) => h("option", { value: String(v.id) }, v.kind === "variant" ? `${v.name} (variant of ${v.preset})` : v.name))) : null;
  return [group("Presets", vehicles.filter((v) => v.kind === "preset")), group("Variants", vehicles.filter((v) => v.kind === "variant"))];
}

/** The sweep history, newest first; refreshed while a sweep of it is queued or running. */
function historySection() {
  const body = h("div");
  /** @type {ReturnType<typeof setTimeout> | undefined} */
  let timer;
  let stopped = false;
  const load = async () => {
    clearTimeout(timer);
    /** @type {{ total: number, sweeps: SweepSummary[] }} */
    const page = await api(`/api/sweeps?limit=${HISTORY_PAGE}`);
    if (stopped) return;
    body.replaceChildren(
      page.sweeps.length
        ? table(
            ["Sweep", "Vehicle", "Varied", "Design", "Conditions", "Status", "Progress", "Created", ""],
            page.sweeps.map((s) =>
              h(
                "tr",
                { dataset: { sweep: s.id, status: s.status } },
                h("td", { class: "num" }, h("a", { href: `#/sweeps/${s.id}` }, `#${s.id}`)),
                h("td", {}, s.vehicle),
                h("td", {}, s.paths.map((p) => h("div", {}, h("code", {}, p)))),
                h("td", {}, `${s.sample}, ${s.variants} variants`),
                h("td", { class: "num" }, s.condition_count),
                h("td", {}, statusBadge(s), s.error ? h("div", { class: "muted small" }, s.error) : ""),
                h("td", { class: "meter" }, h("progress", { max: 1, value: s.progress, "aria-label": `progress of sweep ${s.id}` }), ` ${Math.round(s.progress * 100)} %`),
                h("td", {}, when(s.created_at)),
                h(
                  "td",
                  { class: "actions" },
                  h("a", { href: `#/sweeps/${s.id}` }, s.status === "done" ? "Results" : "Open"),
                  active(s)
                    ? ""
                    : h("button", {
                        type: "button",
                        class: "danger delete-sweep",
                        onclick: async (/** @type {MouseEvent} */ event) => {
                          try {
                            if (await confirmDelete(s)) await load();
                          } catch (error) {
                            /** @type {Element} */ (event.target).after(errorBox(error));
                          }
                        },
                      }, "Delete"),
                ),
              ),
            ),
            { id: "sweeps", class: "data" },
          )
        : h("p", { id: "sweeps-empty" }, "No sweeps yet."),
      page.total > page.sweeps.length ? h("p", { class: "muted small" }, `the newest ${page.sweeps.length} of ${page.total} sweeps`) : "",
    );
    if (page.sweeps.some(active)) timer = setTimeout(reload, HISTORY_POLL_MS);
  };
  const reload = () => load().catch((error) => body.replaceChildren(errorBox(error)));
  reload();
  const section = h("section", { class: "card", id: "sweep-history" }, h("h2", {}, "Sweep history"), body);
  return {
    section,
    stop: () => {
      stopped = true;
      clearTimeout(timer);
    },
  };
}

/**
 * The definition form: vehicle, varied parameters from its parameter tree, design, conditions,
 * reference. Each range is checked against the parameter's allowed range before anything is
 * sent; the server's 422 is shown beside the field it names. A started sweep opens its page.
 * @param {Vehicle[]} vehicles
 * @param {Matrix} matrix
 */
async function sweepForm(vehicles, matrix) {
  const vehicle = h("select", { id: "sweep-vehicle", name: "vehicle" }, vehicleOptions(vehicles));
  if (vehicles.some((v) => v.id === "fcv_midsize")) vehicle.value = "fcv_midsize";
  const parameter = h("select", { id: "sweep-parameter", name: "parameter" });
  const add = h("button", { type: "button", id: "sweep-add", class: "secondary" }, "Vary this parameter");
  const rowsBody = h("tbody");
  const varyTable = h(
    "table",
    { id: "sweep-vary", class: "data" },
    h("thead", {}, h("tr", {}, ["Parameter", "Unit", "Current value", "Allowed range", "Start", "Stop", "Count (grid)", ""].map((x) => h("th", {}, x)))),
    rowsBody,
  );
  const noVary = h("p", { class: "muted", id: "sweep-vary-none" }, "No parameter varied yet: pick one above and add it.");
  const sample = h("select", { id: "sweep-sample", name: "sample" }, Object.entries(SAMPLES).map(([value, label]) => h("option", { value }, label)));
  const n = h("input", { id: "sweep-n", name: "n", type: "number", min: 1, step: 1, size: 8, disabled: true });
  const seed = h("input", { id: "sweep-seed", name: "seed", type: "number", min: 0, step: 1, value: 1, size: 8 });
  const force = h("input", { id: "sweep-force", name: "force", type: "checkbox" });
  const picker = conditionPicker(matrix);
  const chosen = h("span", { id: "sweep-chosen" });
  const reference = h("select", { id: "sweep-reference", name: "reference" }, h("option", { value: "" }, "none: absolute predicted scores"), vehicleOptions(vehicles));
  const size = h("p", { id: "sweep-size" });
  const errors = h("div", { id: "sweep-errors" });
  const submit = h("button", { type: "submit", id: "sweep-start" }, "Start sweep");
  const detailText = h("p", { class: "muted small", id: "sweep-vehicle-detail" });
  /** @type {Record<string, HTMLElement>} field errors by the API's field name */
  const fieldErrors = {
    vehicle: fieldError("vehicle"),
    vary: fieldError("vary"),
    sample: fieldError("sample"),
    n: fieldError("n"),
    seed: fieldError("seed"),
    conditions: fieldError("conditions"),
    reference: fieldError("reference"),
  };
  /** @type {VaryInput[]} */
  let varied = [];
  /** @type {Map<string, ParameterRow>} */
  let tree = new Map();

  const design = () => /** @type {Sample} */ (sample.value);
  const updateSize = () => {
    const counts = varied.map((v) => Number(v.count.value) || 0);
    const variants = variantCount(design(), counts, Number(n.value) || 0);
    const conditions = picker.selected().length;
    chosen.textContent = `${conditions} of ${matrix.conditions.length} conditions chosen`;
    size.replaceChildren(
      varied.length ? `${variants.toLocaleString("en")} variants × ${conditions} conditions = ${(variants * conditions).toLocaleString("en")} drives` : "",
      variants > API_MAX_VARIANTS ? h("span", { class: "field-error" }, ` — more than ${API_MAX_VARIANTS.toLocaleString("en")} variants needs the box below`) : "",
    );
    noVary.hidden = varied.length > 0;
    varyTable.hidden = varied.length === 0;
  };
  const fillParameters = () => {
    const taken = new Set(varied.map((v) => v.row.path));
    /** @type {Map<string, ParameterRow[]>} */
    const sections = new Map();
    for (const row of tree.values()) {
      if (!sweepable(row)) continue;
      const section = row.path.split(".")[0];
      sections.set(section, [...(sections.get(section) || []), row]);
    }
    const keep = parameter.value;
    parameter.replaceChildren(
      ...[...sections.entries()].map(([section, rows]) =>
        h(
          "optgroup",
          { label: section },
          rows.map((r) => h("option", { value: r.path, disabled: taken.has(r.path) }, `${r.path} = ${r.value ?? "unset"}${r.unit ? ` ${r.unit}` : ""}  ${rangeText(r)}`)),
        ),
      ),
    );
    const first = [...parameter.options].find((o) => !o.disabled);
    parameter.value = keep && tree.has(keep) && !taken.has(keep) ? keep : first ? first.value : "";
    add.disabled = !first;
  };
  /**
   * Vary `row` (again, keeping the inputs' text when the vehicle changes).
   * @param {ParameterRow} row
   * @param {{ start: string, stop: string, count: string }} [values]
   */
  const addRow = (row, values) => {
    const [lo, hi] = defaultRange(row);
    const start = h("input", { type: "number", step: "any", name: "start", size: 10, value: values ? values.start : lo, "aria-label": `start of ${row.path}` });
    const stop = h("input", { type: "number", step: "any", name: "stop", size: 10, value: values ? values.stop : hi, "aria-label": `stop of ${row.path}` });
    const count = h("input", { type: "number", step: 1, min: 2, name: "count", size: 5, value: values ? values.count : DEFAULT_COUNT, disabled: design() !== "grid", "aria-label": `grid levels of ${row.path}` });
    const error = h("div", { class: "field-error" });
    const remove = h("button", { type: "button", class: "secondary remove", "aria-label": `stop varying ${row.path}` }, "Remove");
    const tr = h(
      "tr",
      { dataset: { path: row.path } },
      h("td", { title: row.description }, h("code", {}, row.path), row.description ? h("div", { class: "muted small" }, row.description) : ""),
      h("td", { class: "unit" }, row.unit),
      h("td", { class: "num current" }, row.value === null ? "unset" : String(row.value)),
      h("td", { class: "range" }, rangeText(row)),
      h("td", {}, start),
      h("td", {}, stop),
      h("td", {}, count),
      h("td", {}, remove, error),
    );
    const entry = { row, tr, start, stop, count, error };
    remove.addEventListener("click", () => {
      varied = varied.filter((v) => v !== entry);
      tr.remove();
      renumber();
      fillParameters();
      updateSize();
    });
    for (const input of [start, stop, count]) input.addEventListener("input", updateSize);
    varied.push(entry);
    rowsBody.append(tr);
    renumber();
  };
  /** The rows' field names follow their order (`vary[0]`, …), as the API names them. */
  const renumber = () => varied.forEach((v, i) => (v.error.dataset.field = `vary[${i}]`));
  const loadVehicle = async () => {
    /** @type {VehicleDetail} */
    const detail = await api(`/api/vehicles/${encodeURIComponent(vehicle.value)}`);
    tree = new Map(detail.parameters.map((r) => [r.path, r]));
    const before = varied.map((v) => ({ path: v.row.path, values: { start: v.start.value, stop: v.stop.value, count: v.count.value } }));
    varied = [];
    rowsBody.replaceChildren();
    const dropped = [];
    for (const { path, values } of before) {
      const row = tree.get(path);
      if (row && sweepable(row)) addRow(row, values);
      else dropped.push(path);
    }
    const overrides = Object.keys(detail.overrides || {}).length;
    detailText.textContent = `${detail.name}: ${detail.kind === "variant" ? `variant of ${detail.preset} with ${overrides} override${overrides === 1 ? "" : "s"}` : "preset"}, ${detail.powertrain} powertrain.${dropped.length ? ` Not a parameter of it, dropped: ${dropped.join(", ")}.` : ""}`;
    fillParameters();
    updateSize();
  };
  vehicle.addEventListener("change", () => loadVehicle().catch((e) => errors.replaceChildren(errorBox(e))));
  add.addEventListener("click", () => {
    const row = tree.get(parameter.value);
    if (!row) return;
    addRow(row);
    fillParameters();
    updateSize();
  });
  sample.addEventListener("change", () => {
    const grid = design() === "grid";
    n.disabled = grid;
    if (!grid && !n.value) n.value = design() === "sobol" ? "8" : "20";
    for (const v of varied) v.count.disabled = !grid;
    updateSize();
  });
  n.addEventListener("input", updateSize);
  picker.element.addEventListener("change", updateSize);
  const allConditions = h("button", { type: "button", class: "secondary", id: "sweep-conditions-all", onclick: () => (picker.set(matrix.conditions.map((c) => c.id)), updateSize()) }, "All");
  const noConditions = h("button", { type: "button", class: "secondary", id: "sweep-conditions-none", onclick: () => (picker.set([]), updateSize()) }, "None");

  /** @returns {FieldError[]} what is wrong before anything is sent */
  const check = () => {
    /** @type {FieldError[]} */
    const problems = [];
    if (!varied.length) problems.push({ field: "vary", message: "vary at least one parameter" });
    varied.forEach((v, i) => {
      const found = varyProblems(v.row, { start: v.start.value, stop: v.stop.value, count: v.count.value }, design());
      if (found.length) problems.push({ field: `vary[${i}]`, message: `${v.row.path}: ${found.join("; ")}` });
    });
    const nWrong = nProblem(design(), n.value);
    if (nWrong) problems.push({ field: "n", message: nWrong });
    const seedValue = Number(seed.value);
    if (seed.value.trim() === "" || !Number.isInteger(seedValue) || seedValue < 0) problems.push({ field: "seed", message: "give a whole number from 0" });
    if (!picker.selected().length) problems.push({ field: "conditions", message: "choose at least one condition" });
    const variants = variantCount(design(), varied.map((v) => Number(v.count.value) || 0), Number(n.value) || 0);
    if (!problems.length && variants > API_MAX_VARIANTS && !force.checked) {
      problems.push({ field: design() === "grid" ? "vary" : "n", message: `${variants.toLocaleString("en")} variants is more than ${API_MAX_VARIANTS.toLocaleString("en")}; tick “more than ${API_MAX_VARIANTS} variants” to run it anyway` });
    }
    return problems;
  };
  /**
   * Each error beside its field (named as the API names it); the rest listed under a summary.
   * @param {FieldError[]} list
   * @param {boolean} fromServer
   */
  const showErrors = (list, fromServer) => {
    for (const el of [...Object.values(fieldErrors), ...varied.map((v) => v.error)]) el.textContent = "";
    const rest = [];
    for (const e of list) {
      const row = e.field.match(/^vary\[(\d+)\]/);
      const root = e.field.split(/[.[]/)[0];
      const target = row ? varied[Number(row[1])]?.error : fieldErrors[root];
      if (target) target.textContent = `${e.field}: ${e.message}`;
      else rest.push(e);
    }
    const count = list.length === 1 ? "one field needs" : `${list.length} fields need`;
    errors.replaceChildren(
      h("div", { class: "error", role: "alert" }, `The sweep was not started: ${count} a change (${fromServer ? "refused by the server" : "checked here, nothing was sent"}).`),
      ...rest.map((e) => h("div", { class: "field-error" }, `${e.field}: ${e.message}`)),
    );
  };

  const form = h(
    "form",
    { class: "card", id: "sweep-form", novalidate: true },
    h("h2", {}, "New sweep"),
    h("p", {}, "Every variant of the design is driven headless over the chosen conditions and scored with the predicted 1–7 ratings (model estimates, not panel scores). Values in SI units as shown; a square bracket includes its bound, a round one excludes it."),
    h("p", {}, h("label", {}, "Vehicle ", vehicle), fieldErrors.vehicle),
    detailText,
    h(
      "fieldset",
      { id: "sweep-vary-set" },
      h("legend", {}, "Varied parameters"),
      h("p", {}, h("label", {}, "Parameter of the vehicle's tree ", parameter), " ", add),
      noVary,
      varyTable,
      fieldErrors.vary,
    ),
    h(
      "fieldset",
      {},
      h("legend", {}, "Design"),
      h("label", {}, "Sampling ", sample),
      fieldErrors.sample,
      h("label", {}, "n ", n),
      fieldErrors.n,
      h("label", {}, "Seed ", seed),
      fieldErrors.seed,
      h("div", {}, h("label", {}, force, ` more than ${API_MAX_VARIANTS} variants (up to 100,000: hours to days on one machine)`)),
    ),
    h(
      "fieldset",
      { id: "sweep-conditions" },
      h("legend", {}, "Conditions"),
      h("p", { class: "actions" }, allConditions, noConditions, chosen),
      h("details", {}, h("summary", {}, "Choose conditions one by one"), picker.element),
      fieldErrors.conditions,
    ),
    h("p", {}, h("label", {}, "Reference vehicle ", reference), h("span", { class: "muted small" }, " predicted scores anchored to it (4 = the reference), driven through the same conditions"), fieldErrors.reference),
    size,
    errors,
    submit,
  );
  form.addEventListener("submit", async (event) => {
    event.preventDefault();
    clear(errors);
    const problems = check();
    if (problems.length) {
      showErrors(problems, false);
      return;
    }
    const grid = design() === "grid";
    const selected = picker.selected();
    const body = {
      vehicle: vehicleRef(vehicle.value),
      vary: varied.map((v) => ({ path: v.row.path, start: Number(v.start.value), stop: Number(v.stop.value), count: grid ? Number(v.count.value) : null })),
      sample: design(),
      n: grid ? null : Number(n.value),
      seed: Number(seed.value),
      conditions: selected.length === matrix.conditions.length ? null : selected,
      reference: reference.value ? vehicleRef(reference.value) : null,
      force: force.checked,
    };
    submit.disabled = true;
    try {
      /** @type {{ id: number }} */
      const accepted = await api("/api/sweeps", { method: "POST", body });
      location.hash = `#/sweeps/${accepted.id}`;
    } catch (error) {
      if (error instanceof ApiError && error.errors.length) showErrors(error.errors, true);
      else errors.replaceChildren(errorBox(error));
    } finally {
      submit.disabled = false;
    }
  });
  await loadVehicle();
  return form;
}

/**
 * The sweeps page: the history and the definition form; returns what stops the history's
 * refreshing.
 * @param {HTMLElement} main
 */
export async function sweepsPage(main) {
  /** @type {[Vehicle[], Matrix]} */
  const [vehicles, matrix] = await Promise.all([api("/api/vehicles"), api("/api/conditions")]);
  const history = historySection();
  const intro = h(
    "section",
    { class: "card" },
    h("h1", {}, "Parameter sweeps"),
    h("p", {}, "Compare many settings of one vehicle before a panel drives the best few: vary parameters over ranges, watch the sweep run, explore the predicted scores (Pareto set, parallel coordinates, sensitivities), then save the chosen rows as vehicle variants for a session. The same as ", h("code", {}, "python -m sim_core sweep"), "."),
  );
  main.replaceChildren(intro, history.section, await sweepForm(vehicles, matrix));
  return history.stop;
}

/**
 * A labelled select of `options` ([value, label]) with `value` chosen.
 * @param {string} id
 * @param {string} label
 * @param {[string, string][]} options
 * @param {string} value
 */
function choice(id, label, options, value) {
  const select = h("select", { id }, options.map(([v, text]) => h("option", { value: v }, text)));
  select.value = value;
  return { select, element: h("label", {}, `${label} `, select) };
}

/**
 * The results of a done sweep: its variant table fetched as CSV, the figures and tables, and
 * picked rows saved as vehicle variants.
 * @param {HTMLElement} holder
 * @param {Sweep} sweep
 */
async function results(holder, sweep) {
  const { columns, rows } = variantTable(await text(`/api/sweeps/${sweep.id}/table?format=csv`));
  const paths = sweep.definition.vary.map((v) => v.path);
  const ok = rows.filter((r) => r.status === "ok");
  const byVariant = new Map(rows.map((r) => [r.variant, r]));
  const indicators = columns.filter((c) => c.startsWith("score.") && c !== "score.overall").map((c) => c.slice("score.".length));
  const outputs = outputColumns(columns, paths, rows);
  const pareto = sweep.pareto || { indicators: [], chosen_by: "all", conflicts: [], variants: [] };
  const paretoSet = new Set(pareto.variants);
  const anchored = sweep.definition.reference;
  const scoresWord = anchored ? `predicted scores anchored to ${anchored} (4 = ${anchored})` : "predicted 1–7 scores (packaged transfer functions)";
  /** @type {Map<number, string[]>} the indicators each variant is best in */
  const bestIn = new Map();
  for (const b of sweep.best) if (b.variant !== null) bestIn.set(b.variant, [...(bestIn.get(b.variant) || []), b.indicator]);
  /** @type {Set<number>} */
  const picked = new Set();

  // --- picking: every checkbox of a variant, the figures' highlights and the save button
  const pickedText = h("span", { id: "sweep-picked" });
  const saveButton = h("button", { type: "button", id: "sweep-save" }, "Save picked rows as vehicle variants");
  /** @type {(() => void)[]} */
  const redraws = [];
  const pickBox = (/** @type {number} */ variant) => {
    const row = byVariant.get(variant);
    const box = h("input", { type: "checkbox", class: "pick", dataset: { variant }, checked: picked.has(variant), disabled: !row || row.status !== "ok", "aria-label": `pick variant ${variant}` });
    box.addEventListener("change", () => setPicked(variant, box.checked));
    return box;
  };
  const syncPicks = () => {
    for (const box of holder.querySelectorAll("input.pick")) {
      const input = /** @type {HTMLInputElement} */ (box);
      input.checked = picked.has(Number(input.dataset.variant));
      input.closest("tr")?.classList.toggle("picked", input.checked);
    }
    const list = [...picked].sort((a, b) => a - b);
    pickedText.textContent = list.length ? `${list.length} picked: variant${list.length === 1 ? "" : "s"} ${list.join(", ")}` : "none picked: tick rows below or click points in the Pareto scatter or lines in the parallel coordinates";
    saveButton.disabled = !list.length;
  };
  /** @param {number} variant @param {boolean} on */
  const setPicked = (variant, on) => {
    const row = byVariant.get(variant);
    if (!row || row.status !== "ok") return;
    if (on) picked.add(variant);
    else picked.delete(variant);
    syncPicks();
    for (const redraw of redraws) redraw();
  };
  const toggle = (/** @type {number} */ variant) => setPicked(variant, !picked.has(variant));

  // --- summary and downloads
  const message = h("div");
  const ex = sweep.execution;
  const why = {
    asked: "the indicators asked for",
    all: "no indicators conflict over this sweep: all of them",
    conflicts: `the conflicting ones (${pareto.conflicts.map((c) => `${c.a} vs ${c.b}: ρ = ${c.spearman.toFixed(2)}`).join("; ")})`,
  }[pareto.chosen_by];
  const summary = h(
    "section",
    { class: "card", id: "sweep-summary" },
    h("h2", {}, "Results"),
    h("p", {}, `${rows.length} variants (${ok.length} run, ${rows.length - ok.length} refused by the vehicle) × ${sweep.definition.conditions.length} conditions; ${scoresWord}: per indicator the mean over the conditions rating it, overall the mean of the indicators.`),
    h("p", { id: "sweep-pareto-text" }, `Pareto set: ${pareto.variants.length} variant${pareto.variants.length === 1 ? "" : "s"} (${pareto.variants.join(", ") || "none"}) over ${pareto.indicators.join(", ") || "–"}, ${why}.`),
    ex
      ? h(
          "p",
          { id: "sweep-execution", class: "small" },
          `Ran on ${ex.executor}${ex.scheduler ? ` ${ex.scheduler}` : ""}, ${ex.workers} worker${ex.workers === 1 ? "" : "s"}, ${ex.chunks} chunks of up to ${ex.chunk_variants} variants: ${short(ex.sim_s, 5)} simulated s in ${duration(ex.wall_s)} wall time, `,
          h("strong", { id: "sweep-rate" }, `${short(ex.sim_s_per_wall_s, 3)} simulated s per wall s`),
          ".",
          ex.rescheduled_chunks.length ? ` Chunks run again after a lost worker: ${ex.rescheduled_chunks.map((r) => r.chunk).join(", ")}.` : "",
          ...ex.events.filter((e) => e.event !== "worker").map((e) => ` At ${e.t_s.toFixed(1)} s: ${e.event.replaceAll("_", " ")} ${e.worker}.`),
        )
      : "",
    h(
      "p",
      { class: "actions" },
      "Variant table (one row per variant, every condition's metrics and scores): ",
      h("button", { type: "button", id: "sweep-csv", class: "secondary", onclick: () => download(`/api/sweeps/${sweep.id}/table?format=csv`, `sweep-${sweep.id}.csv`).catch((e) => message.replaceChildren(errorBox(e))) }, "Download CSV"),
      h("button", { type: "button", id: "sweep-parquet", class: "secondary", onclick: () => download(`/api/sweeps/${sweep.id}/table?format=parquet`, `sweep-${sweep.id}.parquet`).catch((e) => message.replaceChildren(errorBox(e))) }, "Download Parquet"),
    ),
    message,
  );

  // --- the best variants per indicator and overall
  const valueOf = (/** @type {number | null} */ variant, /** @type {string} */ column) => (variant === null ? null : (byVariant.get(variant)?.values[column] ?? null));
  const bestTable = h(
    "section",
    { class: "card", id: "sweep-best-section" },
    h("h2", {}, "Best variant per indicator and overall"),
    h("p", { class: "muted small" }, "The highest score, the lowest variant number among equals; ties: how many variants share that score."),
    table(
      ["Pick", "Indicator", "Variant", "Score", "Ties", ...paths.map((p) => h("span", { title: p }, leaf(p)))],
      sweep.best.map((b) =>
        h(
          "tr",
          { dataset: { indicator: b.indicator, variant: b.variant ?? "" } },
          h("td", {}, b.variant === null ? "" : pickBox(b.variant)),
          h("td", {}, b.indicator),
          h("td", { class: "num" }, b.variant ?? "–"),
          h("td", { class: "num score" }, short(b.score, 3)),
          h("td", { class: "num" }, b.ties),
          paths.map((p) => h("td", { class: "num" }, short(valueOf(b.variant, p), 5))),
        ),
      ),
      { id: "sweep-best", class: "data" },
    ),
  );

  // --- Pareto scatter of two indicators
  const scored = indicators.filter((k) => ok.some((r) => r.values[`score.${k}`] !== null));
  const pair = pareto.conflicts.length ? [pareto.conflicts[0].a, pareto.conflicts[0].b] : pareto.indicators.length >= 2 ? pareto.indicators.slice(0, 2) : scored.slice(0, 2);
  const indicatorOptions = /** @type {[string, string][]} */ (scored.map((k) => [k, k]));
  const xPick = choice("sweep-pareto-x", "x", indicatorOptions, pair[0] || "");
  const yPick = choice("sweep-pareto-y", "y", indicatorOptions, pair[1] || "");
  const paretoPlot = h("div", { class: "plot", id: "sweep-pareto-plot" });
  const paretoNote = h("p", { class: "muted small", id: "sweep-pareto-front" });
  const drawPareto = () => {
    const [x, y] = [xPick.select.value, yPick.select.value];
    if (!x || !y) {
      paretoPlot.replaceChildren(h("p", {}, "The conditions of this sweep rate fewer than two indicators: no Pareto scatter."));
      return;
    }
    const points = ok.map((r) => ({ id: r.variant, x: r.values[`score.${x}`], y: r.values[`score.${y}`] }));
    const front = paretoFront(points);
    paretoNote.textContent = `Pareto front of ${x} and ${y}: variant${front.length === 1 ? "" : "s"} ${front.join(", ")} (no other variant scores at least as well on both and better on one).`;
    paretoScatter(paretoPlot, { points, xName: x, yName: y, front, sweepSet: pareto.variants, sweepIndicators: pareto.indicators, picked, onClick: toggle }).catch((e) => paretoPlot.replaceChildren(errorBox(e)));
  };
  xPick.select.addEventListener("change", drawPareto);
  yPick.select.addEventListener("change", drawPareto);
  redraws.push(drawPareto);
  const paretoSection = h(
    "section",
    { class: "card", id: "sweep-pareto-section" },
    h("h2", {}, "Pareto scatter"),
    h("p", { class: "muted small" }, `Two indicators' ${scoresWord}, higher is better. Red: the variants no other beats on both; blue diamonds: the sweep's Pareto set over ${pareto.indicators.join(", ") || "its indicators"}. Click a point to pick or unpick it.`),
    h("p", {}, xPick.element, " ", yPick.element),
    paretoPlot,
    paretoNote,
  );

  // --- parallel coordinates of the varied parameters and chosen outputs
  const outputSelect = h("select", { id: "sweep-parallel-outputs", multiple: true, size: 8 });
  const defaults = new Set([...(pareto.indicators.length ? pareto.indicators : indicators).map((k) => `score.${k}`), "score.overall"]);
  /** @param {string} c */
  const groupOf = (c) => (c.startsWith("score.") ? "Indicator scores (mean over the conditions)" : `${c.split(".")[0]}: metrics and predicted scores`);
  /** @type {Map<string, string[]>} */
  const groups = new Map();
  for (const c of outputs) groups.set(groupOf(c), [...(groups.get(groupOf(c)) || []), c]);
  outputSelect.replaceChildren(...[...groups.entries()].map(([label, cs]) => h("optgroup", { label }, cs.map((c) => h("option", { value: c, selected: defaults.has(c) }, c)))));
  const colorPick = choice("sweep-parallel-color", "Colour by", /** @type {[string, string][]} */ (outputs.filter((c) => c.startsWith("score.")).map((c) => [c, c])), "score.overall");
  const parallelPlot = h("div", { class: "plot", id: "sweep-parallel-plot" });
  const drawParallel = () => {
    const chosenOutputs = [...outputSelect.selectedOptions].map((o) => o.value);
    const axis = (/** @type {string} */ c) => ({ name: c, label: c, values: ok.map((r) => r.values[c]) });
    parallelCoordinates(parallelPlot, { ids: ok.map((r) => r.variant), axes: [...paths.map(axis), ...chosenOutputs.map(axis)], color: axis(colorPick.select.value), picked, onClick: toggle }).catch((e) => parallelPlot.replaceChildren(errorBox(e)));
  };
  outputSelect.addEventListener("change", drawParallel);
  colorPick.select.addEventListener("change", drawParallel);
  redraws.push(drawParallel);
  const parallelSection = h(
    "section",
    { class: "card", id: "sweep-parallel-section" },
    h("h2", {}, "Parallel coordinates"),
    h("p", { class: "muted small" }, "One line per variant across the varied parameters and the chosen outputs, each axis from its lowest to its highest value (written at its ends). Picked variants in black; click a line to pick or unpick it."),
    h("p", { class: "actions" }, h("label", {}, "Outputs (Ctrl/Shift for several) ", outputSelect), colorPick.element),
    parallelPlot,
  );

  // --- sensitivity bars
  const sens = sweep.sensitivity;
  const sensitivitySection = h("section", { class: "card", id: "sweep-sensitivity-section" }, h("h2", {}, "Sensitivity"));
  if (!sens || !sens.rows.length) {
    sensitivitySection.append(h("p", { id: "sweep-sensitivity-none" }, "No output varied over this sweep: no sensitivities."));
  } else {
    const sensOutputs = [...new Set(sens.rows.map((r) => r.output))];
    /** @type {Map<string, string[]>} */
    const sensGroups = new Map();
    for (const o of sensOutputs) {
      const key = o.startsWith("score.") ? "scores" : o.split(".")[0];
      sensGroups.set(key, [...(sensGroups.get(key) || []), o]);
    }
    const groupPick = choice("sweep-sensitivity-outputs", "Outputs", /** @type {[string, string][]} */ ([...sensGroups.keys()].map((k) => [k, k === "scores" ? "indicator scores" : `metrics of ${k}`])), [...sensGroups.keys()][0]);
    const indices = [...sens.index, "spearman"];
    const present = sens.index.find((i) => sens.rows.some((r) => r[i] !== null && r[i] !== undefined));
    const indexPick = choice("sweep-sensitivity-index", "Index", /** @type {[string, string][]} */ (indices.map((i) => [i, INDEX_LABELS[i] || i])), present || "spearman");
    const sensitivityPlot = h("div", { class: "plot", id: "sweep-sensitivity-plot" });
    const drawSensitivity = () => {
      const index = /** @type {"pawn" | "S1" | "ST" | "spearman"} */ (indexPick.select.value);
      sensitivityBars(sensitivityPlot, { outputs: sensGroups.get(groupPick.select.value) || [], parameters: paths, rows: sens.rows, index, indexLabel: INDEX_LABELS[index] || index }).catch((e) => sensitivityPlot.replaceChildren(errorBox(e)));
    };
    groupPick.select.addEventListener("change", drawSensitivity);
    indexPick.select.addEventListener("change", drawSensitivity);
    const failed = Object.keys(sens.index_failed);
    sensitivitySection.append(
      h("p", { class: "muted small" }, `Each output's sensitivity to each varied parameter: ${sens.method}, and Spearman's rank correlation.`),
      h("p", {}, groupPick.element, " ", indexPick.element),
      sensitivityPlot,
      sens.constant.length ? h("p", { class: "muted small", id: "sweep-constant" }, `Did not vary over the sweep (left out): ${sens.constant.join(", ")}.`) : "",
      failed.length ? h("p", { class: "muted small" }, `SALib gave no index for ${failed.join(", ")} (Spearman's only).`) : "",
    );
    drawSensitivity();
  }

  // --- every variant, with its pick box
  const scoreColumns = [...indicators, "overall"].map((k) => `score.${k}`);
  const variantsSection = h(
    "section",
    { class: "card", id: "sweep-variants-section" },
    h("h2", {}, "Variants"),
    h("p", { class: "muted small" }, `${scoresWord}. Pareto: in the sweep's Pareto set; best in: the indicators it is the best variant of.`),
    h(
      "div",
      { class: "scroll" },
      table(
        ["Pick", "Variant", ...paths.map((p) => h("span", { title: p }, leaf(p))), ...scoreColumns.map((c) => c.slice("score.".length)), "Status", "Pareto", "Best in"],
        rows.map((r) =>
          h(
            "tr",
            { dataset: { variant: r.variant }, class: paretoSet.has(r.variant) ? "pareto" : "" },
            h("td", {}, pickBox(r.variant)),
            h("td", { class: "num" }, r.variant),
            paths.map((p) => h("td", { class: "num" }, short(r.values[p], 5))),
            scoreColumns.map((c) => h("td", { class: "num", dataset: { column: c } }, short(r.values[c], 3))),
            h("td", { title: r.error }, r.status === "ok" ? "ok" : `${r.status}: ${r.error}`),
            h("td", {}, paretoSet.has(r.variant) ? "✓" : ""),
            h("td", {}, (bestIn.get(r.variant) || []).join(", ")),
          ),
        ),
        { id: "sweep-variants", class: "data" },
      ),
    ),
  );

  // --- picked rows saved as vehicle variants, then on to a session
  const prefix = h("input", { id: "sweep-save-prefix", name: "prefix", size: 24, placeholder: `sweep${sweep.id}` });
  const saved = h("div", { id: "sweep-saved-out" });
  saveButton.addEventListener("click", async () => {
    const list = [...picked].sort((a, b) => a - b);
    const stem = prefix.value.trim();
    saveButton.disabled = true;
    try {
      /** @type {{ variants: { id: number, name: string, row: number }[] }} */
      const made = await api(`/api/sweeps/${sweep.id}/variants`, { method: "POST", body: { rows: list, names: stem ? list.map((r) => `${stem}-v${r}`) : undefined } });
      const ids = made.variants.map((v) => v.id).join(",");
      saved.replaceChildren(
        h("p", { class: "ok" }, `Saved ${made.variants.length} vehicle variant${made.variants.length === 1 ? "" : "s"}:`),
        h("ul", { id: "sweep-saved" }, made.variants.map((v) => h("li", { dataset: { vehicle: v.id, row: v.row } }, h("strong", {}, v.name), ` (row ${v.row}, variant id ${v.id})`))),
        h("p", { class: "actions" }, h("a", { href: `#/sessions?variants=${ids}`, id: "sweep-to-session" }, "New evaluation session with these variants →"), h("a", { href: "#/vehicles" }, "Vehicle variants")),
      );
    } catch (error) {
      const fields = error instanceof ApiError ? error.errors : [];
      saved.replaceChildren(errorBox(error), ...fields.map((e) => h("div", { class: "field-error" }, `${e.field}: ${e.message}`)));
    } finally {
      saveButton.disabled = picked.size === 0;
    }
  });
  const saveSection = h(
    "section",
    { class: "card", id: "sweep-save-section" },
    h("h2", {}, "Save picked rows as vehicle variants"),
    h("p", {}, "Each picked row becomes a vehicle variant (the sweep's vehicle with that row's values), all in one step, ready for a panel session. Names: ", h("code", {}, `PREFIX-v<row>`), ", or ", h("code", {}, `sweep${sweep.id}-v<row>`), " without a prefix."),
    h("p", { class: "actions" }, pickedText),
    h("p", { class: "actions" }, h("label", {}, "Name prefix (optional) ", prefix), saveButton),
    saved,
  );

  holder.replaceChildren(summary, bestTable, paretoSection, parallelSection, sensitivitySection, variantsSection, saveSection);
  syncPicks();
  drawPareto();
  drawParallel();
}

/**
 * One sweep: its definition, progress polled until it ends (variants done, the time left from
 * the progress seen so far), then its results or its error; returns what stops the polling.
 * @param {HTMLElement} main
 * @param {number} id
 */
export async function sweepPage(main, id) {
  const title = h("h1");
  const facts = h("div", { id: "sweep-facts" });
  const bar = h("progress", { id: "sweep-progress", max: 1, value: 0 });
  const progressText = h("span", { id: "sweep-progress-text" });
  const failure = h("div", { id: "sweep-failure" });
  const holder = h("div", { id: "sweep-results" });
  const remove = h("button", { type: "button", class: "danger", id: "sweep-delete" }, "Delete sweep");
  const deleteMessage = h("span");
  const head = h(
    "section",
    { class: "card", id: "sweep-head" },
    title,
    facts,
    h("p", { class: "meter" }, h("label", {}, "Progress ", bar), " ", progressText),
    failure,
    h("p", { class: "actions" }, h("a", { href: "#/sweeps" }, "← All sweeps"), remove, deleteMessage),
  );
  main.replaceChildren(head, holder);
  /** @type {ReturnType<typeof setTimeout> | undefined} */
  let timer;
  let stopped = false;
  /** @type {{ t: number, p: number } | null} the first progress seen while it ran */
  let first = null;
  /** @type {Sweep | null} */
  let current = null;
  remove.addEventListener("click", async () => {
    if (!current) return;
    try {
      if (await confirmDelete(current)) location.hash = "#/sweeps";
    } catch (error) {
      deleteMessage.replaceChildren(errorBox(error));
    }
  });
  /** @param {Sweep} sweep */
  const render = (sweep) => {
    const d = sweep.definition;
    title.replaceChildren(`Sweep #${sweep.id}: ${sweep.vehicle} `, statusBadge(sweep));
    facts.replaceChildren(
      h("p", {}, `${sweep.variants} variants (${sweep.sample}${d.n ? `, n = ${d.n}` : ""}, seed ${d.seed}) × ${sweep.condition_count} conditions; ${d.reference ? `predicted scores anchored to ${d.reference}` : "absolute predicted scores"}. Created ${when(sweep.created_at)}, started ${when(sweep.started_at)}, finished ${when(sweep.finished_at)}.`),
      table(
        ["Varied parameter", "Start", "Stop", "Levels"],
        d.vary.map((v) => h("tr", { dataset: { path: v.path } }, h("td", {}, h("code", {}, v.path)), h("td", { class: "num" }, short(v.start, 6)), h("td", { class: "num" }, short(v.stop, 6)), h("td", { class: "num" }, v.count ?? "–"))),
        { id: "sweep-definition", class: "data" },
      ),
      h("p", { class: "small muted" }, `Conditions: ${d.conditions.join(", ")}`),
    );
    bar.value = sweep.progress;
    const done = Math.round(sweep.progress * sweep.variants);
    const parts = [`${sweep.status}: ${done} of ${sweep.variants} variants done (${Math.round(sweep.progress * 100)} %)`];
    if (active(sweep)) {
      const now = { t: performance.now(), p: sweep.progress };
      if (sweep.status === "running" && first === null) first = now;
      const left = first ? secondsLeft(first, now) : null;
      parts.push(left === null ? "time left: estimated once it progresses" : `about ${duration(left)} left`);
      parts.push(
        sweep.sim_s_per_wall_s === null
          ? "simulated s per wall s: once a variant is done"
          : `${short(sweep.sim_s_per_wall_s, 3)} simulated s per wall s so far`,
      );
    } else if (sweep.execution) {
      const ex = sweep.execution;
      parts.push(`${short(ex.sim_s_per_wall_s, 3)} simulated s per wall s over ${duration(ex.wall_s)}`);
    }
    progressText.textContent = parts.join(" · ");
    remove.disabled = active(sweep);
    remove.title = active(sweep) ? "a sweep can be deleted once it ended" : "";
  };
  const poll = async () => {
    /** @type {Sweep} */
    const sweep = await api(`/api/sweeps/${id}`);
    if (stopped) return;
    current = sweep;
    render(sweep);
    if (sweep.status === "done") {
      holder.replaceChildren(h("p", { class: "muted" }, "loading the variant table…"));
      await results(holder, sweep).catch((error) => holder.replaceChildren(errorBox(error)));
    } else if (sweep.status === "failed") {
      failure.replaceChildren(h("div", { class: "error", role: "alert", id: "sweep-error" }, `The sweep failed: ${sweep.error || "no reason recorded"}`));
    } else {
      timer = setTimeout(() => poll().catch((error) => failure.replaceChildren(errorBox(error))), POLL_MS);
    }
  };
  await poll();
  return () => {
    stopped = true;
    clearTimeout(timer);
  };
}
