// @ts-check
// Pedal-to-photon latency, measured in the page: from a key or gamepad event to the first
// animation frame that shows a state including it. An input rides on the next pedal message
// the page sends (its `t_ms`); a state whose echoed `t_ms` is at least that includes it; the
// frame that first draws such a state is its photon. Sound and rumble are updated when the
// state arrives: their lag is measured to that moment (plus, for sound, what the audio
// output reports as its own latency). All times are this page's performance.now() in ms.
//
// Where the time goes, per input: the page's wait before its handler ran (the event's time to
// the handler: the page's main thread was busy), the server's share (the state's
// `echo_server_ms`: the pedal message's arrival at the server to the state's encoding), the
// rest of the way to the state's arrival in the handler (both sockets, the server's event
// loop, the page's wait to handle the message), and the arrival to the frame.

const KEEP = 20000; // samples kept per drive
const EXPIRE_MS = 3000; // an input no state has answered by then is dropped (e.g. a lost link)

/**
 * @typedef {object} Inflight
 * @property {number} at when the input happened
 * @property {number} handledAt when the page's handler saw it
 * @property {number} tMs the pedal message that carries it (sent then)
 * @property {boolean} heard sound updated
 * @property {boolean} felt rumble updated
 * @property {number | null} arrivedAt when the first state including it arrived
 * @property {number | null} serverMs that state's `echo_server_ms` (if it was the first to echo
 *   the message that carried the input)
 */

/**
 * The `q`-quantile of `values` (nearest rank), or null.
 * @param {number[]} values @param {number} q
 */
export function quantile(values, q) {
  if (!values.length) return null;
  const sorted = [...values].sort((a, b) => a - b);
  return sorted[Math.min(sorted.length - 1, Math.max(0, Math.ceil(q * sorted.length) - 1))];
}

export class PhotonLatency {
  constructor() {
    /** @type {{ at: number, handledAt: number }[]} inputs not yet sent */
    this.pending = [];
    /** @type {Inflight[]} */
    this.inflight = [];
    /** @type {number[]} */
    this.photon = [];
    /** @type {number[]} */
    this.sound = [];
    /** @type {number[]} */
    this.rumble = [];
    /** @type {number[]} input to the arrival of the state including it (socket, server) */
    this.transport = [];
    /** @type {number[]} that arrival to the frame showing it (this page) */
    this.display = [];
    /** @type {number[]} the input event to its handler (this page's main thread busy) */
    this.inputWait = [];
    /** @type {number[]} the server's share: the pedal message's arrival to the state's encoding */
    this.server = [];
    /** @type {number[]} the rest of the input-to-arrival part: sockets, event loops, the page's
     * wait to handle the message */
    this.wire = [];
  }

  /** A new drive: forget every sample. */
  reset() {
    this.pending = [];
    this.inflight = [];
    this.photon = [];
    this.sound = [];
    this.rumble = [];
    this.transport = [];
    this.display = [];
    this.inputWait = [];
    this.server = [];
    this.wire = [];
  }

  /**
   * An input (key or gamepad) happened at `at`; its handler runs at `handledAt` (now).
   * @param {number} at @param {number} [handledAt]
   */
  input(at, handledAt = performance.now()) {
    if (this.pending.length < 64) this.pending.push({ at, handledAt: Math.max(handledAt, at) });
  }

  /** A pedal message stamped `tMs` was sent: the pending inputs ride on it. @param {number} tMs */
  sent(tMs) {
    for (const { at, handledAt } of this.pending) {
      this.inflight.push({ at, handledAt, tMs, heard: false, felt: false, arrivedAt: null, serverMs: null });
    }
    this.pending = [];
    const old = tMs - EXPIRE_MS;
    if (this.inflight.length && this.inflight[0].tMs < old) this.inflight = this.inflight.filter((i) => i.tMs >= old);
  }

  /**
   * A state echoing `echo` was handed to the sound (`soundExtraMs`: the audio output's own
   * latency, null: no sound) and the rumble (`rumble`) at `now`; `serverMs`: the state's
   * `echo_server_ms` (null unless it is the first state to echo that pedal message).
   * @param {number | null} echo @param {number} now @param {number | null} soundExtraMs @param {boolean} rumble
   * @param {number | null} [serverMs]
   */
  arrived(echo, now, soundExtraMs, rumble, serverMs = null) {
    if (echo === null) return;
    for (const i of this.inflight) {
      if (i.tMs > echo) break;
      if (i.arrivedAt === null) {
        i.arrivedAt = now;
        // the server's share is known when this state is the first to echo the input's message
        if (serverMs !== null && i.tMs === echo) i.serverMs = serverMs;
      }
      if (soundExtraMs !== null && !i.heard) {
        i.heard = true;
        push(this.sound, now - i.at + soundExtraMs);
      }
      if (rumble && !i.felt) {
        i.felt = true;
        push(this.rumble, now - i.at);
      }
    }
  }

  /**
   * The frame at `frameTime` shows a state echoing `echo`: the inputs it includes are done.
   * @param {number | null} echo @param {number} frameTime
   */
  shown(echo, frameTime) {
    if (echo === null) return;
    let done = 0;
    for (const i of this.inflight) {
      if (i.tMs > echo) break;
      push(this.photon, frameTime - i.at);
      if (i.arrivedAt !== null) {
        push(this.transport, i.arrivedAt - i.at);
        push(this.display, frameTime - i.arrivedAt);
        push(this.inputWait, i.handledAt - i.at);
        if (i.serverMs !== null) {
          push(this.server, i.serverMs);
          push(this.wire, i.arrivedAt - i.tMs - i.serverMs);
        }
      }
      done += 1;
    }
    if (done) this.inflight = this.inflight.slice(done);
  }

  /** Median of the recent photon latencies (ms), for the readout; null before any. */
  recentMs() {
    return quantile(this.photon.slice(-60), 0.5);
  }

  /**
   * Where the photon latency goes (ms, p50 and p99 of each): to the state's arrival
   * (`transport`), and from there to the frame (`display`); the first split into the page's
   * wait to handle the input (`input_wait`), the server's share (`server`) and the rest
   * (`wire`: sockets, event loops and the page's wait to handle the state).
   */
  breakdown() {
    /** @type {Record<string, number | null>} */
    const parts = {};
    for (const [name, values] of /** @type {[string, number[]][]} */ ([
      ["transport", this.transport],
      ["display", this.display],
      ["input_wait", this.inputWait],
      ["server", this.server],
      ["wire", this.wire],
    ])) {
      parts[`${name}_p50_ms`] = quantile(values, 0.5);
      parts[`${name}_p99_ms`] = quantile(values, 0.99);
    }
    return parts;
  }

  /** The drive's summary (backend/schemas/cues.py PhotonLatency, without camera_hz). */
  stats() {
    const round = (/** @type {number | null} */ v) => (v === null ? null : Math.round(v * 10) / 10);
    return {
      n: this.photon.length,
      p50_ms: round(quantile(this.photon, 0.5)),
      p99_ms: round(quantile(this.photon, 0.99)),
      max_ms: round(quantile(this.photon, 1)),
      sound_p50_ms: round(quantile(this.sound, 0.5)),
      rumble_p50_ms: round(quantile(this.rumble, 0.5)),
    };
  }
}

/** @param {number[]} list @param {number} value */
function push(list, value) {
  if (value >= 0 && list.length < KEEP) list.push(value);
}
