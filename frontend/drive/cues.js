// @ts-check
// The cues of the session's profile (DriveInfo.cues, the same for every evaluator of the
// session) from the streamed state: visual motion cueing in the driver's-eye view (washout.js,
// eyeview.js), sound (sound.js) and gamepad rumble (haptics.js); and what they deliver:
// pedal-to-photon latency (latency.js), the driver camera's update rate, and which cues are
// really active (reported on the drive socket every REPORT_MS and before Finish; the server
// stores the last report with the drive). No profile (null): no cues, the 3D view as before;
// the latency is measured and reported all the same (its photon is then the frame showing the
// readouts).
//
// Each state steps the cueing filter by its simulated time (so its motion is the drive's, not
// the page's timing), updates the sound and the rumble at once, and is drawn by the next
// animation frame; every frame shows the newest state (no interpolation, which would add a
// state period of delay).
//
// For checks and tests the page exposes `window.studioCues.snapshot()`: the camera pose and
// update rate, the audio graph's parameters, the rumble calls, the latencies.

import { byId } from "../common/dom.js";
import { drawEyeView } from "./eyeview.js";
import { CueRumble, rumbleActuator } from "./haptics.js";
import { PhotonLatency } from "./latency.js";
import { firstGamepad } from "./pedals.js";
import { CueSound } from "./sound.js";
import { NO_GAINS, Washout } from "./washout.js";

/** @typedef {import("./connection.js").CueProfile} CueProfile */
/** @typedef {import("./connection.js").CueVehicle} CueVehicle */
/** @typedef {import("./connection.js").VehicleState} VehicleState */
/** @typedef {import("./washout.js").HeadPose} HeadPose */

export const REPORT_MS = 2000;
const RATE_WINDOW = 120; // camera poses kept for the live update rate
const REST = Object.freeze({ surge_m: 0, pitch_rad: 0, heave_m: 0, body_pitch_rad: 0 });

export class Cues {
  /**
   * @param {(message: object) => void} send a client message on the drive socket
   * @param {(text: string) => void} say tell the evaluator something once (the status line)
   */
  constructor(send, say) {
    this.send = send;
    this.say = say;
    /** @type {CueProfile | null} */
    this.profile = null;
    /** @type {CueVehicle | null} */
    this.vehicle = null;
    this.washout = new Washout(NO_GAINS);
    this.sound = new CueSound();
    this.rumble = new CueRumble();
    this.latency = new PhotonLatency();
    this.driving = false;
    /** @type {HeadPose} */
    this.pose = { ...REST };
    this.distance = 0;
    this.lastTime = /** @type {number | null} */ (null);
    this.stateTime = 0; // simulated time of the state the pose is of
    this.seq = 0; // states taken
    this.drawnSeq = -1;
    /** @type {number | null} echo of the newest state taken */
    this.echo = null;
    /** @type {number[]} when each new camera pose was drawn (recent) */
    this.poseTimes = [];
    this.poseFrames = 0;
    this.firstPoseAt = 0;
    this.lastPoseAt = 0;
    this.frames = 0;
    this.driveFrames = 0; // animation frames since the drive started …
    this.driveSince = 0; // … and when it started
    this.lastReport = 0;
    this.toldHaptics = false;
    this.canvas = byId("eyeview", HTMLCanvasElement);
    this.context = this.canvas.getContext("2d", { alpha: false });
    this.lowRes = byId("low-res", HTMLInputElement);
    /** @type {() => void} */
    this.onFrame = () => {};
    const start = () => this.sound.start();
    for (const type of ["pointerdown", "keydown"]) window.addEventListener(type, start, { capture: true });
    requestAnimationFrame((t) => this.frame(t));
  }

  /** Whether the profile shows the driver's-eye view (visual cueing on). */
  get visual() {
    return Boolean(this.profile && this.profile.visual.enabled && this.context);
  }

