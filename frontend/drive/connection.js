// @ts-check
// The drive socket (WS /ws/drive/{trial}): authenticates with a hello message, reconnects with
// back-off after a drop (the server resumes the same drive) and reports round-trip latency from
// the echoed pedal timestamps. Message shapes: backend/drive/messages.py.
//
// A network that goes away rarely closes a socket at once: it just goes quiet. While a drive
// runs the server streams states at 30 Hz or more, so silence is the signal: STALE_MS without a
// message makes the link "stale" (onStale), DROP_MS abandons the socket and opens a new one
// (the server resumes the drive on the new socket and releases the old one); a new socket not
// open within CONNECT_TIMEOUT_MS is abandoned too. Gaps of the page's own timers (a busy tab)
// are not blamed on the network.

/** @typedef {"ready" | "driving" | "finished"} Phase */

/**
 * The real-time loop's tick lateness of a drive (seconds).
 * @typedef {{ ticks: number, max_s: number, p99_s: number, missed: number, missed_threshold_s: number }} Lateness
 */

/**
 * One way a drive did not follow its condition (ProtocolViolationOut).
 * @typedef {{ code: string, message: string }} ProtocolViolation
 */

/**
 * The drive's phase and what the page shows about it (DriveInfo).
 * @typedef {object} DriveInfo
 * @property {"drive"} type
 * @property {Phase} phase
 * @property {string[]} instructions
 * @property {number} initial_speed_mps
 * @property {number | null} target_speed_mps
 * @property {string | null} viewer_url
 * @property {boolean} cruise_assist
 * @property {boolean} resumed
 * @property {Lateness | null} [lateness]
 * @property {string | null} [analysis_error]
 * @property {string | null} [error]
 * @property {boolean | null} [protocol_ok] the finished drive followed its condition
 * @property {ProtocolViolation[]} [protocol_violations] how it did not, in plain words
 * @property {number} [scores_superseded] scores of the previous drive moved to the history
 * @property {boolean} [engineering_readouts] the session shows objective readouts
 * @property {"fcv" | "conventional"} [powertrain] which state fields and gauges the drive has
 * @property {boolean} [reference] the trial drives the session's reference vehicle
 * @property {CueProfile | null} [cues] the session's cue profile (null: no cues)
 * @property {CueVehicle | null} [cue_vehicle] the car as the cues need it
 */

/**
 * The session's cue profile (backend/schemas/cues.py CueProfile).
 * @typedef {object} CueProfile
 * @property {{ enabled: boolean, surge_gain: number, tilt_gain: number, body_gain: number, shuffle_gain: number }} visual
 * @property {{ enabled: boolean, volume: number }} sound
 * @property {{ enabled: boolean, gain: number, threshold_mps3: number }} haptics
 */

/**
 * The car as the cues need it (CueVehicle).
 * @typedef {object} CueVehicle
 * @property {"fcv" | "conventional"} powertrain
 * @property {number | null} motor_peak_torque_Nm
 * @property {number | null} fc_max_power_W
 * @property {number | null} engine_peak_torque_Nm
 * @property {number | null} engine_idle_rpm
 */

/**
 * What the cues are computed from (CueSignals), in each state of a drive with a cue profile.
 * @typedef {object} CueSignals
 * @property {number} accel_mps2
 * @property {number} pitch_rad
 * @property {number} heave_m
 * @property {number} heave_rate_mps
 * @property {number} motor_speed_radps
 * @property {number} motor_torque_Nm
 * @property {number} [regen_brake_torque_Nm] fuel cell vehicle only
 * @property {number} [fc_stack_power_W] fuel cell vehicle only
 * @property {number} [engine_speed_radps] conventional vehicle only
 * @property {number} [engine_load] conventional vehicle only
 * @property {number} [gear] conventional vehicle only
 */

