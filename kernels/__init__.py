"""Warp kernels for batched two-swarm collisions, and a NumPy reference of the same equations.

This layer knows nothing of campaigns, stores or Dask: it imports only ``warp`` and ``numpy``.
"""