  /**
   * The drive's profile and car (from its drive info); null: no cues.
   * @param {CueProfile | null} profile @param {CueVehicle | null} vehicle
   */
  configure(profile, vehicle) {
    const same = JSON.stringify([profile, vehicle]) === JSON.stringify([this.profile, this.vehicle]);
    if (same) return;
    this.profile = profile;
    this.vehicle = vehicle;
    const visual = profile ? profile.visual : null;
    this.washout = new Washout(visual && visual.enabled ? visual : NO_GAINS);
    this.sound.configure(Boolean(profile && profile.sound.enabled), profile ? profile.sound.volume : 0, vehicle);
    const haptics = profile ? profile.haptics : null;
    this.rumble.configure(Boolean(haptics && haptics.enabled), haptics ? haptics.gain : 0, haptics ? haptics.threshold_mps3 : 0);
    byId("sound-controls").hidden = !(profile && profile.sound.enabled);
    if (profile && !this.sound.volumeChosen) byId("sound-volume", HTMLInputElement).value = String(profile.sound.volume);
    const stage = /** @type {HTMLElement} */ (this.canvas.parentElement);
    stage.classList.toggle("eye", this.visual);
    this.canvas.hidden = !this.visual;
    this.drawnSeq = -1;
  }

  /** A drive starts (or stops: `driving` false): everything from rest. @param {boolean} driving */
  setDriving(driving) {
    if (driving === this.driving) return;
    this.driving = driving;
    if (driving) {
      this.washout.reset();
      this.latency.reset();
      this.rumble.reset();
      this.pose = { ...REST };
      this.lastTime = null;
      this.distance = 0;
      this.poseFrames = 0;
      this.poseTimes = [];
      this.driveFrames = 0;
      this.driveSince = performance.now();
      this.sayHapticsOnce();
    } else {
      this.sound.silence();
      this.rumble.stop(firstGamepad());
      this.pose = { ...REST };
    }
    this.drawnSeq = -1;
  }

  /** Where rumble cannot be felt, say so once (the drive goes on). */
  sayHapticsOnce() {
    if (this.toldHaptics || !this.profile || !this.profile.haptics.enabled) return;
    const pad = firstGamepad();
    if (!pad) {
      this.say("This session adds gamepad rumble: no gamepad is connected, so the drive goes on without it.");
    } else if (!rumbleActuator(pad)) {
      this.say("This gamepad (or browser) has no rumble: the drive goes on without it.");
    } else {
      return;
    }
    this.toldHaptics = true;
  }

  /**
   * One streamed state (while driving).
   * @param {VehicleState} s
   */
  onState(s) {
    if (!this.driving) return;
    const now = performance.now();
    this.seq += 1;
    this.echo = s.echo_t_ms;
    this.distance = s.distance_m;
    const signals = s.cue;
    if (!this.profile || !signals) {
      this.latency.arrived(s.echo_t_ms, now, null, false, s.echo_server_ms ?? null);
      return;
    }
    const dt = this.lastTime === null ? 0 : s.time_s - this.lastTime;
    if (dt < 0) this.washout.reset();
    this.lastTime = s.time_s;
    this.stateTime = s.time_s;
    this.washout.update(signals.accel_mps2, Math.min(Math.max(dt, 0), 0.5));
    this.pose = this.washout.pose(signals.pitch_rad, signals.heave_m);
    this.sound.update(s.speed_mps, signals);
    const pad = this.profile.haptics.enabled ? firstGamepad() : null;
    const felt = this.rumble.update(pad, s.time_s, s.speed_mps, signals, now);
    const soundExtra = this.sound.running ? this.sound.outputLatencyMs() : null;
    this.latency.arrived(s.echo_t_ms, now, soundExtra, felt, s.echo_server_ms ?? null);
  }

  /** @param {number} now the frame's time */
  frame(now) {
    requestAnimationFrame((t) => this.frame(t));
    this.frames += 1;
    if (this.driving) this.driveFrames += 1;
    this.onFrame();
    const fresh = this.seq !== this.drawnSeq;
    if (this.visual && (fresh || this.resized())) this.draw(now, fresh && this.driving);
    if (fresh) {
      this.drawnSeq = this.seq;
      if (this.driving) this.latency.shown(this.echo, now);
    }
    if (this.driving && now - this.lastReport > REPORT_MS) this.report();
  }

