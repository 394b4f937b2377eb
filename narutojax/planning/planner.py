"""The planner state machine of the paper's Algorithm 1, one pure jit-able step; ``make_planner``
builds the configured variant: ``paper_planner`` (the paper's goal search and E-RRT) or
``efficient_planner`` (ours), two modules behind the planner protocol that share ``planner_parts``.

Each step: if a plan is required (and no Stay countdown runs), plan: reachability mask from the
agent, goal search over the allowed goals, E-RRT to the goal (retried ``plan_retries`` times);
success -> Move, failure -> the goal is banned and the agent Stays ``stay_steps`` steps before
planning again; no goal scoring > 0 -> Stay likewise. Ours (docs/DEVIATIONS.md): when the map puts
the agent itself in its collision zone, the plan is an escape line to the nearest free lattice point
instead (``escape``; no goal is banned for a plan that could not start); a ban expires after
``ban_map_updates`` map updates (a map update is seen as a change of the SDF volume); when no goal
scores (a young map with little known free space) the agent looks around in place
(``no_goal_look_around``: ``n_lookat`` views around the vertical, level and 35 deg down) instead of
staying, so the map grows. Then act:
- Move: to the next path point facing the most uncertain look-at point, unless the segment
  collides on the CURRENT map (SDF check every ``collision_step``): then Stay and replan;
  after the last path point the mode becomes Observe.
- Observe: greedy least-rotation visits of the look-at points; when all are visited, replan.
- Stay: the pose does not change.
``refused`` reacts to a move the simulator refused (it entered ground-truth geometry although
the map said free): Stay ``stay_steps`` steps (a map update comes meanwhile), then replan.
"""

from __future__ import annotations

from narutojax.config import PlanningConfig

from .efficient_planner import make_efficient_planner
from .paper_planner import make_paper_planner
from .planner_parts import look_around_points, resolved_path_planner, with_blocked
from .planner_state import Planner
from .protocol import MOVE, OBSERVE, STAY


def make_planner(cfg: PlanningConfig, bound, camera=None) -> Planner:
    """Build the planner of ``cfg.variant`` for a bound (3, 2) (concrete; fixes the goal space G).
    camera: the ``CameraConfig`` the frames come from; needed by the efficient planner with
    ``counts_from="sensor"`` (the sensed pixels). The config's fields are range-checked when it is built."""
    if cfg.variant == "efficient":
        return make_efficient_planner(cfg, bound, camera)
    return make_paper_planner(cfg, bound)


__all__ = ["MOVE", "OBSERVE", "STAY", "Planner", "look_around_points", "make_planner", "resolved_path_planner", "with_blocked"]
