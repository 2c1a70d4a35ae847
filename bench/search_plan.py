"""What a lam_min search costs before it runs: its rounds, collisions and device waves (docs/search.md).

The planner of ``sweepengine.search`` (``next_round``: ``choose_points``, ``plan_round``) is replayed
against an *oracle*: every replica of cell c mills exactly when lam >= lam_true[c], with lam_true
taken from a measured dense run (the midpoints of its lam_min intervals in a
``bench/early_exit.py fig4`` JSON). Nothing is simulated. It counts what the search would launch:
collisions per round and waves, ceil(collisions / resident systems), the round's latency floor on a
device full of T = 400 collisions. Real replicas disagree near the threshold, which can only add
points, so these counts are a lower bound on a real search's.

    python bench/search_plan.py bench/results/early-exit-h200.json --resident 528 --out bench/results/search-plan.json

``--resident``: systems the device runs at once (``kernels.launch.resident_systems``: 528 for
N = 100 per swarm on 132 SMs, fast-math build). The seed bracket is the constant-density
theory's, as `sweepengine run` seeds it (``--theory``; the fig4 cell's value, 0.0742, by default),
or the campaign's whole range with ``--no-seed``.
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np

from sweepengine.search import CellState, SearchSpec, bracket, next_round, parse_search

REPO = Path(__file__).resolve().parent.parent


def plan(lam_true: np.ndarray, spec: SearchSpec, resident: int, seed: float | None) -> dict:
    """Rounds of the search ``spec`` against the oracle ``lam_true`` [cells], planned as
    ``search.run_search`` plans them (``next_round``) on a CUDA device of ``resident`` systems."""
    states = [CellState() for _ in range(spec.n_cells)]
    rounds = []
    while len(rounds) < spec.max_rounds:
        seed_bracket = (lambda c: seed) if seed is not None else None
        k, open_cells, points = next_round(spec, states, "cuda", seed_bracket, resident)
        if not points:
            break
        for c, lam in points:
            states[c].add(lam, lam >= lam_true[c], True)  # the replicas agree: one entry per point
        n = len(points) * spec.replicas
        rounds.append({"k": k, "open_cells": open_cells, "collisions": n, "waves": math.ceil(n / resident)})
    final = [bracket(st, spec) for st in states]
    status = [b[0] for b in final]
    return {
        "brackets": [[b[1], b[2]] for b in final],
        "rounds": rounds,
        "collisions": sum(r["collisions"] for r in rounds),
        "waves": sum(r["waves"] for r in rounds),
        "status": {s: status.count(s) for s in sorted(set(status))},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dense", help="a bench/early_exit.py fig4 JSON (its dense_lam_min_interval is the oracle)")
    p.add_argument("--resident", type=int, default=528)
    p.add_argument("--theory", type=float, default=0.0742, help="the seed bracket's low end (theory lam_min)")
    p.add_argument("--no-seed", action="store_true", help="round 0 over the campaign's whole lam range")
    p.add_argument("--out", help="JSON to write")
    args = p.parse_args()
    dense = json.loads(Path(args.dense).read_text())
    lam_true = np.array([math.sqrt(a * b) for a, b in dense["dense_lam_min_interval"]])
    spec = parse_search((REPO / "campaigns" / "fig4_search.toml").read_text())
    seed = None if args.no_seed else args.theory
    out = {
        "oracle": args.dense,
        "lam_true": lam_true.tolist(),
        "resident": args.resident,
        "seed_bracket_low": seed,
    } | plan(lam_true, spec, args.resident, seed)
    # the latency floor: each wave takes at least one full-occupancy wave of the dense run without
    # early exit (dense seconds / dense waves); early exit shortens waves of scattering systems only
    dense_waves = math.ceil(dense["collisions_dense"] / args.resident)
    per_wave = dense["dense_no_early_exit_seconds"] / dense_waves
    out["dense_seconds_per_wave"] = per_wave
    out["seconds_at_dense_wave_time"] = per_wave * out["waves"]
    if seed is not None:  # beside it: round 0 over the whole range
        r = plan(lam_true, spec, args.resident, None)
        out["whole_range"] = {"rounds": len(r["rounds"]), "collisions": r["collisions"], "waves": r["waves"]}
    # the same with k fixed (``points_per_round``): more points per round, fewer rounds
    out["fixed_k"] = {}
    for k in (1, 3, 5, 8):
        r = plan(lam_true, replace(spec, points_per_round=k), args.resident, seed)
        out["fixed_k"][k] = {"rounds": len(r["rounds"]), "collisions": r["collisions"], "waves": r["waves"]}
    print(json.dumps(out, indent=1))
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1) + "\n")


if __name__ == "__main__":
    main()
