"""The per-system feature record as a Warp function, for kernels other than ``integrate_collisions``.

``record_features`` reduces one system's gathered state (block-wide tiles of positions and
velocities) to the feature record of ``sweepengine.features.feature_record`` and writes it. It is
the same reduction, line for line, as the one inlined in ``kernels/collide.py``'s
``integrate_collisions`` (which keeps its own inline copy until that kernel's early-exit rework has
landed; switching it to this function is then a pure deletion there). ``tests/test_delay.py``
holds the delay kernel's records equal to the NumPy ``feature_record`` of its snapshots.
Passing tiles to a ``@wp.func`` copies them; at save points only, that cost is negligible.
"""

from __future__ import annotations

from typing import Any

import warp as wp


@wp.func
def record_features(
    xt: Any,
    vt: Any,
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
    """Reduce agents base..base+n-1 of the tiles; write row ``features[s, k]`` when ``write``.

    Every lane of the system calls it (so every lane learns ``finite`` without another barrier);
    returns 1.0 when the state is finite and within ``speed_limit`` (checked when ``valid``), else 0.0.
    """
    sxa = wp.vec2(0.0, 0.0)
    sxb = wp.vec2(0.0, 0.0)
    sva = wp.vec2(0.0, 0.0)
    svb = wp.vec2(0.0, 0.0)
    sa = float(0.0)
    sb = float(0.0)
    vmax = float(0.0)
    bad = int(0)
    for j in range(n):
        xj = wp.tile_extract(xt, base + j)
        vj = wp.tile_extract(vt, base + j)
        sp = wp.length(vj)
        if not (wp.isfinite(xj[0]) and wp.isfinite(xj[1]) and wp.isfinite(vj[0]) and wp.isfinite(vj[1])):
            bad = 1
        vmax = wp.max(vmax, sp)
        if j < na:
            sxa += xj
            sva += vj
            sa += sp
        else:
            sxb += xj
            svb += vj
            sb += sp
    fa = float(na)
    fb = float(n - na)
    fn = float(wp.max(n, 1))
    com = (sxa + sxb) / fn
    lz = float(0.0)
    lr = float(0.0)
    for j in range(n):
        rel = wp.tile_extract(xt, base + j) - com
        vj = wp.tile_extract(vt, base + j)
        lz += rel[0] * vj[1] - rel[1] * vj[0]
        lr += wp.length(rel) * wp.length(vj)
    finite = 1.0
    if bad == 1 or not wp.isfinite(sa + sb + lz + lr):
        finite = 0.0
    if valid:
        if vmax > speed_limit:
            finite = 0.0
    if write:
        ca = sxa / fa
        cb = sxb / fb
        vt_ = sva + svb
        features[s, k, 0] = ca[0]
        features[s, k, 1] = ca[1]
        features[s, k, 2] = cb[0]
        features[s, k, 3] = cb[1]
        features[s, k, 4] = sva[0] / fa
        features[s, k, 5] = sva[1] / fa
        features[s, k, 6] = svb[0] / fb
        features[s, k, 7] = svb[1] / fb
        features[s, k, 8] = wp.length(vt_) / wp.max(sa + sb, 1.0e-30)
        features[s, k, 9] = wp.length(sva) / wp.max(sa, 1.0e-30)
        features[s, k, 10] = wp.length(svb) / wp.max(sb, 1.0e-30)
        features[s, k, 11] = lz / wp.max(lr, 1.0e-30)
        features[s, k, 12] = wp.length(ca - cb)
        features[s, k, 13] = wp.length(vt_) / fn
        features[s, k, 14] = (sa + sb) / fn
        features[s, k, 15] = vmax
        features[s, k, 16] = finite
    return finite
