// @ts-check
// The result of a difference test (GET /api/sessions/{id}/discrimination): per condition and
// pooled, the correct answers against chance (exact binomial p), Thurstonian d′ with its
// interval, and the evaluators needed for the target power; the sets and their answers.

import { fmt, h, table } from "../common/dom.js";
import { api } from "./client.js";

/**
 * One condition's test (DifferenceTestOut).
 * @typedef {object} TestRow
 * @property {string} condition
 * @property {number} answered
 * @property {number} correct
 * @property {number | null} proportion
 * @property {number | null} p_value
 * @property {boolean | null} significant
 * @property {number | null} critical_correct
 * @property {[number, number] | null} proportion_ci
 * @property {number | null} d_prime
 * @property {[number, number | null] | null} d_prime_ci
 * @property {number | null} d_prime_for_power
 * @property {number | null} evaluators_for_power
 * @property {number | null} power_at_answered
 * @property {Record<string, number>} orders
 * @property {Record<string, number>} chosen
 */

/**
 * @typedef {object} Discrimination
 * @property {string} kind
 * @property {string} protocol
 * @property {number} chance
 * @property {string} question
 * @property {Record<string, string>} vehicles
 * @property {Record<string, string>} vehicle_names
 * @property {string | null} expected_more
 * @property {number} alpha
 * @property {number} target_power
 * @property {number} sets
 * @property {number} answered
 * @property {TestRow[]} conditions
 * @property {TestRow} overall
 * @property {string[]} notes
 */

/** @param {number | null} p */
function pText(p) {
  if (p === null) return "–";
  return p < 0.001 ? p.toExponential(1) : p.toFixed(4);
}

/**
 * @param {[number, number | null] | null} range
 * @param {number} [digits]
 */
function interval(range, digits = 2) {
  if (!range) return "–";
  return `[${fmt(range[0], digits)}, ${range[1] === null ? "∞" : fmt(range[1], digits)}]`;
}

/**
 * @param {Discrimination} result
 */
function resultTable(result) {
  const rows = [...result.conditions, result.overall];
  return table(
    ["Condition", "Answered", "Correct", "Proportion [95 % CI]", "p (one-sided)", "Significant", "Needed correct", "d′ [95 % CI]", `Evaluators for power ${result.target_power}`, "Power now", result.protocol === "two_afc" ? "Chosen" : "Orders"],
    rows.map((r) =>
      h(
        "tr",
        { dataset: { condition: r.condition }, class: r.condition === "all" ? "total" : "" },
        h("td", {}, r.condition === "all" ? "all conditions" : r.condition),
        h("td", { class: "num answered" }, r.answered),
        h("td", { class: "num correct" }, r.correct),
        h("td", { class: "num" }, r.proportion === null ? "–" : `${fmt(r.proportion)} ${interval(r.proportion_ci)}`),
        h("td", { class: "num p" }, pText(r.p_value)),
        h("td", {}, r.significant === null ? "–" : r.significant ? "yes" : "no"),
        h("td", { class: "num" }, r.critical_correct ?? "–"),
        h("td", { class: "num d-prime" }, r.proportion === null ? "–" : `${r.d_prime === null ? "∞" : fmt(r.d_prime)} ${interval(r.d_prime_ci)}`),
        h("td", { class: "num needed" }, r.evaluators_for_power === null ? "–" : `${r.evaluators_for_power} (d′ ${fmt(r.d_prime_for_power)})`),
        h("td", { class: "num" }, fmt(r.power_at_answered)),
        h("td", {}, Object.entries(result.protocol === "two_afc" ? r.chosen : r.orders).map(([k, n]) => `${k}: ${n}`).join(", ")),
      ),
    ),
    { id: "discrimination", class: "data" },
  );
}

/**
 * The result page of difference test `id`; `query` ("d_prime=1&power=0.9") is passed on.
 * @param {HTMLElement} main
 * @param {number} id
 * @param {string} [query]
 */
export async function discriminationPage(main, id, query = "") {
  const params = new URLSearchParams(query);
  /** @type {[Discrimination, { name: string }]} */
  const [result, session] = await Promise.all([api(`/api/sessions/${id}/discrimination${query ? `?${params}` : ""}`), api(`/api/sessions/${id}`)]);
  const dPrime = h("input", { type: "number", id: "d-prime", min: 0.05, max: 6, step: 0.05, size: 5, value: params.get("d_prime") || "", placeholder: "observed" });
  const power = h("input", { type: "number", id: "power", min: 0.5, max: 0.99, step: 0.05, size: 5, value: params.get("power") || String(result.target_power) });
  const apply = () => {
    const next = new URLSearchParams();
    if (dPrime.value) next.set("d_prime", dPrime.value);
    if (power.value) next.set("power", power.value);
    location.hash = `#/sessions/${id}/discrimination${next.toString() ? `?${next}` : ""}`;
  };
  const names = Object.entries(result.vehicles).map(([letter, label]) => `${letter} = ${label} (${result.vehicle_names[label]})`).join(", ");
  main.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h1", {}, `Difference test — ${session.name}`),
      h("p", {}, h("a", { href: `#/sessions/${id}` }, "← session"), " · ", h("a", { href: `#/sessions/${id}/progress` }, "progress"), ` · ${result.kind.replace("_", "–")} · chance ${fmt(result.chance, 3)} · ${result.answered} of ${result.sets} sets answered`),
      h("p", {}, "Question: ", h("em", { id: "question" }, result.question)),
      h("p", { class: "muted" }, `Vehicles: ${names}.`, result.expected_more ? ` Expected to have more: ${result.expected_more}.` : ""),
      h("p", {}, h("label", {}, "Sample size for d′ ", dPrime), " ", h("label", {}, "power ", power), " ", h("button", { type: "button", id: "apply-power", onclick: apply }, "Apply")),
      h("div", { class: "scroll" }, resultTable(result)),
      result.notes.map((n) => h("p", { class: "muted note" }, n)),
    ),
  );
  return null;
}

