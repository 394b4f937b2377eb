"""The host loop around the jitted active loop: chunks, progress, checkpoints, outputs.

``run(config)`` is the Python API behind ``narutojax run`` and ``make demo``. It owns all I/O:
a tqdm progress bar, orbax checkpoints every ``loop.checkpoint_every`` steps, on Ctrl-C and at the
end, exact resume from a run folder, mesh snapshots, and (through ``run_finish.finish``) the run's files:
config.json, mesh.ply, uncertainty.npz, trajectory.txt (TUM), trajectory.png, curves.png, slices.png,
metrics.json and timing.json; trajectory_est.txt (the agent's poses: commanded or tracked, as
trajectory.txt) and trajectory_gt.txt (the true poses) beside them.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from narutojax import config as C
from narutojax import scenes
from narutojax.eval.snapshots import save_snapshot_mesh
from narutojax.ground_truth import backface_share, given_start_pose, gt_collisions, outside_poses, start_pose  # noqa: F401  (re-exported)
from narutojax.loop import loop_knobs, make_loop
from narutojax.mapping.frame import MISS_DEPTH
from narutojax.mapping.mapper import check_finite
from narutojax.planning.protocol import ACTION_NAMES, action_name  # noqa: F401  (ACTION_NAMES re-exported)
from narutojax.provenance import warn_kernel_fallback
from narutojax.run_finish import finish
from narutojax.run_parts import RunParts, frame_source, with_refined_keyframes
from narutojax.scenes import orient
from narutojax.stop_rule import SurfaceProgress


@dataclass(frozen=True)
class RunResult:
    """What a run leaves: its folder, metrics, timing and the per-step records (host arrays)."""

    out_dir: Path | None
    metrics: dict
    timing: dict
    poses: np.ndarray  # (T + 1, 4, 4) start pose then one per step, as the agent believes them (commanded, or tracked)
    records: dict  # name -> (T, ...) arrays of the StepRecord fields
    gt_poses: np.ndarray | None = None  # (T + 1, 4, 4) the true poses (equal to ``poses`` without tracking and actuation noise)


def chunk_length(steps: int, chunk: int) -> int:
    """The largest divisor of ``steps`` not above ``chunk`` (every chunk has one compiled shape)."""
    chunk = max(1, min(chunk, steps))
    while steps % chunk:
        chunk -= 1
    return chunk


def _records_to_host(records) -> dict:
    return {f.name: np.asarray(getattr(records, f.name)) for f in dataclasses.fields(records)}


def _concat_records(parts: list[dict]) -> dict:
    if not parts:
        return {}
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


class _Checkpoints:
    """Orbax checkpoints of the LoopState plus the host-side records, in ``<run>/checkpoints``."""

    def __init__(self, out_dir: Path):
        import orbax.checkpoint as ocp

        self.ocp = ocp
        self.dir = (out_dir / "checkpoints").resolve()
        self.manager = ocp.CheckpointManager(self.dir, options=ocp.CheckpointManagerOptions(max_to_keep=2))

    def save(self, step: int, state, records: dict) -> None:
        if self.manager.latest_step() == step:
            return
        self.manager.save(step, args=self.ocp.args.StandardSave(state))
        self.manager.wait_until_finished()
        np.savez(self.dir / f"records_{step}.npz", **records)

    def latest(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, step: int, template):
        state = self.manager.restore(step, args=self.ocp.args.StandardRestore(template))
        # orbax hands back arrays committed to a device: jit would lower them with sharding annotations,
        # another program than the uninterrupted run's (a second compile, and no promise of the same
        # numerics). Uncommitted, a resumed run reuses the very program (and compile-cache entry) of the live state.
        state = jax.tree.map(lambda leaf: jnp.asarray(np.asarray(leaf)), state)
        with np.load(self.dir / f"records_{step}.npz") as data:
            records = {k: data[k] for k in data.files}
        return state, records


def latest_checkpoint(out_dir) -> int | None:
    """The step of the latest checkpoint in the run folder ``out_dir`` (what ``run(..., resume=True)``
    would continue from), or None when it holds none."""
    folder = Path(out_dir) / "checkpoints"
    if not folder.is_dir():
        return None
    return _Checkpoints(Path(out_dir)).latest()


def _snapshot(loop, state, mapping_cfg, scene, voxel: float, n_points: int, seed: int):
    """A coarse mesh of the current map and its completion ratio against the GT (uncropped); mapping_cfg:
    the run's (a cached loop's own config may hold other traced values). -> (mesh, ratio, seconds)."""
    from narutojax.eval.snapshots import snapshot

    return snapshot(loop.mapper.field, state.mapper.params, loop.mapper.bound, mapping_cfg, scene, n_points, seed, voxel)


_LOOPS: dict = {}


# loop settings the host loop reads but the compiled loop does not (a run differing only in them reuses it);
# the fixed values they take in the cache key (each inside its field's range)
_HOST_ONLY_LOOP_FIELDS = dict(
    seed=0, trials=1, start=(), checkpoint_every=0, snapshot_every=0, eval_points=1, stop_when_done=False,
    done_sigma2=1.0, done_window=1, done_growth=0.0, done_cells=0, start_clearance=0.0, start_hit_ratio=0.0,
)


def _cached_loop(config: C.Config, planner_factory):
    """The compiled loop of a config, reused across runs that differ only in host-side loop settings
    (the seed enters the jitted code as data; start, checkpoints, snapshots, evaluation points and the
    early stop are the host loop's) or in traced fields (``config.TRACED_FIELDS``, data in
    ``LoopState.knobs``), so a rerun, a resume, another trial or a sweep over a loss weight does not
    recompile. The loop's own ``config`` is the first such config's: the run passes its knobs and
    reads its host-side values from its own config."""
    from narutojax.sim.simulator import scene_simulator

    key = (C.untraced(dataclasses.replace(config, loop=dataclasses.replace(config.loop, **_HOST_ONLY_LOOP_FIELDS))), planner_factory)
    if key not in _LOOPS:
        if len(_LOOPS) >= 2:
            old = _LOOPS.pop(next(iter(_LOOPS)))
            getattr(old.host, "close", lambda: None)()
        _LOOPS[key] = make_loop(config, scene_simulator(config, scenes.load(config.scene.spec, config.scene)), planner_factory)
    return _LOOPS[key]  # sensor noise comes from the loop's keys, so nothing on the host depends on the seed


def _start_state(loop, config: C.Config, resume_from, first_pose):
    """The state a run starts from: the latest checkpoint of ``resume_from`` (a ``_Checkpoints``; None
    or empty: a new run), with its records and snapshots so far, else the first frame's map.
    -> (LoopState, [records] or [], snapshots {"steps", "ratio"})."""
    key = jax.random.PRNGKey(config.loop.seed)
    snapshots = {"steps": [], "ratio": []}
    if resume_from is not None and resume_from.latest() is not None:
        state, records = resume_from.restore(resume_from.latest(), loop.state_template(key, jnp.asarray(first_pose)))
        saved = resume_from.dir / "snapshots.json"
        return state, [records], json.loads(saved.read_text()) if saved.is_file() else snapshots
    state, first_metrics = loop.init(key, jnp.asarray(first_pose), loop_knobs(config))
    check_finite(first_metrics, 0)
    return state, [], snapshots


def _save_checkpoint(ckpt, done: int, state, parts: list, snapshots: dict) -> None:
    """A checkpoint of the state and records after step ``done``, with the snapshots so far."""
    ckpt.save(done, state, _concat_records(parts))
    (ckpt.dir / "snapshots.json").write_text(json.dumps(snapshots))


def _check_resume(config: C.Config, out: Path | None) -> None:
    """--resume: the folder must hold an earlier run's config.json, equal to ``config``."""
    if out is None or not (out / "config.json").is_file():
        raise FileNotFoundError(f"--resume: {out} holds no config.json of an earlier run")
    if C.load(out / "config.json") != config:
        raise ValueError(f"--resume: the config in {out / 'config.json'} differs from the one given; resume with the saved one")


