// Canvas renderer of the landing field (the paper's: 1024 x 768 px).
//
// The field is the plant's (core.plant.PlantParams), sent in hello.task: x in x_bounds (the
// walls; pad at 0, pad_half_width wide on each side), y in y_bounds up from the ground (the
// ceiling at the top), the same px as the server's state. Until the hello arrives no field is
// drawn. The canvas keeps the field's aspect and is scaled to its box; the backing store
// follows devicePixelRatio so lines stay sharp on laptop screens.
//
// States arrive at 30 Hz; frames run at the display rate. The renderer draws one tick in
// the past, interpolating between the last two states by arrival time, so motion is
// smooth without extrapolating into states the server has not computed.

const GRID = 128; // px between the faint grid lines
const TRAIL_S = 1.5; // seconds of trail
const MAX_FRAME_DT = 0.1; // s: clamp after a hidden tab wakes (rAF pauses in background)
const DEMO_CENTRE = 0.28; // the instruction animation's pad, as a fraction of the field width

const lerp = (a, b, t) => a + (b - a) * t;

export class Renderer {
  /** @param {HTMLCanvasElement} canvas */
  constructor(canvas) {
    this.canvas = canvas;
    this.ctx = canvas.getContext("2d");
    this.prev = null; // {x, at}
    this.cur = null;
    this.tickMs = 1000 / 30;
    this.trail = [];
    this.field = null; // {xBounds, yBounds, padHalfWidth} (px): the plant's, from hello.task (setField)
    this.lastFrame = null;
    this.rotor = 0; // propeller animation phase
    this.thrust = 0;
    this.banner = null; // text drawn over the field (e.g. countdown), or null
    this.demo = null; // the instruction animation (demo.js) drawn instead of the trial, or null
    this.trialId = null; // the trial whose x0 / states are drawn
    this.resize();
  }

  resize() {
    const dpr = Math.max(1, Math.min(3, window.devicePixelRatio || 1));
    const rect = this.canvas.getBoundingClientRect();
    const w = Math.max(1, Math.round(rect.width * dpr));
    const h = Math.max(1, Math.round(rect.height * dpr));
    if (this.canvas.width !== w || this.canvas.height !== h) {
      this.canvas.width = w;
      this.canvas.height = h;
    }
  }

  /** The field of the plant: `task` is hello.task (x_bounds, y_bounds, pad_half_width, px). */
  setField(task) {
    const pair = (v, what) => {
      if (!Array.isArray(v) || v.length !== 2 || !v.every(Number.isFinite) || !(v[0] < v[1])) {
        throw new Error(`hello.task.${what} must be [low, high] in px, found ${JSON.stringify(v)}: ` +
          "the server and this page do not match; reload the page");
      }
      return v.map(Number);
    };
    const xBounds = pair(task?.x_bounds, "x_bounds");
    const yBounds = pair(task?.y_bounds, "y_bounds");
    const padHalfWidth = Number(task?.pad_half_width);
    if (!(padHalfWidth >= 0)) throw new Error(`hello.task.pad_half_width must be >= 0 px, found ${task?.pad_half_width}`);
    this.field = { xBounds, yBounds, padHalfWidth };
  }

  /** New trial: place the quadrotor at x0, forget the trail. */
  setTrial(trial) {
    const x0 = Array.isArray(trial.x0) ? trial.x0.map(Number) : [0, 600, 0, 0, 0, 0];
    if (Number.isFinite(trial.dt) && trial.dt > 0) this.tickMs = trial.dt * 1000;
    this.prev = null;
    this.cur = { x: x0, at: performance.now() };
    this.trail = [];
    this.trialId = trial.id ?? null;
  }

  /** A state message arrived (x: [x, y, xdot, ydot, psi, psidot], u: applied input). */
  pushState(msg, at = performance.now()) {
    this.prev = this.cur;
    this.cur = { x: msg.x, at };
    if (Array.isArray(msg.u)) this.thrust = Number(msg.u[1]) || 0;
    this.trail.push({ x: msg.x[0], y: msg.x[1], at });
    const cutoff = at - TRAIL_S * 1000;
    while (this.trail.length && this.trail[0].at < cutoff) this.trail.shift();
  }

