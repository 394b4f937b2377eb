"""The run / demo / map / eval commands of the CLI (registered by ``narutojax.cli``)."""

from __future__ import annotations

import json

HANDLERS: dict = {}


def register(sub, add_common) -> None:
    """Add this module's sub-commands to the CLI's sub-parser set."""
    passive = sub.add_parser("map", help="passive mapping along a trajectory (the tracking-disabled baseline)")
    passive.add_argument("spec", help="scene spec")
    passive.add_argument("--trajectory", default="orbit", help="orbit, lawnmower, or a TUM / 4x4 pose file")
    passive.add_argument("--steps", type=int, default=400, help="frames to map")
    passive.add_argument("--out", required=True, help="output folder")
    passive.add_argument("--preset", default="demo", choices=["replica", "mp3d", "demo", "debug"], help="config preset")
    passive.add_argument("--active-rays", dest="active_rays", action="store_true", default=None, help="active ray sampling on")
    passive.add_argument("--no-active-rays", dest="active_rays", action="store_false", help="active ray sampling off")
    add_common(passive)
    HANDLERS["map"] = cmd_map


def cmd_map(args) -> int:
    from narutojax.cli import _config_for
    from narutojax.passive import run_passive

    if args.steps < 1:
        raise ValueError(f"--steps must be >= 1, got {args.steps}")
    cfg = _config_for(args, args.preset, args.spec)
    metrics = run_passive(cfg, args.trajectory, args.steps, args.out, active_rays=args.active_rays)
    keys = ("accuracy_cm", "completion_cm", "completion_ratio", "mad_cm", "trajectory_length_m", "mapping_wall_s")
    print(json.dumps({k: metrics.get(k) for k in keys}, indent=2))
    return 0