/**
 * One streamed vehicle state (VehicleStateOut), as far as the page uses it.
 * @typedef {object} VehicleState
 * @property {"state"} type
 * @property {"fcv" | "conventional"} powertrain the fields of the other powertrain are absent
 * @property {number} speed_mps
 * @property {number} [engine_speed_rpm] conventional vehicle: its tachometer
 * @property {number} [gear] conventional vehicle: the engaged gear (1 = first)
 * @property {number | null} accel_mps2 null unless the session shows engineering readouts
 * @property {number} throttle
 * @property {number} brake
 * @property {boolean} cruise
 * @property {boolean} input_lost
 * @property {number | null} echo_t_ms
 * @property {number | null} [echo_server_ms]
 * @property {number} time_s simulated time since the drive started
 * @property {number} distance_m
 * @property {number} lateness_ms
 * @property {CueSignals | null} [cue] with a cue profile only
 */

/** @typedef {{ type: "notice", code: string, message: string }} Notice */
/** @typedef {{ type: "error", field: string, message: string, allowed: string }} Refusal */
/** @typedef {DriveInfo | VehicleState | Notice | Refusal} ServerMessage */

/**
 * @typedef {object} Handlers
 * @property {(message: ServerMessage) => void} onMessage every message of the server
 * @property {() => void} onOpen the socket opened (the hello is sent)
 * @property {(code: number, final: boolean) => void} onDown the socket closed with `code`;
 *   `final`: no reconnect follows
 * @property {(stale: boolean) => void} onStale the stream went quiet (true) or came back
 *   (false) on the same socket
 * @property {() => boolean} streaming whether the server streams now (a drive runs), so that
 *   silence means a lost connection
 */

// 4401 no token, 4403 refused (wrong token, not your trial), 4404 no such trial or session
// deleted, 4409 taken over, 4410 invite re-issued (token revoked), 4423 session closed, 4429
// too many messages or failed logins; 4408 (stopped reading) and others reconnect.
const NO_RECONNECT = new Set([4401, 4403, 4404, 4409, 4410, 4423, 4429]);
export const STALE_MS = 300; // no message for this long while streaming: the link is stale
export const DROP_MS = 1500; // … this long: abandon the socket and connect anew
const CONNECT_TIMEOUT_MS = 4000; // a socket not open by then is abandoned too
const WATCH_MS = 100;
const RETRY_FIRST_MS = 300;
const RETRY_MAX_MS = 2000; // a drive goes on while the page is away: retry often

export class DriveConnection {
  /**
   * @param {number} trialId
   * @param {string} token evaluator token
   * @param {Handlers} handlers
   */
  constructor(trialId, token, handlers) {
    this.trialId = trialId;
    this.token = token;
    this.handlers = handlers;
    /** @type {WebSocket | null} */
    this.socket = null;
    this.closed = false;
    this.retryMs = RETRY_FIRST_MS;
    /** @type {number | null} */
    this.lastEcho = null;
    /** @type {number[]} */
    this.rtts = [];
    this.quietMs = 0; // responsive time without a message (see watch)
    this.lastWatch = performance.now();
    this.stale = false;
    /** @type {ReturnType<typeof setTimeout> | null} */
    this.retryTimer = null;
    this.watchTimer = setInterval(() => this.watch(), WATCH_MS);
    this.onOnline = () => this.socket === null && this.reconnectNow();
    window.addEventListener("online", this.onOnline);
    this.connect();
  }

  connect() {
    this.retryTimer = null;
    if (this.closed) return;
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    const socket = new WebSocket(`${scheme}://${location.host}/ws/drive/${this.trialId}`);
    this.socket = socket;
    this.quietMs = 0;
    socket.addEventListener("open", () => {
      if (this.socket !== socket) return;
      socket.send(JSON.stringify({ type: "hello", token: this.token }));
      this.retryMs = RETRY_FIRST_MS;
      this.quietMs = 0;
      this.rtts = [];
      this.lastEcho = null;
      this.handlers.onOpen();
    });
    socket.addEventListener("message", (event) => {
      if (this.socket !== socket) return; // an abandoned socket that came back late
      /** @type {ServerMessage} */
      let message;
      try {
        message = JSON.parse(event.data);
      } catch {
        return;
      }
      this.quietMs = 0;
      if (this.stale) {
        this.stale = false;
        this.handlers.onStale(false);
      }
      if (message.type === "state") this.measure(message);
      this.handlers.onMessage(message);
    });
    socket.addEventListener("close", (event) => {
      if (this.socket !== socket) return;
      this.lost(event.code);
    });
  }