def _bar_postfix(loop, state, host: dict) -> dict:
    """The progress bar's counters after a chunk: keyframes, uncertainty, last action, refusals and,
    for a planner with a ``summary`` hook, plans without a goal and look-arounds (an idle planner)."""
    postfix = dict(kf=int(state.mapper.keyframes.count), unc=f"{float(host['uncertainty_sum'][-1]):.3g}", act=action_name(host["action"][-1]), refused=int(state.gt_refusals))
    summary = getattr(loop.planner, "summary", None)
    if summary is not None:
        counts = summary(state.planner)
        postfix.update(nogoal=counts.get("no_goal_plans", 0), look=counts.get("look_arounds", 0))
    return postfix


def _take_snapshot(loop, state, config: C.Config, scene, out: Path, done: int, snapshots: dict) -> None:
    """A completion snapshot at step ``done``: its mesh under ``out/snapshots``, its ratio and time in ``snapshots``."""
    mesh, ratio, seconds = _snapshot(loop, state, config.mapping, scene, 0.05, config.loop.eval_points, config.loop.seed)
    snapshots.setdefault("seconds", []).append(seconds)
    save_snapshot_mesh(mesh, out, done)
    snapshots["steps"].append(done)
    snapshots["ratio"].append(ratio)


def _done_message(config: C.Config, progress_rule, done: int) -> str:
    """What the progress bar says when the done rule first holds (``narutojax.stop_rule``)."""
    then = "stopping" if config.loop.stop_when_done else "going on: the budget is --steps (loop.stop_when_done=true stops here)"
    return (f"narutojax: done at step {done} of {config.loop.steps}: the observed surface gained {progress_rule.new_cells()} cells of 20 cm "
            f"({100 * progress_rule.growth():.2f} %) in the last {config.loop.done_window} steps (loop.done_cells {config.loop.done_cells}, "
            f"loop.done_growth {100 * config.loop.done_growth:g} %); {then}")


