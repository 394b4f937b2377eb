"""Replay a finished active run's motion through the ICP depth odometry alone, to compare odometry
settings on the views an agent really chose without rerunning the loop (the tracking issue's probes).

The run folder's records.npz gives the true poses (``gt_pose``), the agent's tracked poses and its
commanded next poses; each frame's prior is the commanded move (tracked pose to commanded pose)
composed onto the replayed estimate, so the actuation noise is the run's own. Each frame's depth grid
is cast at its true pose with the run's depth noise (draws from ``--noise-seed``). Prints and writes to
--out (odometry_replay.md / .json) one row per ``--variant`` (a comma list of KEY=VALUE overrides; ""
is the run's config): ATE RMSE (cm, the first pose known), the max error and the ms a frame.

    python experiments/odometry_replay.py runs/noisy_room --variant "" --variant tracking.icp_keyframes=0
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import config as C
from narutojax import scenes
from narutojax.mapping.frame import make_camera
from narutojax.sim import Sensor
from narutojax.tracking.odometry import make_odometry


def run_motion(run_dir: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """-> (true poses (T, 4, 4), tracked poses (T, 4, 4), commanded next poses (T, 4, 4)) of a run; the
    true pose of step t is the GT pose after step t - 1 (step 0: the known start)."""
    path = run_dir / "records.npz"
    if not path.exists():
        raise SystemExit(f"{path}: no such file (a finished `narutojax run` folder has one)")
    records = np.load(path)
    tracked = records["tracked_pose"].astype(np.float64)
    truth = np.concatenate([tracked[:1], records["gt_pose"][:-1].astype(np.float64)])
    return truth, tracked, records["pose"].astype(np.float64)


def replay(cfg: C.Config, truth, tracked, commanded, noise_seed: int) -> dict:
    """The odometry of ``cfg`` along the recorded motion. -> {"ate_cm", "max_error_cm", "ms_per_frame"}."""
    sensor = Sensor(scenes.load(cfg.scene.spec, cfg.scene), cfg.camera, depth_noise=C.depth_noise(cfg))
    odometry = make_odometry(cfg.tracking, make_camera(cfg.camera))
    track, next_reference = jax.jit(odometry.track), jax.jit(odometry.next_reference)

    def grid(pose, t):
        return jnp.asarray(sensor.render_pixels(pose, odometry.pixel_index, noise_seed=[noise_seed, t, 2])[1].reshape(odometry.shape))

    estimate = [truth[0]]
    reference = next_reference(odometry.blank_reference(), grid(truth[0], 0), jnp.asarray(truth[0], jnp.float32), True)
    errors, seconds = [0.0], []
    for t in range(1, len(truth)):
        prior = estimate[-1] @ np.linalg.inv(tracked[t - 1]) @ commanded[t - 1]
        depth = grid(truth[t], t)
        start = time.perf_counter()
        pose, metrics = track(jnp.asarray(prior, jnp.float32), depth, reference)
        pose = np.asarray(jax.block_until_ready(pose), np.float64)
        seconds.append(time.perf_counter() - start)
        estimate.append(pose)
        reference = next_reference(reference, depth, jnp.asarray(pose, jnp.float32), metrics["odometry_ok"])
        errors.append(100 * float(np.linalg.norm(pose[:3, 3] - truth[t][:3, 3])))
    sensor.close()
    errors = np.asarray(errors)
    return {"ate_cm": float(np.sqrt(np.mean(errors**2))), "max_error_cm": float(errors.max()), "ms_per_frame": 1e3 * float(np.median(seconds[1:] or seconds))}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dir", help="a finished `narutojax run` folder (config.json, records.npz)")
    p.add_argument("--variant", action="append", default=None, help='comma list of KEY=VALUE overrides (repeatable: one row each; "" = the run\'s config)')
    p.add_argument("--noise-seed", type=int, default=7, help="seed of the depth-noise draws")
    p.add_argument("--out", default="experiments/results/odometry_replay")
    args = p.parse_args(argv)
    run_dir = Path(args.run_dir)
    if not (run_dir / "config.json").exists():
        raise SystemExit(f"{run_dir / 'config.json'}: no such file (a finished `narutojax run` folder has one)")
    base = C.load(run_dir / "config.json")
    truth, tracked, commanded = run_motion(run_dir)
    rows = {}
    for variant in args.variant or [""]:
        sets = [s for s in variant.split(",") if s]
        rows[variant or "the run's config"] = replay(C.override(base, sets), truth, tracked, commanded, args.noise_seed)
    lines = ["| variant | ATE (cm) | max error (cm) | ms / frame |", "|---|---|---|---|"]
    lines += [f"| {name} | {r['ate_cm']:.2f} | {r['max_error_cm']:.2f} | {r['ms_per_frame']:.0f} |" for name, r in rows.items()]
    text = "\n".join(lines)
    print(text)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "odometry_replay.md").write_text(f"Run {run_dir} ({len(truth)} frames), depth-noise seed {args.noise_seed}.\n\n{text}\n")
    (out / "odometry_replay.json").write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
