"""Keyboard pilots in Chromium: the page's real timing path, against core.flight's model of it.

    .venv/bin/python bench/keyboard_browser.py --trials 10

Why a scripted tapping pilot that lands offline landed far fewer manual trials in the browser
(issue 22). The real server (uvicorn on a loopback port, SQLite) and Chromium (headless) with
the participant page:

1. **Open loop.** A fixed key sequence (taps of 50-400 ms, both axes) is dispatched inside the
   page at exact animation-frame times; the server stores what each tick applied. Against
   core.keyboard's reproduction of the same sequence (the ramp per 60 Hz frame, sampled by the
   30 Hz tick at every frame/tick phase): the impulse each tap delivered to the plant. Shows
   whether the page's input path itself distorts taps beyond the tick's sampling.
2. **Closed loop.** core.pilots' ``practiced`` pilot flies N manual trials through the page:
   each loop it reads ``performance.now()`` and the state the renderer draws
   (``hsc.renderer.stateAt``) and decides its keys. Its taps are either released by the
   script's own loop (as a Playwright script does: the hold lasts until the next loop after its
   end) or timed by the page (down now, up at the frame past the hold: as a person times a tap).
   Once with the bare keys (``keyboard_levelling = false``), once levelled. Printed beside it:
   the loop's period (its extra reaction delay), and core.flight's prediction on the same x0 and
   pilot seeds without the page (the offline figure) and through the modelled page path.

Measured on a shared machine the frame and loop periods are indicative; the landings are the
point.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
from core.flight import FRAME_S, PagePath, fly  # noqa: E402
from core.keyboard import Keyboard, KeyRamp, held_impulse  # noqa: E402
from core.pilots import Pilot, skill  # noqa: E402
from core.plant import PlanarQuadrotor  # noqa: E402
from server.devtools.chromium import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from server.devtools.loopback import free_port  # noqa: E402

TOKEN = "bench-keyboard-admin-token-0123456789"
KEYBOARD = Keyboard.from_dict(json.loads((ROOT / "web" / "keyboard.json").read_text()))
PLANT = PlanarQuadrotor()
KEYS = {(0, 1): "ArrowRight", (0, -1): "ArrowLeft", (1, 1): "ArrowUp", (1, -1): "ArrowDown"}
# (start s, hold s, axis, sign) after the trial's first drawn state; both axes, overlapping.
TAPS = [(0.3, 0.05, 0, 1), (0.8, 0.05, 0, -1), (1.3, 0.1, 0, 1), (1.9, 0.1, 0, -1), (2.5, 0.4, 1, 1),
        (3.2, 0.07, 0, 1), (3.25, 0.2, 1, -1), (3.9, 0.03, 0, -1), (4.4, 0.15, 0, 1), (5.0, 0.25, 0, -1)]

# Dispatch TAPS inside the page at the first animation frame at or after each time.
SCHEDULE_JS = """(taps) => new Promise((resolve) => {
    const events = [];
    for (const [at, hold, axis, sign] of taps) {
        const code = axis === 0 ? (sign > 0 ? 'ArrowRight' : 'ArrowLeft') : (sign > 0 ? 'ArrowUp' : 'ArrowDown');
        events.push([at, code, 'keydown'], [at + hold, code, 'keyup']);
    }
    events.sort((a, b) => a[0] - b[0]);
    let t0 = null, i = 0;
    const sent = [];
    const step = (now) => {
        if (t0 === null && window.hsc.flow.screen === 'running') t0 = now;
        if (t0 !== null) {
            while (i < events.length && (now - t0) / 1000 >= events[i][0]) {
                const [, code, kind] = events[i++];
                window.dispatchEvent(new KeyboardEvent(kind, {code, key: code}));
                sent.push([kind, code, (now - t0) / 1000]);
            }
        }
        if (i < events.length) requestAnimationFrame(step); else resolve(sent);
    };
    requestAnimationFrame(step);
})"""

FRAME_PERIOD_JS = """() => new Promise((resolve) => {
    const at = [];
    const step = (now) => { at.push(now); if (at.length < 121) requestAnimationFrame(step); else resolve(at); };
    requestAnimationFrame(step);
})"""


class Server:
    def __init__(self, data: Path) -> None:
        import uvicorn

        from server.app import create_app
        from server.cli import uvicorn_config
        from server.settings import Settings

        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        settings = Settings.build(environ={}, data_dir=data, host="127.0.0.1", port=self.port, admin_token=TOKEN,
                                  expert_demos=3, trials_per_condition=1, expert_trials=1, trial_steps=30, countdown=0.0)
        self.server = uvicorn.Server(uvicorn_config(create_app(settings), settings))
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.api = httpx.Client(base_url=self.base, timeout=30.0, headers={"Authorization": f"Bearer {TOKEN}"})

    def __enter__(self) -> "Server":
        self.thread.start()
        while not self.server.started:
            time.sleep(0.05)
        return self

    def __exit__(self, *exc) -> None:
        self.api.close()
        self.server.should_exit = True
        self.thread.join(timeout=15)

    def study(self, name: str, **protocol) -> tuple[int, dict]:
        protocol = {"conditions": ["manual"], "practice_trials": 0, "countdown": 0.5, "trial_steps": 300, **protocol}
        sid = self.api.post("/api/studies", json={"name": name, "overrides": protocol}).json()["id"]
        return sid, self.api.post(f"/api/studies/{sid}/participants", json={"role": "novice"}).json()

    def trials(self, sid: int) -> list[dict]:
        rows = self.api.get(f"/api/studies/{sid}/trials").json()
        return sorted(rows.get("trials", rows) if isinstance(rows, dict) else rows, key=lambda t: t["index"])

    def ticks(self, tid: int) -> list[dict]:
        return [json.loads(line) for line in self.api.get(f"/api/trials/{tid}/ticks").text.splitlines() if line]


def wait_screen(page, name: str, timeout: float = 30.0) -> None:
    page.wait_for_selector(f"body[data-screen={name}]", timeout=timeout * 1000, state="attached")


def start_page(page, url: str) -> None:
    page.goto(url)
    wait_screen(page, "welcome")
    page.keyboard.press("Enter")
    wait_screen(page, "press")
    page.keyboard.press("k")
    wait_screen(page, "instructions")
    page.keyboard.press("Enter")
    wait_screen(page, "ready")


def next_card(page) -> None:
    page.wait_for_selector("#panel-action:not([disabled])", state="visible", timeout=10000)
    page.keyboard.press("Enter")
    wait_screen(page, "ready")


def open_loop(srv: Server, page) -> None:
    sid, part = srv.study("open-loop", trials_per_condition=2, trial_steps=200, keyboard_levelling=False)
    start_page(page, f"{srv.base}/p/{part['token']}")
    periods = np.diff(page.evaluate(FRAME_PERIOD_JS))
    print(f"page frames: median {np.median(periods):.1f} ms, p95 {np.percentile(periods, 95):.1f} ms, "
          f"longest {periods.max():.1f} ms ({len(periods)} frames)")
    got = []
    for i in range(2):
        page.keyboard.press("Enter")
        sent = page.evaluate(SCHEDULE_JS, TAPS)
        wait_screen(page, "feedback", timeout=20)
        tid = srv.trials(sid)[i]["id"]
        while len(ticks := srv.ticks(tid)) < 200 and not srv.trials(sid)[i]["status"] == "completed":
            time.sleep(0.2)
        u = np.array([t["u_h"] for t in ticks])
        u[:, 0] *= -1  # stick right = -u_x
        got.append(u)
        if i == 0:
            next_card(page)
    # Each tap's impulse on its axis: the stored ticks around it (the taps are 0.5 s apart per axis).
    dt = PLANT.dt
    print("tap (hold ms, axis): ideal ramp impulse | browser (2 runs) | offline, over the frame/tick phases (min-max)")
    for at, hold, axis, sign in TAPS:
        ideal = held_impulse(hold, KEYBOARD.ramps[axis])
        offline = []
        for phase in np.linspace(0, FRAME_S, 8, endpoint=False):
            offline.append(sign * replay([(at, hold, axis, sign)], phase)[:, axis].sum() * dt)
        # The same window in the browser: from the tap's start to its end + 0.1 s, shifted by the
        # first state's arrival (the page starts at its first drawn state, one tick after tick 0).
        k0, k1 = int(at / dt), int((at + hold + 0.12) / dt) + 2
        browser = [sign * float(u[k0:k1 + 1, axis].sum() * dt) for u in got]
        print(f"  {hold * 1e3:4.0f} ms, {'xy'[axis]}: {ideal:.3f} | {browser[0]:.3f} {browser[1]:.3f} | "
              f"{min(offline):.3f}-{max(offline):.3f}")


def replay(taps, phase: float, steps: int = 200) -> np.ndarray:
    """core.keyboard's ramp of ``taps`` at 60 Hz frames starting ``phase`` s before tick 0's sampling,
    the tick using the newest frame (stick (right, up) per tick, shape (steps, 2))."""
    ramp = KeyRamp(KEYBOARD)
    out, f = [], 0
    stick = np.zeros(2)
    for k in range(steps):
        while f * FRAME_S - phase <= k * PLANT.dt:
            t = f * FRAME_S - phase - PLANT.dt  # the page's clock starts at the first drawn state
            target = np.zeros(2)
            for at, hold, axis, sign in taps:
                if at <= t < at + hold:
                    target[axis] += sign
            stick = ramp.frame(np.clip(target, -1, 1), 0.0 if f == 0 else FRAME_S).copy()
            f += 1
        out.append(stick)
    return np.array(out)


# One loop of the closed-loop pilot: carry out its key actions, return the clock and the drawn
# state. An action is [code, "down" | "up"] (pressed now), or [code, hold ms]: a tap timed by the
# page (down now, up at the first animation frame past the hold), as a person times a tap.
STEP_JS = """(actions) => {
    const now = performance.now();
    for (const [code, what] of actions) {
        if (what === 'down' || what === 'up') {
            window.dispatchEvent(new KeyboardEvent(what === 'down' ? 'keydown' : 'keyup', {code, key: code}));
        } else {
            window.dispatchEvent(new KeyboardEvent('keydown', {code, key: code}));
            const until = now + what;
            const up = (t) => t >= until ? window.dispatchEvent(new KeyboardEvent('keyup', {code, key: code}))
                                         : requestAnimationFrame(up);
            requestAnimationFrame(up);
        }
    }
    return [now, window.hsc.flow.screen, window.hsc.renderer.stateAt(now)];
}"""


def closed_loop(srv: Server, page, n: int, levelling: bool, seed: int, timing: str) -> dict:
    """``timing``: "loop" (keys pressed and released by the script's loop, as the issue's script
    did) or "page" (a judged tap's release timed by the page)."""
    sid, part = srv.study(f"closed-{levelling}-{timing}", trials_per_condition=n, keyboard_levelling=levelling)
    start_page(page, f"{srv.base}/p/{part['token']}")
    loops, holds = [], []
    for i in range(n):
        pilot = Pilot(skill("practiced"), np.random.default_rng([seed, i]), KEYBOARD.ramps, PLANT)
        pilot.reset()
        page.keyboard.press("Enter")
        wait_screen(page, "running", timeout=10)
        held = [0, 0]
        actions: list = []
        last = None
        while True:
            now, screen, shown = page.evaluate(STEP_JS, actions)
            actions = []
            if screen != "running" or shown is None:
                break
            if last is not None:
                loops.append(now - last)
            last = now
            t = now / 1000.0
            keys = pilot.keys_at(t, np.array(shown))
            for axis in (0, 1):
                want = int(keys[axis])
                if want == held[axis]:
                    continue
                if timing == "loop":
                    if held[axis]:
                        actions.append([KEYS[(axis, held[axis])], "up"])
                    if want:
                        actions.append([KEYS[(axis, want)], "down"])
                elif want:  # a judged tap: the page lets go after its hold
                    hold = max(0.0, float(pilot.release[axis]) - t) * 1000.0
                    holds.append(hold)
                    actions.append([KEYS[(axis, want)], hold])
                held[axis] = want
        for axis in (0, 1):
            if held[axis] and timing == "loop":
                page.evaluate(STEP_JS, [[KEYS[(axis, held[axis])], "up"]])
        wait_screen(page, "feedback", timeout=20)
        if i < n - 1:
            next_card(page)
    time.sleep(1.0)
    rows = srv.trials(sid)
    m = [r.get("metrics") or {} for r in rows]
    return {"landed": sum(bool(r.get("landed")) for r in m), "crashed": sum(bool(r.get("crashed")) for r in m),
            "time_up": sum(not r.get("touched_down") for r in m), "n": len(m),
            "stale": sum(int(r.get("stale_ticks") or 0) for r in m),
            "loop_ms": (float(np.median(loops)), float(np.percentile(loops, 95))), "x0": [r["x0"] for r in rows]}


def predicted(x0s, levelling: bool, seed: int, path: PagePath) -> tuple[int, int]:
    kb = KEYBOARD if levelling else Keyboard(KEYBOARD.keys, KEYBOARD.ramps, None)
    landed = crashed = 0
    for i, x0 in enumerate(x0s):
        rng = np.random.default_rng([seed, i])
        td = fly(PLANT, Pilot(skill("practiced"), rng, kb.ramps, PLANT), np.array(x0, float), 300, kb, path=path).touchdown
        landed += bool(td and td.landed)
        crashed += bool(td and td.crashed)
    return landed, crashed


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--trials", type=int, default=10, help="closed-loop trials per setting")
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--skip-open-loop", action="store_true")
    args = ap.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp, Server(Path(tmp)) as srv, sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), headless=True, args=CHROMIUM_ARGS)
        page = browser.new_page(viewport={"width": 1280, "height": 720})
        if not args.skip_open_loop:
            open_loop(srv, page)
        for levelling in (False, True):
            bare = None
            for timing in ("loop", "page"):
                page = browser.new_page(viewport={"width": 1280, "height": 720})
                r = closed_loop(srv, page, args.trials, levelling, args.seed, timing)
                page.close()
                extra = r["loop_ms"][0] / 1000.0
                bare = bare or predicted(r["x0"], levelling, args.seed, PagePath(drawn=False))
                model = predicted(r["x0"], levelling, args.seed, PagePath(latency_s=extra / 2))
                print(f"{'levelled' if levelling else 'bare keys'}, taps timed by the {timing}: browser landed "
                      f"{r['landed']}/{r['n']} (crashed {r['crashed']}, time up {r['time_up']}, stale ticks {r['stale']}); "
                      f"pilot loop median "
                      f"{r['loop_ms'][0]:.1f} ms, p95 {r['loop_ms'][1]:.1f} ms | offline without the page {bare[0]}/"
                      f"{r['n']} (crashed {bare[1]}) | core.flight with the renderer and {extra * 500:.1f} ms each "
                      f"way {model[0]}/{r['n']} (crashed {model[1]})", flush=True)
        browser.close()


if __name__ == "__main__":
    main()