def _save_goals(out: Path | None, goals: list) -> None:
    """goals.npz: the planner's goal sample after each chunk (step, then one stacked array per key), for the viewer."""
    if out is not None and goals and goals[0][1] is not None:  # a planner without the sample writes none
        np.savez(out / "goals.npz", step=np.array([g[0] for g in goals]), **{k: np.stack([g[1][k] for g in goals]) for k in goals[0][1]})


def _assemble(config: C.Config, out: Path | None, planner_factory, parts: RunParts | None):
    """A run's loop (the cached one of an active run; ``parts``: built on its simulator and planner),
    its simulator's GT oracle (``ground_truth``, None without one), GT scene (None: a recording) and
    start pose; writes config.json. -> (loop, ground_truth, scene, first_pose (4, 4))."""
    if parts is not None and planner_factory is not None:
        raise ValueError("run: give the planner factory in parts (RunParts.planner_factory), not beside it")
    loop = _cached_loop(config, planner_factory) if parts is None else make_loop(config, parts.simulator, parts.planner_factory)
    ground_truth = getattr(loop.host, "ground_truth", None)
    scene = ground_truth.scene if parts is None else parts.scene
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        C.save(config, out / "config.json", derived=orient.scene_record(scene) if parts is None or parts.derived is None else parts.derived)
    given = None if parts is None else parts.first_pose
    if given is None and ground_truth is None:
        raise ValueError(f"run: the simulator {type(loop.host).__name__} has no ground_truth oracle to sample a start from: give RunParts(first_pose=...)")
    first_pose = start_pose(ground_truth, config.loop.seed, config.loop, config.planning.agent_radius) if given is None else np.asarray(given, np.float32)
    return loop, ground_truth, scene, first_pose


