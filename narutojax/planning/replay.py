"""The replay planner: a given pose sequence as a planner, so that passive scans (orbit, lawn-mower,
a pose file) and recorded sequences run the active loop's one step (``loop.make_loop``).

Step t of the loop observes at the pose of t - 1 moves (the start is pose 0) and then moves: the
replay commands pose ``index + 1`` (the last pose once the sequence is used up, a ``STAY``). With
``T`` poses and ``T`` loop steps, frames are taken at poses 0 .. T - 1, and the loop's schedule
(keyframe every ``keyframe_every`` steps, map update every ``map_every``) applies to them as to an
active run. The poses ride in the planner state, not in the compiled program: replays of the same
length share one program (and its compile-cache entry).

A refused move (the simulator's ground-truth check) keeps the pose, as for any planner; the replay
then goes on with the next pose from where the agent stands.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from .protocol import MOVE, STAY


@struct.dataclass
class ReplayState:
    """index: () int32 the pose the agent was last commanded to; poses: (T, 4, 4) float32 the sequence."""

    index: jax.Array
    poses: jax.Array


@dataclass(frozen=True)
class ReplayPlanner:
    """Pure ``init`` / ``step`` / ``refused`` of the planner protocol (``planning.protocol``) over
    ``poses`` (T, 4, 4)."""

    poses: np.ndarray
    init: Callable
    step: Callable
    refused: Callable

    def summary(self, state) -> dict:
        """JSON-ready: how many poses the replay holds and how far it got (host)."""
        return {"replay_poses": int(state.poses.shape[0]), "replay_index": int(state.index)}


def make_replay_planner(poses) -> ReplayPlanner:
    """The replay of ``poses`` (T, 4, 4) camera-to-world, T >= 1. -> ReplayPlanner."""
    poses = np.asarray(poses, np.float32)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4) or len(poses) < 1:
        raise ValueError(f"make_replay_planner: poses must be (T, 4, 4) with T >= 1, got shape {poses.shape}")
    if not np.all(np.isfinite(poses)):
        raise ValueError(
            f"make_replay_planner: pose {int(np.flatnonzero(~np.isfinite(poses).all(axis=(1, 2)))[0])} is not finite"
        )
    last = len(poses) - 1

    def init(pose) -> ReplayState:
        del pose  # the start is pose 0 (the runner starts there)
        return ReplayState(index=jnp.int32(0), poses=jnp.asarray(poses))

    def step(state: ReplayState, key, volumes, pose):
        """-> (state, the next pose (4, 4), MOVE, or STAY once the poses are used up)."""
        del key, volumes, pose
        index = jnp.minimum(state.index + 1, last)
        action = jnp.where(state.index >= last, STAY, MOVE).astype(jnp.int32)
        return state.replace(index=index), state.poses[index], action

    def refused(state: ReplayState) -> ReplayState:
        return state

    return ReplayPlanner(poses=poses, init=init, step=step, refused=refused)


def replay_factory(poses) -> Callable:
    """A planner factory ``(planning_cfg, bound) -> ReplayPlanner`` for ``runner.run`` / ``make_loop``."""
    planner = make_replay_planner(poses)

    def factory(planning_cfg, bound) -> ReplayPlanner:
        del planning_cfg, bound
        return planner

    factory.__name__ = "replay_factory"
    return factory


__all__ = ["ReplayPlanner", "ReplayState", "make_replay_planner", "replay_factory"]
