// @ts-check
// The evaluator's drive-and-score page (reached from the invite link /evaluate#token=…): the
// wiring of its parts.
//
// REST (client.js): GET /api/me, GET /api/sessions/{id}/trials (trials.js),
// PUT /api/sessions/{id}/scores (scoring.js). Drive socket: connection.js, which also tells a
// lost connection from the silence of the state stream; what the drive did meanwhile is said
// here. Status socket (status.js): the session being closed or re-opened, driving or not; what
// the evaluator can still do is said here. A page loaded while one of the evaluator's drives
// runs (a reload) goes to that trial and resumes the drive. Pedals: pedals.js (key rates:
// keys-dialog.js), sent by hud.js. The 3D view (viewer.js) is the drive's viser viewer, served
// by the studio under /viewer/{key}/ and embedded as a same-origin iframe.
// The session's cue profile (cues.js: the driver's-eye view with motion cueing, sound, rumble,
// and the pedal-to-photon latency) comes with the drive info.

import { byId, query } from "../common/dom.js";
import { goToNextDrive, renderAnswer, submitAnswer } from "./answer.js";
import { api, inviteToken, problem } from "./client.js";
import {
  clearNotice,
  instructionsShown,
  outcomeOf,
  renderCondition,
  renderControls,
  setNotice,
  showNotice,
} from "./condition.js";
import { DriveConnection } from "./connection.js";
import { resetCue } from "./cue.js";
import { Cues } from "./cues.js";
import { gamepadDialog } from "./gamepad-dialog.js";
import { showReadouts, startPedalLoop } from "./hud.js";
import { keysDialog } from "./keys-dialog.js";
import { GamepadPedals, KeyboardPedals } from "./pedals.js";
import { focusScoring, onSessionStatusSeen, renderScoring, submitScores } from "./scoring.js";
import { state, toDo } from "./state.js";
import { StatusConnection } from "./status.js";
import { loadTrials, onTrialChosen, selectTrial } from "./trials.js";
import {
  attachViewer,
  chooseLowRes,
  onViewerReport,
  savedLowRes,
  setViewer,
  showViewerProgress,
} from "./viewer.js";

/** @typedef {import("./connection.js").ServerMessage} ServerMessage */
/** @typedef {import("./connection.js").DriveInfo} DriveInfo */

const keyboard = new KeyboardPedals(() => state.phase === "driving");
const gamepad = new GamepadPedals();
const cruiseAssist = byId("cruise-assist", HTMLInputElement);
const chaseView = byId("chase-view", HTMLInputElement);
const BACK_NOTICE_MS = 15000;
const REOPENED_NOTICE_MS = 15000;
const CLOSED_TEXT =
  "The organiser closed this evaluation session. Your stored drives and the scores you " +
  "submitted are kept. You cannot drive or score now; if the session is re-opened, this page " +
  "lets you go on.";
const CLOSED_MID_DRIVE =
  "The organiser closed this evaluation session. The drive you were doing was stopped and is " +
  "not stored; your earlier stored drives and the scores you submitted are kept. You cannot " +
  "drive or score now; if the session is re-opened, this page lets you go on.";
const RESUMED_TEXT = "Your drive of this trial was still running: it is resumed, you have the pedals again.";
/** The drive socket ended because the session closed: a re-opening connects it again. */
let driveClosedBySession = false;
const CUES_NOTICE_MS = 12000;
const cues = new Cues(
  (message) => state.connection?.send(message),
  (text) => setNotice(text, CUES_NOTICE_MS, "cues"),
);
cues.onFrame = showReadouts;
window.studioCues = cues; // for checks and tests: window.studioCues.snapshot()

/** What the banner says while nothing else is to be said: the session closed, the link ended. */
let standing = "";

/** @param {string} text the alert under the header; "" shows the standing one, if any */
function showBanner(text) {
  const banner = byId("banner");
  const shown = text || standing;
  banner.textContent = shown;
  banner.hidden = !shown;
}

/**
 * The link indicator and the page state for the drive socket being `kind`.
 * @param {"up" | "stale" | "down" | "gone"} kind
 */
function setLink(kind) {
  state.link = kind;
  const link = byId("link");
  link.className = `link ${kind}`;
  link.textContent = { up: "connected", stale: "connection lost", down: "reconnecting…", gone: "offline" }[kind];
  if (kind !== "up" && state.lost === null) {
    // the keys stay as they are held: this page still sees them, and sends them once back
    state.lost = { since: performance.now(), wasDriving: state.phase === "driving" };
  }
  if ((kind === "stale" || kind === "down") && state.lost) {
    showBanner(
      state.lost.wasDriving
        ? "Connection lost: reconnecting… While it is lost the pedals are released and the car " +
            "coasts; the drive goes on, and you get it back when the connection returns."
        : "Connection lost: reconnecting…",
    );
  }
  renderControls();
}

/**
 * The connection is back (`info`: the drive message of a new socket, or null when the same
 * socket's stream resumed): say what happened to the drive meanwhile.
 * @param {DriveInfo | null} info
 */
