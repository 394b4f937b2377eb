"""Sweeps on a real local Ray cluster (127.0.0.1): two debug jobs, one worker killed mid-job.

The killed job's worker process dies for real (``os._exit`` right after its step-5 checkpoint),
Ray starts the task again in a new worker, the job resumes from that checkpoint, and both jobs'
metrics and per-step records equal those of the same jobs run without Ray, bit for bit.
Needs the ``cluster`` extra: ``make test-integration`` installs it and runs this file.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

from narutojax import sweep

pytestmark = [pytest.mark.integration, pytest.mark.cluster]

STEPS, KILL_AT = 10, 5  # chunks of 5 steps, a checkpoint after each; map updates at steps 5 and 10
TIMING = ("wall_time_s", "mapping_wall_s", "peak_memory_gb")  # wall clocks and process memory: not comparable across runs


def _jobs(root: Path) -> list[dict]:
    """Two trials (seeds 0, 1) of the full method on the debug preset's scene. -> job dicts."""
    overrides = [f"loop.chunk={KILL_AT}", f"loop.checkpoint_every={KILL_AT}", "loop.eval_points=5000"]
    return sweep.make_jobs(["procedural:room:1"], 2, ["full"], STEPS, root, preset="debug", overrides=overrides)


def _comparable(job: dict) -> dict:
    """A finished job's metrics.json without its timing fields."""
    metrics = json.loads((Path(job["out"]) / "metrics.json").read_text())
    for key in TIMING:
        metrics.pop(key)
    metrics.get("completion_curve", {}).pop("seconds", None)
    return metrics


def _records(job: dict) -> dict:
    with np.load(Path(job["out"]) / "records.npz") as data:
        return {k: data[k] for k in data.files}


def test_ray_sweep_survives_a_killed_worker_bit_for_bit(tmp_path):
    import ray

    plain, on_ray = _jobs(tmp_path / "plain"), _jobs(tmp_path / "ray")
    baseline = sweep.run_local(plain, workers=2)  # the same jobs without Ray, in worker processes
    assert [r["status"] for r in baseline] == ["done", "done"], baseline

    marker = tmp_path / "killed_worker_pid"
    victim = on_ray[0]["out"]

    def dies_once(job: dict) -> dict:
        """run_job, except that the first attempt at the victim job kills its own worker process
        right after the step-KILL_AT checkpoint (Ray pickles this closure by value)."""
        from narutojax import runner
        from narutojax import sweep as worker_sweep

        if job["out"] == victim and not marker.exists():
            save = runner._Checkpoints.save

            def save_then_die(self, step, state, records):
                save(self, step, state, records)
                if step == KILL_AT:
                    marker.write_text(str(os.getpid()))
                    os._exit(1)  # a real death: no exception, no cleanup, Ray sees the worker crash

            runner._Checkpoints.save = save_then_die
        return worker_sweep.run_job(job)

    assert sweep.init_ray("local", num_cpus=2)
    try:
        assert {node["NodeManagerAddress"] for node in ray.nodes()} == {"127.0.0.1"}
        # the timeout only guards against a hang: with two other runs on the 2-core machine the two jobs
        # took longer than 240 s
        results = sweep.run_ray(on_ray, fn=dies_once, retries=2, timeout_s=480)
        assert [r["status"] for r in results] == ["done", "done"], [r.get("error") for r in results]
        # the victim died once after its checkpoint and the retry continued from it
        killed = int(marker.read_text())
        first, second = sweep.attempts(on_ray[0])
        assert first["pid"] == killed and first["resumed_from_step"] is None
        assert second["pid"] != killed and second["resumed_from_step"] == KILL_AT
        assert results[0]["resumed_from_step"] == KILL_AT
        assert [a["resumed_from_step"] for a in sweep.attempts(on_ray[1])] == [None]
        # finished jobs are skipped on a rerun on the same cluster
        again = sweep.run_ray(on_ray, timeout_s=120)
        assert [r["status"] for r in again] == ["skipped", "skipped"]
    finally:
        ray.shutdown()
    assert not ray.is_initialized()
    for ours, theirs in zip(on_ray, plain):
        assert _comparable(ours) == _comparable(theirs), ours["out"]  # JSON floats round-trip: equal means bit-identical
        a, b = _records(ours), _records(theirs)
        assert a.keys() == b.keys()
        for key in a:
            np.testing.assert_array_equal(a[key], b[key], err_msg=f"{ours['out']}: records[{key!r}]")
