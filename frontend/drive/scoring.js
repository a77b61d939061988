// @ts-check
// The scoring form of a driven trial: one 1–7 radio group per indicator of its condition (the
// reference score marked), a comment, and the submission (PUT /api/sessions/{id}/scores).
//
// From the keyboard (outside a drive the keys belong to the page, not to the pedals): Tab goes
// from group to group, the arrows move within one and choose, Space chooses the focused score,
// and a digit key chooses that score.
//
// Scores belong to the drive they were given for: after the trial was driven again the form
// starts empty and asks for new scores (the earlier ones are kept in the history).
//
// While the session is not open the form is disabled and says so in one sentence; a submission
// the server refuses shows the server's own sentence (and a refusal because the session closed
// meanwhile is passed on to the page: onSessionStatusSeen).
//
// In a session with a reference vehicle every condition starts with the reference (labelled
// "Reference"): the form then says that 4 means "as good as the reference you just drove" and
// offers to drive the reference again before scoring (its drive moves no scores). A reference
// that is not scored gets no form: the panel says so and leads on to the next trial (or back
// to the trial whose form opened it).

import { ApiError } from "../common/api.js";
import { byId, h } from "../common/dom.js";
import { api, problem } from "./client.js";
import { referenceOf, state, toDo } from "./state.js";
import { loadTrials, selectTrial } from "./trials.js";

/** @typedef {import("./state.js").Me} Me */
/** @typedef {import("./state.js").Trial} Trial */

// What each indicator asks (paper §5), shown under its name in the scoring panel.
/** @type {Record<string, string>} */
const INDICATOR_HINTS = {
  response: "How promptly the car reacts when you press the pedal.",
  feeling: "The push-back feeling: is the acceleration as strong as the pedal suggests?",
  jerk: "Shocks and jolts when the drive force builds up or drops.",
  pitch: "How much the body nods (pitches) during the manoeuvre.",
  shrugging: "Surging or shuffling while you hold a constant speed.",
  controllability: "How easily you can hold the speed you want.",
  speed_response: "How the speed follows pressing and releasing the pedal.",
};

/**
 * An indicator's name as shown: "speed_response" -> "Speed response".
 * @param {string} text
 */
function label(text) {
  return text.replaceAll("_", " ").replace(/^./, (c) => c.toUpperCase());
}

/**
 * One indicator's radio group, with the trial's score chosen.
 * @param {Me} me
 * @param {Trial} trial
 * @param {string} indicator
 */
function indicatorScale(me, trial, indicator) {
  const labels = me.scale.labels;
  const options = [];
  for (let value = me.scale.minimum; value <= me.scale.maximum; value += 1) {
    const input = h("input", { type: "radio", name: `score-${indicator}`, value: String(value), dataset: { indicator } });
    if (trial.scores[indicator] === value) input.checked = true;
    options.push(
      h(
        "label",
        { class: value === me.scale.reference_score ? "reference" : null },
        input,
        h("b", {}, String(value)),
        h("span", {}, labels[value] || labels[String(value)]),
      ),
    );
  }
  const nameId = `indicator-${indicator}`;
  const group = h("div", { class: "scale", role: "radiogroup", "aria-labelledby": nameId, onkeydown: pickByDigit }, options);
  return h(
    "div",
    { class: "indicator" },
    h("div", { class: "name", id: nameId }, label(indicator)),
    h("div", { class: "hint" }, INDICATOR_HINTS[indicator] || ""),
    group,
  );
}

/**
 * A digit key in a radio group chooses that score (and focuses it).
 * @param {KeyboardEvent} event
 */
function pickByDigit(event) {
  if (event.altKey || event.ctrlKey || event.metaKey) return;
  const match = /^(?:Digit|Numpad)([0-9])$/.exec(event.code);
  const group = /** @type {HTMLElement} */ (event.currentTarget);
  if (!match) return;
  const input = group.querySelector(`input[value="${match[1]}"]`);
  if (!(input instanceof HTMLInputElement)) return;
  event.preventDefault();
  input.checked = true;
  input.focus();
  input.dispatchEvent(new Event("change", { bubbles: true }));
}

/** Put the focus on the first indicator's chosen score (or its first), for the keyboard. */
export function focusScoring() {
  const first = document.querySelector("#indicators .scale");
  if (!first) return;
  const input = first.querySelector("input:checked") || first.querySelector("input");
  if (input instanceof HTMLInputElement) input.focus();
}

const RESCORE = "You drove this again: please score it again (your earlier scores are kept in the history).";
const DEFAULT_ANCHOR = "1 Severe … 7 Excellent. 4 Fair is the reference (conventional) vehicle.";

/**
 * What the scale's 4 means for `trial`: the reference just driven, in a session with one.
 * @param {Trial} trial
 */
function anchorText(trial) {
  const me = /** @type {Me} */ (state.me);
  if (!me.reference) return DEFAULT_ANCHOR;
  if (trial.reference) {
    return `1 Severe … 7 Excellent. This is the reference (${me.reference}): score it as you felt it; 4 Fair is what it stands for.`;
  }
  return `1 Severe … 7 Excellent. 4 = as good as the reference you just drove (${me.reference}).`;
}

/**
 * The trial to go to after the drive-only reference `reference`: the one whose form opened
 * it, else the next trial of its condition that still asks for something, else the next one.
 * @param {Trial} reference
 */
