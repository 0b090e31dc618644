"""Experimenter REST API under /api (Bearer token; OpenAPI at /docs): :func:`build_router`, one
module per resource (studies.py, participants.py, trials.py, results.py, checks.py), and the
platform's own routes here: health, live sessions, the monitor, stats, the deletion audit.

Every route except ``GET /api/health`` depends on :func:`require_admin`; the participant
token never opens these routes (it is not the experimenter token).
"""

from __future__ import annotations

from fastapi import APIRouter, Depends, HTTPException, Request

from records.status import IllegalTransition

from ..http.openapi import returns, store_free
from ..session.messages import PROTOCOL_VERSION
from . import models
from .checks import add_check_routes
from .common import require_admin, runtime
from .participants import add_participant_routes
from .results import add_result_routes
from .studies import add_study_routes
from .trials import add_trial_routes


def build_router() -> APIRouter:
    r = APIRouter(prefix="/api", tags=["experimenter"])
    admin = [Depends(require_admin)]

    @r.get("/health", summary="Liveness and the store's state, ok or degraded (no auth)", **returns(models.Health))
    @store_free
    def health(request: Request) -> dict:
        rt = runtime(request)
        store = rt.health.describe()
        return {"status": store["state"], "protocol": PROTOCOL_VERSION, "sessions": len(rt.sessions),
                "store": store}

    @r.get("/sessions", dependencies=admin, summary="Live participant sessions", **returns(list[dict]))
    def sessions(request: Request) -> list[dict]:
        return runtime(request).live_sessions()  # every worker's, on a shared store

    @r.get("/monitor", dependencies=admin, summary="URL of the viser 3D monitor (live sessions, replay); "
           "on a shared store also every worker's (each worker's monitor shows its own sessions)",
           **returns(dict, 404))
    def monitor(request: Request) -> dict:
        rt = runtime(request)
        if rt.monitor is None:
            raise HTTPException(404, "the 3D monitor is off: start the server without --no-monitor "
                                     "(hsc serve starts it by default)")
        out = rt.monitor.describe()
        if rt.peers is not None:
            out["workers"] = rt.peers.monitor_links(out)
        return out

    @r.get("/stats", dependencies=admin, summary="Tick lateness since the last call, writer and collector counters",
           **returns(dict))
    def stats(request: Request) -> dict:
        rt = runtime(request)
        pacing = getattr(rt.clock, "pacing", None)
        w = rt.writer
        return {"lateness": rt.lateness.take(), "sessions": len(rt.sessions),
                "rows_written": w.rows_written, "commits": w.commits, "failed_batches": w.failed_batches,
                "retained": w.retained, "refused_blocks": w.refused_blocks, "dropped_ticks": w.dropped_ticks,
                "gc": pacing.stats() if pacing is not None else None}

    @r.get("/audit", dependencies=admin, summary="Deletions so far (what was erased, when; no personal data)",
           **returns(list[models.Audit]))
    def audit(request: Request) -> list[dict]:
        return runtime(request).store.list_audit()

    add_study_routes(r, admin)
    add_participant_routes(r, admin)
    add_trial_routes(r, admin)
    add_result_routes(r, admin)
    add_check_routes(r, admin)
    return r


__all__ = ["build_router", "require_admin", "IllegalTransition"]
