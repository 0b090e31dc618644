"""Headless participant: plays a whole protocol over the real WebSocket with a core human.

``await play(url, token, ...)`` is used by ``hsc bot``, the tests and bench/load.py. A bot
refused with ``consent_required`` (a study with a consent page, a participant enrolled by hand)
reads the consent page and agrees to it over HTTP, as a participant ticking the box would, then
connects again (``consent=False``: it stops there instead). It speaks protocol 2 as the page
does: each input carries a sequence number, its send time and the newest round trip
(:class:`PathClock`); each trial's end is answered with a ``latency`` summary (round trip only:
a bot draws nothing); a device check is answered with real pings and a nominal display (a
gamepad, 60 frames a second, 1280 x 720, no drift).
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import httpx
import numpy as np
from websockets.asyncio.client import connect
from websockets.exceptions import ConnectionClosed

from core.expert import ExpertModel
from core.humans import SimulatedNovice, simulated_expert
from core.plant import PlanarQuadrotor


def http_url(url: str) -> str:
    """``ws(s)://host:port[/...]`` or ``http(s)://host:port`` -> ``http(s)://host:port``."""
    if url.startswith("ws"):
        url = "http" + url[2:]
    return url.split("/ws/participant/")[0].rstrip("/")


async def agree_to_consent(url: str, token: str) -> None:
    """Answer the participant's consent page (``/p/{token}/consent``): agree to the text shown."""
    async with httpx.AsyncClient(base_url=http_url(url), timeout=30) as c:
        page = (await c.get(f"/p/{token}/consent")).raise_for_status().json()
        if page.get("consent") is None:
            raise ValueError("the server asked for consent, but the study has no consent page")
        (await c.post(f"/p/{token}/consent", json={"agree": True, "consent_digest": page["consent"]["digest"]})
         ).raise_for_status()


def ws_url(url: str, token: str) -> str:
    """``http(s)://host:port`` or ``ws(s)://host:port[/...]`` -> the participant socket URL."""
    url = url.rstrip("/")
    if url.startswith("http"):
        url = "ws" + url[4:]
    if "/ws/participant/" not in url:
        url += f"/ws/participant/{token}"
    return url


@dataclass
class TrialLog:
    trial: dict
    ks: list[int] = field(default_factory=list)
    ts: list[float] = field(default_factory=list)  # server t
    arrivals: list[float] = field(default_factory=list)  # client monotonic time
    states: list[dict] = field(default_factory=list)
    end: dict | None = None

    @property
    def rate_hz(self) -> float:
        """Ticks per second measured at the client over the trial's states."""
        if len(self.arrivals) < 2:
            return float("nan")
        return (len(self.arrivals) - 1) / (self.arrivals[-1] - self.arrivals[0])


@dataclass
class BotResult:
    hello: dict | None = None
    trials: list[TrialLog] = field(default_factory=list)
    errors: list[dict] = field(default_factory=list)
    done: bool = False
    close_code: int | None = None
    checks: list[dict] = field(default_factory=list)  # check_result messages
    screened_out: dict | None = None
    path: "PathClock | None" = None


class PathClock:
    """The bot's side of the latency figures (docs/latency.md), on its own monotonic clock, ms."""

    def __init__(self) -> None:
        self.seq, self.rtt, self.rtts = 0, None, []
        self.sent: dict[int, float] = {}  # seq -> the send time it carried

    @staticmethod
    def now() -> float:
        return time.monotonic() * 1e3

    def input(self, u) -> dict:
        self.seq += 1
        self.sent[self.seq] = t = round(self.now(), 3)
        return {"type": "input", "u": [float(u[0]), float(u[1])], "seq": self.seq, "t": t,
                "rtt": None if self.rtt is None else round(self.rtt, 3)}

    def state(self, msg: dict, received: float) -> None:
        """A state frame received at ``received`` (ms): the round trip of the input it applied."""
        if msg.get("echo") is not None:
            self.rtt = max(0.0, received - msg["echo"] - msg["held"])
            self.rtts.append(self.rtt)

    def summary(self, trial_id: int) -> dict:
        r = np.array(self.rtts)
        self.rtts = []
        q = (lambda p: round(float(np.quantile(r, p)), 3)) if r.size else (lambda p: None)
        return {"type": "latency", "trial": trial_id, "rtt_ms_median": q(0.5), "rtt_ms_p95": q(0.95),
                "display_ms_median": None, "display_ms_p95": None, "fps_median": None, "frames_dropped": None,
                "samples": int(r.size)}


async def device_check(ws, pongs: asyncio.Queue, n: int = 10) -> dict:
    """The page's check, as a bot can do it: ``n`` real pings, a nominal display."""
    rtts = []
    for i in range(n):
        await ws.send(json.dumps({"type": "ping", "id": i, "t": PathClock.now()}))
        pong = await asyncio.wait_for(pongs.get(), 10)
        rtts.append(PathClock.now() - pong["t"])
    r = np.array(rtts)
    return {"type": "device_check", "input": "gamepad", "gamepad": {"id": "hsc bot", "mapping": "standard"},
            "drift": 0.0, "rtt_ms_median": float(np.median(r)), "rtt_ms_p95": float(np.quantile(r, 0.95)),
            "pings": n, "fps": 60.0, "width": 1280, "height": 720}


