#!/usr/bin/env python
"""Accuracy of the metric inference (alice_gym.core.inference) on the task families.

1. Accuracy: for every generated task family, for 2, 3 and 5 demonstrations
   (the first K of ``demonstrations=5``, LIBERTY-level capture noise), over
   ``--seeds`` seeds, each object's inferred metric against the family's
   intended one, on the aspects the intended spec names (an intended
   ``relative_position`` says nothing about angles, so the inferred angular
   term is not scored).  Per object:

   * correct: every scored aspect identified (credible set of one term) and equal;
   * wrong: identified but different;
   * ambiguous: some scored aspect not identified, or no candidate explains it
     (``in-set``: the intended term is among the candidates it cannot tell apart).

   ``accuracy`` = correct / (correct + wrong): over the objects the
   demonstrations identify.  ``best=intended``: the spec's entry matches the
   intended terms, whether ambiguous or not.
2. End to end (``--e2e-seeds``, K = 3): the analytic mechanism imitates on
   both platforms from the scenario's imitator start, once with the intended
   spec and once with the inferred one (the robots: their displacement terms);
   each run's final configuration is judged against where the *intended*
   recipe ends (:func:`alice_gym.solve`), within 1 cm (and 5 degrees on the
   manipulator where the intended spec has an angular term).

    python benchmarks/inference.py [--seeds 20] [--e2e-seeds 3] [--families a,b] [--out F.json]
"""

from __future__ import annotations

import argparse
import json
import math
import time
from typing import Any

import numpy as np
from tqdm import tqdm

import alice_gym
from alice_gym.core import scenarios
from alice_gym.core.inference import aspect_ambiguity, infer_metrics
from alice_gym.core.io import atomic_write_text
from alice_gym.core.metrics import parse_metrics
from alice_gym.suite.evaluation import evaluate_env
from alice_gym.suite.imitate import _displacement_only, make_env

KS = (2, 3, 5)


def _terms(metric: Any, kind: str) -> str:
    terms = metric.displacement_terms if kind == "displacement" else metric.angular_terms
    return "+".join(t.to_string() for t in terms)


def score_objects(result: Any, intended: str) -> list[tuple[str, bool]]:
    """Per object ``(status, best matches intended)``; status correct | wrong | ambiguous."""
    spec = parse_metrics(intended, result.objects)
    chosen = parse_metrics(result.spec, result.objects)
    out = []
    for o in result.objects:
        amb = aspect_ambiguity(result, o)
        status, match = "correct", True
        for kind in ("displacement", "angle"):
            want = _terms(spec[o], kind)
            if not want:
                continue  # the intended spec does not name this aspect
            got = _terms(chosen[o], kind)
            match = match and got == want
            if len(amb[kind]) > 1 or not result.explained[o]:
                status = "ambiguous" if want in amb[kind] else "ambiguous-without"
            elif got != want and status == "correct":
                status = "wrong"
        out.append((status, match))
    return out


def accuracy(families: list[str], seeds: int) -> dict[str, Any]:
    """Part 1 (module docstring)."""
    table: dict[str, Any] = {}
    bar = tqdm(total=len(families) * seeds, desc="accuracy", unit="scenario")
    for fam in families:
        counts = {k: {"correct": 0, "wrong": 0, "ambiguous": 0, "ambiguous-without": 0,
                      "best=intended": 0, "objects": 0} for k in KS}
        t_infer = {k: 0.0 for k in KS}
        examples: dict[int, list[str]] = {k: [] for k in KS}
        for seed in range(seeds):
            sc = scenarios.load(fam, seed=seed, demonstrations=max(KS))
            for k in KS:
                t0 = time.perf_counter()
                r = infer_metrics(sc.demonstrations[:k], sc.granularity)
                t_infer[k] += time.perf_counter() - t0
                for (status, match), o in zip(score_objects(r, sc.intended_metrics), r.objects):
                    counts[k][status] += 1
                    counts[k]["best=intended"] += int(match)
                    counts[k]["objects"] += 1
                    if status == "wrong" and len(examples[k]) < 3:
                        examples[k].append(f"seed {seed} {o}: {r.best(o)}")
            bar.update(1)
        table[fam] = {"intended": scenarios.family_info(fam).intended_metrics,
                      "per_k": {k: {**counts[k], "infer_seconds": t_infer[k] / seeds,
                                    "wrong_examples": examples[k]} for k in KS}}
    bar.close()
    return table


def _final_poses(platform: str, sc: Any, spec: str) -> tuple[Any, bool, Any]:
    """Final object poses, the env's own success, and the env (closed) of one analytic run."""
    env = make_env(platform, scenario=sc, metrics=spec, imitator_start="scenario")
    final: list[Any] = []
    try:
        rep = evaluate_env("analytic", env, episodes=1, seed=0,
                           on_episode_end=lambda e, _r: final.append(
                               np.array(e.unwrapped.embodiment.object_poses())))
    finally:
        env.close()
    return final[0], bool(rep.episodes[0].success), env.unwrapped


