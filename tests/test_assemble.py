"""config.assemble: preset + scene spec + loop fields + ablation + --set overrides, the one path the
CLI, the sweep and the notebooks build a run's Config by (no run, no jax)."""

from __future__ import annotations

import dataclasses

import pytest

from narutojax import config as C
from narutojax import sweep
from narutojax.cli import build_parser
from narutojax.commands import config_from_args


def test_preset_follows_the_spec_and_replica_takes_the_scene_name():
    office = C.assemble("replica:office3")
    assert office.name == "replica" and office.scene.spec == "replica:office3" and office.loop.steps == C.replica().loop.steps
    assert C.assemble("mp3d:GdvgFV5R1Z5").name == "mp3d" and C.assemble("mp3d:GdvgFV5R1Z5").loop.steps == 5000
    assert C.assemble("procedural:office") == dataclasses.replace(C.demo(), scene=dataclasses.replace(C.demo().scene, spec="procedural:office"))
    assert C.assemble(None, "debug") == C.debug()  # no spec: the preset's own scene
    assert C.assemble("", "replica") == C.replica()
    assert C.assemble("procedural:room", "replica").scene.spec == "procedural:room"  # an explicit preset wins over the spec's kind


def test_loop_fields_then_ablation_then_overrides_which_win():
    cfg = C.assemble("procedural:office", "debug", ["loop.chunk=5", "loop.steps=7"], ablation="no-active-rays", steps=30, seed=3, trials=None)
    assert cfg.loop.steps == 7 and cfg.loop.chunk == 5 and cfg.loop.seed == 3 and cfg.loop.trials == C.debug().loop.trials
    assert cfg.loop.ablation == "no-active-rays" and not cfg.mapping.active_rays  # folded by apply_ablation
    net = C.assemble(None, "debug", ["loop.ablation=uncertainty-net"])
    assert net.mapping.uncertainty == "net"


def test_bad_inputs_name_the_problem():
    with pytest.raises(ValueError, match="unknown preset 'nope'"):
        C.assemble("procedural:room", "nope")
    with pytest.raises(ValueError, match="unknown loop field.*stepz"):
        C.assemble("procedural:room", "debug", stepz=3)
    with pytest.raises(ValueError, match="unknown config field 'loop.nope'"):
        C.assemble("procedural:room", "debug", ["loop.nope=1"])
    with pytest.raises(ValueError, match="config field loop.ablation must be one of '', 'no-active-rays', 'uncertainty-net', got 'other'"):
        C.assemble("procedural:room", "debug", ablation="other")
    with pytest.raises(ValueError, match="mp3d preset needs a scene"):
        C.assemble(None, "mp3d")


def _args(argv):
    return build_parser().parse_args(argv)


def test_cli_run_builds_its_config_with_assemble():
    args = _args(["run", "replica:room1", "--steps", "12", "--seed", "4", "--trials", "2", "--ablation", "uncertainty-net", "--set", "loop.chunk=3", "--data-root", "/data"])
    cfg = config_from_args(args, args.spec, args.preset, ablation=args.ablation, steps=args.steps, seed=args.seed, trials=args.trials)
    expected = C.assemble("replica:room1", None, ["scene.data_root=/data", "loop.chunk=3"], ablation="uncertainty-net", steps=12, seed=4, trials=2)
    assert cfg == expected
    assert cfg.name == "replica" and cfg.scene.spec == "replica:room1" and cfg.scene.data_root == "/data"
    assert (cfg.loop.steps, cfg.loop.seed, cfg.loop.trials, cfg.loop.chunk) == (12, 4, 2, 3) and cfg.mapping.uncertainty == "net"
    plain = _args(["run", "procedural:office"])
    assert config_from_args(plain, plain.spec, plain.preset) == C.assemble("procedural:office")  # no flags: the preset's values
    explicit = _args(["run", "procedural:office", "--data-root", "/a", "--set", "scene.data_root=/b"])
    assert config_from_args(explicit, explicit.spec, explicit.preset).scene.data_root == "/b"  # --set comes last


