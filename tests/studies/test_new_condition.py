"""Issue 25, acceptance 2: a fourth condition is one registry entry and no other source edit.

This test alone defines "expert" (theta = 0 always: the automation flies alone) and registers
it (:func:`studies.conditions.registered`); nothing else of the platform names it. A real
server in this process (uvicorn in a thread, loopback) then runs a study whose protocol lists
manual, MDA, hybrid and expert: it plans, four bots play it over the WebSocket, the store keeps
the trials and ticks, the CSV export and the Frictionless data package carry them, the
analysis tests four levels (checked against a hand-computed repeated-measures F on the exported
CSV), the figures draw the condition in its colour under its label, and the page's authority
table has its indicator.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
from functools import cached_property

import frictionless
import httpx
import numpy as np
import pytest
from studies_live import serve

from core.decision import BatchDecision, no_commit
from core.expert import ExpertModel
from core.plant import PlanarQuadrotor
from server.bot import play
from studies import conditions, datapackage, figures, plan, report, results

NAME, LABEL, COLOUR = "expert", "always expert", (20, 40, 200)
ORDER = ["manual", "mda", "hybrid", NAME]
PARTICIPANTS = 4  # pingouin's sphericity test needs n - 1 >= k - 1 participants for k = 4 levels
STEPS = 45  # 1.5 s trials: the bots play in real time


class AlwaysExpert:
    """The automation alone: ``u = clip(K_e x)``, ``theta = 0`` (core.arbiter's interface)."""

    def __init__(self, plant: PlanarQuadrotor, expert: ExpertModel) -> None:
        self.plant, self.expert = plant, expert

    def reset(self, x0=None, steps=None) -> None:
        pass

    def step(self, x, u_h):
        return self.decide_many([self], np.asarray(x, float)[None], np.asarray(u_h, float)[None])[0].row(0)

    @cached_property
    def batch_key(self) -> tuple:
        return (NAME, self.plant.params.u_max, self.expert.K.tobytes())

    @staticmethod
    def decide_many(arbiters, X, U_h):
        a = arbiters[0]
        u_a = a.plant.clip_input(X @ a.expert.K.T)
        S = X.shape[0]
        return BatchDecision(u=u_a, theta=np.zeros(S), u_a=u_a, u_h=a.plant.clip_input(U_h),
                             mode=np.zeros(S, dtype=int)), no_commit


EXPERT = conditions.Condition(
    name=NAME, label=LABEL, phrase="the automation alone", colour=COLOUR, colour_name="deep blue",
    indicator={"indicator": True, "summary": "The automation flies; your input is not applied.",
               "states": [{"theta": 0, "color": [20, 40, 200], "name": "deep blue", "label": "Automation 100 %"},
                          {"theta": 1, "color": [31, 111, 214], "name": "blue", "label": "You 100 %"}],
               "between": "You {you} %"},
    build=lambda plant, expert, params: AlwaysExpert(plant, expert))


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    """The served study after every bot has played it: (live, study id, its trials, the admin client)."""
    with conditions.registered(EXPERT), serve(tmp_path_factory.mktemp("fourth-condition")) as live, \
            live.api() as api:
        r = api.post("/api/studies", json={"name": "four conditions", "protocol": "paper", "seed": 11, "overrides": {
            "conditions": ORDER, "trials_per_condition": 1, "trial_steps": STEPS, "countdown": 0,
            "practice_trials": 0}})
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        tokens = [api.post(f"/api/studies/{sid}/participants", json={}).json()["token"] for _ in range(PARTICIPANTS)]

        async def everyone():
            return await asyncio.gather(*(play(live.url, tok, skill=0.2 + 0.2 * i, seed=i, keep_states=False)
                                          for i, tok in enumerate(tokens)))

        played = asyncio.run(everyone())
        assert all(p.done and not p.errors for p in played), [p.errors for p in played]
        yield live, sid, api.get(f"/api/studies/{sid}/trials").json(), api


def test_a_protocol_lists_it_and_the_planner_builds_its_arbiter(study):
    live, sid, _, api = study
    s = api.get(f"/api/studies/{sid}").json()
    assert s["protocol"]["conditions"] == ORDER
    plant = PlanarQuadrotor()
    people = live.rt.store.list_participants(sid)
    for p in people:
        trials = plan.participant_plan(plant, s["protocol"], p)
        assert sorted(t.condition for t in trials) == sorted(ORDER)
    arbiter = plan.make_arbiter(NAME, plant, ExpertModel.default(plant), s["protocol"])
    assert isinstance(arbiter, AlwaysExpert)
    # Every participant got an order of the four blocks.
    assert all(sorted(p["condition_order"]) == sorted(ORDER) for p in people)


def test_it_runs_over_the_socket_and_is_stored(study):
    live, sid, trials, api = study
    ours = [t for t in trials if t["condition"] == NAME]
    assert len(ours) == PARTICIPANTS and all(t["status"] == "completed" for t in ours)
    K = np.array(api.get(f"/api/studies/{sid}").json()["expert"]["K"])
    lim = PlanarQuadrotor().params.u_max
    for t in ours:
        ticks = [json.loads(line) for line in api.get(f"/api/trials/{t['id']}/ticks").text.splitlines()]
        assert len(ticks) == STEPS
        x, u, u_h = (np.array([k[f] for k in ticks]) for f in ("x", "u", "u_h"))
        # The automation alone: the applied input is clip(K_e x) whatever the bot pushed.
        np.testing.assert_allclose(u, np.clip(x @ K.T, -lim, lim), atol=1e-9)
        assert all(k["theta"] == 0.0 for k in ticks)
        assert np.abs(u_h - u).max() > 1e-3  # the premise: the bot's input differed from what flew
        assert t["metrics"]["theta_avg"] == 0.0
    others = [t for t in trials if t["condition"] != NAME]
    assert {t["condition"] for t in others} == set(ORDER[:3]) and all(t["metrics"]["theta_avg"] > 0 for t in others)


def _hand_rm_f(rows: list[dict]) -> tuple[float, int]:
    """Repeated-measures F over participant means (one trial each here), by hand."""
    pids = sorted({r["participant_id"] for r in rows})
    wide = np.array([[float(next(r["j_ratio"] for r in rows if r["participant_id"] == p and r["condition"] == c))
                      for c in ORDER] for p in pids])
    n, k = wide.shape
    grand = wide.mean()
    ss_cond = n * ((wide.mean(0) - grand) ** 2).sum()
    ss_subj = k * ((wide.mean(1) - grand) ** 2).sum()
    ss_err = ((wide - grand) ** 2).sum() - ss_cond - ss_subj
    return (ss_cond / (k - 1)) / (ss_err / ((n - 1) * (k - 1))), k - 1


def test_it_exports_and_analyses_four_levels(study, tmp_path):
    live, sid, _, api = study
    rows = list(csv.DictReader(io.StringIO(api.get(f"/api/studies/{sid}/export", params={"format": "csv"}).text)))
    assert sum(r["condition"] == NAME for r in rows) == PARTICIPANTS
    assert {r["condition"] for r in rows} == set(ORDER)
    out = datapackage.write_package(live.rt.store, sid, tmp_path / "package")
    package = tmp_path / "package" / "datapackage.json"
    assert package in out
    enum = next(f for r in json.loads(package.read_text())["resources"] if r["name"] == "trials"
                for f in r["schema"]["fields"] if f["name"] == "condition")["constraints"]["enum"]
    assert NAME in enum
    report_ = frictionless.validate(str(package))
    assert report_.valid, report_.flatten(["rowNumber", "fieldName", "type", "note"])[:5]

    res = api.get(f"/api/studies/{sid}/analysis").json()
    assert list(res["conditions"]) == ORDER  # the registry's order
    assert res["conditions"][NAME]["theta_avg_mean"] == 0.0
    rm = res["rm_anova"]
    F, df = _hand_rm_f(rows)
    assert rm["df_condition"] == df == 3 and rm["n_participants"] == PARTICIPANTS
    assert rm["F"] == pytest.approx(F, rel=1e-9)
    assert len(res["pairwise"]) == 6  # every pair of four
    lines = "\n".join(report.report(res))
    assert f"\n  {NAME} " in lines  # its row of the per-condition table


def test_it_draws(study):
    live, sid, _, api = study
    for name in ("fig5", "fig6"):
        r = api.get(f"/api/studies/{sid}/figures/{name}.png")
        assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n", name
    f6 = figures.fig6_figure(results.trajectories(live.rt.store, sid))
    axes = [ax for ax in f6.axes if ax.get_title()]
    assert [ax.get_title() for ax in axes][-1] == f"{LABEL} (n = {PARTICIPANTS})"
    ours = [ln for ln in axes[-1].get_lines() if ln.get_gid() != "pad"]
    assert len(ours) == PARTICIPANTS and all(ln.get_color() == EXPERT.hex == "#1428c8" for ln in ours)
    table = results.analysis_table(results.trial_table(live.rt.store, sid))
    f5 = figures.fig5_figure(table)
    labels = [t.get_text() for t in f5.axes[0].get_legend().get_texts()]
    assert labels == ["manual", "MDA", "hybrid", LABEL]


def test_the_page_gets_its_indicator(study):
    live, *_ = study
    r = httpx.get(f"{live.url}/static/authority.json")
    assert r.status_code == 200
    assert r.json()["conditions"][NAME] == EXPERT.indicator
