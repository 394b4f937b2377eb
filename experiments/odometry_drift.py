"""How far the ICP depth odometry drifts along a scan, without a map (the tracking issue's front end).

The scan's commanded poses (orbit, lawnmower or a pose file) are executed with the config's actuation
noise from the last true pose (``actuation.executed_move``); each frame's depth grid is cast at its
true pose with the config's depth noise, and aligned to the previous frame's grid from the commanded
relative move composed onto the last estimate (``tracking.odometry``). Dead reckoning composes the
commanded moves alone. Prints and writes to --out (odometry_drift.md, odometry_drift.json) one row
per run: ATE (cm, the first pose known; and after SE(3) alignment), dead reckoning's ATE, and the
per-frame error of the estimated relative move against the true one (median / 90th percentile / max,
mm), the median paired share and the ms a frame.

    python experiments/odometry_drift.py --steps 150 --noise 0.005,0.5,0.005 --set tracking.icp_smooth=0
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import actuation, scenes
from narutojax import config as C
from narutojax.eval.trajectory_error import trajectory_metrics
from narutojax.mapping.frame import make_camera
from narutojax.passive import passive_poses
from narutojax.sim import Sensor
from narutojax.tracking.odometry import make_odometry


def parse_noise(text: str) -> tuple[float, float, float]:
    """'translation_m,rotation_deg,depth_m' -> the three stds; ValueError names the text."""
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(v) and v >= 0 for v in values):
        raise ValueError(f"--noise {text!r}: expected three stds >= 0, translation_m,rotation_deg,depth_m (e.g. 0.005,0.5,0.005)")
    return values


def drift(cfg: C.Config, trajectory: str, steps: int, seed: int = 0) -> dict:
    """One run of the odometry along the scan. -> the row's figures (see the module docstring)."""
    scene = scenes.load(cfg.scene.spec, cfg.scene)
    sensor = Sensor(scene, cfg.camera, depth_noise=C.depth_noise(cfg))
    odometry = make_odometry(cfg.tracking, make_camera(cfg.camera))
    track = jax.jit(odometry.track)
    commanded = passive_poses(sensor, trajectory, steps)
    key = jax.random.PRNGKey(seed)

    def grid(pose, t):
        return jnp.asarray(sensor.render_pixels(pose, odometry.pixel_index, noise_seed=[seed, t, 2])[1].reshape(odometry.shape))

    gt, est, dead = [commanded[0]], [commanded[0]], [commanded[0]]
    reference = odometry.next_reference(odometry.blank_reference(), grid(commanded[0], 0), jnp.asarray(commanded[0], jnp.float32), True)
    step_reference = jax.jit(odometry.next_reference)
    frame_errors, matched, seconds = [], [], []
    for t in range(1, steps):
        move = np.linalg.inv(commanded[t - 1]) @ commanded[t]
        if cfg.noise.moves:
            gt.append(np.asarray(actuation.executed_move(jax.random.fold_in(key, t), jnp.asarray(gt[-1]), jnp.asarray(commanded[t - 1]), jnp.asarray(commanded[t]), cfg.noise)))
        else:
            gt.append(gt[-1] @ move)
        dead.append(dead[-1] @ move)
        depth = grid(gt[-1], t)
        start = time.perf_counter()
        pose, metrics = track(jnp.asarray(est[-1] @ move, jnp.float32), depth, reference)
        pose = np.asarray(jax.block_until_ready(pose), np.float64)
        seconds.append(time.perf_counter() - start)
        est.append(pose)
        matched.append(float(metrics["matched"]))
        estimated, true = np.linalg.inv(est[-2]) @ est[-1], np.linalg.inv(gt[-2]) @ gt[-1]
        frame_errors.append(1e3 * float(np.linalg.norm(estimated[:3, 3] - true[:3, 3])))
        reference = step_reference(reference, depth, jnp.asarray(pose, jnp.float32), metrics["odometry_ok"])
    sensor.close()
    ours = trajectory_metrics(np.stack(est).astype(np.float32), np.stack(gt).astype(np.float32))
    reckoned = trajectory_metrics(np.stack(dead).astype(np.float32), np.stack(gt).astype(np.float32))
    errors = np.asarray(frame_errors)
    return {
        "ate_cm": ours["ate_rmse_cm"], "ate_aligned_cm": ours["ate_rmse_aligned_cm"], "dead_reckoning_ate_cm": reckoned["ate_rmse_cm"],
        "frame_error_mm": [float(np.median(errors)), float(np.percentile(errors, 90)), float(errors.max())],
        "matched": float(np.median(matched)), "ms_per_frame": 1e3 * float(np.median(seconds[1:] or seconds)),
    }


def table(rows: dict[str, dict]) -> str:
    """The markdown table of ``drift`` rows keyed by label."""
    lines = ["| run | ATE (cm) | aligned (cm) | dead reckoning (cm) | frame error median / p90 / max (mm) | paired | ms / frame |", "|---|---|---|---|---|---|---|"]
    for label, r in rows.items():
        e = r["frame_error_mm"]
        lines.append(f"| {label} | {r['ate_cm']:.2f} | {r['ate_aligned_cm']:.2f} | {r['dead_reckoning_ate_cm']:.2f} | {e[0]:.2f} / {e[1]:.2f} / {e[2]:.2f} | {r['matched']:.2f} | {r['ms_per_frame']:.0f} |")
    return "\n".join(lines)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scene", default="procedural:room")
    p.add_argument("--preset", default="demo")
    p.add_argument("--trajectory", default="orbit", help="orbit, lawnmower or a pose file")
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--noise", action="append", default=[], help="translation_m,rotation_deg,depth_m (repeatable: one row each); default 0,0,0")
    p.add_argument("--set", dest="overrides", action="append", default=[], help="config override, KEY=VALUE (tracking.icp_* fields)")
    p.add_argument("--out", default="experiments/results/odometry_drift")
    args = p.parse_args(argv)
    if args.steps < 2:
        raise SystemExit(f"--steps must be >= 2, got {args.steps}")
    rows = {}
    for text in args.noise or ["0,0,0"]:
        t, r, d = parse_noise(text)
        sets = args.overrides + [f"noise.translation_std={t}", f"noise.rotation_std_deg={r}", f"noise.depth_std={d}"]
        rows[f"noise {t} m / {r} deg / depth {d} m"] = drift(C.assemble(args.scene, args.preset, sets), args.trajectory, args.steps)
    text = table(rows)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    header = f"Scene {args.scene}, preset {args.preset}, {args.trajectory}, {args.steps} frames, overrides {args.overrides or 'none'}.\n\n"
    (out / "odometry_drift.md").write_text(header + text + "\n")
    (out / "odometry_drift.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
