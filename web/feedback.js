// What the participant is told after a trial, in plain words and plain units.
//
// Pure: from the server's trial_end metrics (px, px/s, rad; docs/protocol.md) and hello.task
// (the plant's thresholds and px_per_m) to sentences. The outcome follows the plant's own
// classification (core/plant.py): crashed = faster than max_landing_speed or tilted more than
// max_landing_tilt; landed = not crashed and on the pad; soft touchdowns (at most
// soft_landing_speed) keep the whole trial's score.

const DEG = 180 / Math.PI;

/** Metres, one decimal ("1.2 m"); speeds "2.3 m/s"; angles "17°". */
export function units(task) {
  const m = (px) => `${(px / task.px_per_m).toFixed(1)} m`;
  const ms = (pxs) => `${(pxs / task.px_per_m).toFixed(1)} m/s`;
  const deg = (rad) => `${Math.round(rad * DEG)}°`;
  return { m, ms, deg };
}

/** The landing rule in words (instruction screen and feedback). */
export function landingRule(task) {
  const u = units(task);
  return {
    fast: u.ms(task.max_landing_speed).replace(".0 ", " "),
    soft: u.ms(task.soft_landing_speed).replace(".0 ", " "),
    tilt: u.deg(task.max_landing_tilt),
    padWidth: u.m(2 * task.pad_half_width),
  };
}

/**
 * @param {object} end  trial_end.trial (landed, crashed, touched_down, touchdown_speed, landing_error, j_ratio, ...)
 * @param {object} task  hello.task
 * @param {{tilt?: number, x?: number, height?: number}} last  the final state seen: tilt (rad) and x (px) at
 *   touchdown, height (px) when the time ran out (the trial_end metrics carry neither)
 * @returns {{kind: string, headline: string, detail: string}} kind: landed | hard | beside | crashed | time
 */
export function outcome(end, task, last = {}) {
  const u = units(task);
  const rule = landingRule(task);
  const speed = Number(end.touchdown_speed);
  if (end.crashed) {
    const fast = speed > task.max_landing_speed;
    const tilted = Number.isFinite(last.tilt) && last.tilt > task.max_landing_tilt;
    const tiltWords = last.tilt > Math.PI ? "too tilted (it had turned over)" : `too tilted (${u.deg(last.tilt)})`;
    const why = [fast ? `too fast (${u.ms(speed)})` : null, tilted ? tiltWords : null]
      .filter(Boolean).join(" and ") || "too fast or too tilted";
    const how = Number.isFinite(last.tilt) && last.tilt <= Math.PI ? `, tilted ${u.deg(last.tilt)}` : "";
    return {
      kind: "crashed",
      headline: `Crashed: ${why}`,
      detail: `Touchdown at ${u.ms(speed)}${how}. A landing must be slower than ${rule.fast} and within ${rule.tilt} of level.`,
    };
  }
  if (end.landed) {
    const soft = speed <= task.soft_landing_speed;
    return {
      kind: soft ? "landed" : "hard",
      headline: soft ? "Landed softly on the pad" : "Landed on the pad, a little hard",
      detail: soft
        ? `Touchdown at ${u.ms(speed)}: soft (under ${rule.soft}).`
        : `Touchdown at ${u.ms(speed)}: under ${rule.soft} is softer and scores better.`,
    };
  }
  if (end.touched_down) {
    const error = Number(end.landing_error);
    const beside = Math.max(0, error - task.pad_half_width);
    const side = Number.isFinite(last.x) ? (last.x < 0 ? " to the left of" : " to the right of") : " beside";
    return {
      kind: "beside",
      headline: `Touched down ${u.m(beside)}${side} the pad`,
      detail: `Touchdown at ${u.ms(speed)}. Land on the striped pad (${rule.padWidth} wide) in the middle.`,
    };
  }
  const height = Number.isFinite(last.height) ? ` It was still ${u.m(last.height)} above the ground.` : "";
  return {
    kind: "time",
    headline: "Time is up",
    detail: `The trial ended after ${Number(task.trial_seconds).toFixed(1)} s.${height} Descend sooner next time.`,
  };
}

/** The score line, when the study shows it: the cost as a multiple of the expert's. */
export function scoreLine(end) {
  if (!Number.isFinite(end.j_ratio)) return null;
  return {
    text: `Score: cost ${end.j_ratio.toFixed(1)}× the expert's`,
    explain: "1.0× flies like the expert from the same start; lower is better.",
  };
}

/** The walls touched during the trial ("left", "right"), in words; null when none. */
export function wallLine(walls = []) {
  if (!walls.length) return null;
  const which = walls.length > 1 ? "both walls" : `the ${walls[0]} wall`;
  return `It touched ${which} on the way: a wall stops the craft. Steer back toward the middle sooner.`;
}
