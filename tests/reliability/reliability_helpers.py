"""What the reliability tests share: bots that keep a timed log, and the store read independently."""

from __future__ import annotations

import asyncio
import json
import sqlite3
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

from server.bot import BotResult, play

ADMIN = "reliability-admin-token-0123456789"
AUTH = {"Authorization": f"Bearer {ADMIN}"}


def hover(x):
    return np.zeros(2)


def study_and_people(url: str, name: str, n: int, **protocol) -> tuple[dict, list[dict]]:
    """A study of ``protocol`` (countdown 0 and no practice block unless given) and ``n``
    participants enrolled in it."""
    with httpx.Client(base_url=url, headers=AUTH, timeout=30) as c:
        r = c.post("/api/studies", json={"name": name, "overrides": {"countdown": 0, "practice_trials": 0, **protocol}})
        r.raise_for_status()
        study = r.json()
        return study, [c.post(f"/api/studies/{study['id']}/participants").json() for _ in range(n)]


@dataclass
class Timed:
    """A bot's run with the arrival time of every server message."""

    log: list[tuple[float, dict]] = field(default_factory=list)
    result: BotResult | None = None

    def on_message(self, msg: dict) -> None:
        self.log.append((time.monotonic(), msg))

    def states_by_trial(self) -> dict[int, dict[int, list[float]]]:
        """trial id -> k -> the state x the client was sent (the client's view, an independent record)."""
        out: dict[int, dict[int, list[float]]] = {}
        tid = None
        for _, m in self.log:
            if m["type"] == "trial":
                tid = m["trial"]["id"]
            elif m["type"] == "state":
                out.setdefault(tid, {})[m["k"]] = m["x"]
        return out

    def last_state_at(self) -> dict[int, float]:
        """trial id -> when the client received that trial's last state frame (its end, as played)."""
        out: dict[int, float] = {}
        tid = None
        for at, m in self.log:
            if m["type"] == "trial":
                tid = m["trial"]["id"]
            elif m["type"] == "state":
                out[tid] = at
        return out

    def ended_at(self) -> dict[int, float]:
        """trial id -> when its ``trial_end`` arrived (the server announces only committed ends)."""
        return {m["trial"]["id"]: at for at, m in self.log if m["type"] == "trial_end"}

    def ended(self) -> list[dict]:
        return [m["trial"] for _, m in self.log if m["type"] == "trial_end"]

    def first_after(self, t: float, kinds: tuple[str, ...]) -> float | None:
        return next((at for at, m in self.log if at >= t and m["type"] in kinds), None)


async def timed_play(url: str, token: str, rec: Timed, **kw) -> Timed:
    rec.result = await play(url, token, policy=kw.pop("policy", hover), on_message=rec.on_message,
                            keep_states=False, **kw)
    return rec


def on_server_loop(rt, fn, timeout: float = 10.0):
    """``await fn()`` on the running server's event loop (from the test's thread)."""
    async def run():
        return await fn()

    return asyncio.run_coroutine_threadsafe(run(), rt.health._loop).result(timeout)


def stored_ticks(db: Path) -> dict[int, np.ndarray]:
    """trial id -> its tick rows (k, t, lateness, x(6), x_next(6), ...), decoded from the blocks with
    numpy as docs/protocol.md documents them, independently of the store's reader."""
    c = sqlite3.connect(db)
    try:
        rows: dict[int, list[np.ndarray]] = {}
        for tid, data in c.execute("SELECT trial_id, data FROM tick_blocks ORDER BY trial_id, k0"):
            rows.setdefault(tid, []).append(np.frombuffer(data, dtype="<f8").reshape(-1, 31))  # 31 a tick (docs)
        return {t: np.concatenate(v) for t, v in rows.items()}
    finally:
        c.close()


def trial_rows(db: Path) -> dict[int, dict]:
    c = sqlite3.connect(db)
    c.row_factory = sqlite3.Row
    try:
        return {r["id"]: {**dict(r), "metrics": json.loads(r["metrics"]) if r["metrics"] else None}
                for r in c.execute("SELECT * FROM trials")}
    finally:
        c.close()


def check_ticks_are_their_trials(db: Path, runs: list[Timed]) -> int:
    """Every stored trial's ticks are k = 0, 1, ... without a gap, and each tick is the state its
    own session streamed for that trial id (no tick filed under another trial). Returns ticks checked."""
    ticks, trials = stored_ticks(db), trial_rows(db)
    seen: dict[int, dict[int, list[float]]] = {}
    for r in runs:
        for tid, states in r.states_by_trial().items():
            assert tid not in seen, f"trial {tid} was announced to two sessions"
            seen[tid] = states
    checked = 0
    for tid, rows in ticks.items():
        ks = rows[:, 0].astype(int)
        assert ks.tolist() == list(range(len(ks))), f"trial {tid}: k is not 0..n-1 ({ks[:5]}...{ks[-5:]})"
        t = trials[tid]
        if t["status"] == "completed":
            assert len(ks) == t["metrics"]["steps"], f"trial {tid}: {len(ks)} ticks for {t['metrics']['steps']} steps"
        streamed = seen.get(tid, {})
        for k, x in streamed.items():
            if k >= len(rows):  # streamed, not stored yet when the server died (bounded elsewhere)
                assert t["status"] != "completed", f"trial {tid} is completed without its tick {k}"
                continue
            assert np.allclose(rows[k, 9:15], x, rtol=0, atol=1e-6), f"trial {tid} tick {k} is not its session's"
            checked += 1
    return checked
