"""Sweeps: a job list (scene x trial x variant) run in parallel worker processes, or on Ray.

A job is a plain dict (JSON-able), so the same list runs locally (``run_local``) or on a cluster
(``run_ray``, optional extra ``cluster``). A job whose folder holds its finished metrics (and the same
``job.json``) is skipped on rerun; an active job that stopped part way (a killed worker, a lost node,
Ctrl-C) continues from its latest checkpoint (``runner.run(..., resume=True)``), so its result equals
an uninterrupted run's. Each start is appended to the folder's ``attempts.json``.

Variants (the paper's ablation rows): ``full`` (NARUTO), ``no-active-rays``, ``uncertainty-net``,
``passive`` (mapping along an orbit, no planning), ``passive-active-rays`` and
``passive-lawnmower`` (the lawn-mower scan, no active rays).
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import socket
import time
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


def _same_job(out: Path, job: dict) -> bool:
    """Whether ``out/job.json`` describes this very job (same scene, variant, trial, steps, preset and
    overrides: the folder name alone does not say the steps or the overrides). The folder itself may
    have moved: ``out`` is not compared."""
    spec = out / "job.json"
    if not spec.is_file():
        return False
    try:
        recorded = json.loads(spec.read_text())
    except json.JSONDecodeError:
        return False
    return {k: v for k, v in recorded.items() if k != "out"} == {k: v for k, v in job.items() if k != "out"}


def _finished(out: Path, job: dict) -> bool:
    """Whether ``out`` holds the metrics of this very job (``_same_job`` and a ``metrics.json``)."""
    return (out / "metrics.json").is_file() and _same_job(out, job)


def resume_step(job: dict) -> int | None:
    """The checkpoint step an unfinished active job continues from: its folder holds this job's
    ``job.json``, the same ``config.json`` and a checkpoint. None: the job starts from scratch
    (passive jobs always do; they keep no checkpoints)."""
    out = Path(job["out"])
    if job["variant"].startswith("passive") or not _same_job(out, job) or not (out / "config.json").is_file():
        return None
    from narutojax import config as C
    from narutojax.runner import latest_checkpoint

    try:
        if C.load(out / "config.json") != C.apply_ablation(job_config(job)):
            return None
    except Exception:  # an unreadable or older config.json: start again
        return None
    return latest_checkpoint(out)


def attempts(job: dict) -> list[dict]:
    """The starts of a job recorded in its ``attempts.json``: [{"pid", "host", "time",
    "resumed_from_step": int | None}], oldest first ([] when none)."""
    path = Path(job["out"]) / "attempts.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError):
        return []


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
    step = resume_step(job)
    history = attempts(job) if _same_job(out, job) else []
    done.unlink(missing_ok=True)
    if step is None:  # another job's checkpoints (or a stale config) must not be continued
        shutil.rmtree(out / "checkpoints", ignore_errors=True)
    out.mkdir(parents=True, exist_ok=True)
    (out / "job.json").write_text(json.dumps(job, indent=1, sort_keys=True))
    history.append({"pid": os.getpid(), "host": socket.gethostname(), "time": time.strftime("%Y-%m-%dT%H:%M:%S"), "resumed_from_step": step})
    (out / "attempts.json").write_text(json.dumps(history, indent=1))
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

            metrics = run(cfg, out, resume=step is not None, progress=False).metrics
        return {"job": job, "status": "done", "metrics": json.loads(done.read_text()) if done.is_file() else metrics, "resumed_from_step": step}
    except Exception as err:  # a failed job is reported, the sweep goes on
        return {"job": job, "status": "failed", "error": f"{type(err).__name__}: {err}", "traceback": traceback.format_exc(), "resumed_from_step": step}


WORKER_XLA_FLAGS = "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"
RAY_RETRIES = 3  # restarts of a job whose worker died (Ray task max_retries); each resumes from the checkpoint


def _worker_init() -> None:
    """Each worker gets one core's worth of XLA threads so parallel jobs do not oversubscribe
    (an XLA_FLAGS already set is kept); the same in local and Ray workers, so results agree."""
    os.environ.setdefault("XLA_FLAGS", WORKER_XLA_FLAGS)


def run_local(jobs: list[dict], workers: int = 2) -> list[dict]:
    """Run jobs in ``workers`` fresh processes (spawned, so each has its own JAX). -> results in job order."""
    if workers <= 1:
        return [run_job(job) for job in jobs]
    with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
        return list(pool.map(run_job, jobs))


def _import_ray():
    try:
        import ray
    except ImportError:
        raise RuntimeError("run_ray / --ray needs Ray: pip install 'narutojax[cluster]' (or use run_local / leave --ray out)") from None
    return ray


def init_ray(address: str = "local", num_cpus: int | None = None) -> bool:
    """Connect this process to Ray. ``address="local"`` starts a private one-machine cluster bound to
    127.0.0.1 with ``num_cpus`` CPUs (default 1: jobs one at a time) and no dashboard; any other
    address (``host:port``, ``ray://host:port``, ``auto``) joins that running cluster, whose nodes
    must have narutojax installed and see the job folders (a shared file system). Already
    connected: nothing happens. -> whether this call connected (then ``ray.shutdown()`` is yours)."""
    ray = _import_ray()
    if ray.is_initialized():
        return False
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--ray: expected 'local' or a cluster address (host:port, ray://host:port, auto), got {address!r}")
    if address != "local":
        ray.init(address=address, logging_level="warning")
        return True
    cpus = 1 if num_cpus is None else int(num_cpus)
    if cpus < 1:
        raise ValueError(f"init_ray: num_cpus must be >= 1, got {num_cpus!r}")
    _init_loopback(ray, cpus)
    node = ray.nodes()[0]["NodeManagerAddress"]
    if node != "127.0.0.1":
        ray.shutdown()
        raise RuntimeError(f"--ray local: the local Ray cluster came up on {node}, not 127.0.0.1 (Ray {ray.__version__}); start one yourself and pass its address")
    return True


# On Linux Ray turns 127.0.0.1 into the machine's reachable address unless this is "0" (its switch for
# one-machine clusters); the processes the local cluster spawns read it from their environment.
_RAY_LOOPBACK_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"


def _init_loopback(ray, cpus: int) -> None:
    """``ray.init`` of a new one-machine cluster with every process bound to 127.0.0.1."""
    try:
        from ray._private import ray_constants
    except ImportError:  # another Ray layout: init_ray checks the address it got
        ray_constants = None
    saved_env, saved_flag = os.environ.get(_RAY_LOOPBACK_ENV), getattr(ray_constants, "ENABLE_RAY_CLUSTER", None)
    os.environ[_RAY_LOOPBACK_ENV] = "0"
    if saved_flag is not None:
        ray_constants.ENABLE_RAY_CLUSTER = False  # this process read the variable when it imported ray
    try:
        ray.init(address="local", num_cpus=cpus, include_dashboard=False, _node_ip_address="127.0.0.1", logging_level="warning")
    finally:
        if saved_env is None:
            os.environ.pop(_RAY_LOOPBACK_ENV, None)
        else:
            os.environ[_RAY_LOOPBACK_ENV] = saved_env
        if saved_flag is not None:
            ray_constants.ENABLE_RAY_CLUSTER = saved_flag


def _ray_task(fn, job: dict) -> dict:
    """What one Ray task runs: the worker's XLA threads as ``run_local``'s, then ``fn(job)``."""
    _worker_init()
    return fn(job)


def run_ray(jobs: list[dict], address: str | None = None, num_cpus: int | None = None, retries: int = RAY_RETRIES, fn=None, timeout_s: float | None = None) -> list[dict]:
    """Run the same job list on Ray (``pip install 'narutojax[cluster]'``), one CPU per job.

    address: ``init_ray``'s (None: ``"local"``), used only when this process is not connected yet
    (a cluster this call started is shut down at the end); num_cpus: the local cluster's CPUs;
    retries: how often a job whose worker process died is started again (Ray ``max_retries``;
    it resumes from the job's checkpoint, so the result is the uninterrupted one); fn: the function
    run per job (default ``run_job``; a wrapper takes and returns the same dicts); timeout_s: a bound
    on the whole list (jobs still running then are cancelled). A job that still fails, or did not
    finish in time, is reported as ``"failed"``. -> results in job order, as ``run_local``.
    """
    ray = _import_ray()
    started = init_ray("local" if address is None else address, num_cpus)
    try:
        task = ray.remote(_ray_task).options(num_cpus=1, max_retries=int(retries), retry_exceptions=False)
        refs = [task.remote(fn or run_job, job) for job in jobs]
        deadline = None if timeout_s is None else time.monotonic() + float(timeout_s)
        results = []
        for job, ref in zip(jobs, refs):
            try:
                results.append(ray.get(ref, timeout=None if deadline is None else max(0.0, deadline - time.monotonic())))
            except ray.exceptions.GetTimeoutError:
                ray.cancel(ref, force=True)
                results.append({"job": job, "status": "failed", "error": f"not finished within run_ray's timeout_s={timeout_s}"})
            except ray.exceptions.RayError as err:  # the worker died more often than retries allow, or the node went
                results.append({"job": job, "status": "failed", "error": f"{type(err).__name__}: {err}"})
        return results
    finally:
        if started:
            ray.shutdown()