  /** Whether the canvas must change size (and so be drawn anew). */
  resized() {
    const { width, height } = this.canvasSize();
    return this.canvas.width !== width || this.canvas.height !== height;
  }

  canvasSize() {
    // the page's low-resolution mode draws a quarter of the pixels here too
    const ratio = Math.min(window.devicePixelRatio || 1, 2) * (this.lowRes.checked ? 0.5 : 1);
    return {
      width: Math.max(Math.round(this.canvas.clientWidth * ratio), 1),
      height: Math.max(Math.round(this.canvas.clientHeight * ratio), 1),
    };
  }

  /** @param {number} now @param {boolean} newPose */
  draw(now, newPose) {
    const g = /** @type {CanvasRenderingContext2D} */ (this.context);
    const { width, height } = this.canvasSize();
    if (this.canvas.width !== width || this.canvas.height !== height) {
      this.canvas.width = width;
      this.canvas.height = height;
    }
    drawEyeView(g, width, height, this.driving ? this.pose : REST, this.driving ? this.distance : 0);
    if (!newPose) return;
    this.poseFrames += 1;
    if (this.poseFrames === 1) this.firstPoseAt = now;
    this.lastPoseAt = now;
    this.poseTimes.push(now);
    if (this.poseTimes.length > RATE_WINDOW) this.poseTimes.shift();
  }

  /** New camera poses drawn per second over the drive so far (null before two). */
  cameraHz() {
    if (this.poseFrames < 2 || this.lastPoseAt <= this.firstPoseAt) return null;
    return ((this.poseFrames - 1) * 1000) / (this.lastPoseAt - this.firstPoseAt);
  }

  /** Which cues run as the profile asks, and why one does not. */
  active() {
    const p = this.profile;
    /** @type {string[]} */
    const notes = [];
    const visual = Boolean(p && p.visual.enabled && this.context);
    if (p && p.visual.enabled && !this.context) notes.push("visual: no 2D canvas in this browser");
    let sound = Boolean(p && p.sound.enabled && this.sound.running && !this.sound.muted && this.sound.volume > 0);
    if (p && p.sound.enabled && !sound) {
      notes.push(this.sound.running ? "sound: muted by the evaluator" : "sound: the audio did not start");
    }
    let haptics = false;
    if (p && p.haptics.enabled) {
      const pad = firstGamepad();
      haptics = Boolean(rumbleActuator(pad));
      if (!haptics) notes.push(pad ? "haptics: the gamepad has no rumble" : "haptics: no gamepad");
    }
    if (!p) sound = false;
    return { visual, sound, haptics, notes };
  }

  /** Send what the cues delivered so far (the server keeps the newest with the drive). */
  report() {
    this.lastReport = performance.now();
    const hz = this.cameraHz();
    const latency = { ...this.latency.stats(), camera_hz: this.visual && hz !== null ? Math.round(hz * 10) / 10 : null };
    this.send({ type: "cues", active: this.active(), latency });
  }

  /** What the cues do now (for checks and tests). */
  snapshot() {
    const now = performance.now();
    const recent = this.poseTimes;
    const liveHz = recent.length > 1 ? ((recent.length - 1) * 1000) / (recent[recent.length - 1] - recent[0]) : null;
    return {
      profile: this.profile,
      driving: this.driving,
      visual: this.visual,
      pose: { ...this.pose },
      state_time_s: this.stateTime,
      tilt_rad: this.washout.tilt,
      shuffle_rad: this.washout.shuffle,
      camera_hz: this.cameraHz(),
      camera_hz_recent: liveHz,
      pose_frames: this.poseFrames,
      frames: this.frames,
      frame_hz: this.driving && now > this.driveSince ? (this.driveFrames * 1000) / (now - this.driveSince) : null,
      photon_ms: this.latency.photon.slice(-5000),
      sound: this.sound.snapshot(),
      rumble: { calls: this.rumble.calls, last: this.rumble.last, jerk: this.rumble.jerk, strong: this.rumble.strong },
      latency: this.latency.stats(),
      latency_parts: this.latency.breakdown(),
      active: this.active(),
    };
  }
}