def test_cli_run_applies_the_overrides_once(monkeypatch):
    from narutojax import commands

    calls = []
    original = C.override

    def counting(config, assignments):
        assignments = list(assignments)
        calls.append(assignments)
        return original(config, assignments)

    monkeypatch.setattr(C, "override", counting)
    captured = {}

    def fake_trials(cfg, out, resume=False, progress=True, **kwargs):
        captured["cfg"] = cfg
        return []

    monkeypatch.setattr(commands, "run_trials", fake_trials)
    monkeypatch.setattr(commands, "summary_table", lambda results: "")
    commands.cmd_run(_args(["run", "procedural:room", "--preset", "debug", "--set", "loop.chunk=2"]))
    assert calls == [["loop.chunk=2"]] and captured["cfg"].loop.chunk == 2


def test_cli_map_scene_and_demo_configs():
    args = _args(["map", "procedural:room", "--out", "x", "--preset", "debug", "--set", "camera.downsample=8"])
    assert config_from_args(args, args.spec, args.preset) == C.assemble("procedural:room", "debug", ["camera.downsample=8"])
    scene = _args(["scene", "replica:office0", "--out", "x"])
    assert config_from_args(scene, scene.spec, "demo").name == "demo"  # narutojax scene renders at the demo camera
    demo = _args(["demo", "--set", "loop.steps=9"])
    assert config_from_args(demo, None, "demo") == C.assemble(None, "demo", ["loop.steps=9"])


def test_sweep_job_config_is_assemble(tmp_path):
    jobs = sweep.make_jobs(["replica:office0"], 2, ["no-active-rays", "passive"], 30, tmp_path, preset="replica", overrides=["loop.chunk=5"])
    ablated, passive = sweep.job_config(jobs[1]), sweep.job_config(jobs[2])
    assert ablated == C.assemble("replica:office0", "replica", ["loop.chunk=5"], ablation="no-active-rays", steps=30, seed=1, trials=1)
    base = C.assemble("replica:office0", "replica", ["loop.chunk=5"], ablation="", steps=30, seed=0, trials=1)
    assert passive == dataclasses.replace(base, mapping=dataclasses.replace(base.mapping, active_rays=False))


def test_cli_start_flag_sets_loop_start_and_rejects_bad_values(monkeypatch, capsys):
    import narutojax.commands as commands

    seen = {}
    monkeypatch.setattr(commands, "run_trials", lambda cfg, out, resume=False, progress=True, **kwargs: seen.setdefault("cfg", cfg) and [])
    monkeypatch.setattr(commands, "summary_table", lambda results: "")
    args = _args(["run", "procedural:room", "--start", "1.5,2.0,1.2,90"])
    commands.cmd_run(args)
    assert seen["cfg"].loop.start == (1.5, 2.0, 1.2, 90.0)
    assert C.assemble("procedural:room", overrides=["loop.start=[1.5, 2.0, 1.2]"]).loop.start == (1.5, 2.0, 1.2)
    with pytest.raises(SystemExit):
        _args(["run", "procedural:room", "--start", "1.5,2.0"])
    assert "--start must be x,y,z or x,y,z,yaw_deg" in capsys.readouterr().err


def test_eval_applies_its_overrides_to_the_run_folders_config(tmp_path):
    from narutojax.commands import run_folder_config

    C.save(C.assemble("procedural:room", "debug"), tmp_path / "config.json")
    args = _args(["eval", str(tmp_path), "--set", "loop.eval_points=1234", "--data-root", "/scans"])
    cfg = run_folder_config(args, tmp_path)
    assert cfg.loop.eval_points == 1234 and cfg.scene.data_root == "/scans" and cfg.scene.spec == "procedural:room"
    with pytest.raises(ValueError, match="loop.no_such_field"):
        run_folder_config(_args(["eval", str(tmp_path), "--set", "loop.no_such_field=1"]), tmp_path)


def test_the_demo_preset_and_a_mesh_file_fly_the_efficient_planner_and_the_protocols_the_papers():
    assert C.assemble(None).planning.variant == "efficient"  # make demo
    assert C.assemble("/data/scan.ply").planning.variant == "efficient"  # a user's scan: the demo preset
    for spec, preset in (("replica:office0", None), ("mp3d:gZ6f7yhEvPG", None), (None, "debug"), ("/data/scan.ply", "debug")):
        assert C.assemble(spec, preset).planning.variant == "paper", (spec, preset)
    assert C.assemble(None, overrides=["planning.variant=paper"]).planning.variant == "paper"
