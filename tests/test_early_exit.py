"""Early exit of decided collisions (kernels/exit.py): same answers, continued records, switch off = old kernel."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import pytest
from conftest import device_loop_params, device_params
from early_exit_case import FIXTURE, integrate_kwargs, kernel_inputs, scatter_and_mill_kwargs

from sweepengine.analysis.classify import Outcome, classify, window_statistics
from sweepengine.engine import integrate, simulate
from sweepengine.features import feature_record, swarm_labels
from sweepengine.kernels.exit import EXIT_APART, EXIT_FLOCK, EXIT_NONE, FLOAT32_RESOLUTION, interaction_cutoff
from sweepengine.kernels.reference import morse_derivative
from sweepengine.specs import CollisionBatch

DEVICES = device_params()
T_LONG = 300.0


@functools.cache
def long_runs(device: str) -> dict[bool, object]:
    """The scatter-and-mill batch to T = 300 with and without early exit, snapshots at every save."""
    kw = scatter_and_mill_kwargs(device, T=T_LONG) | {"snapshot_systems": tuple(range(10)), "snapshot_interval": 1.0}
    return {ee: simulate(CollisionBatch(**kw, early_exit=ee)) for ee in (False, True)}


def test_cutoff_puts_the_cross_swarm_force_below_float32_resolution_of_self_propulsion():
    """lam n_o |U'(r)| < eps alpha v0 for r >= r_cut (NumPy reference U'), and not just below it."""
    lam, n, C, l, alpha, beta = 1.0, 100, 10 / 9, 0.75, 1.0, 5.0
    r_cut = float(interaction_cutoff(lam, n, C, l, alpha, beta))
    assert 20.0 < r_cut < 25.0  # the docstring's 22.3 for the paper's parameters
    resolution = FLOAT32_RESOLUTION * alpha * np.sqrt(alpha / beta)
    r = np.linspace(r_cut, r_cut + 30, 200)
    assert np.all(lam * n * np.abs(morse_derivative(r, C, l)) < resolution)
    # tight to within the bound's factor (1 + C/l): half the cutoff is far inside the range
    assert lam * n * np.abs(morse_derivative(0.9 * r_cut, C, l)) > resolution
    # a long repulsive tail (l > 1) sets the scale; no coupling never interacts
    r_long = float(interaction_cutoff(lam, n, C, 1.5, alpha, beta))
    assert np.all(lam * n * np.abs(morse_derivative(np.linspace(r_long, r_long + 30, 200), C, 1.5)) < resolution)
    assert interaction_cutoff(0.0, n, C, l, alpha, beta) == 0.0


@pytest.mark.parametrize("device", [p for p in DEVICES if p.id == "cpu"])
def test_early_exit_off_is_bit_identical_to_the_kernel_before_it(device):
    ref = np.load(FIXTURE)
    r = integrate(**integrate_kwargs(device), early_exit=False)
    assert np.array_equal(r.features, ref["features"])
    assert np.array_equal(r.x, ref["x"]) and np.array_equal(r.v, ref["v"])
    assert np.all(np.isnan(r.exit_time))


@pytest.mark.parametrize("device", DEVICES)
def test_outcomes_and_late_window_features_agree_with_and_without_early_exit(device):
    runs = long_runs(device)
    off, on = runs[False], runs[True]
    outcome_off, outcome_on = classify(off.features, off.times), classify(on.features, on.times)
    np.testing.assert_array_equal(outcome_on, outcome_off)
    # the batch spans scatter, mill and a merged flock: the six weakest couplings scatter and exit
    # apart well before T; each merged flock exits as one, the mills never (kernels/exit.py). Which
    # of the four captured collisions (lam 1.5 and 3 at N = 10, theta 0.1 / 0.3) mill and which
    # translate is decided near the mill/flock boundary, to round-off: on the CPU systems 6, 7 and 9
    # mill and 8 flocks, on an H200 (2026-12-15) one more of them flocks. Both must occur.
    assert set(outcome_off[:6]) == {Outcome.SCATTER}
    captured = outcome_off[6:]
    assert set(captured.tolist()) == {Outcome.MILL, Outcome.FLOCK}
    exited = np.isfinite(on.exit_time)
    kinds = [EXIT_APART] * 6 + [EXIT_FLOCK if o == Outcome.FLOCK else EXIT_NONE for o in captured]
    np.testing.assert_array_equal(on.exit_kind, kinds)
    np.testing.assert_array_equal(exited, on.exit_kind != EXIT_NONE)
    assert np.all(off.exit_kind == EXIT_NONE)
    assert np.all(on.exit_time[exited] < T_LONG) and np.all(on.exit_time[exited] > 0)
    assert np.all(np.isnan(off.exit_time))
    stats_off, stats_on = window_statistics(off.features, off.times), window_statistics(on.features, on.times)
    # to the settle tolerance (1e-2) relative, and absolute on the flock's scale (radius ~1.4): a merged
    # flock's two centres, 0.1 apart, still shift by ~1e-3 inside it after the exit
    for key in ("separation", "separation_min", "separation_trend", "speed"):
        np.testing.assert_allclose(stats_on[key], stats_off[key], rtol=1e-2, atol=1e-2, err_msg=key)
    for key in ("polarization", "polarization_swarms", "angular_momentum"):
        np.testing.assert_allclose(stats_on[key], stats_off[key], atol=1e-2, err_msg=key)
    # records up to the exit are the integration itself
    for s in np.flatnonzero(exited):
        k = int(round(on.exit_time[s]))
        np.testing.assert_array_equal(on.features[s, : k + 1], off.features[s, : k + 1])


@pytest.mark.parametrize("device", DEVICES)
def test_continued_records_equal_the_rigid_translation_of_the_exit_state(device):
    """After exit_time: x_i = x_i(t_e) + V (t - t_e), v_i = v_i(t_e), recorded by features.feature_record;
    V is the agent's swarm's mean velocity when apart, the common mean velocity of a merged flock."""
    on = long_runs(device)[True]
    labels = swarm_labels(10, 10)
    checked = {EXIT_APART: 0, EXIT_FLOCK: 0}
    for s in np.flatnonzero(np.isfinite(on.exit_time)):
        k = int(round(on.exit_time[s] / 1.0))
        x_e, v_e = on.snapshot_x[s, k].astype(np.float64), on.snapshot_v[s, k].astype(np.float64)
        velocity = np.where(labels[:, None] == 0, v_e[labels == 0].mean(0), v_e[labels == 1].mean(0))
        if on.exit_kind[s] == EXIT_FLOCK:
            velocity = np.broadcast_to(v_e.mean(0), v_e.shape)
            assert np.linalg.norm(x_e[labels == 0].mean(0) - x_e[labels == 1].mean(0)) < 2.0  # merged
        elapsed = on.times[k:] - on.times[k]
        x_cont = x_e[None] + elapsed[:, None, None] * velocity[None]
        v_cont = np.broadcast_to(v_e, x_cont.shape)
        np.testing.assert_allclose(on.snapshot_x[s, k:], x_cont, atol=2e-4 * (1 + np.abs(x_cont)).max(), rtol=0)
        np.testing.assert_array_equal(on.snapshot_v[s, k:], v_cont)
        expected = feature_record(x_cont, v_cont, labels)
        np.testing.assert_allclose(on.features[s, k:], expected, rtol=1e-4, atol=1e-4)
        checked[int(on.exit_kind[s])] += 1
    assert checked[EXIT_APART] >= 4 and checked[EXIT_FLOCK] >= 1


@pytest.mark.warp_cpu
def test_a_block_of_several_systems_exits_with_its_last_system():
    """CPU, four systems per block: the same exits and records as one system per block."""
    import sweepengine.kernels.collide as collide

    args, kw = kernel_inputs(T=150.0)
    one = collide.integrate(*args, **kw, systems_per_block=1)
    four = collide.integrate(*args, **kw, systems_per_block=4)
    assert (one["exit_index"][:6] > 0).all() and (one["exit_index"][6:] == -1).all()
    np.testing.assert_array_equal(four["exit_index"], one["exit_index"])
    np.testing.assert_array_equal(four["features"], one["features"])
    np.testing.assert_array_equal(four["x"], one["x"])


CAMPAIGN = """\
name = "early-exit"
[grid]
theta = [0.1, 0.3]
lam = [0.15, 0.6, 3.0]
C = 1.1111111111111112
l = 0.75
alpha = 1.0
N = 10
seeds = 2

