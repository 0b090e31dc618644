// The participant page's screens and the moves between them (the flow's state table, flow.js),
// and the server's close codes the page answers with a screen (docs/protocol.md). Checked by
// ScreenFlow.go: a move not in ALLOWED is a bug in the page, never input.

export const Screen = Object.freeze({
  CONNECTING: "connecting",
  ELSEWHERE: "elsewhere",
  WELCOME: "welcome",
  PRESS: "press",
  CALIBRATE: "calibrate",
  CHECK: "check",
  INSTRUCTIONS: "instructions",
  READY: "ready",
  COUNTDOWN: "countdown",
  RUNNING: "running",
  FEEDBACK: "feedback",
  QUESTIONNAIRE: "questionnaire",
  DONE: "done",
  REFUSED: "refused",
  SCREENED_OUT: "screened_out",
});

/** The server's close codes after which the page shows a refusal (docs/protocol.md). */
export const Close = Object.freeze({ WITHDRAWN: 4403, UNKNOWN: 4404, ELSEWHERE: 4409 });

const S = Screen;
const LEAVE = [S.DONE, S.REFUSED, S.CONNECTING, S.ELSEWHERE, S.SCREENED_OUT]; // reachable from (almost) anywhere
/** Screen -> the screens it may go to. */
export const ALLOWED = Object.freeze({
  [S.CONNECTING]: [S.WELCOME, S.READY, ...LEAVE],
  [S.ELSEWHERE]: [S.WELCOME, S.READY, ...LEAVE],
  [S.WELCOME]: [S.PRESS, S.WELCOME, ...LEAVE],
  [S.PRESS]: [S.CALIBRATE, S.CHECK, S.INSTRUCTIONS, ...LEAVE],
  [S.CALIBRATE]: [S.CHECK, S.INSTRUCTIONS, ...LEAVE],
  [S.CHECK]: [S.CHECK, S.INSTRUCTIONS, ...LEAVE],
  [S.INSTRUCTIONS]: [S.READY, S.QUESTIONNAIRE, S.CHECK, ...LEAVE],
  [S.READY]: [S.COUNTDOWN, S.READY, S.FEEDBACK, S.QUESTIONNAIRE, S.CHECK, ...LEAVE],
  [S.COUNTDOWN]: [S.RUNNING, S.FEEDBACK, S.READY, ...LEAVE],
  [S.RUNNING]: [S.FEEDBACK, S.READY, ...LEAVE],
  [S.FEEDBACK]: [S.READY, S.QUESTIONNAIRE, ...LEAVE],
  [S.QUESTIONNAIRE]: [S.READY, ...LEAVE],
  [S.DONE]: [S.DONE],
  [S.REFUSED]: [S.REFUSED, S.CONNECTING],
  [S.SCREENED_OUT]: [S.SCREENED_OUT],
});
