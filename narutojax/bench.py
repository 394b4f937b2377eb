"""``narutojax bench``: named speed figures, medians after compile, for the README and notes.

``median_ms`` lives in ``narutojax.timing`` (importable from here too); the groups' figures come from
``bench_render`` here, ``narutojax.mapping.bench`` (mapping and the odometry) and ``narutojax.planning.bench``."""

from __future__ import annotations

import numpy as np

from narutojax.timing import median_ms

GROUPS = ("render", "map", "plan", "track")


def bench_render(preset: str = "office") -> dict:
    """Sensor figures on a procedural preset: rays/s (depth + colour) and frame times."""
    from narutojax import geometry, scenes
    from narutojax.config import CameraConfig
    from narutojax.sim import Sensor
    from narutojax.sim.free_space import sample_free_points

    scene = scenes.load(f"procedural:{preset}")
    full = Sensor(scene, CameraConfig(downsample=1))
    small = Sensor(scene, CameraConfig(downsample=4))
    start = sample_free_points(full, 1, seed=0)[0]
    centre = np.asarray(scene.bound, np.float64).mean(axis=1)
    c2w = np.asarray(geometry.look_at(start, [centre[0], centre[1], start[2]]))
    ms_full = median_ms(lambda: full.render(c2w), repeats=3)
    ms_small = median_ms(lambda: small.render(c2w), repeats=5)
    dirs = full._camera_dirs @ c2w[:3, :3].T
    ms_depth = median_ms(lambda: full.cast(c2w[:3, 3], dirs, with_color=False), repeats=3)
    out = {
        "render_ms_1200x680": round(ms_full, 2),
        "render_ms_300x170": round(ms_small, 2),
        "render_mrays_per_s": round(1200 * 680 / ms_full / 1e3, 3),
        "render_depth_only_mrays_per_s": round(1200 * 680 / ms_depth / 1e3, 3),
        "render_scene_faces": int(scene.n_faces),
    }
    full.close()
    small.close()
    return out


def run(groups) -> dict:
    """Run the named groups and merge their figures into one dict."""
    figures: dict = {}
    if "render" in groups:
        figures.update(bench_render())
    if "map" in groups:
        from narutojax.mapping.bench import bench_map

        figures.update(bench_map())
    if "plan" in groups:
        from narutojax.planning import bench as plan_bench

        figures.update(plan_bench.bench_goal_search())
        figures.update(plan_bench.bench_rrt())
    if "track" in groups:
        from narutojax.mapping.bench import bench_odometry

        figures.update(bench_odometry())
    return figures
