// The one place where the participant's stick becomes the plant's input (docs/protocol.md,
// "Input mapping").
//
// The input manager (input.js) reports the stick as [right, up] in [-1, 1]^2: a pad's left
// stick, or the ramped arrow / WASD keys. The plant has xddot = -g psi and psiddot = b u_x, so a
// positive torque u_x tilts the quadrotor until it accelerates LEFT. By default the page sends
// u_x = -right, u_y = +up: push right, go right; push up, climb. A protocol with
// `invert_x = true` sends the raw torque, u_x = +right (the quadrotor then moves left).
// Everything downstream (server, arbiters, stored u_h) is in u-space: u_h is this function's
// output, and the raw stick is u_h with the sign of u_x undone (the mapping is in the meta) -
// except on ticks where the server levelled a keyboard's released horizontal axis (stored
// `levelled = 1`): the input frame says `level: true` while the keyboard is in use and its
// horizontal axis is at 0, and the server then sets u_x from the tick's state
// (web/keyboard.json level_on_release; docs/participant.md, Keyboard).

import { KEYBOARD } from "./keyboard.js";

/** The stick -> input map of a study (`invertX` from hello.task.invert_x, `levelling` from
 * hello.task.keyboard_levelling). */
export function inputMapping({ invertX = false, levelling = false } = {}) {
  if (typeof invertX !== "boolean") throw new TypeError(`invert_x must be true or false, found ${invertX}`);
  const sx = invertX ? 1 : -1;
  const levels = Boolean(levelling) && Boolean(KEYBOARD?.level_on_release);
  return Object.freeze({
    invertX,
    /** Whether a released keyboard's horizontal axis is levelled by the server in this study. */
    levelling: levels,
    /** @param {number[]} stick [right, up] -> [u_x, u_y] (no -0: it would be sent as 0 anyway) */
    toInput: (stick) => [sx * stick[0] || 0, stick[1] || 0],
    /** The input frame's `level` field ({} or {level: true}) for this frame's poll: the keyboard
     * is the device in use (`source`, else the press step's `device`) and its horizontal axis is 0. */
    levelField: (polled, device) => (levels && (polled.source ?? device) === "keyboard" && polled.stick[0] === 0
      ? { level: true } : {}),
    /** How the craft answers "right" in this study: +1 it moves right, -1 it moves left. */
    rightMoves: invertX ? -1 : 1,
    /** What the session's meta records (and the server stores as an event). */
    describe: () => ({
      invert_x: invertX,
      u_x: invertX ? "+stick_x" : "-stick_x",
      u_y: "+stick_y",
      stick: "stick_x > 0 right (Right arrow, D), stick_y > 0 up (Up arrow, W)",
      keyboard_ramp: KEYBOARD?.ramp ?? null,
      keyboard_levelling: levels ? KEYBOARD.level_on_release : null,
    }),
  });
}
