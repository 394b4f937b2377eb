"""The sweep runner: job lists, job configs, skipping finished jobs, failures, Ray absent."""

from __future__ import annotations

import json

import pytest

from narutojax import sweep


def test_job_list_is_scene_by_variant_by_trial(tmp_path):
    jobs = sweep.make_jobs(["procedural:room", "procedural:office"], 2, ["full", "passive"], 50, tmp_path, overrides=["loop.chunk=5"])
    assert len(jobs) == 8
    assert len({j["out"] for j in jobs}) == 8
    assert jobs[0]["out"] == str(tmp_path / "procedural_room" / "full" / "trial_0")
    assert [j["trial"] for j in jobs[:2]] == [0, 1]
    with pytest.raises(ValueError, match="unknown variant.*nope"):
        sweep.make_jobs(["procedural:room"], 1, ["full", "nope"], 10, tmp_path)


def test_job_config_sets_scene_steps_seed_and_ablation(tmp_path):
    jobs = sweep.make_jobs(["procedural:office"], 2, ["uncertainty-net", "passive", "no-active-rays"], 30, tmp_path, preset="debug", overrides=["loop.chunk=5"])
    net, passive, no_active = (sweep.job_config(j) for j in (jobs[1], jobs[2], jobs[4]))
    assert net.scene.spec == "procedural:office" and net.loop.steps == 30 and net.loop.seed == 1 and net.loop.chunk == 5
    assert net.mapping.uncertainty == "net" and net.loop.ablation == "uncertainty-net"
    assert not passive.mapping.active_rays and passive.loop.seed == 0
    assert not no_active.mapping.active_rays and no_active.loop.ablation == "no-active-rays"


def _fake_runner(monkeypatch, calls):
    from narutojax import runner

    class Result:
        def __init__(self, metrics):
            self.metrics = metrics

    def fake_run(cfg, out, resume=False, progress=True):
        calls.append((cfg.loop.steps, cfg.loop.seed))
        (out / "metrics.json").write_text(json.dumps({"completion_ratio": 50.0 + cfg.loop.steps}))
        return Result({"completion_ratio": 50.0 + cfg.loop.steps})

    monkeypatch.setattr(runner, "run", fake_run)


def test_finished_jobs_are_skipped_and_changed_jobs_rerun(tmp_path, monkeypatch):
    calls = []
    _fake_runner(monkeypatch, calls)
    jobs = sweep.make_jobs(["procedural:room"], 2, ["full"], 10, tmp_path, preset="debug")
    first = sweep.run_local(jobs, workers=1)
    assert [r["status"] for r in first] == ["done", "done"] and calls == [(10, 0), (10, 1)]
    assert sweep.finished(jobs[1])["metrics"]["completion_ratio"] == 60.0
    again = sweep.run_local(jobs, workers=1)
    assert [r["status"] for r in again] == ["skipped", "skipped"] and len(calls) == 2
    assert again[1]["metrics"]["completion_ratio"] == 60.0
    # same folders, other steps: the old metrics must not be reused
    longer = sweep.make_jobs(["procedural:room"], 2, ["full"], 20, tmp_path, preset="debug")
    assert sweep.finished(longer[0]) is None
    results = sweep.run_local(longer, workers=1)
    assert [r["status"] for r in results] == ["done", "done"] and calls[2:] == [(20, 0), (20, 1)]
    assert results[0]["metrics"]["completion_ratio"] == 70.0
    # a moved sweep folder is still finished
    moved = tmp_path / "moved"
    (tmp_path / "procedural_room").rename(moved)
    relocated = [dict(job, out=job["out"].replace(str(tmp_path / "procedural_room"), str(moved))) for job in longer]
    assert sweep.finished(relocated[0])["metrics"]["completion_ratio"] == 70.0
    moved.rename(tmp_path / "procedural_room")
    # a metrics file without its job description (an interrupted or foreign folder) is rerun
    (tmp_path / "procedural_room" / "full" / "trial_0" / "job.json").unlink()
    assert sweep.run_job(longer[0])["status"] == "done" and len(calls) == 5


def test_an_unfinished_job_resumes_and_another_jobs_checkpoints_go(tmp_path, monkeypatch):
    from narutojax import config as C
    from narutojax import runner

    resumed = []

    def fake_run(cfg, out, resume=False, progress=True):
        resumed.append(resume)
        (out / "metrics.json").write_text(json.dumps({"completion_ratio": 1.0}))
        return type("Result", (), {"metrics": {"completion_ratio": 1.0}})()

    monkeypatch.setattr(runner, "run", fake_run)
    monkeypatch.setattr(runner, "latest_checkpoint", lambda out: 10 if (out / "checkpoints").is_dir() else None)
    job = sweep.make_jobs(["procedural:room"], 1, ["full"], 20, tmp_path, preset="debug")[0]
    out = tmp_path / "procedural_room" / "full" / "trial_0"
    (out / "checkpoints").mkdir(parents=True)  # what a worker killed after its step-10 checkpoint leaves
    (out / "job.json").write_text(json.dumps(job))
    C.save(C.apply_ablation(sweep.job_config(job)), out / "config.json")
    assert sweep.resume_step(job) == 10
    result = sweep.run_job(job)
    assert result["status"] == "done" and result["resumed_from_step"] == 10 and resumed == [True]
    assert [a["resumed_from_step"] for a in sweep.attempts(job)] == [10]
    # the same folder, another job (more steps): the old checkpoints are removed, it starts from scratch
    (out / "metrics.json").unlink()
    longer = dict(job, steps=30)
    assert sweep.resume_step(longer) is None
    result = sweep.run_job(longer)
    assert result["resumed_from_step"] is None and resumed == [True, False] and not (out / "checkpoints").exists()
    assert [a["resumed_from_step"] for a in sweep.attempts(longer)] == [None]
    # passive jobs keep no checkpoints: never resumed
    assert sweep.resume_step(dict(job, variant="passive")) is None


def test_a_failed_job_is_reported_and_the_sweep_goes_on(tmp_path, monkeypatch):
    calls = []
    _fake_runner(monkeypatch, calls)
    bad = sweep.make_jobs(["procedural:room"], 1, ["full"], 10, tmp_path / "bad", preset="debug", overrides=["loop.nosuchfield=1"])
    good = sweep.make_jobs(["procedural:room"], 1, ["full"], 10, tmp_path / "good", preset="debug")
    results = sweep.run_local(bad + good, workers=1)
    assert results[0]["status"] == "failed" and "nosuchfield" in results[0]["error"]
    assert results[1]["status"] == "done" and calls == [(10, 0)]


def test_ray_missing_is_a_clear_message(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def no_ray(name, *args, **kwargs):
        if name == "ray":
            raise ImportError("No module named 'ray'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_ray)
    with pytest.raises(RuntimeError, match=r"pip install 'narutojax\[cluster\]'"):
        sweep.run_ray([])
