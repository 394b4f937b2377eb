"""The efficient planner's test world: a 3 x 2 x 2 m box room with one block of furniture on its GT
SDF, never observed (sigma^2 3 everywhere), and the planning config its cases were laid out for."""

import dataclasses

import numpy as np

from narutojax.config import PlanningConfig
from narutojax.ground_truth.distance import gt_sdf_grid
from narutojax.planning.box_scenes import box_room
from narutojax.planning.volumes import volumes_from_arrays

# the layers these cases were laid out for (1, 2, 3 m above the floor; the efficient default is 1, 1.5, 2)
CFG = dataclasses.replace(PlanningConfig(), variant="efficient", efficient_goal_z_offsets=(), top_k=64, rrt_max_nodes=1024, rrt_max_iters=400, max_path_len=256)


def small_world():
    vertices, faces, bound = box_room(size=(3.0, 2.0, 2.0), furniture=[((1.8, 0.6, 0.0), (2.4, 1.2, 1.0))])
    sdf = gt_sdf_grid(vertices + np.float32(0.013), faces, bound)
    return volumes_from_arrays(sdf, np.full(sdf.shape, 3.0, np.float32), bound, 0.1), bound