def make_human(role: str, skill: float, seed: int, learning: float = 0.0):
    plant = PlanarQuadrotor()
    K_e = ExpertModel.default(plant).K
    rng = np.random.default_rng(seed)
    if role == "expert":
        return simulated_expert(plant, K_e, rng)
    return SimulatedNovice(plant, K_e, skill, rng, learning=learning)


async def play(url: str, token: str, skill: float = 0.5, seed: int = 0, learning: float = 0.0,
               max_trials: int | None = None, keep_states: bool = True,
               policy: Callable[[np.ndarray], np.ndarray] | None = None,
               on_message: Callable[[dict], None] | None = None,
               progress: Callable[[str], None] | None = None, consent: bool = True) -> BotResult:
    """Play until ``done`` (or ``max_trials`` trials ended, then disconnect).

    ``policy(x) -> u`` replaces the simulated human when given; ``consent``: agree to the
    study's consent page when the server asks for it first.
    """
    res = await _play(url, token, skill, seed, learning, max_trials, keep_states, policy, on_message, progress)
    if consent and res.hello is None and [e.get("code") for e in res.errors] == ["consent_required"]:
        if progress:
            progress("agreeing to the study's consent page")
        await agree_to_consent(url, token)
        res = await _play(url, token, skill, seed, learning, max_trials, keep_states, policy, on_message, progress)
    return res


async def _play(url, token, skill, seed, learning, max_trials, keep_states, policy, on_message,
                progress) -> BotResult:
    res = BotResult()
    human = None
    current: TrialLog | None = None
    path, pongs = PathClock(), asyncio.Queue()
    res.path = path
    checking: asyncio.Task | None = None
    async with connect(ws_url(url, token), compression=None, max_size=2**20) as ws:

        async def send(msg: dict) -> None:
            """A send the server's close overtook is dropped: the messages it sent before its close
            (the last trial_end and done) are still to be read."""
            try:
                await ws.send(json.dumps(msg))
            except ConnectionClosed:
                pass

        try:
            async for raw in ws:
                now = time.monotonic()
                msg = json.loads(raw)
                if on_message:
                    on_message(msg)
                kind = msg["type"]
                if kind == "hello":
                    res.hello = msg
                    human = make_human(msg.get("role", "novice"), skill, seed, learning)
                    act = policy or human.act
                elif kind == "trial":
                    tr = msg["trial"]
                    current = TrialLog(tr)
                    res.trials.append(current)
                    x0 = np.array(tr["x0"])
                    human.reset(x0)
                    await send({"type": "ready"})
                    await send(path.input(act(x0)))
                elif kind == "state":
                    path.state(msg, now * 1e3)
                    current.ks.append(msg["k"])
                    current.ts.append(msg["t"])
                    current.arrivals.append(now)
                    if keep_states:
                        current.states.append(msg)
                    if msg.get("last"):  # the trial's last tick: its latency summary, then trial_end
                        await send(path.summary(current.trial["id"]))
                        continue
                    await send(path.input(act(np.array(msg["x"]))))
                elif kind == "trial_end":
                    current.end = msg["trial"]
                    human.end_trial()
                    if progress:
                        e = msg["trial"]
                        progress(f"trial {e['index'] + 1}/{e['total']} {e['condition']:>6}: "
                                 f"j_ratio={e['j_ratio']} theta_avg={e['theta_avg']:.2f} "
                                 f"landed={e['landed']} ({current.rate_hz:.2f} Hz at the client)")
                    if max_trials is not None and sum(t.end is not None for t in res.trials) >= max_trials:
                        break
                elif kind == "questionnaire":  # the scales' middles; free text left empty
                    q = msg["questionnaire"]
                    await send({"type": "answers", "questionnaire": q["id"], "block": q["block"], "answers": {
                        i["id"]: 50 if i["type"] == "slider" else (i["points"] + 1) // 2 if i["type"] == "likert"
                        else None for i in q["items"]}})
                elif kind == "done":
                    res.done = True
                elif kind == "check":  # measured beside the receive loop (the pongs come through it)
                    checking = asyncio.create_task(_answer_check(ws, pongs, send))
                elif kind == "pong":
                    pongs.put_nowait(msg)
                elif kind == "check_result":
                    res.checks.append(msg["result"])
                    if not msg["result"]["passed"] and msg["result"]["retries_left"]:  # try again, as a page may
                        checking = asyncio.create_task(_answer_check(ws, pongs, send))
                elif kind == "screened_out":
                    res.screened_out = msg["screened_out"]
                elif kind == "error":
                    res.errors.append(msg)
                    if progress:
                        progress(f"server error {msg['code']}: {msg['message']}")
                else:
                    raise ValueError(f"unknown server message type {kind!r}")
        except ConnectionClosed:
            pass
        finally:
            if checking is not None:
                checking.cancel()
    res.close_code = ws.close_code
    return res


async def _answer_check(ws, pongs: asyncio.Queue, send) -> None:
    await send(await device_check(ws, pongs))


def run(url: str, token: str, **kwargs) -> BotResult:
    return asyncio.run(play(url, token, **kwargs))