  /** After a hidden tab: snap to the newest state instead of animating the gap. */
  snap() {
    this.prev = null;
    this.lastFrame = null;
  }

  /** Interpolated state for time `now` (ms). */
  stateAt(now) {
    if (!this.cur) return null;
    if (!this.prev) return this.cur.x;
    const span = Math.max(1, this.cur.at - this.prev.at, this.tickMs * 0.5);
    const t = Math.max(0, Math.min(1, (now - this.cur.at) / span));
    return this.prev.x.map((v, i) => lerp(v, this.cur.x[i], t));
  }

  draw(now) {
    const dt = this.lastFrame === null ? 0 : Math.min(MAX_FRAME_DT, Math.max(0, (now - this.lastFrame) / 1000));
    this.lastFrame = now;
    // The rotors stop once the quadrotor is on the ground (the trial's final frame).
    const onGround = this.demo ? this.demo.frame(now).x[1] <= 0 : this.cur !== null && this.cur.x[1] <= 0;
    if (!onGround) this.rotor += dt * (20 + 15 * this.thrust);

    this.resize();
    const { ctx, canvas } = this;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    ctx.fillStyle = "#0b1420";
    ctx.fillRect(0, 0, canvas.width, canvas.height);
    if (!this.field) return; // before the hello: no field known yet
    const { xBounds: [xLo, xHi], yBounds: [yLo, yHi] } = this.field;
    const [W, H] = [xHi - xLo, yHi - yLo];
    const s = Math.min(canvas.width / W, canvas.height / H);
    const ox = (canvas.width - W * s) / 2;
    const oy = (canvas.height - H * s) / 2;
    // Field transform: world (x, y up) -> canvas (x right, y down).
    ctx.setTransform(s, 0, 0, -s, ox - xLo * s, oy + yHi * s);

    this._sky(ctx);
    if (this.demo) {
      this._drawDemo(ctx, now, s, ox, oy);
      return;
    }
    this._ground(ctx);
    this._trail(ctx, now);
    const x = this.stateAt(now);
    this._walls(ctx, this.cur?.x);
    if (x) this._quad(ctx, x[0], x[1], x[4]);

    ctx.setTransform(1, 0, 0, 1, 0, 0);
    if (this.banner) {
      ctx.fillStyle = "rgba(255,255,255,0.92)";
      ctx.font = `700 ${Math.round(120 * s)}px system-ui, sans-serif`;
      ctx.textAlign = "center";
      ctx.textBaseline = "middle";
      ctx.fillText(this.banner, canvas.width / 2, oy + H * s * 0.42);
    }
  }

  /** The instruction animation (demo.js) in the left part of the field, zoomed in a little. */
  _drawDemo(ctx, now, s, ox, oy) {
    const f = this.demo.frame(now);
    const z = s; // the trial's own scale
    const { xBounds: [xLo, xHi], yBounds: [yLo, yHi] } = this.field;
    const W = xHi - xLo;
    const cx = ox + W * s * DEMO_CENTRE;
    ctx.setTransform(z, 0, 0, -z, cx, oy + yHi * s);
    this._ground(ctx, W);
    this._quad(ctx, f.x[0], f.x[1], f.x[4]);
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    const width = W * s * 0.52; // left of the instruction panel
    this.demo.drawOverlay(ctx, f, { left: ox, top: oy, width, unit: Math.max(10, 22 * s) });
  }

  _sky(ctx) {
    const { xBounds: [xLo, xHi], yBounds: [yLo, yHi] } = this.field;
    const g = ctx.createLinearGradient(0, yHi, 0, yLo);
    g.addColorStop(0, "#1c3550");
    g.addColorStop(1, "#5d8fb8");
    ctx.fillStyle = g;
    ctx.fillRect(xLo, yLo, xHi - xLo, yHi - yLo);
    // Faint grid every GRID px (lines through the pad's centre) helps judge height and drift.
    ctx.strokeStyle = "rgba(255,255,255,0.07)";
    ctx.lineWidth = 1;
    ctx.beginPath();
    for (let gx = Math.ceil(xLo / GRID) * GRID; gx <= xHi; gx += GRID) {
      ctx.moveTo(gx, yLo);
      ctx.lineTo(gx, yHi);
    }
    for (let gy = yLo + GRID; gy < yHi; gy += GRID) {
      ctx.moveTo(xLo, gy);
      ctx.lineTo(xHi, gy);
    }
    ctx.stroke();
  }

