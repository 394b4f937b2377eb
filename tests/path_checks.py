"""Checks shared by the path-planner tests (E-RRT and lattice paths)."""

import numpy as np


def path_ends_and_steps(res, start, goal, cfg, start_atol: float = 1e-5) -> np.ndarray:
    """The planned path (n, 3) of a result with ``path`` and ``path_length``, after checking that
    it runs from ``start`` (within ``start_atol``) to ``goal`` in steps of at most ``cfg.rrt_step``."""
    path = np.asarray(res.path)[: int(res.path_length)]
    np.testing.assert_allclose(path[0], start, atol=start_atol)
    np.testing.assert_allclose(path[-1], goal, atol=1e-5)
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    assert steps.max() <= cfg.rrt_step + 1e-5
    return path