function afterReference(reference) {
  const back = state.returnTo === null ? null : state.trials.find((t) => t.id === state.returnTo);
  if (back) return { trial: back, text: `Back to ${back.vehicle_label}` };
  const index = state.trials.findIndex((t) => t.id === reference.id);
  const later = state.trials.slice(index + 1);
  const next = later.find((t) => t.condition.id === reference.condition.id && toDo(t)) || later.find(toDo) || null;
  return next ? { trial: next, text: `Next: ${next.vehicle_label}` } : null;
}

/** The panel of a drive-only reference trial once driven: what it is for, and where next. */
function renderReferenceNote() {
  const note = byId("reference-note");
  const trial = state.current;
  const show = Boolean(trial && trial.scored === false && (trial.finished_at || state.phase === "finished") && state.phase !== "driving");
  note.hidden = !show;
  if (!show || !trial) return;
  const next = afterReference(trial);
  byId("reference-text").textContent =
    "This is the reference: it is not scored. Remember how it felt: 4 on the scale of the vehicles that follow means as good as this car." +
    (next ? "" : " You have driven every trial.");
  const button = byId("after-reference", HTMLButtonElement);
  button.hidden = !next;
  if (next) {
    button.textContent = next.text;
    button.onclick = () => selectTrial(next.trial.id);
  }
}

/** @type {(status: Me["session_status"]) => void} */
let statusSeen = () => {};

/**
 * Call `callback` with the session's status when a refused submission found it changed.
 * @param {(status: Me["session_status"]) => void} callback
 */
export function onSessionStatusSeen(callback) {
  statusSeen = callback;
}

/**
 * Why the form is disabled, in one sentence, or "" while scores can be submitted.
 * @param {Me} me
 * @param {Trial} trial
 */
function closedText(me, trial) {
  if (state.ended) return "This invite link no longer works: scores cannot be submitted here.";
  if (me.session_status === "draft") return "The session is not open yet: scores can be submitted once it is.";
  if (me.session_status !== "closed") return "";
  return Object.keys(trial.scores).length
    ? "The session is closed: the scores you submitted are kept; they can no longer be changed."
    : "The session is closed: scores can no longer be submitted.";
}

/** The form for the chosen trial once it was driven, hidden while driving; built once per drive. */
export function renderScoring() {
  const form = byId("scoring", HTMLFormElement);
  const trial = state.current;
  renderReferenceNote();
  const driven = trial && (trial.finished_at || state.phase === "finished");
  // a drive of a set is answered with its set (answer.js), not scored; a drive-only reference
  // is not scored either
  form.hidden = !driven || state.phase === "driving" || (trial !== null && (trial.scored === false || trial.set_id !== null));
  if (form.hidden || !trial) return;
  const me = /** @type {Me} */ (state.me);
  const closed = closedText(me, trial);
  byId("score-fields", HTMLFieldSetElement).disabled = closed !== "";
  const note = byId("score-closed");
  note.textContent = closed;
  note.hidden = closed === "";
  byId("scale-anchor").textContent = anchorText(trial);
  const reference = referenceOf(trial);
  const again = byId("drive-reference", HTMLButtonElement);
  again.hidden = !reference;
  again.onclick = reference ? () => selectTrial(reference.id, { returnTo: trial.id }) : null;
  const box = byId("indicators");
  const drive = String(trial.drive_number);
  if (box.dataset.trial === String(trial.id) && box.dataset.drive === drive && box.children.length) return;
  box.dataset.trial = String(trial.id);
  box.dataset.drive = drive;
  box.replaceChildren(...trial.condition.indicators.map((indicator) => indicatorScale(me, trial, indicator)));
  const comments = Object.values(trial.comments || {});
  byId("comment", HTMLTextAreaElement).value = comments.length ? comments[0] : "";
  byId("score-status").textContent = trial.complete
    ? "Scored. You can revise the scores until the session closes."
    : trial.earlier_scores > 0
      ? RESCORE
      : "";
}

/**
 * Submit the chosen trial's scores (every indicator needed), then show the next trial to score.
 * @param {SubmitEvent} event
 */
export async function submitScores(event) {
  event.preventDefault();
  const trial = /** @type {Trial} */ (state.current);
  const me = /** @type {Me} */ (state.me);
  const status = byId("score-status");
  const comment = byId("comment", HTMLTextAreaElement).value.trim();
  const chosen = /** @type {HTMLInputElement[]} */ ([...document.querySelectorAll("#indicators input:checked")]);
  const missing = trial.condition.indicators.filter(
    (indicator) => !chosen.some((input) => input.dataset.indicator === indicator),
  );
  if (missing.length) {
    status.textContent = `Please score: ${missing.map(label).join(", ")}.`;
    return;
  }
  const scores = chosen.map((input) => ({
    trial_id: trial.id,
    indicator: input.dataset.indicator,
    score: Number(input.value),
    comment: comment || null,
  }));
  try {
    await api(`/api/sessions/${me.session_id}/scores`, { method: "PUT", body: { scores } });
    await loadTrials();
    byId("indicators").dataset.trial = "";
    renderScoring();
    status.textContent = "Saved. You can revise the scores until the session closes.";
    const next = state.trials.find(toDo);
    if (next && next.id !== trial.id) status.textContent += ` Next: ${next.condition.id}.`;
  } catch (error) {
    // the server's sentence, as it says it (never its status code)
    const said = (error instanceof ApiError ? error.message : problem(error)) || "the server did not answer";
    status.textContent = `Not saved: ${said.replace(/\.?$/, ".")}`;
    if (error instanceof ApiError && error.status === 409) {
      try {
        const now = await api("/api/me"); // the session may have closed unseen
        if (now.session_status !== me.session_status) statusSeen(now.session_status);
      } catch {
        // the sentence above says enough
      }
    }
  }
}
