"""Delay/noise analysis (analysis/delay_noise.py) on synthetic feature records with known answers."""

from __future__ import annotations

import numpy as np
import xarray as xr

from sweepengine.analysis.delay_noise import (
    escape_statistics,
    escaped_state,
    in_mill,
    mill_intervals,
    parameter_maps,
    wilson,
)
from sweepengine.features import FEATURE_NAMES, INDEX


def synthetic_store(starts: np.ndarray, ends: np.ndarray, times: np.ndarray) -> xr.Dataset:
    """series [noise, lam, seed, time, feature]: milling (|L| = 0.9, P = 0.1, bound) on [start, end)."""
    shape = starts.shape + (times.size, len(FEATURE_NAMES))
    s = np.zeros(shape, np.float32)
    t = times[None, None, None, :]
    milling = (t >= starts[..., None]) & (t < ends[..., None])
    s[..., INDEX["angular_momentum"]] = np.where(milling, -0.9, 0.05)
    s[..., INDEX["polarization"]] = np.where(milling, 0.1, 0.95)
    s[..., INDEX["separation"]] = np.where(milling, 0.5, 30.0)
    s[..., INDEX["finite"]] = 1.0
    coords = {"noise": [0.0, 0.01], "lam": [2.0], "seed": np.arange(shape[2]), "time": times}
    return xr.Dataset({"series": (("noise", "lam", "seed", "time", "feature"), s)}, coords=coords)


def test_mill_intervals_follow_the_replicas_milling_at_the_start():
    times = np.arange(0, 200.0, 1.0)
    starts = np.array([[[20.0, 30.0, 1e9]], [[20.0, 40.0, 70.0]]])
    ends = np.array([[[1e9, 1e9, 1e9]], [[80.0, 140.0, 1e9]]])
    ds = synthetic_store(starts, ends, times)
    series = ds["series"].values
    milling, escaped, duration = mill_intervals(in_mill(series, 10), escaped_state(series, 10), times, start=50.0)
    # the third replica of the second row starts milling only after t = 50: not followed
    assert milling.tolist() == [[[True, True, False]], [[True, True, False]]]
    assert escaped.tolist() == [[[False, False, False]], [[True, True, False]]]
    # the detection lags the exit: the trailing mean separation (0.5 -> 30) reaches 20 once 2/3
    # of the 10-point window is past the exit (P, 0.1 -> 0.95, would reach 0.7 only after 0.71 of it)
    lag = np.ceil(10 * (20.0 - 0.5) / (30.0 - 0.5)) - 1  # save points after the first one outside
    np.testing.assert_allclose(duration[1, 0, :2], [80 - 50 + lag, 140 - 50 + lag], atol=1.0)
    np.testing.assert_allclose(duration[0, 0, :2], [199 - 50, 199 - 50])  # censored at the end


def test_a_spell_without_rotation_that_turns_back_into_a_mill_is_not_an_escape():
    """Merged swarms that lose their rotation for a while (|L| 0.3, P 0.2, bound) and then mill
    again never left the mill's basin; one that becomes a translating flock (P 0.95, still bound)
    did, at the flock. Seen at N = 10: most such spells return (docs/delay-noise.md §5)."""
    times = np.arange(0, 300.0, 1.0)
    s = np.zeros((3, times.size, len(FEATURE_NAMES)), np.float32)
    s[..., INDEX["finite"]] = 1.0
    s[..., INDEX["angular_momentum"]] = 0.9
    s[..., INDEX["polarization"]] = 0.1
    s[..., INDEX["separation"]] = 0.5
    spell = (times >= 100) & (times < 180)
    s[0][spell, INDEX["angular_momentum"]] = 0.3  # replica 0: a spell without rotation, then a mill
    s[0][spell, INDEX["polarization"]] = 0.2
    s[1][times >= 100, INDEX["angular_momentum"]] = 0.3  # replica 1: the same, for good
    s[1][times >= 100, INDEX["polarization"]] = 0.2
    s[2][times >= 150, INDEX["angular_momentum"]] = 0.05  # replica 2: one translating flock
    s[2][times >= 150, INDEX["polarization"]] = 0.95
    mill = in_mill(s, 10)
    assert not mill[0, 120] and mill[0, 250]  # it did leave the mill state, and came back
    milling, escaped, duration = mill_intervals(mill, escaped_state(s, 10), times, start=50.0)
    assert milling.tolist() == [True, True, True]
    assert escaped.tolist() == [False, False, True]
    # P's trailing mean (0.1 -> 0.95) reaches 0.7 once ceil(10 x 0.6 / 0.85) = 8 points are flock
    np.testing.assert_allclose(duration, [299 - 50, 299 - 50, 150 + 7 - 50])


