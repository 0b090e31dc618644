"""The simulated study's findings over many seeds: the default guard against a baseline guard.

    python bench/study_seeds.py [--seeds 0 32] [--baseline loss=task estimator=robust switch_floor=0] [--workers 2]

For each seed, ``hsc simulate --participants 6 --seed S`` (in process: the paper's protocol,
the mixed population) then ``hsc analyze``, once with the default hybrid parameters and once
with the baseline's overrides; prints, per configuration, at how many seeds each of issue 11's
acceptance-4 criteria holds (one-way ANOVA p < 0.001 with hybrid best; Holm-corrected paired
t of hybrid vs manual on participant means p < 0.05; Spearman rho(manual J_ratio, hybrid
theta_avg) < -0.5), the mean rho, the hybrid condition's mean J_ratio and landing rate, and
issue 21's: the hybrid trials landed in all (and their distribution over seeds and by kind of
novice) and the participants who crash more often under hybrid than under manual. The default
baseline is the guard of the previous release (the linear task-aware prediction, the robust
estimator, no switch floor).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from records.store import Store  # noqa: E402
from studies.protocol import Protocol, load  # noqa: E402
from studies.results import analysis_table, analyze_study, trial_table  # noqa: E402
from studies.simulate import simulate_study  # noqa: E402


def protocol_with(overrides: dict) -> Protocol:
    d = load("paper").to_dict()
    d["condition_params"]["hybrid"] = {**d["condition_params"]["hybrid"], **overrides}
    return Protocol.from_dict(d, source="bench/study_seeds.py")


def one(job: tuple[dict, int]) -> dict:
    overrides, seed = job
    with tempfile.TemporaryDirectory() as d:
        store = Store(Path(d) / "hsc.sqlite3")
        try:
            study = simulate_study(store, protocol_with(overrides), participants=6, seed=seed).study
            a = analyze_study(store, study["id"])
            t = analysis_table(trial_table(store, study["id"]))
            human = {tr["id"]: (tr.get("metrics") or {}).get("human") for tr in store.list_trials(study_id=study["id"])}
        finally:
            store.close()
    c = a["conditions"]
    holm = next(r["p_holm"] for r in a["pairwise"] if {r["a"], r["b"]} == {"hybrid", "manual"})
    crashes = t.groupby(["participant_id", "condition"])["crashed"].sum().unstack()
    hybrid = t[t.condition == "hybrid"]
    by_kind = {}
    for trial_id, landed in zip(hybrid.trial_id, hybrid.landed):
        kind = human.get(trial_id)
        n, k = by_kind.get(kind, (0, 0))
        by_kind[kind] = (n + 1, k + bool(landed))
    return dict(seed=seed, anova=a["one_way_anova"]["p"] < 1e-3 and min(c, key=lambda k: c[k]["j_ratio_mean"]) == "hybrid",
                holm=holm < 0.05, rho=a["authority_vs_skill"]["spearman_rho"],
                j=c["hybrid"]["j_ratio_mean"], landed=c["hybrid"]["landed_rate"],
                hybrid_trials=len(hybrid), hybrid_landed=int(hybrid.landed.sum()), by_kind=by_kind,
                worse=int((crashes["hybrid"] > crashes["manual"]).sum()))


def parse_overrides(items: list[str]) -> dict:
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep:
            raise SystemExit(f"--baseline takes KEY=VALUE items (HybridParams keys), found {item!r}")
        try:
            out[key] = None if value == "none" else float(value)
        except ValueError:  # a word (loss=task)
            out[key] = value
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, nargs=2, default=(0, 32), metavar=("FIRST", "STOP"))
    ap.add_argument("--baseline", nargs="*", default=["loss=task", "estimator=robust", "switch_floor=0"],
                    metavar="KEY=VALUE")
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    if not args.baseline:
        ap.error("--baseline needs at least one KEY=VALUE (else it is the default guard again)")
    seeds = range(*args.seeds)
    configs = {"default": {}, "baseline " + " ".join(args.baseline): parse_overrides(args.baseline)}
    for overrides in configs.values():
        try:
            protocol_with(overrides)  # validates the hybrid parameters
        except ValueError as exc:  # an unknown key or a bad value: say so before any worker starts
            ap.error(str(exc))
    print(f"simulated study, 6 participants, seeds {seeds.start}-{seeds.stop - 1} ({len(seeds)})")
    with ProcessPoolExecutor(args.workers) as ex:
        for name, overrides in configs.items():
            rows = list(ex.map(one, [(overrides, s) for s in seeds]))
            all4 = sum(r["anova"] and r["holm"] and r["rho"] < -0.5 for r in rows)
            print(f"{name:<40} all four {all4:>3}/{len(rows)} | ANOVA {sum(r['anova'] for r in rows):>3} | "
                  f"Holm {sum(r['holm'] for r in rows):>3} | rho < -0.5 {sum(r['rho'] < -0.5 for r in rows):>3} "
                  f"(mean {statistics.mean(r['rho'] for r in rows):+.3f}) | hybrid J_ratio "
                  f"{statistics.mean(r['j'] for r in rows):.3f}, landed {statistics.mean(r['landed'] for r in rows):.3f}")
            failed = [r["seed"] for r in rows if not (r["anova"] and r["holm"] and r["rho"] < -0.5)]
            print(f"{'':<40} seeds where not all four hold: {failed}")
            n, k = sum(r["hybrid_trials"] for r in rows), sum(r["hybrid_landed"] for r in rows)
            rates = sorted(r["hybrid_landed"] / r["hybrid_trials"] for r in rows)
            q = [rates[int(f * (len(rates) - 1))] for f in (0.0, 0.1, 0.5, 0.9, 1.0)]
            print(f"{'':<40} hybrid trials landed {k}/{n} = {k / n:.2%}; per seed min / 10 % / median / 90 % / max "
                  f"{' / '.join(f'{v:.3f}' for v in q)}; seeds with every hybrid trial landed "
                  f"{sum(v == 1.0 for v in rates)}/{len(rates)}")
            kinds: dict = {}
            for r in rows:
                for kind, (a, b) in r["by_kind"].items():
                    kinds[kind] = (kinds.get(kind, (0, 0))[0] + a, kinds.get(kind, (0, 0))[1] + b)
            print(f"{'':<40} landed by kind: " + ", ".join(f"{kind} {b}/{a}" for kind, (a, b) in sorted(kinds.items())))
            worse = [(r["seed"], r["worse"]) for r in rows if r["worse"]]
            print(f"{'':<40} participants crashing more often under hybrid than manual: "
                  f"{sum(w for _, w in worse)} (seed, count: {worse})")


if __name__ == "__main__":
    main()
