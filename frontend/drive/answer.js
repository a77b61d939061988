// @ts-check
// The answer form of a set of drives (a difference test, a staircase): the set's drives, each
// driven or not, the way to the next one, then the question with one choice per drive it
// offers, and the answer (POST /api/sessions/{id}/sets/{set}/answer). Answers are final.

import { byId, h } from "../common/dom.js";
import { api, problem } from "./client.js";
import { state } from "./state.js";
import { loadTrials, selectTrial, setOf } from "./trials.js";

/** @typedef {import("./state.js").DriveSet} DriveSet */

/** The form for the chosen trial's set, hidden for a rated trial and while driving. */
export function renderAnswer() {
  const form = byId("answer", HTMLFormElement);
  const trial = state.current;
  const set = trial ? setOf(trial) : null;
  form.hidden = !set || state.phase === "driving";
  if (form.hidden || !set || !trial) return;
  const driven = set.drives.filter((d) => d.driven || (d.trial_id === trial.id && state.phase === "finished"));
  const next = set.drives.find((d) => !driven.includes(d) && d.trial_id !== trial.id);
  byId("answer-drives").replaceChildren(
    ...set.drives.map((d) =>
      h(
        "li",
        { class: d.trial_id === trial.id ? "current" : null, dataset: { drive: d.drive } },
        `Drive ${d.drive}: ${driven.includes(d) ? "driven" : "not driven yet"}`,
      ),
    ),
  );
  const nextButton = byId("next-drive", HTMLButtonElement);
  nextButton.hidden = !next || set.answer !== null;
  if (next) {
    nextButton.textContent = `Go to Drive ${next.drive}`;
    nextButton.dataset.trial = String(next.trial_id);
  }
  byId("answer-question").textContent = set.question;
  const box = byId("answer-choices");
  if (box.dataset.set !== String(set.id) || box.dataset.answer !== String(set.answer)) {
    box.dataset.set = String(set.id);
    box.dataset.answer = String(set.answer);
    box.replaceChildren(
      ...set.choices.map((drive) => {
        const input = h("input", { type: "radio", name: "answer-drive", value: String(drive), checked: set.answer === drive, disabled: set.answer !== null });
        return h("label", { class: "choice" }, input, ` Drive ${drive}`);
      }),
    );
  }
  const all = driven.length === set.drives.length || Boolean(state.me && state.me.allow_scoring_without_drive);
  byId("answer-submit", HTMLButtonElement).disabled = set.answer !== null || !all || state.ended || !state.me || state.me.session_status !== "open";
  const status = byId("answer-status");
  if (set.answer !== null) status.textContent = `Answered: Drive ${set.answer}.`;
  else if (!all) status.textContent = `Drive all ${set.drives.length} drives of this set, then answer.`;
  else if (!status.dataset.kept) status.textContent = "";
  delete status.dataset.kept;
}

/** Go to the set's next drive not driven yet. */
export function goToNextDrive() {
  const id = Number(byId("next-drive").dataset.trial);
  if (id) selectTrial(id);
}

/**
 * Send the chosen drive as the set's answer, then show the next set to drive.
 * @param {SubmitEvent} event
 */
export async function submitAnswer(event) {
  event.preventDefault();
  const trial = state.current;
  const set = trial ? setOf(trial) : null;
  const me = state.me;
  const status = byId("answer-status");
  if (!set || !me) return;
  const chosen = document.querySelector("#answer-choices input:checked");
  if (!(chosen instanceof HTMLInputElement)) {
    status.textContent = "Please choose a drive.";
    return;
  }
  try {
    await api(`/api/sessions/${me.session_id}/sets/${set.id}/answer`, { method: "POST", body: { drive: Number(chosen.value) } });
  } catch (error) {
    status.textContent = `Not saved: ${problem(error)}`;
    return;
  }
  await loadTrials();
  const left = state.sets.find((s) => s.answer === null);
  const first = left ? state.trials.find((t) => t.set_id === left.id && !t.finished_at) || state.trials.find((t) => t.set_id === left.id) : null;
  if (first) selectTrial(first.id);
  renderAnswer();
  const saved = `Answer saved: Drive ${chosen.value}.`;
  status.textContent = left ? `${saved} Next: set ${left.position + 1}.` : `${saved} That was your last set: thank you.`;
  status.dataset.kept = "1";
}
