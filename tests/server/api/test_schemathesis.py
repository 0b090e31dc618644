"""Acceptance 4 of issue 23: schemathesis over every operation of ``/openapi.json``, with the
experimenter token, finds no server error and no response the schema does not describe
(status code, body schema, media type).

The server is this module's own (real uvicorn on a loopback port, SQLite): the fuzzer deletes
studies and participants, withdraws, closes links, and must not disturb other tests. Its data
is the project's: a short study played by seeded simulated novices (``studies.simulate``, so
trials and ticks exist), a study with its public link open, participants enrolled, one
withdrawn, one deleted (an audit row). First every GET is called with those real ids (each must
answer its documented success, so the success schemas are checked, not only the errors); then
schemathesis generates cases for every operation (deterministic: ``derandomize``).
"""

from __future__ import annotations

import re

from collections import Counter

import httpx
import pytest
import schemathesis
from schemathesis.checks import load_all_checks
from schemathesis.engine import Status, events, from_schema

from records.backends import open_store
from server.settings import Settings
from studies.protocol import load
from studies.simulate import simulate_study
from server.devtools.loopback import free_port, running_app
from tests.support import BACKENDS, database_url, launch_ready

ADMIN = "schemathesis-admin-token-0123456789"
AUTH = {"Authorization": f"Bearer {ADMIN}"}
CHECKS = ("not_a_server_error", "status_code_conformance", "response_schema_conformance", "content_type_conformance")
MAX_EXAMPLES = 12  # per operation and phase: the whole module stays well under a minute
SEED = 23

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module", params=BACKENDS)
def fuzzed(request, tmp_path_factory):
    """The server, and the ids of real rows for every path parameter."""
    data = tmp_path_factory.mktemp("schemathesis")
    database = database_url(request)
    store = open_store(database or f"sqlite:///{data / 'hsc.sqlite3'}")
    protocol = load("paper").with_overrides({"trials_per_condition": 1, "practice_trials": 0, "trial_steps": 40})
    played = simulate_study(store, protocol, participants=4, seed=23, name="played")
    store.close()
    settings_ = Settings.build(environ={}, data_dir=data, port=free_port(), admin_token=ADMIN, expert_demos=3,
                               database_url=database,
                               trials_per_condition=1, expert_trials=1, trial_steps=40, countdown=0.0,
                               link_burst=100_000)  # the fuzzer's visits to the public link are not the point here
    with running_app(settings_) as rt:
        url = f"http://127.0.0.1:{settings_.port}"
        with httpx.Client(base_url=url, headers=AUTH, timeout=60) as c:
            sid = played.study["id"]
            online = c.post("/api/studies", json={"name": "online", "protocol": "online", "seed": 5,
                                                       "overrides": launch_ready()}).json()
            slug = c.post(f"/api/studies/{online['id']}/link", json={"open": True}).json()["slug"]
            people = [c.post(f"/api/studies/{sid}/participants", json={}).json() for _ in range(4)]
            c.post(f"/api/participants/{people[1]['id']}/withdraw", json={"reason": "fuzz"}).raise_for_status()
            c.delete(f"/api/participants/{people[2]['id']}").raise_for_status()
            trial = c.get(f"/api/studies/{sid}/trials").json()[0]
        ids = {"study_id": sid, "participant_id": trial["participant_id"], "trial_id": trial["id"],
               "slug": slug, "token": people[0]["token"], "name": "fig5", "fmt": "png", "spare": people[3]["id"]}
        yield url, ids, rt


def check_functions():
    load_all_checks()
    from schemathesis.checks import CHECKS as registry

    return [registry.get_one(name) for name in CHECKS]