function connectionBack(info) {
  const lost = state.lost;
  state.lost = null;
  showBanner("");
  if (!lost || !lost.wasDriving) return;
  const seconds = ((performance.now() - lost.since) / 1000).toFixed(1);
  const phase = info ? info.phase : state.phase;
  let text;
  if (phase === "driving") {
    text =
      `The connection was lost for ${seconds} s: the pedals were released while it was lost and ` +
      "the car coasted; the drive continued and is resumed: you have the pedals again.";
  } else if (phase === "finished") {
    text = `The connection was lost for ${seconds} s; meanwhile the drive ended and was stored.`;
  } else {
    text = `The connection was lost for ${seconds} s; meanwhile the drive ended without being stored.`;
  }
  setNotice(text, BACK_NOTICE_MS, "link");
}

/** The drive on this page is over without a word from its socket (it was ended or taken over). */
function dropDrive() {
  keyboard.clear();
  state.phase = "ready";
  state.lastState = null;
  state.aborting = false;
  state.outcome = "";
  setViewer(null);
  showViewerProgress(null);
  clearNotice();
  cues.setDriving(false); // silence, no rumble, the camera at rest
}

/**
 * The session's status is now `status` (from the status socket, the drive socket's close or a
 * refused submission): say what the evaluator can still do, and let the page follow.
 * @param {"draft" | "open" | "closed"} status
 */
function sessionStatus(status) {
  const me = state.me;
  if (!me) return;
  const was = me.session_status;
  me.session_status = status;
  if (status === "closed" && was !== "closed") {
    const midDrive = state.phase === "driving";
    if (midDrive) dropDrive();
    standing = midDrive ? CLOSED_MID_DRIVE : CLOSED_TEXT;
    showBanner(standing);
  } else if (status === "open" && was !== "open") {
    standing = "";
    showBanner("");
    setNotice("The session is open again: you can drive and score.", REOPENED_NOTICE_MS, "link");
    const current = state.current;
    if (current && driveClosedBySession && (state.connection === null || state.link === "gone")) {
      driveClosedBySession = false;
      state.connection?.close();
      state.connection = null;
      connectDrive(current);
    }
  }
  renderCondition();
  renderScoring();
  renderAnswer();
}

/**
 * This page's invite link stopped working (`code` 4410), or its session was deleted (4404) or
 * its token refused (4403): say so; nothing can be done on this page any more.
 * @param {number} code
 */
function linkEnded(code) {
  if (state.phase === "driving") dropDrive();
  if (code === 4410) {
    standing = "A new invite link was issued for you: this one no longer works. Open the new link to go on.";
  } else if (code === 4404) {
    standing = "The evaluation session was deleted: there is nothing more to drive or score.";
  } else {
    standing = "This invite link no longer works.";
  }
  state.ended = true;
  showBanner(standing);
  renderControls();
  renderScoring();
  renderAnswer();
}

/**
 * The 3D view as the drive info says (its viewer once built). With visual cueing the
 * driver's-eye view fills the stage and the 3D chase view is an inset the evaluator switches
 * on ("3D chase view"): the viewer's WebGL runs in this page's thread (a same-origin frame) and,
 * drawn in software, would slow the driver's-eye view down.
 */
function showView() {
  const info = state.drive;
  const driving = Boolean(info && info.phase === "driving");
  const chase = !cues.visual || chaseView.checked;
  byId("chase-control").hidden = !cues.visual;
  query(".stage").classList.toggle("chase", chase);
  showViewerProgress(driving && chase ? "Loading the 3D view…" : null);
  setViewer(driving && chase && info ? info.viewer_url : null);
}

/** @param {ServerMessage} message */
function onMessage(message) {
  if (message.type === "drive") {
    const was = state.phase;
    const back = state.lost !== null;
    state.drive = message;
    state.phase = message.phase;
    cues.configure(message.cues ?? null, message.cue_vehicle ?? null);
    cues.setDriving(message.phase === "driving");
    if (message.phase === "driving" && was !== "driving" && !message.resumed && state.current) {
      resetCue(state.current.condition); // a new drive: the protocol starts again
    }
    if (message.phase !== "driving") {
      state.lastState = null;
      keyboard.clear();
      if (was === "driving") {
        clearNotice();
        state.outcome = outcomeOf(message, state.aborting, state.current !== null && state.current.set_id !== null);
        if (message.error) console.warn("drive not stored:", message.error);
        if (message.analysis_error) console.info("drive analysis:", message.analysis_error);
      }
      state.aborting = false;
    } else if (was !== "driving") {
      state.outcome = "";
      clearNotice();
      if (message.resumed && !back) setNotice(RESUMED_TEXT, BACK_NOTICE_MS, "link"); // a reload
    }
    // the car runs at once; its 3D view follows in a later drive message
    showView();
    cruiseAssist.checked = message.cruise_assist;
    if (was !== message.phase || !instructionsShown()) renderCondition();
    else renderControls();
    if (back) connectionBack(message);
    if (message.phase === "finished" && was === "driving") {
      loadTrials().then(() => {
        renderScoring();
        renderAnswer();
        focusScoring();
      });
    }
    renderScoring();
    renderAnswer();
  } else if (message.type === "state") {
    state.lastState = message;
    cues.onState(message);
  } else if (message.type === "notice") {
    showNotice(message);
    if (message.code === "cruise_handover") cruiseAssist.checked = false;
  } else if (message.type === "error") {
    if (state.phase !== "driving") showViewerProgress(null);
    setNotice(`Refused: ${message.message}.`, 6000);
  }
}

