"""The per-system feature record as a Warp function: the one reduction every integrator kernel records with.

``record_features`` gathers one system's state (every lane's position and velocity, into block-wide
tiles), reduces it to the feature record of ``sweepengine.features.feature_record`` and writes it.
It returns the reduction's sums (``RecordSums``), from which ``kernels/collide.py`` decides early
exit without reducing again. The CPU tests hold ``integrate_collisions`` bit for bit to its output
before this function replaced its inline copy (``tests/data/early_exit_off.npz``), and
``tests/test_delay.py`` holds the delay kernel's records equal to the NumPy ``feature_record`` of
its snapshots.

It takes each lane's (x, v), not tiles, and builds the tiles itself. With tile arguments (``Any``,
as it once had) the storage of the caller's tiles depended on build order, on Warp 1.19:
``tile_extract`` moves its tile to shared memory by marking the tile's type while the function is
built, and a generic ``@wp.func`` is built once per argument signature (storage not part of it), so
only the first kernel to call it in a process got shared tiles. Every later one (the second delay
variant built, e.g. "inter" after "all") kept the register tiles of ``wp.tile``, and on Warp's CPU
backend extracting from a register tile costs three block barriers (a switch through all M lane
fibers each), 4 n extracts per record: ~0.55 s per launch at M = 200, S = 16 (bench/README.md,
delay section). Tiles built here are this function's own, always shared (one barrier to gather).
"""

from __future__ import annotations

import warp as wp


@wp.struct
class RecordSums:
    """A system's sums at one save point: positions, velocities and speeds per swarm, the largest
    speed, a non-finite flag, the angular momentum about the common centre and its normaliser
    sum |r - R| |v|, and ``finite`` (1.0: finite and within the speed limit, else 0.0)."""

    sxa: wp.vec2
    sxb: wp.vec2
    sva: wp.vec2
    svb: wp.vec2
    sa: float
    sb: float
    vmax: float
    bad: int
    lz: float
    lr: float
    finite: float


@wp.func
def add_agent(sums: RecordSums, xj: wp.vec2, vj: wp.vec2, in_a: bool):
    """``sums`` with agent j's position, velocity and speed added to its swarm's (first pass)."""
    out = sums
    sp = wp.length(vj)
    if not (wp.isfinite(xj[0]) and wp.isfinite(xj[1]) and wp.isfinite(vj[0]) and wp.isfinite(vj[1])):
        out.bad = 1
    out.vmax = wp.max(out.vmax, sp)
    if in_a:
        out.sxa = out.sxa + xj
        out.sva = out.sva + vj
        out.sa = out.sa + sp
    else:
        out.sxb = out.sxb + xj
        out.svb = out.svb + vj
        out.sb = out.sb + sp
    return out


@wp.func
def add_rotation(sums: RecordSums, xj: wp.vec2, vj: wp.vec2, com: wp.vec2):
    """``sums`` with agent j's angular momentum about ``com`` and its normaliser added (second pass)."""
    out = sums
    rel = xj - com
    out.lz = out.lz + (rel[0] * vj[1] - rel[1] * vj[0])
    out.lr = out.lr + wp.length(rel) * wp.length(vj)
    return out


@wp.func
def centre(sums: RecordSums, n: int):
    """The common centre of mass R of the first pass's sums (n agents)."""
    return (sums.sxa + sums.sxb) / float(wp.max(n, 1))


@wp.func
def finish_record(
    sums: RecordSums,
    n: int,
    na: int,
    valid: bool,
    write: bool,
    s: int,
    k: int,
    speed_limit: float,
    features: wp.array3d(dtype=float),
):
    """Set ``finite`` from both passes' sums and, when ``write``, write row ``features[s, k]``."""
    out = sums
    sa = sums.sa
    sb = sums.sb
    finite = 1.0
    if sums.bad == 1 or not wp.isfinite(sa + sb + sums.lz + sums.lr):
        finite = 0.0
    if valid:
        if sums.vmax > speed_limit:
            finite = 0.0
    out.finite = finite
    if write:
        fa = float(na)
        fb = float(n - na)
        fn = float(wp.max(n, 1))
        ca = sums.sxa / fa
        cb = sums.sxb / fb
        vt_ = sums.sva + sums.svb
        features[s, k, 0] = ca[0]
        features[s, k, 1] = ca[1]
        features[s, k, 2] = cb[0]
        features[s, k, 3] = cb[1]
        features[s, k, 4] = sums.sva[0] / fa
        features[s, k, 5] = sums.sva[1] / fa
        features[s, k, 6] = sums.svb[0] / fb
        features[s, k, 7] = sums.svb[1] / fb
        features[s, k, 8] = wp.length(vt_) / wp.max(sa + sb, 1.0e-30)
        features[s, k, 9] = wp.length(sums.sva) / wp.max(sa, 1.0e-30)
        features[s, k, 10] = wp.length(sums.svb) / wp.max(sb, 1.0e-30)
        features[s, k, 11] = sums.lz / wp.max(sums.lr, 1.0e-30)
        features[s, k, 12] = wp.length(ca - cb)
        features[s, k, 13] = wp.length(vt_) / fn
        features[s, k, 14] = (sa + sb) / fn
        features[s, k, 15] = sums.vmax
        features[s, k, 16] = finite
    return out


@wp.func
def record_features(
    x: wp.vec2,
    v: wp.vec2,
    base: int,
    n: int,
    na: int,
    valid: bool,
    write: bool,
    s: int,
    k: int,
    speed_limit: float,
    features: wp.array3d(dtype=float),
):
    """Gather every lane's (x, v); reduce agents base..base+n-1; write row ``features[s, k]`` when ``write``.

    Every lane of the block calls it (the gather is block-wide; every lane learns the sums without
    another barrier); returns ``RecordSums``, whose ``finite`` is 1.0 when the state is finite and
    within ``speed_limit`` (checked when ``valid``), else 0.0.
    """
    xt = wp.tile(x, preserve_type=True)
    vt = wp.tile(v, preserve_type=True)
    sums = RecordSums()
    for j in range(n):
        sums = add_agent(sums, wp.tile_extract(xt, base + j), wp.tile_extract(vt, base + j), j < na)
    com = centre(sums, n)
    for j in range(n):
        sums = add_rotation(sums, wp.tile_extract(xt, base + j), wp.tile_extract(vt, base + j), com)
    return finish_record(sums, n, na, valid, write, s, k, speed_limit, features)


@wp.func
def record_system(
    x: wp.array2d(dtype=wp.vec2),
    v: wp.array2d(dtype=wp.vec2),
    s: int,
    n: int,
    na: int,
    k: int,
    speed_limit: float,
    features: wp.array3d(dtype=float),
):
    """``record_features`` for a thread that holds a whole system: agents x[s, :n], v[s, :n]."""
    sums = RecordSums()
    for j in range(n):
        sums = add_agent(sums, x[s, j], v[s, j], j < na)
    com = centre(sums, n)
    for j in range(n):
        sums = add_rotation(sums, x[s, j], v[s, j], com)
    return finish_record(sums, n, na, True, True, s, k, speed_limit, features)
