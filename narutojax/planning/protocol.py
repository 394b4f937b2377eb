"""The planner protocol: what the active loop and the runner need of a planner, and nothing more.

A planner factory ``(planning_cfg: PlanningConfig, bound (3, 2)) -> Planner`` is what
``narutojax.run(config, out_dir, planner_factory=...)`` and ``loop.make_loop(config, sensor,
planner_factory)`` take (None: the NARUTO planner, ``planning.planner.make_planner``). The planner's
functions are pure and traced inside the loop's jitted ``lax.scan``:

- ``init(pose (4, 4)) -> state``: any pytree (a ``flax.struct.dataclass``, a dict of arrays) whose
  shapes and dtypes never change: it is part of the scan carry and of the checkpoints;
- ``step(state, key, volumes, pose (4, 4)) -> (state, next_pose (4, 4), action () int32)``:
  ``volumes`` is the map's ``planning.volumes.Volumes`` (SDF in metres, sigma^2), refreshed every map
  update; ``next_pose`` must stay within ``planning_cfg.max_translation`` and ``max_rotation_deg`` of
  ``pose``; ``action`` indexes ``ACTION_NAMES`` (``MOVE``, ``OBSERVE``, ``STAY``), which the run's
  records and ``metrics.json["actions"]`` count;
- ``refused(state) -> state``: the simulator refused the last move (it entered ground-truth
  geometry), the pose did not change;
- optional, ``sensed_pixels``: (R,) int32 camera pixel indices (row-major, of the camera's
  downsampled image) or None; when set, the loop casts those pixels through the simulator every step
  at the true pose and calls ``step(state, key, volumes, pose, sensed=depth (R,))`` (depth as in
  ``mapping.frame``: > 0 return, 0 invalid, ``MISS_DEPTH`` no return);
- optional, ``timing(state, volumes, pose) -> dict``: called by the runner once after the run, on the
  final planner state, volumes and pose, outside jit; returns ``{name: median milliseconds}`` rows
  that are merged into ``timing.json`` (the NARUTO planner times its step, reachability, goal search
  and E-RRT);
- optional, ``summary(state) -> dict`` (JSON-ready counts: metrics.json ``planner`` and the progress
  bar), ``goal_sample(state) -> dict`` ({"goal" (3,), "targets" (L, 3), "target_valid" (L,)}: goals.npz and
  the live viewer) and ``targets_left(state, volumes) -> float`` (``loop.stop_when_done``'s target
  rule), all on the host after a chunk. Nothing else of a planner is read outside it.
"""

from __future__ import annotations

from typing import Any, Callable, Protocol, runtime_checkable

MOVE, OBSERVE, STAY = 0, 1, 2  # the actions a planner step reports
ACTION_NAMES = ("move", "observe", "stay")  # action -> name, in records, metrics.json and the progress bar


def action_name(action: int) -> str:
    """The name of an action code (its number as text when it is not one of ``ACTION_NAMES``)."""
    action = int(action)
    return ACTION_NAMES[action] if 0 <= action < len(ACTION_NAMES) else str(action)


@runtime_checkable
class Planner(Protocol):
    """The planner protocol (see the module docstring); ``timing`` is optional (``TimedPlanner``)."""

    def init(self, pose: Any) -> Any:
        """pose (4, 4) camera-to-world -> the initial planner state (a fixed-shape pytree)."""
        ...

    def step(self, state: Any, key: Any, volumes: Any, pose: Any) -> tuple[Any, Any, Any]:
        """(state, PRNG key, Volumes, pose (4, 4)) -> (state, next_pose (4, 4), action () int32)."""
        ...

    def refused(self, state: Any) -> Any:
        """The simulator refused the last move (ground-truth collision) -> the state to carry on with."""
        ...


@runtime_checkable
class TimedPlanner(Planner, Protocol):
    """A planner with the optional ``timing`` hook."""

    def timing(self, state: Any, volumes: Any, pose: Any) -> dict:
        """Median milliseconds of the planner's parts on this state, volumes and pose (host, after the run)."""
        ...


@runtime_checkable
class SummarisedPlanner(Planner, Protocol):
    """A planner with the optional ``summary`` hook: counts of what it did (written to metrics.json
    under ``planner`` and shown in the progress bar)."""

    def summary(self, state: Any) -> dict:
        """JSON-ready counts of the planner state (host)."""
        ...


PlannerFactory = Callable[[Any, Any], Planner]  # (planning_cfg: PlanningConfig, bound (3, 2)) -> Planner