/**
 * A socket to the drive of `trial`.
 * @param {import("./state.js").Trial} trial
 */
function connectDrive(trial) {
  state.connection = new DriveConnection(trial.id, state.token || "", {
    onOpen: () => setLink("up"),
    onMessage,
    onStale: (stale) => {
      if (stale) setLink("stale");
      else {
        setLink("up");
        connectionBack(null);
      }
    },
    streaming: () => state.phase === "driving",
    onDown: (code, final) => {
      if (!final) {
        setLink("down");
        return;
      }
      keyboard.clear();
      setLink("gone");
      state.lost = null;
      if (code === 4409) {
        // another window took this drive over: this one has no say in it any more
        showBanner("This drive was opened in another window; reload to take it back.");
        state.connection = null;
        state.phase = "ready";
        state.lastState = null;
        setViewer(null);
        cues.setDriving(false);
        renderControls();
      } else if (code === 4423) {
        driveClosedBySession = true;
        sessionStatus("closed");
      } else if (code === 4410 || code === 4404) {
        linkEnded(code);
      } else if (code !== 1000) {
        showBanner(`The drive server refused this page (code ${code}).`);
      }
    },
  });
}

// a trial chosen in the list: its condition, its form, and a socket to its drive
onTrialChosen((trial) => {
  resetCue(trial.condition);
  setViewer(null);
  clearNotice();
  renderCondition();
  renderScoring();
  renderAnswer();
  showBanner("");
  driveClosedBySession = false;
  connectDrive(trial);
});

attachViewer(keyboard);
onViewerReport((text) => setNotice(text, Infinity, "viewer")); // for the rest of the drive
const poke = startPedalLoop(keyboard, gamepad, gamepadDialog(gamepad), {
  input: (at) => cues.latency.input(at),
  sent: (tMs) => cues.latency.sent(tMs),
  photonMs: () => cues.latency.recentMs(),
});
keyboard.onInput = (/** @type {number} */ at) => {
  cues.latency.input(at);
  poke();
};
keysDialog(keyboard);
document.addEventListener("visibilitychange", () => {
  if (document.hidden) keyboard.clear(); // the server zeroes the pedals when the resends stop
});

/** @param {object} message a client message of the drive socket */
const send = (message) => state.connection?.send(message);
function startDrive() {
  showViewerProgress("Preparing the drive…");
  send({ type: "start", cruise_assist: cruiseAssist.checked });
}
byId("start").addEventListener("click", () => {
  startDrive();
  byId("start").blur();
});
byId("finish").addEventListener("click", () => {
  if (state.phase === "driving") cues.report(); // stored with the drive
  send({ type: "finish" });
});
byId("abort").addEventListener("click", () => {
  state.aborting = true;
  send({ type: "abort" });
});
byId("again").addEventListener("click", startDrive);
const lowRes = byId("low-res", HTMLInputElement);
lowRes.addEventListener("change", () => chooseLowRes(lowRes.checked));
lowRes.checked = savedLowRes();
cruiseAssist.addEventListener("change", () => {
  if (state.phase === "driving") send({ type: "cruise", enabled: cruiseAssist.checked });
});
byId("scoring", HTMLFormElement).addEventListener("submit", submitScores);
onSessionStatusSeen(sessionStatus);
chaseView.addEventListener("change", showView);
const volume = byId("sound-volume", HTMLInputElement);
volume.addEventListener("input", () => cues.sound.setVolume(Number(volume.value)));
const mute = byId("sound-mute", HTMLInputElement);
mute.addEventListener("change", () => cues.sound.setMuted(mute.checked));
byId("answer", HTMLFormElement).addEventListener("submit", submitAnswer);
byId("next-drive").addEventListener("click", goToNextDrive);

async function main() {
  renderControls();
  state.token = inviteToken();
  if (!state.token) {
    showBanner("No invite token: open the link from your invitation (…/evaluate#token=…).");
    return;
  }
  try {
    state.me = await api("/api/me");
  } catch (error) {
    showBanner(`This invite link is not valid (${problem(error)}).`);
    return;
  }
  const me = /** @type {import("./state.js").Me} */ (state.me);
  byId("who").textContent = `${me.evaluator.name} · ${me.session_name}`;
  if (me.session_status === "closed") {
    standing = CLOSED_TEXT;
    showBanner("");
  }
  new StatusConnection(state.token, { onStatus: sessionStatus, onFinal: linkEnded });
  await loadTrials();
  // a drive still running (the page was reloaded during it) comes first: it is resumed
  const running = state.trials.find((t) => t.drive_running);
  const first = running || state.trials.find(toDo) || state.trials[0];
  if (first) selectTrial(first.id);
}

main();