  _ground(ctx, half = (this.field.xBounds[1] - this.field.xBounds[0]) / 2) {
    // Ground surface at y = 0, drawn as a band just above it so it stays inside the field.
    ctx.fillStyle = "#3b4a2f";
    ctx.fillRect(-half, 0, 2 * half, 14);
    ctx.fillStyle = "#56693f";
    ctx.fillRect(-half, 12, 2 * half, 3);
    // Landing pad centred on the origin.
    const w = this.field.padHalfWidth;
    ctx.fillStyle = "#e9edf2";
    ctx.fillRect(-w, 0, 2 * w, 15);
    ctx.fillStyle = "#f2c500";
    for (let px = -w; px < w; px += 16) ctx.fillRect(px, 12, 8, 3);
    ctx.fillStyle = "#1f2a36";
    ctx.fillRect(-3, 0, 6, 15);
  }

  /** The walls at the field's sides: a faint band, red while the craft touches it (newest state). */
  _walls(ctx, x) {
    const [lo, hi] = this.field.xBounds;
    const [yLo, yHi] = this.field.yBounds;
    for (const [at, side] of [[lo, -1], [hi, 1]]) {
      const touching = Array.isArray(x) && side * x[0] >= side * at - 0.5;
      ctx.fillStyle = touching ? "rgba(255, 107, 94, 0.85)" : "rgba(255, 255, 255, 0.12)";
      ctx.fillRect(side < 0 ? at : at - (touching ? 10 : 5), yLo, touching ? 10 : 5, yHi - yLo);
    }
  }

  _trail(ctx, now) {
    const n = this.trail.length;
    if (n < 2) return;
    ctx.lineWidth = 3;
    ctx.lineCap = "round";
    for (let i = 1; i < n; i++) {
      const a = this.trail[i - 1];
      const b = this.trail[i];
      const age = (now - b.at) / (TRAIL_S * 1000);
      ctx.strokeStyle = `rgba(255, 255, 255, ${Math.max(0, 0.5 * (1 - age)).toFixed(3)})`;
      ctx.beginPath();
      ctx.moveTo(a.x, a.y + 14);
      ctx.lineTo(b.x, b.y + 14);
      ctx.stroke();
    }
  }

  // The state position is the skids' contact point; the body sits above it.
  _quad(ctx, x, y, psi) {
    ctx.save();
    ctx.translate(x, y + 14);
    // Positive psi tilts the thrust toward -x (xddot = -g psi): in y-up coordinates that
    // is a counter-clockwise rotation by psi.
    ctx.rotate(psi);
    // skids
    ctx.strokeStyle = "#1a1f26";
    ctx.lineWidth = 3;
    ctx.beginPath();
    ctx.moveTo(-22, 0);
    ctx.lineTo(-16, 10);
    ctx.moveTo(22, 0);
    ctx.lineTo(16, 10);
    ctx.moveTo(-28, 0);
    ctx.lineTo(-14, 0);
    ctx.moveTo(14, 0);
    ctx.lineTo(28, 0);
    ctx.stroke();
    // arm and body
    ctx.fillStyle = "#2b3440";
    ctx.fillRect(-48, 14, 96, 6);
    ctx.fillStyle = "#e8563f";
    ctx.beginPath();
    ctx.roundRect(-18, 8, 36, 18, 6);
    ctx.fill();
    // rotors (animated width suggests spin)
    ctx.fillStyle = "rgba(220, 230, 240, 0.85)";
    for (const rx of [-44, 44]) {
      const w = 22 * Math.abs(Math.cos(this.rotor + (rx > 0 ? 1 : 0))) + 4;
      ctx.fillRect(rx - w, 24, 2 * w, 3);
      ctx.fillStyle = "#2b3440";
      ctx.fillRect(rx - 2, 18, 4, 7);
      ctx.fillStyle = "rgba(220, 230, 240, 0.85)";
    }
    ctx.restore();
  }
}

