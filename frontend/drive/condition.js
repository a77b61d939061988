// @ts-check
// The condition panel: the chosen trial's condition and vehicle, the drive's instructions,
// which drive controls are enabled, and the status line under them: the drive's state or what
// became of it, with the server's notices for a few seconds each, in plain words. (Engineering
// details, such as the real-time loop's lateness, stay in the stored trial for the admin.)

import { byId, h } from "../common/dom.js";
import { state } from "./state.js";

/** @typedef {import("./connection.js").Notice} Notice */

/** The condition's title and description, the instructions, then the controls. */
export function renderCondition() {
  const trial = state.current;
  byId("condition-title").textContent = trial ? trial.condition.id : "–";
  const what = trial && trial.reference ? " — drive it first: the vehicles of this condition are scored against it" : "";
  byId("vehicle-label").textContent = trial
    ? `${trial.vehicle_label}${trial.vehicle_name ? ` (${trial.vehicle_name})` : ""}${what} · ${trial.condition.description}`
    : "";
  const steps = state.drive ? state.drive.instructions : [];
  // the last step names the keys
  byId("instructions").replaceChildren(...steps.map((text, index) => h("li", { class: index === steps.length - 1 ? "keys" : null }, text)));
  renderControls();
}

/**
 * What the page says about a stored drive that did not follow its condition: each way, in
 * plain words, and the offer to drive again.
 * @param {import("./connection.js").DriveInfo} info
 */
function offProtocol(info) {
  const ways = (info.protocol_violations || []).map((v) => v.message).join(" ");
  return `Drive stored. It did not follow the instructions: ${ways} Please drive it again (Start drive or Drive again); a drive like this one is not counted in the results.`;
}

/** Whether the instructions are shown (they come with the drive's first message). */
export function instructionsShown() {
  return byId("instructions").children.length > 0;
}

/**
 * The notices shown after the status, by slot: the server's ("server": input lost, cruise
 * handed over, …), what the connection did ("link"), the 3D view ("viewer") and the cues
 * ("cues": a cue this browser cannot give); each with the time (performance.now) it shows
 * until, Infinity: until replaced or the phase changes.
 * @typedef {"server" | "link" | "viewer" | "cues"} NoticeSlot
 * @type {Map<NoticeSlot, { text: string, until: number }>}
 */
const notices = new Map();
/** @type {Map<NoticeSlot, ReturnType<typeof setTimeout>>} */
const timers = new Map();

/**
 * The server's notice codes in the evaluator's words, and how long each shows (ms).
 * @type {Record<string, [string | null, number]>}
 */
const NOTICES = {
  input_lost: ["No pedal input reaches the car: the pedals are released and the car coasts.", Infinity],
  input_back: ["Pedal input is back.", 3000],
  cruise_handover: ["Cruise assist off: you have the pedals.", 4000],
  cruise_off: ["Cruise assist off.", 4000],
  time_limit: ["The drive reached its time limit and ends now.", Infinity],
  taken_over: [null, 0], // the banner says it
};

/**
 * Show the server's notice `message` in the status line for its time.
 * @param {Notice} message
 */
export function showNotice(message) {
  const [text, ms] = NOTICES[message.code] || [message.message, 4000];
  if (text === null) return;
  setNotice(text, ms, "server");
}

/**
 * Show `text` in the status line's `slot` for `ms` (Infinity: until replaced or the phase
 * changes).
 * @param {string} text
 * @param {number} ms
 * @param {NoticeSlot} [slot]
 */
export function setNotice(text, ms, slot = "server") {
  notices.set(slot, { text, until: performance.now() + ms });
  const timer = timers.get(slot);
  if (timer !== undefined) clearTimeout(timer);
  if (Number.isFinite(ms)) timers.set(slot, setTimeout(renderControls, ms + 20));
  renderControls();
}

/** Drop the notices of the drive (the phase changed): the server's and the 3D view's. */
export function clearNotice() {
  notices.delete("server");
  notices.delete("viewer");
}

/**
 * What became of the drive that just ended, in plain words, from the drive message `info`.
 * @param {import("./connection.js").DriveInfo} info
 * @param {boolean} aborted the evaluator pressed Abort
 * @param {boolean} [inSet] a drive of a set, answered with its set instead of scored
 */
export function outcomeOf(info, aborted, inSet = false) {
  if (info.phase === "finished" && inSet) return "Drive stored. Drive the set's other drives, then answer below.";
  if (info.phase === "finished") {
    if (info.protocol_ok === false) return offProtocol(info);
    if (info.analysis_error) {
      // the analysis did not find the pedal action after the hold (details: the admin's trial)
      return (
        "Drive stored. It did not show the pedal action after holding the start speed as " +
        "the steps describe: score it, or drive it again following the cue."
      );
    }
    if (info.reference && state.current && state.current.scored === false) {
      return "Reference driven: now drive the vehicles of this condition and compare them with it.";
    }
    return "Drive stored. Score it below, or drive it again.";
  }
  if (aborted) return "Drive aborted and discarded: nothing was stored. Start it again when you are ready.";
  if (info.error) return "The drive could not be stored. Please drive it again.";
  return "The drive ended without being stored. Please drive it again.";
}

/** Start/Finish/Abort and cruise assist for the phase and the session; the status line. */
export function renderControls() {
  const driving = state.phase === "driving";
  const open = state.me && state.me.session_status === "open" && !state.ended;
  const live = state.connection !== null && state.link !== "gone";
  byId("start", HTMLButtonElement).disabled = driving || !open || !live;
  byId("finish", HTMLButtonElement).disabled = !driving || !live;
  byId("abort", HTMLButtonElement).disabled = !driving || !live;
  byId("cruise-assist", HTMLInputElement).disabled = !open || !live;
  const info = state.drive;
  let text = "";
  if (!state.me || state.ended) text = "";
  else if (!open) text = `The session is ${state.me.session_status}: no drives now.`;
  else if (driving) text = info && info.resumed ? "Driving (resumed)." : "Driving.";
  else if (state.outcome) text = state.outcome;
  else if (state.current && state.current.finished_at && state.current.scored === false) {
    text = "Reference driven before: drive it again to feel it once more, or go on.";
  } else if (state.current && state.current.finished_at) text = state.current.set_id === null ? "Driven before: score it or drive it again." : "Driven before: drive it again, or go on with the set.";
  const now = performance.now();
  for (const slot of /** @type {NoticeSlot[]} */ (["link", "server", "viewer", "cues"])) {
    const shown = notices.get(slot);
    if (shown && now < shown.until) text = `${text} ${shown.text}`.trim();
  }
  byId("drive-status").textContent = text;
}