def run(config: C.Config, out_dir=None, resume: bool = False, progress: bool = True, stop_after: int | None = None, planner_factory=None, viewer=None, parts: RunParts | None = None) -> RunResult:
    """Run NARUTO active reconstruction with ``config``; with ``parts``, any mode (a passive scan, a
    recorded sequence: ``run_parts``), through the same loop step.

    out_dir: run folder (None: nothing is written, no checkpoints); resume: continue from the
    latest checkpoint in ``out_dir`` (its config.json must match); stop_after: stop (with a
    checkpoint) once this many steps are done, as an interruption would; planner_factory: a
    planner variant for ``make_loop`` (None: the NARUTO planner; with ``parts``, give it there);
    viewer: a live viewer (``viz.viewer.LiveViewer``: begin, update after each chunk, end), its host
    time timed into timing.json ``viewer_s`` and ``viewer_share`` (of the wall time). -> RunResult.
    """
    from tqdm import tqdm

    wall_start = time.perf_counter()
    config = C.apply_ablation(config)
    out = Path(out_dir) if out_dir is not None else None
    if resume:
        _check_resume(config, out)
    steps = config.loop.steps
    if steps < 1:
        raise ValueError(f"loop.steps must be >= 1, got {steps}")
    warn_kernel_fallback(config.mapping.encoding_backend)
    loop, ground_truth, scene, first_pose = _assemble(config, out, planner_factory, parts)
    timer_marks = {name: len(times) for name, times in getattr(loop.host, "seconds", {}).items()}  # a reused loop's timers hold earlier runs
    chunk = chunk_length(steps, config.loop.chunk)
    ckpt = _Checkpoints(out) if out is not None else None
    compile_start = time.perf_counter()
    state, chunks, snapshots = _start_state(loop, config, ckpt if resume else None, first_pose)
    init_seconds = time.perf_counter() - compile_start
    goals, goals_hook = [], getattr(loop.planner, "goal_sample", None)  # (step, the planner's goal sample) after each chunk run here: goals.npz
    viewer_seconds = _timed(viewer, "begin", out, first_pose, config)
    done = int(state.step) - 1
    progress_rule = SurfaceProgress(frame_source(loop.host), config, loop.mapper.bound, first_pose, MISS_DEPTH if config.mapping.miss_free_space else 0.0)
    if chunks:  # resumed: the steps done so far
        viewer_seconds += _timed(viewer, "update", done, chunks[0], state)
        progress_rule.add(chunks[0], 1)
    bar = tqdm(total=steps, initial=done, disable=not progress, unit="step", dynamic_ncols=True)
    loop_seconds = compile_seconds = 0.0
    interrupted = False
    stopped = None  # {"step", "max_target_sigma2"} when loop.stop_when_done ended the run early
    try:
        while done < steps:
            if stop_after is not None and done >= stop_after:
                interrupted = True
                break
            run_chunk, seconds = compiled_chunk(loop, state, chunk)
            compile_seconds += seconds
            t0 = time.perf_counter()
            state, records = run_chunk(state)
            host = _records_to_host(records)
            loop_seconds += time.perf_counter() - t0
            chunks.append(host)
            done += chunk
            if not np.all(host["finite"]):
                bad = int(np.nonzero(~host["finite"])[0][0]) + done - chunk + 1
                raise FloatingPointError(f"map update at step {bad} produced a non-finite loss or parameter")
            bar.set_postfix(**_bar_postfix(loop, state, host))
            bar.update(chunk)
            every = config.loop.snapshot_every
            if out is not None and every and done % every < chunk and scene is not None:
                _take_snapshot(loop, state, config, scene, out, done, snapshots)
            sample = goals_hook(state.planner) if goals_hook is not None else None
            goals.append((done, sample))
            viewer_seconds += _timed(viewer, "update", done, host, state, sample)
            if ckpt is not None and config.loop.checkpoint_every and done % config.loop.checkpoint_every < chunk and done < steps:
                _save_checkpoint(ckpt, done, state, chunks, snapshots)
            stalled_before = progress_rule.stalled_at
            surface_done = progress_rule.add(host, done - chunk + 1)
            if surface_done and stalled_before is None and done < steps:
                bar.write(_done_message(config, progress_rule, done))
            if config.loop.stop_when_done and done < steps:
                stopped = _stop_reason(loop, state, config, done, surface_done, progress_rule)
                if stopped is not None:
                    if stopped["rule"] == "targets":
                        bar.write(f"narutojax: stopping at step {done} of {steps}: no target left above sigma^2 {config.loop.done_sigma2} (largest {stopped['max_target_sigma2']:.4g}; loop.stop_when_done)")
                    break
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        bar.close()
        if ckpt is not None and chunks and (interrupted or done >= steps or stopped is not None):
            _save_checkpoint(ckpt, done, state, chunks, snapshots)
    records = _concat_records(chunks)
    poses, gt_poses = run_poses(first_pose, records)
    if config.mapping.bundle_adjust:  # the keyframes' poses as the last update left them
        stored = int(state.mapper.keyframes.count)
        poses = with_refined_keyframes(poses, np.asarray(state.mapper.keyframes.poses[:stored]), config.mapping.keyframe_every)
    if interrupted:
        return RunResult(out, {"steps_done": done, "interrupted": True}, {}, poses, records, gt_poses)
    metrics, timing = finish(loop, config, state, scene, ground_truth, poses, records, snapshots, out, wall_start, init_seconds, loop_seconds, stopped, compile_seconds, gt_poses, progress_rule, parts, timer_marks)
    _save_goals(out, goals)
    if viewer is not None:
        viewer_seconds += _timed(viewer, "end", out)
        timing.update(viewer_s=viewer_seconds, viewer_share=viewer_seconds / (time.perf_counter() - wall_start))
        if out is not None:
            from narutojax.eval.report import to_json_ready

            (out / "timing.json").write_text(json.dumps(to_json_ready(timing), indent=2) + "\n")
    return RunResult(out, metrics, timing, poses, records, gt_poses)


