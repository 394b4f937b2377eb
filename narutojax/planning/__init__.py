"""Uncertainty-aware planning (paper section 3.3, SPEC section 5).

Modules (pure functions, fixed shapes, jit-able):
- ``volumes``: the ``Volumes`` pytree (SDF in metres, uncertainty at 0.1 m voxel centres),
  ``make_volumes``, trilinear lookups, segment collision checks, the near-surface target band;
- ``goal_search``: goal space, true top-k reachable targets, uncertainty aggregation;
- ``rrt``: E-RRT (direct line + fast tree) with fixed-capacity trees, paths, retries;
- ``reachability``: the reachability filter (free-lattice flood fill, or the paper's full-volume RRT);
- ``motion``: Move / Observe / Stay steps within 10 cm and 10 degrees;
- ``planner``: Algorithm 1's state machine, ``make_planner(cfg, bound) -> Planner(init, step, refused)``
  of the configured variant: ``paper_planner`` or ``efficient_planner`` (ours), which share
  ``planner_parts`` (plan, escape, Move checks, Stay, refusals); ``planner_state`` their state;
- ``replay``: a given pose sequence as a planner (passive scans and recorded sequences);
- ``bench``: ``goal_search_ms`` and ``rrt_plan_ms``; ``box_scenes``: the bench's box meshes (the tests build on them too).

The ground-truth SDF of a mesh (host side) is ``narutojax.ground_truth.distance``.
"""
