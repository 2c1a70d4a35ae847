"""sweepengine: batched two-swarm collision sweeps (Warp kernels, Zarr stores, Dask analysis).

Importing this package does not import Warp; the engine loads it on first use.
"""

from sweepengine.features import FEATURE_NAMES, feature_record
from sweepengine.specs import CollisionBatch

__version__ = "0.1.0"


def simulate(batch: CollisionBatch):
    """Run a batch of collisions (see ``sweepengine.engine.simulate``)."""
    from sweepengine.engine import simulate as _simulate

    return _simulate(batch)


__all__ = ["FEATURE_NAMES", "CollisionBatch", "feature_record", "simulate", "__version__"]
