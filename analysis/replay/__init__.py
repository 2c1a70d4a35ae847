"""Replay of recorded mixed-reality experiments through the same features and classifier as simulations.

docs/physics.md §6. Readers (``readers``, ``rosbag``) -> ``kinematics`` (flight plane, gaps,
Savitzky-Golay velocities, model units via ``sweepengine.units``) -> ``sweepengine.features`` and
``sweepengine.analysis.classify`` -> ``approach`` (the approach window: theta, the alignment),
``sanity`` (units and scales against sqrt(alpha/beta) and the relaxed flock's spacing) ->
``compare`` (weighted campaign-grid cells, coverage, 'undecided'). ``command.run_replay`` (one
log) and ``batch.run_replay_many`` (several logs, ``--table``) are what the ``sweepengine replay``
verb calls. Never imports Warp.
"""

from sweepengine.analysis.replay.command import Replay, replay, run_replay
from sweepengine.analysis.replay.sidecar import ReplayError, load_sidecar

__all__ = ["Replay", "ReplayError", "load_sidecar", "replay", "run_replay"]
