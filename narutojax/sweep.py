"""Sweeps: a job list (scene x trial x variant) run in parallel worker processes, or on Ray.

A job is a plain dict (JSON-able), so the same list runs locally (``run_local``) or on a cluster
(``run_ray``, optional extra ``cluster``). A job whose folder holds its finished metrics (and the same
``job.json``) is skipped on rerun.

Variants (the paper's ablation rows): ``full`` (NARUTO), ``no-active-rays``, ``uncertainty-net``,
``passive`` (mapping along an orbit, no planning), ``passive-active-rays`` and
``passive-lawnmower`` (the lawn-mower scan, no active rays).
"""

from __future__ import annotations

import dataclasses
import json
import os
import traceback
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

VARIANTS = ("full", "no-active-rays", "uncertainty-net", "passive", "passive-active-rays", "passive-lawnmower")


def make_jobs(scenes: list[str], trials: int, variants: list[str], steps: int, root, preset: str = "demo", overrides=()) -> list[dict]:
    """The job list: one dict per (scene, variant, trial) with its output folder under ``root``."""
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise ValueError(f"unknown variant(s) {', '.join(unknown)}; known: {', '.join(VARIANTS)}")
    jobs = []
    for scene in scenes:
        for variant in variants:
            for trial in range(trials):
                folder = Path(root) / scene.replace(":", "_").replace("/", "_") / variant / f"trial_{trial}"
                jobs.append(dict(scene=scene, variant=variant, trial=trial, steps=steps, preset=preset, overrides=list(overrides), out=str(folder)))
    return jobs


def job_config(job: dict):
    """The Config of a job: ``config.assemble`` of its scene, preset, overrides, the variant's
    ablation, steps, seed = trial and one trial; ``passive`` also turns active rays off."""
    from narutojax import config as C

    ablation = job["variant"] if job["variant"] in ("no-active-rays", "uncertainty-net") else ""
    cfg = C.assemble(job["scene"], job["preset"], job["overrides"], ablation=ablation, steps=job["steps"], seed=job["trial"], trials=1)
    if job["variant"] in ("passive", "passive-lawnmower"):
        cfg = dataclasses.replace(cfg, mapping=dataclasses.replace(cfg.mapping, active_rays=False))
    return cfg


def _finished(out: Path, job: dict) -> bool:
    """Whether ``out`` holds the metrics of this very job (same scene, variant, trial, steps,
    preset and overrides: the folder name alone does not say the steps or the overrides). The
    folder itself may have moved: ``out`` is not compared."""
    done, spec = out / "metrics.json", out / "job.json"
    if not (done.is_file() and spec.is_file()):
        return False
    try:
        recorded = json.loads(spec.read_text())
    except json.JSONDecodeError:
        return False
    return {k: v for k, v in recorded.items() if k != "out"} == {k: v for k, v in job.items() if k != "out"}


def finished(job: dict) -> dict | None:
    """The result of a job that has finished (as ``run_job`` would report it when skipping),
    or None. For tables over a sweep still running elsewhere."""
    out = Path(job["out"])
    if not _finished(out, job):
        return None
    return {"job": job, "status": "skipped", "metrics": json.loads((out / "metrics.json").read_text())}


def run_job(job: dict) -> dict:
    """Run one job, unless its folder holds this job's finished metrics (``job.json`` equal to
    ``job`` and a ``metrics.json``); a folder of another job (e.g. other steps) is run again.
    -> {"job", "status": "done" | "skipped" | "failed", "metrics" | "error"}."""
    out = Path(job["out"])
    done = out / "metrics.json"
    result = finished(job)
    if result is not None:
        return result
    done.unlink(missing_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "job.json").write_text(json.dumps(job, indent=1, sort_keys=True))
    try:
        from narutojax import compile_cache

        compile_cache.enable()  # workers and reruns share the compiled loop
        cfg = job_config(job)
        if job["variant"].startswith("passive"):
            from narutojax.passive import run_passive

            trajectory = "lawnmower" if job["variant"] == "passive-lawnmower" else "orbit"
            metrics = run_passive(cfg, trajectory, job["steps"], out, active_rays=job["variant"] == "passive-active-rays")
        else:
            from narutojax.runner import run

            metrics = run(cfg, out, progress=False).metrics
        return {"job": job, "status": "done", "metrics": json.loads(done.read_text()) if done.is_file() else metrics}
    except Exception as err:  # a failed job is reported, the sweep goes on
        return {"job": job, "status": "failed", "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc()}


def _worker_init() -> None:
    # each worker gets one core's worth of XLA threads so parallel jobs do not oversubscribe
    os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")


def run_local(jobs: list[dict], workers: int = 2) -> list[dict]:
    """Run jobs in ``workers`` fresh processes (spawned, so each has its own JAX). -> results in job order."""
    if workers <= 1:
        return [run_job(job) for job in jobs]
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
        return list(pool.map(run_job, jobs))


def run_ray(jobs: list[dict], address: str | None = None) -> list[dict]:
    """Run the same job list on a Ray cluster (``pip install narutojax[cluster]``)."""
    try:
        import ray
    except ImportError:
        raise RuntimeError("run_ray needs Ray: pip install 'narutojax[cluster]' (or use run_local)") from None
    ray.init(address=address, ignore_reinit_error=True)
    remote = ray.remote(run_job)
    return ray.get([remote.remote(job) for job in jobs])
