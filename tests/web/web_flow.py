"""What the participant-page tests share: walking the screens, an in-page autopilot for the
fake pad, a per-tick recorder of the authority indicator, screenshots into artifacts/.

Imported by the test modules of tests/web (this folder is on the path, as for any test
module without a package).
"""

from __future__ import annotations

import time

import numpy as np

from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from tests.support import ARTIFACTS


def wait_for(page, expression: str, arg=None, timeout: float = 10.0):
    """Poll ``expression`` (or a function of ``arg``) in the page until it is truthy; return it.

    Playwright's ``wait_for_function`` evaluates its string with ``eval`` inside the page, which
    the page's Content-Security-Policy forbids (no 'unsafe-eval'); ``page.evaluate`` is not.
    """
    deadline = time.monotonic() + timeout
    while not (value := page.evaluate(expression) if arg is None else page.evaluate(expression, arg)):
        assert time.monotonic() < deadline, f"{expression} never became true"
        page.wait_for_timeout(20)
    return value


def open_and_pass_press_step(probe, url: str, device: str) -> None:
    """Welcome -> (Enter) -> 'press any button' -> pad button or key -> instructions ->
    (Enter) -> the first trial's card."""
    probe.page.goto(url)
    pass_press_step(probe, device)


def pass_press_step(probe, device: str) -> None:
    """From the welcome screen on show to the next card (open_and_pass_press_step without the goto)."""
    page = probe.page
    probe.wait_screen("welcome")
    page.keyboard.press("Enter")
    probe.wait_screen("press")
    if device == "gamepad":
        page.evaluate("window.__padConnect()")
        probe.press_pad_button(0)
    else:
        page.keyboard.press("k")
    probe.wait_screen("instructions")
    page.keyboard.press("Enter")
    probe.wait_screen("ready")


def continue_after_feedback(probe) -> None:
    """Enter on the feedback screen, once its short guard against stray presses is over."""
    probe.page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=5000)
    probe.page.keyboard.press("Enter")


def start_trial(probe) -> None:
    """Enter on a trial card once it offers Start: right after a questionnaire the card says
    "Please wait" (no button, Enter does nothing) until the server has announced the next trial."""
    probe.page.wait_for_selector("body[data-screen=ready] #panel-action:not([disabled])", state="visible",
                                 timeout=10000)
    probe.page.keyboard.press("Enter")


def run_until_feedback(probe, timeout: float = 20.0) -> None:
    probe.wait_screen("running", timeout=10)
    probe.wait_screen("feedback", timeout=timeout)


def completed_trial(srv, study_id: int, participant_id: int, index: int) -> dict:
    return srv.wait_trial_status(study_id, participant_id, index, {"completed"})


def module_page(probe, srv) -> None:
    """A page of the app to import the page's modules in (`await import('/static/...')`): the
    unknown-link page, which connects nowhere; its expected refusal warning is cleared."""
    probe.page.goto(f"{srv.base}/p/no-such-token")
    probe.wait_screen("refused", timeout=10)
    probe.problems[:] = [p for p in probe.problems if "unknown_participant" not in p]


def next_trial(probe) -> None:
    """From a feedback screen to the next trial's card."""
    continue_after_feedback(probe)
    probe.wait_screen("ready")


#: Every participant screen the suite photographs into artifacts/, each listed with one line in
#: docs/participant.md (tests/web/test_screens.py checks that the two lists agree).
SCREENSHOTS = (
    "welcome", "welcome_back", "press", "calibrate", "instructions_keyboard", "instructions_gamepad",
    "card_practice", "card_scored", "card_mda", "countdown", "running_practice", "running_manual",
    "running_mda_accepted", "running_mda_blocked", "running_hybrid", "running_gauges_red", "running_wall",
    "feedback_landed", "feedback_hard", "feedback_beside", "feedback_crashed_fast", "feedback_crashed_tilted",
    "feedback_time", "feedback_wall", "feedback_guard", "done", "already_completed", "reconnecting",
    "refused_second_tab", "refused_unknown_link", "refused_withdrawn",
    "consent", "declined", "questionnaire_tlx", "questionnaire_tlx_partly", "questionnaire_end",
    "device_gate_phone", "done_completion", "link_closed", "check", "check_failed", "screened_out",
)


