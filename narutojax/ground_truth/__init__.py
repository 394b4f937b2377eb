"""Ground truth on the host (the simulator's scene, never the map).

Modules:
- ``checks``: the start pose, executed poses outside the scene and GT collisions (audited after a run);
- ``distance``: the exact distance and signed distance of a triangle mesh (``MeshDistance``,
  ``MeshSDF``, ``gt_sdf_grid``, ``gt_volumes``), which the evaluation and the planner benches read.

The run-level checks are re-exported here (``ground_truth.start_pose`` and the rest).
"""

from narutojax.ground_truth.checks import backface_share, given_start_pose, gt_collisions, outside_poses, start_pose

__all__ = ["backface_share", "given_start_pose", "gt_collisions", "outside_poses", "start_pose"]
