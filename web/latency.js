// What the participant's path costs, measured on the page's own clock (docs/latency.md).
//
// Each input carries a sequence number and the page's send time (`t`, performance.now() ms);
// each state says which input its tick applied (`seq`), returns that input's `t` as `echo`
// and says how long the server held it (`held`, server clock). So, with no clock offset in any
// figure:
//   round trip  = received - echo - held   (the network's two halves, without the tick's wait)
//   display     = the first frame drawn after the state arrived - echo   (stick read -> on screen)
//   frame rate  = from the intervals between animation frames.
// `LatencyMeter` keeps a trial's samples and summarises them for the `latency` message; it is
// pure (no DOM): tests/web/test_latency_page.py runs it under node.

/** The `q` quantile (0..1) of `values` by linear interpolation (numpy's default); null if empty. */
export function quantile(values, q) {
  const v = values.filter(Number.isFinite).sort((a, b) => a - b);
  if (!v.length) return null;
  const at = (v.length - 1) * q;
  const lo = Math.floor(at);
  const hi = Math.min(v.length - 1, lo + 1);
  return v[lo] + (v[hi] - v[lo]) * (at - lo);
}

const round = (x, digits = 3) => (x === null || !Number.isFinite(x) ? null : Number(x.toFixed(digits)));

/** Frames dropped in `intervals` (ms): each interval longer than 1.5 frames of the median
 * interval counts the frames it skipped. */
export function droppedFrames(intervals) {
  const frame = quantile(intervals, 0.5);
  if (!frame) return 0;
  let dropped = 0;
  for (const dt of intervals) if (dt > 1.5 * frame) dropped += Math.round(dt / frame) - 1;
  return dropped;
}

const RATE_WINDOW = 60; // frames: the current frame rate (the live view, each input)
const MAX_SAMPLES = 20000; // per trial (a 10 s trial has ~300 states and ~600 frames)

export class LatencyMeter {
  constructor() {
    this.seq = 0;
    this.rtt = null; // the newest round trip, ms (sent with each input)
    this.recent = []; // the last RATE_WINDOW frame intervals
    this.lastFrame = null;
    this.pending = []; // echoes of states received since the last frame drawn
    this.lastShownSeq = null;
    this.reset();
  }

  /** A new trial: its samples start empty. */
  reset() {
    this.rtts = [];
    this.displays = [];
    this.intervals = [];
  }

  /** The current frame rate (Hz) over the last frames, or null. */
  get fps() {
    const m = quantile(this.recent, 0.5);
    return m ? round(1000 / m, 2) : null;
  }

  /** The `input` message for stick input `u`, sent at `now` (ms, page clock; 0.1 ms is finer than
   * the browser's clock: short numbers parse faster, 60 times a second per session). */
  input(u, now) {
    this.seq += 1;
    return { type: "input", u, seq: this.seq, t: round(now, 1), rtt: round(this.rtt, 1), fps: round(this.fps, 1) };
  }

  /** A state frame received at `now`: the round trip of the input it applied. */
  state(msg, now) {
    if (msg.echo === null || msg.echo === undefined || !Number.isFinite(msg.held)) return;
    this.rtt = Math.max(0, now - msg.echo - msg.held);
    if (this.rtts.length < MAX_SAMPLES) this.rtts.push(this.rtt);
    if (msg.seq !== this.lastShownSeq) { // only its first state counts for the display
      this.lastShownSeq = msg.seq;
      this.pending.push(msg.echo);
    }
  }

  /** An animation frame at `now` (its timestamp) drawn at `drawnAt` (performance.now()),
   * `measuring`: a trial is running (its intervals and display samples count). */
  frame(now, drawnAt, measuring) {
    if (this.lastFrame !== null) {
      const dt = now - this.lastFrame;
      this.recent.push(dt);
      if (this.recent.length > RATE_WINDOW) this.recent.shift();
      if (measuring && this.intervals.length < MAX_SAMPLES) this.intervals.push(dt);
    }
    this.lastFrame = now;
    for (const echo of this.pending) if (measuring && this.displays.length < MAX_SAMPLES) this.displays.push(drawnAt - echo);
    this.pending = [];
  }

  /** A hidden tab wakes: the gap is not a frame interval. */
  pause() {
    this.lastFrame = null;
  }

  /** The `latency` message of trial `trialId`; the samples start again. */
  summary(trialId) {
    const med = quantile(this.intervals, 0.5);
    const out = {
      type: "latency", trial: trialId,
      rtt_ms_median: round(quantile(this.rtts, 0.5)), rtt_ms_p95: round(quantile(this.rtts, 0.95)),
      display_ms_median: round(quantile(this.displays, 0.5)), display_ms_p95: round(quantile(this.displays, 0.95)),
      fps_median: med ? round(1000 / med, 2) : null, frames_dropped: droppedFrames(this.intervals),
      samples: this.rtts.length,
    };
    this.reset();
    return out;
  }
}
