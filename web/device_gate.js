// The public study link's coarse device gate, before consent and enrollment (docs/participant.md,
// "Touch-only devices"): the quadrotor is flown with a keyboard or a gamepad, so a device that
// shows only a touch screen (a phone, a tablet without keyboard) gets a plain page instead of
// the consent form, and is not enrolled - nothing is sent to the server, so it never counts in
// the balancing. A key pressed outside a text field, or a gamepad button, shows that a keyboard
// or a pad is there after all, and the visitor goes on to the consent page.
// (The participant page's device and connection check after consent is a later, finer step.)

/** True when the device reports touch and no fine pointer and no hover (no mouse, trackpad or pen). */
export function touchOnly(win = window) {
  const mm = (q) => Boolean(win.matchMedia && win.matchMedia(q).matches);
  const touch = (win.navigator.maxTouchPoints ?? 0) > 0 || mm("(pointer: coarse)");
  return touch && !mm("(any-pointer: fine)") && !mm("(any-hover: hover)");
}

export const GATE = Object.freeze({
  title: "This study needs a keyboard or a gamepad",
  text: "In this study you land a small quadrotor with the arrow keys of a keyboard or with a gamepad, "
    + "so it cannot be done with a touch screen alone.\n\n"
    + "Please open this link on a computer with a keyboard (a gamepad is even better). "
    + "You have not been enrolled and nothing has been recorded.\n\n"
    + "If a keyboard or a gamepad is connected to this device, press any key or one of the gamepad's buttons to go on.",
});

/** Resolves with "keyboard" or "gamepad" once the visitor presses a key (not typing in a field) or a pad button. */
export function keyOrPad(win = window) {
  return new Promise((resolve) => {
    let frame = null;
    const done = (how) => {
      win.removeEventListener("keydown", onKey);
      if (frame !== null) win.cancelAnimationFrame(frame);
      resolve(how);
    };
    const onKey = (e) => {
      if (!e.repeat && !(e.target instanceof win.HTMLInputElement || e.target instanceof win.HTMLTextAreaElement)) done("keyboard");
    };
    const poll = () => {
      const pads = win.navigator.getGamepads ? Array.from(win.navigator.getGamepads() || []) : [];
      if (pads.some((p) => p && p.buttons.some((b) => b.pressed))) done("gamepad");
      else frame = win.requestAnimationFrame(poll);
    };
    win.addEventListener("keydown", onKey);
    frame = win.requestAnimationFrame(poll);
  });
}