def test_escape_statistics_estimate_an_exponential_escape_time():
    rng = np.random.default_rng(4)
    R, T, mean_true = 4000, 300.0, 150.0
    times = np.arange(0, T, 0.5)
    starts = np.full((2, 1, R), 10.0)
    ends = starts + np.stack([np.full(R, 1e9), rng.exponential(mean_true, R)])[:, None, :]
    out = escape_statistics(synthetic_store(starts, ends, times), window=4, start=20.0)
    # replicas that escaped before t = 20 are not followed; by memorylessness the remaining
    # waiting times are still exponential with the same mean
    assert out["milling"].values[0, 0] == R and out["milling"].values[1, 0] < R
    assert out["escaped"].values[0, 0] == 0
    assert np.isinf(out["mean_escape_time"].values[0, 0])
    m, lo, hi = (out[k].values[1, 0] for k in ("mean_escape_time", "mean_escape_time_lo", "mean_escape_time_hi"))
    assert lo < mean_true < hi and hi - lo < 0.2 * mean_true, (m, lo, hi)
    # fraction escaping within the run: 1 - exp(-(T - start) / mean), inside its Wilson interval
    expected = 1 - np.exp(-(times[-1] - 20.0) / mean_true)
    f_lo, f_hi = out["escape_fraction_lo"].values[1, 0], out["escape_fraction_hi"].values[1, 0]
    assert f_lo < expected < f_hi


def test_escape_statistics_of_a_chunked_series_equal_the_loaded_ones():
    """A store's series is dask-backed: the chunk-wise reduction gives the in-memory numbers."""
    rng = np.random.default_rng(5)
    times = np.arange(0, 120.0, 1.0)
    starts = rng.uniform(5, 30, (2, 1, 37))
    ends = starts + rng.exponential(60.0, starts.shape)
    ds = synthetic_store(starts, ends, times)
    loaded = escape_statistics(ds, window=4, start=30.0)
    chunked = escape_statistics(ds.chunk({"noise": 1, "seed": 8, "time": 40}), window=4, start=30.0)
    assert loaded["escaped"].values.sum() > 10
    xr.testing.assert_allclose(chunked, loaded)


def test_wilson_interval_covers_and_parameter_maps_select_a_plane():
    p, lo, hi = wilson(np.array([0, 5, 10]), np.array([10, 10, 10]))
    assert lo[0] == 0.0 and hi[2] == 1.0 and lo[1] < 0.5 < hi[1]
    # against the closed form: centre (k + z^2/2) / (n + z^2), half-width z sqrt(k (n - k)/n + z^2/4) / (n + z^2)
    z = 1.959964
    assert abs(lo[1] - (5 + z * z / 2 - z * np.sqrt(2.5 + z * z / 4)) / (10 + z * z)) < 1e-12
    frac = xr.DataArray(
        np.random.default_rng(0).random((3, 2, 4, 2, 4)),
        dims=("tau", "lam", "N", "seed", "kind"),
        coords={"tau": [0.0, 0.5, 1.0], "lam": [1.0, 2.0], "N": [5, 10, 20, 40], "seed": [0, 1]},
    )
    cells = xr.Dataset({"outcome_fraction": frac.mean("seed"), "polarization_late": frac.isel(kind=0)})
    maps = parameter_maps(cells, "tau", at={"N": 20})
    assert maps["outcome_fraction"].dims == ("tau", "lam", "kind") and maps.attrs["fixed"] == {"N": 20.0}
    np.testing.assert_allclose(maps["polarization"].values, frac.isel(kind=0).sel(N=20).mean("seed").values)


def test_escape_figure_draws_the_statistics_of_a_noise_axis(tmp_path):
    import matplotlib.image as mpimg

    from sweepengine.analysis.plots_delay import escape

    times = np.arange(0, 200.0, 1.0)
    rng = np.random.default_rng(1)
    starts = np.full((2, 1, 64), 10.0)
    ends = starts + np.stack([np.full(64, 1e9), rng.exponential(80.0, 64)])[:, None, :]
    png, pdf = escape(synthetic_store(starts, ends, times), xr.Dataset(), tmp_path)
    assert png.name == "escape.png" and pdf.read_bytes()[:4] == b"%PDF"
    assert mpimg.imread(png)[..., :3].std() > 0.05  # not blank
