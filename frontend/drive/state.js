// @ts-check
// What the drive page knows: the evaluator and their session (GET /api/me), their trials
// (GET /api/sessions/{id}/trials), the chosen trial and the state of its drive.

/** @typedef {import("./connection.js").DriveConnection} DriveConnection */
/** @typedef {import("./connection.js").DriveInfo} DriveInfo */
/** @typedef {import("./connection.js").Phase} Phase */
/** @typedef {import("./connection.js").VehicleState} VehicleState */

/**
 * The 1–7 scale (backend/schemas.py ScaleOut); `labels` by score.
 * @typedef {{ minimum: number, maximum: number, reference_score: number, labels: Record<string, string> }} Scale
 */

/**
 * The calling evaluator and their session (MeOut).
 * @typedef {object} Me
 * @property {{ id: number, name: string }} evaluator
 * @property {number} session_id
 * @property {string} session_name
 * @property {"draft" | "open" | "closed"} session_status
 * @property {"rating" | "triangle" | "duo_trio" | "paired" | "staircase"} session_kind rating:
 *   score each trial; the others: drive sets of drives and answer a question about each set
 * @property {boolean} allow_scoring_without_drive
 * @property {boolean} engineering_readouts show acceleration while driving
 * @property {string | null} [reference] the session's reference vehicle (null: none): 4 on the
 *   scale is "as good as the reference"
 * @property {boolean} [score_reference] the reference is scored too
 * @property {Scale} scale
 */

/**
 * What the driver does with the accelerator once the initial speed is held (sim_core's
 * PedalProgram): openings 0..1, times in s.
 * @typedef {object} PedalProgram
 * @property {"step" | "ramp" | "hold_speed"} kind
 * @property {number | null} [level]
 * @property {number | null} [apply_time_s]
 * @property {number | null} [ramp_time_s]
 * @property {number | null} [release_after_s]
 */

/**
 * When a run ends: target speed reached, or duration_s after the action's start.
 * @typedef {{ target_speed_kph?: number | null, duration_s?: number | null, max_time_s: number }} EndCriterion
 */

/**
 * One test condition (ConditionOut), as far as the page uses it.
 * @typedef {object} Condition
 * @property {string} id
 * @property {string} description
 * @property {string[]} indicators
 * @property {number} initial_speed_kph
 * @property {PedalProgram} pedal
 * @property {EndCriterion} end
 */

/**
 * One trial of the evaluator (TrialOut), as far as the page uses it.
 * @typedef {object} Trial
 * @property {number} id
 * @property {string} vehicle_label
 * @property {string | null} vehicle_name
 * @property {Condition} condition
 * @property {number | null} set_id the set of drives it belongs to (null: a rated trial)
 * @property {number | null} slot its place in the set (0: Drive 1)
 * @property {string | null} finished_at
 * @property {boolean | null} protocol_ok the stored drive followed its condition (null: unknown)
 * @property {import("./connection.js").ProtocolViolation[]} protocol_violations
 * @property {number} drive_number stored drives (0: not driven yet)
 * @property {number} earlier_scores scores of earlier drives, kept in the history
 * @property {Record<string, number>} scores
 * @property {Record<string, string>} comments
 * @property {boolean} [reference] a trial of the session's reference vehicle (first in its
 *   condition, labelled "Reference", never blinded)
 * @property {boolean} [scored] the trial takes scores (false: a drive-only reference)
 * @property {boolean} complete
 * @property {boolean} drive_running a drive of it runs now (the page resumes it on load)
 */

/**
 * One of the evaluator's sets of drives (SetOut): the question, the drives, the answer.
 * @typedef {object} DriveSet
 * @property {number} id
 * @property {number} position the set's place in the evaluator's order (0 first)
 * @property {string} question
 * @property {number[]} choices the drive numbers the answer may name
 * @property {{ drive: number, trial_id: number, driven: boolean }[]} drives
 * @property {boolean} ready it may be answered now
 * @property {number | null} answer the drive chosen
 */

/**
 * @typedef {object} PageState
 * @property {string | null} token the invite token
 * @property {Me | null} me
 * @property {Trial[]} trials
 * @property {DriveSet[]} sets the sets of drives (sessions other than rating)
 * @property {Trial | null} current the selected trial
 * @property {DriveConnection | null} connection the selected trial's drive socket
 * @property {DriveInfo | null} drive the latest drive info message
 * @property {Phase} phase
 * @property {VehicleState | null} lastState the latest vehicle state message
 * @property {string | null} viewerUrl the 3D view shown
 * @property {"up" | "stale" | "down" | "gone"} link the drive socket: open and fresh, quiet,
 *   reconnecting, or given up (refused, or taken over by another window)
 * @property {{ since: number, wasDriving: boolean } | null} lost since when (performance.now)
 *   the link is not up, and whether a drive ran then
 * @property {string} outcome what became of the last drive, for the status line
 * @property {boolean} aborting Abort was pressed: the drive that ends is discarded
 * @property {boolean} ended the invite link stopped working (replaced, or the session deleted)
 * @property {number | null} returnTo the trial whose score form opened its reference ("Drive
 *   the reference again"): the reference's panel leads back to it
 */

/** @type {PageState} */
export const state = {
  token: null,
  me: null,
  trials: [],
  sets: [],
  current: null,
  connection: null,
  drive: null,
  phase: "ready",
  lastState: null,
  viewerUrl: null,
  link: "down",
  lost: null,
  outcome: "",
  aborting: false,
  ended: false,
  returnTo: null,
};

/**
 * Whether `trial` still asks for something: a trial that takes scores until every indicator
 * is scored, a drive-only reference until it was driven.
 * @param {Trial} trial
 */
export function toDo(trial) {
  return trial.scored === false ? !trial.finished_at : !trial.complete;
}

/**
 * The evaluator's reference trial of `trial`'s condition (null: the session has no reference,
 * or `trial` is it): the one that opened `trial`'s block, the last before it in the order
 * (with replicates the reference opens the condition's block in every round).
 * @param {Trial} trial
 */
export function referenceOf(trial) {
  if (trial.reference) return null;
  const index = state.trials.findIndex((t) => t.id === trial.id);
  const same = state.trials.filter((t, i) => t.reference && t.condition.id === trial.condition.id && (index < 0 || i < index));
  return same.length ? same[same.length - 1] : state.trials.find((t) => t.reference && t.condition.id === trial.condition.id) || null;
}
