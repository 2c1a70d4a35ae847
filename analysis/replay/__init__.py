"""Replay of recorded mixed-reality experiments through the same features and classifier as simulations.

Physics notes §6. Readers (``readers``, ``rosbag``) -> ``kinematics`` (flight plane, gaps,
Savitzky-Golay velocities, model units via ``sweepengine.units``) -> ``sweepengine.features`` and
``analysis.classify`` -> ``compare`` (nearest campaign-grid cells). ``command`` holds the
``sweepengine replay`` verb (``add_replay_arguments``, ``run_replay``). Never imports Warp.
"""

from analysis.replay.command import Replay, add_replay_arguments, replay, run_replay
from analysis.replay.sidecar import ReplayError, load_sidecar

__all__ = ["Replay", "ReplayError", "add_replay_arguments", "load_sidecar", "replay", "run_replay"]