def test_every_get_answers_its_documented_success_with_real_ids(fuzzed):
    url, ids, rt = fuzzed
    fuzz_schema = schemathesis.openapi.from_url(url + "/openapi.json")
    checks = check_functions()
    gets = [op for result in fuzz_schema.get_all_operations() if (op := result.ok()).method.upper() == "GET"]
    assert len(gets) >= 20, [op.label for op in gets]  # the premise: the schema lists the routes
    for op in gets:
        params = {name: ids[name] for name in re.findall(r"\{(\w+)\}", op.path)}
        query = {"format": "json"} if op.path.endswith("/export") else {}
        case = op.Case(path_parameters=params, query=query)
        response = case.call_and_validate(headers=AUTH, checks=checks)
        expected = 404 if op.path == "/api/monitor" else 200  # this server runs without the 3D monitor
        assert response.status_code == expected, (op.label, response.status_code, response.text[:300])
    # Both media types of the export and the figures, and a trial's ticks in their own.
    for path, query, media in [("/api/studies/{study_id}/export", {"format": "csv", "table": "ticks"}, "text/csv"),
                               ("/api/studies/{study_id}/figures/{name}.{fmt}", None, "image/svg+xml")]:
        op = fuzz_schema[path]["GET"]
        params = {"study_id": ids["study_id"], **({"name": "fig6", "fmt": "svg"} if "figures" in path else {})}
        r = op.Case(path_parameters=params, query=query or {}).call_and_validate(headers=AUTH, checks=checks)
        assert r.status_code == 200 and r.headers["content-type"][0].startswith(media)
    # Text PostgreSQL cannot store (a NUL character) is refused as bad input, never a 500; SQLite stores it.
    for path, method, params, body in [("/api/participants/{participant_id}/withdraw", "POST",
                                        {"participant_id": ids["spare"]}, {"reason": "a\x00b"}),
                                       ("/s/{slug}/info", "GET", {"slug": "a\x00b"}, None)]:
        case = fuzz_schema[path][method].Case(path_parameters=params, **({"body": body} if body else {}))
        r = case.call_and_validate(headers=AUTH, checks=checks)
        assert r.status_code == (422 if rt.store.shared else 200 if body else 404), (path, r.status_code, r.text)
    ticks = httpx.get(f"{url}/api/trials/{ids['trial_id']}/ticks", headers=AUTH)
    steps = httpx.get(f"{url}/api/trials/{ids['trial_id']}", headers=AUTH).json()["steps"]
    assert ticks.headers["content-type"] == "application/x-ndjson" and len(ticks.text.splitlines()) == steps > 0


def test_schemathesis_over_every_operation_finds_nothing(fuzzed):
    """``st run --checks <the four> --max-examples 12 --seed 23 -w 1``: every phase (examples,
    coverage, fuzzing, stateful), run by schemathesis's engine, as its CLI would."""
    url, _, _ = fuzzed
    config = schemathesis.Config.from_dict({
        "seed": SEED, "workers": 1, "headers": AUTH, "cache": {"enabled": False},  # nothing written, nothing replayed
        "generation": {"max-examples": MAX_EXAMPLES, "database": "none"},
        "checks": {"enabled": False, **{name: {"enabled": True} for name in CHECKS}}})
    schema = schemathesis.openapi.from_url(url + "/openapi.json", config=config)
    operations = {result.ok().label for result in schema.get_all_operations()}
    failures, errors, tested, checked = [], [], set(), Counter()
    for event in from_schema(schema).execute():
        if isinstance(event, events.ScenarioFinished):
            tested.add(event.recorder.label)
            for nodes in event.recorder.checks.values():
                for node in nodes:
                    checked[node.name] += 1
                    if node.status == Status.FAILURE:
                        failures.append(f"{event.recorder.label}: {node.name}: {node.failure_info.failure.title}\n"
                                        f"{node.failure_info.failure.message}\n{node.failure_info.code_sample}")
        elif isinstance(event, (events.NonFatalError, events.FatalError)):
            errors.append(f"{getattr(event, 'label', '')}: {event.info.format() if hasattr(event.info, 'format') else event.info}")
    print(f"{len(operations)} operations, {sum(checked.values())} checks run: {dict(checked)}")
    assert not errors, "\n".join(errors)
    assert not failures, f"{len(failures)} failure(s):\n" + "\n\n".join(failures[:20])
    assert operations <= tested and len(operations) >= 30, sorted(operations - tested)  # every operation ran
    assert set(checked) == set(CHECKS) and min(checked.values()) >= 10 * len(operations), checked
