// @ts-check
// Live progress: evaluators × (vehicle × condition), scored / partial / driven / pending,
// refreshed every few seconds while the page is shown.

import { errorBox, h } from "../common/dom.js";
import { api } from "./client.js";

/** @typedef {"scored" | "partial" | "driven" | "pending"} CellState */

/**
 * GET /api/sessions/{id}/progress: `matrix[e][c]` of evaluator e and column c.
 * @typedef {object} Progress
 * @property {{ id: number, name: string }[]} evaluators
 * @property {{ label: string, condition: string, session_variant_id: number, replicate: number, reference?: boolean, scored?: boolean }[]} columns
 *   a drive-only reference's columns (`scored` false) are shown but not counted
 * @property {CellState[][]} matrix
 * @property {number} scored_cells
 * @property {number} total_cells
 */

const REFRESH_MS = 3000;
/** @type {Record<CellState, string>} */
const SYMBOL = { scored: "●", partial: "◐", driven: "○", pending: "·" };

/** @param {Progress} data */
function render(data) {
  const replicated = data.columns.some((c) => c.replicate > 1);
  /** @param {Progress["columns"][number]} c "Vehicle A start_30" (with replicates: "… #2") */
  const name = (c) => `${c.label} ${c.condition}${replicated ? ` #${c.replicate}` : ""}`;
  const header = h(
    "tr",
    {},
    h("th", {}, "Evaluator"),
    data.columns.map((c) => h("th", { class: c.reference ? "vertical reference" : "vertical", title: `${name(c)}${c.scored === false ? " (driven, not scored)" : ""}` }, h("span", {}, name(c)))),
    h("th", {}, "Done"),
  );
  const rows = data.evaluators.map((e, i) => {
    const states = data.matrix[i];
    const counted = states.filter((_, j) => data.columns[j].scored !== false);
    const done = counted.filter((s) => s === "scored").length;
    return h(
      "tr",
      { dataset: { evaluator: e.id } },
      h("th", {}, e.name),
      states.map((s, j) =>
        h(
          "td",
          {
            class: `state ${s}`,
            title: `${e.name} · ${name(data.columns[j])}: ${s}`,
            dataset: { state: s, variant: data.columns[j].session_variant_id, condition: data.columns[j].condition, replicate: data.columns[j].replicate },
          },
          SYMBOL[s],
        ),
      ),
      h("td", { class: "num done" }, `${done}/${counted.length}`),
    );
  });
  return h("table", { class: "progress-matrix", id: "progress" }, h("thead", {}, header), h("tbody", {}, rows));
}

/**
 * The progress matrix of session `id`; returns a cleanup that stops the refresh.
 * @param {HTMLElement} main
 * @param {number} id
 */
export async function progressPage(main, id) {
  const session = await api(`/api/sessions/${id}`);
  const holder = h("div", { class: "scroll" });
  const stamp = h("span", { class: "muted", id: "progress-updated" });
  const summary = h("span", { id: "progress-summary" });
  const legend = Object.entries(SYMBOL).map(([s, sym]) => h("span", { class: `state ${s} legend` }, `${sym} ${s}`));
  main.replaceChildren(
    h(
      "section",
      { class: "card" },
      h("h1", {}, `Progress — ${session.name}`),
      h("p", {}, h("a", { href: `#/sessions/${id}` }, "← session"), " · ", h("a", { href: `#/sessions/${id}/results` }, "results")),
      h("p", {}, legend, " · ", summary, " · ", stamp),
      holder,
    ),
  );
  async function refresh() {
    try {
      const data = await api(`/api/sessions/${id}/progress`);
      holder.replaceChildren(render(data));
      summary.textContent = `${data.scored_cells}/${data.total_cells} scored`;
      stamp.textContent = `updated ${new Date().toLocaleTimeString()} (refreshes every ${REFRESH_MS / 1000} s)`;
    } catch (error) {
      holder.replaceChildren(errorBox(error));
    }
  }
  await refresh();
  const timer = setInterval(refresh, REFRESH_MS);
  return () => clearInterval(timer);
}
