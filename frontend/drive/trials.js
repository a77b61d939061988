// @ts-check
// The evaluator's trials: the list with each trial's state and the scored count, and the
// choice of the trial to drive and score. In a session of sets (a difference test, a
// staircase) the trials are the sets' drives, listed as "Set 2 · Drive 1", and a set is done
// once answered.

import { byId, h } from "../common/dom.js";
import { api } from "./client.js";
import { state } from "./state.js";

/** @typedef {import("./state.js").Trial} Trial */

/** @type {(trial: Trial) => void} */
let chosen = () => {};

/**
 * The set of drives `trial` belongs to, if any.
 * @param {Trial} trial
 */
export function setOf(trial) {
  return trial.set_id === null ? null : state.sets.find((s) => s.id === trial.set_id) || null;
}

/**
 * "scored" (a drive of a set: "answered"), "drive again" (the last drive did not follow the
 * instructions), "partly scored", "driven" or "to drive"; a drive-only reference trial is
 * "driven" or "to drive".
 * @param {Trial} trial
 */
function trialState(trial) {
  if (trial.scored === false) return trial.finished_at ? "driven" : "to drive";
  if (trial.complete) return trial.set_id === null ? "scored" : "answered";
  if (trial.protocol_ok === false) return "drive again";
  if (Object.keys(trial.scores).length) return "partly scored";
  return trial.finished_at ? "driven" : "to drive";
}

/** The trial list, the chosen trial marked, and "n of m scored". */
export function renderTrials() {
  const list = byId("trial-list");
  list.replaceChildren();
  state.trials.forEach((trial, index) => {
    const stateText = trialState(trial);
    const current = state.current && trial.id === state.current.id;
    const set = setOf(trial);
    const name = set ? `Set ${set.position + 1} · ${trial.vehicle_label} · ${trial.condition.id}` : `${index + 1}. ${trial.condition.id} · ${trial.vehicle_label}`;
    const button = h(
      "button",
      {
        type: "button",
        dataset: trial.reference ? { trial: trial.id, reference: "true" } : { trial: trial.id },
        class: [current ? "current" : "", trial.reference ? "reference" : ""].join(" ").trim() || null,
        onclick: () => selectTrial(trial.id),
      },
      h("span", { class: "name" }, name),
      h("span", { class: `state ${trial.complete ? "scored" : ""}` }, stateText),
    );
    list.append(h("li", {}, button));
  });
  if (state.sets.length) {
    const answered = state.sets.filter((s) => s.answer !== null).length;
    byId("progress").textContent = `${answered} of ${state.sets.length} sets answered`;
    return;
  }
  const scored = state.trials.filter((t) => t.scored !== false); // a drive-only reference is not
  const done = scored.filter((t) => t.complete).length;
  byId("progress").textContent = `${done} of ${scored.length} scored`;
}

/** Fetch the trials again (the chosen one updated) and show them. */
export async function loadTrials() {
  const me = /** @type {import("./state.js").Me} */ (state.me);
  const sets = me.session_kind === "rating" ? Promise.resolve([]) : api(`/api/sessions/${me.session_id}/sets`);
  [state.trials, state.sets] = await Promise.all([api(`/api/sessions/${me.session_id}/trials`), sets]);
  if (state.current) state.current = state.trials.find((t) => t.id === state.current?.id) || null;
  renderTrials();
}

/**
 * Call `callback` with each trial chosen, once the page state is reset to it.
 * @param {(trial: Trial) => void} callback
 */
export function onTrialChosen(callback) {
  chosen = callback;
}

/**
 * Choose the trial `trialId`: closes the drive socket of the one before (the same trial
 * again keeps its socket). `returnTo`: the trial to lead back to after it (a reference opened
 * from a score form).
 * @param {number} trialId
 * @param {{ returnTo?: number | null }} [options]
 */
export function selectTrial(trialId, { returnTo = null } = {}) {
  const trial = state.trials.find((t) => t.id === trialId);
  if (!trial) return;
  if (state.connection && state.current && state.current.id === trialId) return;
  state.returnTo = returnTo;
  if (state.connection) state.connection.close();
  state.current = trial;
  state.drive = null;
  state.phase = "ready";
  state.lastState = null;
  state.lost = null;
  state.outcome = "";
  state.aborting = false;
  renderTrials();
  chosen(trial);
}
