"""sweepengine: batched two-swarm collision sweeps (Warp kernels, Zarr stores, Dask analysis).

Importing this package does not import Warp; the engine loads it on first use.
"""

import os

from sweepengine.features import FEATURE_NAMES, feature_record
from sweepengine.specs import CollisionBatch

__version__ = "0.1.0"


def simulate(batch: CollisionBatch):
    """Run a batch of collisions (see ``sweepengine.engine.simulate``)."""
    from sweepengine.engine import simulate as _simulate

    return _simulate(batch)


def open_results(store: str | os.PathLike, group: str = "analysis"):
    """Cells, parameters and outcomes of a campaign store as one Dataset (``sweepengine.results``);
    ``sweepengine.open_results("q.zarr").to_dataframe()`` is the tidy table, a row per cell."""
    from sweepengine.results import open_results as _open_results

    return _open_results(store, group=group)


__all__ = ["FEATURE_NAMES", "CollisionBatch", "feature_record", "open_results", "simulate", "__version__"]