[fixed]
beta = 5.0
D = 25.0
T = 150.0
dt = 0.02
save_interval = 1.0

[run]
systems_per_batch = 12
"""


@pytest.mark.warp_cpu
def test_a_campaign_with_and_without_early_exit_stores_the_same_outcomes(tmp_path):
    """CPU campaign spanning scatter and mill: [run] early_exit (default) against early_exit = false."""
    from sweepengine.campaign import parse_campaign
    from sweepengine.runner import run_campaign
    from sweepengine.store import open_campaign

    stores = {}
    for on in (True, False):
        spec = parse_campaign(CAMPAIGN if on else CAMPAIGN.replace("[run]", "[run]\nearly_exit = false"))
        assert spec.early_exit is on
        stores[on] = tmp_path / f"{on}.zarr"
        run_campaign(spec, stores[on], progress=False, log=lambda s: None)
    on, off = open_campaign(stores[True]).load(), open_campaign(stores[False]).load()
    outcome_on = classify(on.series.values, on.time.values)
    outcome_off = classify(off.series.values, off.time.values)
    np.testing.assert_array_equal(outcome_on, outcome_off)
    assert Outcome.SCATTER in outcome_off and (outcome_off != Outcome.SCATTER).any()
    exit_time = on.exit_time.values
    exited = np.isfinite(exit_time)
    assert exited.any() and np.all(exit_time[exited] < 150.0)
    assert np.all(outcome_on[exited] == Outcome.SCATTER)  # only decided scatters exit
    assert np.all(np.isnan(off.exit_time.values))
    # the stored continuation kind: apart where the run exited, none elsewhere and without early exit
    np.testing.assert_array_equal(on.exit_kind.values, np.where(exited, EXIT_APART, EXIT_NONE))
    assert np.all(off.exit_kind.values == EXIT_NONE) and on.exit_kind.attrs["long_name"]
    series_on, series_off = on.series.values, off.series.values
    for idx in zip(*np.nonzero(exited), strict=True):
        k = int(round(exit_time[idx]))
        np.testing.assert_array_equal(series_on[idx][: k + 1], series_off[idx][: k + 1])
    np.testing.assert_array_equal(series_on[~exited], series_off[~exited])
    late_on, late_off = window_statistics(series_on, on.time.values), window_statistics(series_off, off.time.values)
    np.testing.assert_allclose(late_on["separation"], late_off["separation"], rtol=1e-2)
    np.testing.assert_allclose(late_on["separation_trend"], late_off["separation_trend"], rtol=1e-2, atol=1e-3)


@pytest.mark.parametrize("device", DEVICES)
def test_a_segmented_run_resumes_early_exit_bit_for_bit(device):
    """The progress path (several resuming launches) gives the single launch's exits and
    continued records exactly, whatever the segment lengths."""
    batch = CollisionBatch(**scatter_and_mill_kwargs(device, T=150.0))
    one = simulate(batch)
    calls = []
    seg = simulate(batch, on_segment=lambda done, total: calls.append(done), segment_seconds=0.0)
    assert len(calls) == 150  # one save interval per launch: every exit falls inside a segment
    exited = np.isfinite(one.exit_time)
    assert exited.sum() >= 3 and (one.exit_time[exited] < 100.0).sum() >= 2  # some continue for >= 50 launches
    np.testing.assert_array_equal(seg.exit_time, one.exit_time)
    for name in ("features", "x", "v"):
        assert np.array_equal(getattr(seg, name), getattr(one, name)), name


#: (device, pair_loop): the default loop on every device, "serial" on the CPU (its only device)
SEGMENT_LOOPS = device_loop_params()


@pytest.mark.parametrize(("device", "pair_loop"), SEGMENT_LOOPS)
def test_a_segmented_run_keeps_the_merged_flock_streak(device, pair_loop):
    """Merged flocks exit after MERGED_STREAK save points in a row, and that count is carried from
    launch to launch: with a launch per save interval every streak straddles a boundary. (It once
    restarted at each launch: segmented merged flocks then exited later or never, and a Ctrl-C'd
    and resumed store differed from an uninterrupted run in exit_time.)"""
    from sweepengine.campaign import load_campaign
    from sweepengine.grid import batch_kwargs, cell_seeds

    spec = load_campaign(Path(__file__).parent / "data" / "campaigns" / "sigint.toml")  # N = 10, T = 400
    flat = np.array([0, 4, 7, 8, 9, 10])  # cells that part, merge, and neither
    kw = batch_kwargs(spec, flat, cell_seeds(spec).reshape(-1)[flat]) | {"device": device, "pair_loop": pair_loop}
    batch = CollisionBatch(**kw)
    one = simulate(batch)
    seg = simulate(batch, on_segment=lambda done, total: None, segment_seconds=0.0)
    assert set(one.exit_kind.tolist()) == {EXIT_NONE, EXIT_APART, EXIT_FLOCK}
    np.testing.assert_array_equal(seg.exit_kind, one.exit_kind)
    np.testing.assert_array_equal(seg.exit_time, one.exit_time)
    assert np.array_equal(seg.features, one.features, equal_nan=True)


@pytest.mark.filterwarnings("ignore::UserWarning")  # zarr's own, from editing the store by hand
@pytest.mark.warp_cpu
def test_a_store_made_before_exit_kind_resumes_without_it(tmp_path):
    """An older store has no exit_kind array (nor, older still, exit_time or flock_radius): its
    remaining units are written without them, nothing stored changes, and it opens as before."""
    import zarr

    from sweepengine.campaign import parse_campaign
    from sweepengine.runner import run_campaign
    from sweepengine.store import LATER_VARIABLES, open_campaign

    assert "exit_kind" in LATER_VARIABLES
    spec = parse_campaign(CAMPAIGN)
    path = tmp_path / "old.zarr"
    run_campaign(spec, path, progress=False, log=lambda s: None, max_units=1)
    group = zarr.open_group(path, mode="r+")
    for name in LATER_VARIABLES:  # as a store made before these were stored
        del group[name]
    zarr.consolidate_metadata(path)
    before = open_campaign(path).load()
    done_before = before.unit_done.values.copy()
    assert done_before.sum() == 1 and not done_before.all()
    run_campaign(spec, path, progress=False, log=lambda s: None)
    after = open_campaign(path).load()
    assert after.unit_done.values.all() and not set(LATER_VARIABLES) & set(after.data_vars)
    first = np.isfinite(before.final.values[..., 0])  # the cells of the unit written first
    np.testing.assert_array_equal(after.series.values[first], before.series.values[first])
    assert np.isfinite(after.final.values[..., 0]).all()


def reach_mirror(snap_x: np.ndarray, snap_v: np.ndarray, n: int, cutoff: float, interval: float) -> np.ndarray:
    """NumPy float64 mirror of ``exit.swarms_out_of_reach`` at every save point [K] of one system's
    snapshots [K, M, 2] (two swarms of n agents): the gap bound less the closing bound above the
    cutoff, and the centres separating."""
    from sweepengine.kernels.exit import SKIP_SPEED_HEADROOM

    x, v = snap_x[:, : 2 * n].astype(np.float64), snap_v[:, : 2 * n].astype(np.float64)
    ca, cb = x[:, :n].mean(1), x[:, n:].mean(1)
    r_a = np.linalg.norm(x[:, :n] - ca[:, None], axis=-1).max(1)
    r_b = np.linalg.norm(x[:, n:] - cb[:, None], axis=-1).max(1)
    closing = 2 * SKIP_SPEED_HEADROOM * np.linalg.norm(v, axis=-1).max(1) * interval
    gap = np.linalg.norm(ca - cb, axis=-1) - r_a - r_b - closing
    separating = np.einsum("kd,kd->k", ca - cb, v[:, :n].mean(1) - v[:, n:].mean(1)) > 0
    return (gap > cutoff) & separating


@pytest.mark.parametrize(("device", "pair_loop"), SEGMENT_LOOPS)
def test_separating_swarms_out_of_reach_leave_out_only_pairs_below_float32_resolution(device, pair_loop, monkeypatch):
    """Near the threshold scattered swarms settle for ~50-70 time units after they are out of range;
    meanwhile each agent sums its own swarm only (kernels/exit.py). With the cutoff cut to a
    quarter (pairs still in range left out) the records leave those of the exit-only run at the
    save point after the first where the NumPy mirror of the rule holds: that is where the kernel
    starts. With the true cutoff the pairs left out pull below eps alpha v0 (NumPy U'), and the
    records, exits and continuations are the exit-only run's to round-off."""
    from sweepengine import engine
    from sweepengine.kernels import exit as exit_rules

    N, lam = 20, np.array([0.28, 0.34])
    kw = dict(
        n_a=N, n_b=N, alpha_a=1.0, alpha_b=1.0, lam_a=lam, lam_b=lam, beta=5.0, C=10 / 9, l=0.75, theta=0.2,
        D=25.0, seed=np.array([7, 8]), T=150.0, dt=0.02, save_interval=1.0, device=device, pair_loop=pair_loop,
        snapshot_systems=(0, 1),
    )  # fmt: skip
    cutoff = interaction_cutoff(lam, N, 10 / 9, 0.75, 1.0, 5.0)

    def run(skip: bool, scale: float = 1.0):
        monkeypatch.setattr(exit_rules, "SKIP_OUT_OF_RANGE", skip)
        real = engine.exit_cutoffs
        monkeypatch.setattr(engine, "exit_cutoffs", lambda *a: real(*a) * scale)
        try:
            return simulate(CollisionBatch(**kw))
        finally:
            monkeypatch.setattr(engine, "exit_cutoffs", real)

    full, skipped = run(False), run(True)
    near_full, near_skipped = run(False, 0.25), run(True, 0.25)
    for s in range(2):
        exit_k = int(full.exit_time[s])
        assert 90 < exit_k < 150  # a scatter that settles late
        reach = reach_mirror(full.snapshot_x[s], full.snapshot_v[s], N, cutoff[s], 1.0)
        k0 = int(np.argmax(reach))
        assert reach[k0] and exit_k - k0 > 40  # out of reach for most of the time before the exit
        # the pull the skip leaves out, from the other swarm's agents, on every agent at those save points
        x = full.snapshot_x[s, k0:exit_k].astype(np.float64)
        d = np.linalg.norm(x[:, :N, None] - x[:, None, N : 2 * N], axis=-1)
        pull = lam[s] * np.abs(morse_derivative(d, 10 / 9, 0.75)).sum(-1)
        assert pull.max() < FLOAT32_RESOLUTION * 1.0 * np.sqrt(1 / 5.0)
        np.testing.assert_array_equal(skipped.exit_time, full.exit_time)
        np.testing.assert_array_equal(skipped.exit_kind, full.exit_kind)
        np.testing.assert_allclose(skipped.features[s], full.features[s], rtol=1e-5, atol=1e-6)
        # the mechanism itself: a quarter of the cutoff leaves out pulls that matter
        near = reach_mirror(near_full.snapshot_x[s], near_full.snapshot_v[s], N, cutoff[s] / 4, 1.0)
        k1 = int(np.argmax(near))
        assert near[k1] and k1 < k0
        differs = np.flatnonzero(np.any(near_skipped.features[s] != near_full.features[s], axis=-1))
        assert differs.size and differs[0] == k1 + 1