  /**
   * The socket is gone (closed with `code`, or abandoned): tell the page, retry unless final.
   * @param {number} code
   */
  lost(code) {
    this.socket = null;
    this.stale = false;
    this.rtts = [];
    const final = this.closed || NO_RECONNECT.has(code);
    this.handlers.onDown(code, final);
    if (!final && this.retryTimer === null) {
      this.retryTimer = setTimeout(() => this.connect(), this.retryMs);
      this.retryMs = Math.min(this.retryMs * 2, RETRY_MAX_MS);
    }
  }

  /** Retry at once (the browser is online again). */
  reconnectNow() {
    if (this.closed) return;
    if (this.retryTimer !== null) clearTimeout(this.retryTimer);
    this.retryMs = RETRY_FIRST_MS;
    this.connect();
  }

  /** Abandon the current socket as if it had closed (it went quiet or never opened). */
  abandon() {
    const socket = this.socket;
    if (!socket) return;
    this.socket = null; // its late events are ignored from now on
    try {
      socket.close(4000, "no messages");
    } catch {
      // closing a socket that never opened may throw in some browsers
    }
    this.lost(1006);
  }

  /**
   * Every WATCH_MS: staleness of the stream and sockets that never open. The silence counted is
   * the time this page was responsive: a timer gap (a busy tab) adds at most 1.5 × WATCH_MS,
   * since messages that arrived meanwhile may not be handled yet.
   */
  watch() {
    const now = performance.now();
    const step = Math.min(now - this.lastWatch, 1.5 * WATCH_MS);
    this.lastWatch = now;
    const socket = this.socket;
    if (!socket) return;
    if (socket.readyState === WebSocket.CONNECTING) {
      this.quietMs += step;
      if (this.quietMs > CONNECT_TIMEOUT_MS) this.abandon();
      return;
    }
    if (socket.readyState !== WebSocket.OPEN || !this.handlers.streaming()) {
      this.quietMs = 0;
      return;
    }
    this.quietMs += step;
    if (this.quietMs > DROP_MS) {
      this.abandon();
    } else if (this.quietMs > STALE_MS && !this.stale) {
      this.stale = true;
      this.rtts = [];
      this.handlers.onStale(true);
    }
  }

  get open() {
    return this.socket !== null && this.socket.readyState === WebSocket.OPEN;
  }

  /** @param {object} message a client message (hello, pedal, start, cruise, finish, abort, cues) */
  send(message) {
    if (this.socket && this.open) this.socket.send(JSON.stringify(message));
  }

  /**
   * Round trip of the newest pedal message the server applied (ms), sampled once per echo.
   * @param {VehicleState} state
   */
  measure(state) {
    if (state.echo_t_ms === null || state.echo_t_ms === this.lastEcho) return;
    this.lastEcho = state.echo_t_ms;
    const rtt = performance.now() - state.echo_t_ms;
    if (rtt < 0 || rtt > 60000) return;
    this.rtts.push(rtt);
    if (this.rtts.length > 60) this.rtts.shift();
  }

  /**
   * Median of the recent round trips (ms), or null.
   * @returns {number | null}
   */
  latencyMs() {
    if (!this.rtts.length) return null;
    const sorted = [...this.rtts].sort((a, b) => a - b);
    return sorted[Math.floor(sorted.length / 2)];
  }

  close() {
    this.closed = true;
    clearInterval(this.watchTimer);
    if (this.retryTimer !== null) clearTimeout(this.retryTimer);
    window.removeEventListener("online", this.onOnline);
    const socket = this.socket;
    this.socket = null; // closed on purpose: its close event is not reported
    if (socket) socket.close(1000);
  }
}