def _stop_reason(loop, state, config, done: int, surface_done: bool, progress_rule) -> dict | None:
    """Why ``loop.stop_when_done`` ends the run after step ``done``, or None: the observed surface
    stopped growing ({"rule": "surface", "growth"}) or the planner has no target above
    ``loop.done_sigma2`` ({"rule": "targets", "max_target_sigma2"}; a planner with ``targets_left``)."""
    if surface_done:
        return {"step": done, "rule": "surface", "growth": progress_rule.growth(), "new_cells": progress_rule.new_cells(), "window": config.loop.done_window}
    left = getattr(loop.planner, "targets_left", None)
    if left is not None:
        value = left(state.planner, state.volumes)
        if value < config.loop.done_sigma2:
            return {"step": done, "rule": "targets", "max_target_sigma2": value}
    return None


def run_poses(first_pose: np.ndarray, records: dict) -> tuple[np.ndarray, np.ndarray]:
    """The run's poses (T + 1, 4, 4) from its step records: the agent's estimates (the known start, then
    each executed pose as tracked by the step that took frames there, the last one as commanded) and
    the true ones. Without tracking the estimates are the commanded poses."""
    if not records:
        return first_pose[None], first_pose[None]
    est = np.concatenate([first_pose[None], records["tracked_pose"][1:], records["pose"][-1:]])
    return est, np.concatenate([first_pose[None], records["gt_pose"]])


def _timed(viewer, method: str, *args) -> float:
    """Call ``viewer.<method>(*args)`` (nothing without a viewer). -> its host seconds."""
    if viewer is None:
        return 0.0
    t0 = time.perf_counter()
    getattr(viewer, method)(*args)
    return time.perf_counter() - t0


def compiled_chunk(loop, state, n_steps: int):
    """The loop's chunk of ``n_steps`` compiled ahead of time (once per loop and chunk size, kept in
    ``loop.compiled_chunks``), so the compile is timed apart from the steps.
    -> (callable LoopState -> (LoopState, records), compile seconds (0 when reused))."""
    if n_steps in loop.compiled_chunks:
        return loop.compiled_chunks[n_steps], 0.0
    t0 = time.perf_counter()
    compiled = loop.run_chunk.lower(state, n_steps).compile()
    loop.compiled_chunks[n_steps] = compiled
    return compiled, time.perf_counter() - t0
