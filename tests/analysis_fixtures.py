"""Small real campaign stores for the analysis tests (run on CPU through the real runner)."""

from __future__ import annotations

from pathlib import Path

#: N = 5 and 10 per swarm, lam across the scatter -> mill transition at two small angles and two C;
#: snapshots every 10 time units (for the snapshot, trajectory and gamma(r) figures).
SMALL_CAMPAIGN = """
name = "analysis-test"
description = "small CPU store for the analysis tests"
[grid]
theta = [0.05, 0.15]
lam = [0.3, 0.5, 0.7, 1.0, 1.5, 2.5]
C = [1.1111111111111112, 1.3]
l = [0.75]
alpha = [1.0]
N = [5, 10]
seeds = 2
[fixed]
beta = 5.0
D = 25.0
T = 200.0
dt = 0.05
save_interval = 1.0
snapshot_interval = 10.0
[run]
device = "cpu"
systems_per_batch = 256
cells_per_unit = 24
"""


def make_store(path: Path, text: str = SMALL_CAMPAIGN) -> Path:
    """Run the campaign ``text`` into a new store at ``path`` (in-process, CPU) and return the path."""
    from sweepengine.campaign import parse_campaign
    from sweepengine.runner import run_campaign

    run_campaign(parse_campaign(text, source="analysis-test.toml"), path, progress=False, log=lambda _: None)
    return path


#: asymmetric axes (N_B, alpha_B): one equal pair and two unequal ones, short runs
ASYMMETRIC_CAMPAIGN = """
name = "analysis-asym-test"
[grid]
theta = [0.1]
lam = [0.5, 1.5, 3.0]
C = [1.1111111111111112]
l = [0.75]
alpha = [1.0]
N = [5]
N_B = [5, 8]
alpha_B = [1.0, 2.0]
seeds = 2
[fixed]
beta = 5.0
D = 25.0
T = 100.0
dt = 0.05
save_interval = 1.0
snapshot_interval = 100.0
[run]
device = "cpu"
"""