def shot(page, name: str) -> None:
    """A screenshot of the page as the participant sees it, into artifacts/ (docs/participant.md)."""
    if name not in SCREENSHOTS:
        raise ValueError(f"screenshot {name!r} is not in web_flow.SCREENSHOTS; add it there and to docs/participant.md")
    ARTIFACTS.mkdir(exist_ok=True)
    page.screenshot(path=str(ARTIFACTS / f"{name}.png"))


def expert_gain() -> list[list[float]]:
    return np.asarray(ExpertModel.default(PlanarQuadrotor()).K).tolist()


# Each animation frame, set the fake pad from the newest state message by window.__policy.
# The pad is the participant's stick ([right, up]; axis 1 = -up); the page maps it to u with
# the study's mapping (u_x = -right by default), so a policy in u-space gives the stick
# [-u_x, u_y]. Policies: {kind: "lqr", K, target: [x, ...]}: u = clip(K (x - target));
# {kind: "mda", oppose | opposeUntil: k}: u_h = -u_a (opposed; until tick k) or u_a (with it),
# u_a of the last tick;
# {kind: "stick", stick: [right, up]}; {kind: "lean", K, target, below, angle}: as "lqr", but
# below a height the attitude is held at `angle` (rad) instead.
AUTOPILOT_JS = """(invert) => {
    const clip = (v) => Math.max(-1, Math.min(1, v));
    const dot = (k, x) => k.reduce((a, v, j) => a + v * x[j], 0);
    const toStick = (u) => [invert ? u[0] : -u[0], u[1]];
    window.__policy = {kind: 'stick', stick: [0, 0]};
    const step = () => {
        const p = window.__policy, s = window.hsc.flow.lastState;
        let stick = [0, 0];
        if (p.kind === 'stick') stick = p.stick;
        else if (s && document.body.dataset.screen === 'running') {
            if (p.kind === 'lqr' || p.kind === 'lean') {
                const e = s.x.map((v, i) => v - (p.target ? p.target[i] : 0));
                const u = [clip(dot(p.K[0], e)), clip(dot(p.K[1], e))];
                if (p.kind === 'lean' && s.x[1] < p.below) u[0] = clip(p.K[0][4] * (s.x[4] - p.angle) + p.K[0][5] * s.x[5]);
                stick = toStick(u);
            } else if (p.kind === 'mda') {
                const oppose = p.opposeUntil === undefined ? p.oppose : s.k < p.opposeUntil;
                const ua = s.u_a, sign = oppose ? -1 : 1;
                stick = toStick([sign * ua[0], sign * ua[1]]);
            }
        }
        window.__pad.axes[0] = stick[0];
        window.__pad.axes[1] = -stick[1];
        requestAnimationFrame(step);
    };
    requestAnimationFrame(step);
}"""


def start_autopilot(page, invert_x: bool = False) -> None:
    page.evaluate(AUTOPILOT_JS, invert_x)


def policy(page, **p) -> None:
    page.evaluate("(p) => { window.__policy = p; }", p)


# After every state message: what the indicator shows (the MutationObserver-free way: the
# handler is wrapped, so each record belongs to exactly one state message).
RECORD_INDICATOR_JS = """() => {
    window.__shown = [];
    const flow = window.hsc.flow, orig = flow.onState.bind(flow);
    flow.onState = (m) => {
        orig(m);
        const node = document.getElementById('authority');
        window.__shown.push({k: m.k, trial: flow.lastTrialAnnounced && flow.lastTrialAnnounced.id,
            theta: m.theta, hidden: node.hidden, label: node.querySelector('.label').textContent,
            color: node.dataset.color, swatch: getComputedStyle(node.querySelector('.swatch')).backgroundColor,
            hud: document.getElementById('hud').textContent});
    };
}"""


def record_indicator(page) -> None:
    page.evaluate(RECORD_INDICATOR_JS)


def shown_for(page, trial_id: int) -> list[dict]:
    return page.evaluate("(id) => window.__shown.filter((r) => r.trial === id)", trial_id)