def end_to_end(families: list[str], seeds: int) -> dict[str, Any]:
    """Part 2 (module docstring)."""
    out: dict[str, Any] = {}
    bar = tqdm(total=len(families) * seeds * 2, desc="end to end", unit="run")
    for fam in families:
        rows = {p: {"intended": 0, "inferred": 0, "env_success_inferred": 0, "runs": 0,
                    "same_spec": 0, "errors": []} for p in ("robots", "manipulator")}
        for seed in range(seeds):
            sc = scenarios.load(fam, seed=seed, demonstrations=3)
            r = infer_metrics(sc.demonstrations, sc.granularity)
            for platform in ("robots", "manipulator"):
                intended, inferred = sc.intended_metrics, r.spec
                if platform == "robots":
                    intended = _displacement_only(intended, sc)
                    inferred = r.displacement_spec()
                row = rows[platform]
                try:
                    f_int, _ok, u = _final_poses(platform, sc, intended)
                    f_inf, ok_inf, _u = _final_poses(platform, sc, inferred)
                except alice_gym.AliceGymError as exc:
                    row["errors"].append(f"seed {seed}: {exc}")
                    bar.update(1)
                    continue
                spec = parse_metrics(intended, u.objects)
                recipe = alice_gym.solve(u.subgoals, spec, sc.imitator_start, u.workspace,
                                         footprints=u.footprints)
                goal = recipe.achieved[-1]
                use_ang = platform == "manipulator"

                def within(final: Any, spec: Any = spec, goal: Any = goal,
                           use_ang: bool = use_ang) -> bool:
                    for i, m in enumerate(spec.per_object):
                        if m.uses_displacement and math.hypot(*(final[i, :2] - goal[i, :2])) > 0.01:
                            return False
                        d = abs((final[i, 2] - goal[i, 2] + math.pi) % (2 * math.pi) - math.pi)
                        if use_ang and m.uses_angle and d > math.radians(5):
                            return False
                    return True

                row["runs"] += 1
                row["intended"] += int(within(f_int))
                row["inferred"] += int(within(f_inf))
                row["env_success_inferred"] += int(ok_inf)
                row["same_spec"] += int(parse_metrics(inferred, u.objects).to_string()
                                        == spec.to_string())
                bar.update(1)
        out[fam] = rows
    bar.close()
    return out


def main() -> None:
    """Run both parts and print the tables (``--out``: also as JSON)."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--e2e-seeds", type=int, default=3)
    ap.add_argument("--families", default=None, help="comma-separated (default: all generated)")
    ap.add_argument("--out", default=None)
    args = ap.parse_args()
    families = ([f.strip() for f in args.families.split(",")] if args.families else
                [n for n, i in scenarios.families().items() if i.generated])
    t0 = time.perf_counter()
    acc = accuracy(families, args.seeds)
    t1 = time.perf_counter()
    e2e = end_to_end(families, args.e2e_seeds) if args.e2e_seeds > 0 else {}
    t2 = time.perf_counter()
    print(f"\nper-object accuracy against the intended spec, {args.seeds} seeds "
          f"(accuracy over identified objects; amb = ambiguous, in-set: intended among them)")
    print(f"{'family':14s} {'K':>2s} {'objects':>7s} {'accuracy':>8s} {'wrong':>5s} "
          f"{'amb':>5s} {'amb in-set':>10s} {'best=intended':>13s}")
    for fam, row in acc.items():
        for k in KS:
            c = row["per_k"][k]
            ident = c["correct"] + c["wrong"]
            acc_text = f"{c['correct'] / ident:8.3f}" if ident else f"{'-':>8s}"
            amb = c["ambiguous"] + c["ambiguous-without"]
            print(f"{fam:14s} {k:2d} {c['objects']:7d} {acc_text} {c['wrong']:5d} "
                  f"{amb / c['objects']:5.2f} {c['ambiguous'] / max(1, amb):10.2f} "
                  f"{c['best=intended'] / c['objects']:13.2f}")
    if e2e:
        print(f"\nend to end, analytic mechanism, K = 3, {args.e2e_seeds} seeds: final "
              "configuration within 1 cm (5 deg) of the intended recipe's end")
        print(f"{'family':14s} {'platform':12s} {'intended':>8s} {'inferred':>8s} "
              f"{'same spec':>9s} {'env success (inferred)':>22s}")
        for fam, rows in e2e.items():
            for platform, r in rows.items():
                n = max(1, r["runs"])
                print(f"{fam:14s} {platform:12s} {r['intended']}/{r['runs']:<6d} "
                      f"{r['inferred']}/{r['runs']:<6d} {r['same_spec']}/{r['runs']:<7d} "
                      f"{r['env_success_inferred'] / n:22.2f}"
                      + (f"  errors: {r['errors']}" if r["errors"] else ""))
    print(f"\naccuracy part {t1 - t0:.0f} s, end to end {t2 - t1:.0f} s")
    if args.out:
        atomic_write_text(args.out, json.dumps({"accuracy": acc, "end_to_end": e2e},
                                               indent=1, default=str) + "\n")


if __name__ == "__main__":
    main()
