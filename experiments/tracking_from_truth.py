"""How far each tracker moves a frame away from its TRUE pose (the tracking issue's drift diagnosis).

The scene is mapped passively at the GT poses of a scan (nothing is tracked into the map; the replay
of the scan through ``runner.run``); after each frame t, frame t + 1 is cast at its true pose and tracked against the map from that true pose by each
tracker variant. A perfect tracker on a perfect map stays put, so the distance it moves is its error
from the map's bias and its own, free of accumulated drift. Prints a markdown table (median / mean /
max translation in mm, median / max rotation in deg, median usable pixel share) and writes it to
--out as tracking_from_truth.md with the per-frame errors in tracking_from_truth.json.

    python experiments/tracking_from_truth.py --steps 30 --set mapping.map_every=1 --set mapping.map_iters=20 \
        --tracker render-adam: --tracker surface-gn:objective=surface,optimizer=gauss_newton,max_sigma2=3.0
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from scipy.spatial.transform import Rotation

from narutojax import config as C
from narutojax import runner, scenes
from narutojax.mapping.field import make_field
from narutojax.passive import passive_poses
from narutojax.planning.replay import replay_factory
from narutojax.run_parts import RunParts
from narutojax.sim import Sensor
from narutojax.tracking.tracker import make_tracker


def parse_tracker(text: str) -> tuple[str, list[str]]:
    """'name:field=value,field=value' -> (name, ["tracking.field=value", ...]); ValueError names the text."""
    name, _, fields = text.partition(":")
    if not name:
        raise ValueError(f"--tracker {text!r}: expected NAME:field=value,... (the fields may be empty)")
    return name, [f"tracking.{item}" for item in fields.split(",") if item]


class _TrackAfterEachStep:
    """A run observer (``runner.run``'s viewer hooks, one step a chunk): after step s, which mapped
    the frame taken at pose s - 1, frame s is cast at its true pose and tracked from there on the map
    by each tracker (the map trackers alone: frontend none, backend map)."""

    def __init__(self, cfg: C.Config, trackers: dict[str, C.Config], sensor, poses):
        field = make_field(cfg.mapping, sensor.scene.bound)  # the loop's own field (same config and bound)
        self.trackers = {name: make_tracker(dataclasses.replace(t.tracking, enabled=True, frontend="none", backend="map"), cfg.camera, field, cfg.camera.far) for name, t in trackers.items()}
        self.cfg, self.sensor, self.poses = cfg, sensor, poses
        self.rows: dict[str, list] = {name: [] for name in trackers}

    def begin(self, *args) -> None:
        pass

    def end(self, *args) -> None:
        pass

    def update(self, done: int, records, state, goals=None) -> None:
        if done >= len(self.poses):
            return
        true = self.poses[done]
        for name, tracker in self.trackers.items():
            key = jax.random.PRNGKey(done)
            stencil = np.asarray(tracker.pixels(key))
            rgb, depth = self.sensor.render_pixels(true, stencil, noise_seed=[self.cfg.loop.seed, done, 1])
            frame = tracker.frame_from(jnp.asarray(stencil), jnp.asarray(rgb), jnp.asarray(depth))
            pose, metrics = tracker.track(state.mapper.params, frame, jnp.asarray(true), key)
            pose = np.asarray(pose, np.float64)
            t_err = float(np.linalg.norm(pose[:3, 3] - true[:3, 3]))
            r_err = float(np.degrees(Rotation.from_matrix(pose[:3, :3].T @ true[:3, :3].astype(np.float64)).magnitude()))
            self.rows[name].append((t_err, r_err, float(metrics["usable"])))


def errors_from_truth(cfg: C.Config, trackers: dict[str, C.Config], trajectory: str, steps: int) -> dict[str, np.ndarray]:
    """Per-frame errors of each tracker config from the true pose, on a passive scan mapped through
    ``runner.run`` (the replay of ``trajectory``). -> {name: (steps - 1, 3) array of (translation
    error m, rotation error deg, usable pixel share)}."""
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera, depth_noise=C.depth_noise(cfg))  # --set noise.depth_std applies, as in narutojax map
    poses = passive_poses(sensor, trajectory, steps)
    cfg = dataclasses.replace(cfg, loop=dataclasses.replace(cfg.loop, steps=steps, chunk=1, snapshot_every=0, checkpoint_every=0))
    observer = _TrackAfterEachStep(cfg, trackers, sensor, poses)
    try:
        runner.run(cfg, None, progress=False, parts=RunParts(simulator=sensor, planner_factory=replay_factory(poses), first_pose=poses[0], scene=scene), viewer=observer)
    finally:
        sensor.close()
    return {name: np.asarray(r, np.float64).reshape(-1, 3) for name, r in observer.rows.items()}


def table(errors: dict[str, np.ndarray]) -> str:
    """The markdown table of ``errors_from_truth``'s result."""
    lines = ["| tracker | trans median (mm) | mean | max | rot median (deg) | max | usable (median) |", "|---|---|---|---|---|---|---|"]
    for name, e in errors.items():
        t_mm = 1e3 * e[:, 0]
        lines.append(f"| {name} | {np.median(t_mm):.2f} | {t_mm.mean():.2f} | {t_mm.max():.2f} | {np.median(e[:, 1]):.3f} | {e[:, 1].max():.3f} | {np.median(e[:, 2]):.2f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="procedural:room")
    p.add_argument("--preset", default="demo")
    p.add_argument("--trajectory", default="orbit", help="orbit, lawnmower or a pose file")
    p.add_argument("--steps", type=int, default=30)
    p.add_argument("--set", dest="overrides", action="append", default=[], help="config override of the mapping run and every tracker, KEY=VALUE")
    p.add_argument("--tracker", action="append", default=[], help="NAME:field=value,... (tracking fields; repeatable); default: Co-SLAM's")
    p.add_argument("--out", default="experiments/results/tracking_from_truth")
    args = p.parse_args(argv)
    if args.steps < 2:
        raise SystemExit(f"--steps must be >= 2 (frame t + 1 is tracked on the map after frame t), got {args.steps}")
    cfg = C.assemble(args.scene, args.preset, args.overrides)
    trackers = {}
    for text in args.tracker or ["render-adam:"]:
        name, fields = parse_tracker(text)
        trackers[name] = C.override(cfg, fields)
    errors = errors_from_truth(cfg, trackers, args.trajectory, args.steps)
    text = table(errors)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    header = f"Scene {args.scene}, preset {args.preset}, {args.trajectory}, {args.steps} frames, overrides {args.overrides or 'none'}.\n\n"
    (out / "tracking_from_truth.md").write_text(header + text + "\n")
    (out / "tracking_from_truth.json").write_text(json.dumps({name: e.tolist() for name, e in errors.items()}))


if __name__ == "__main__":
    main()
