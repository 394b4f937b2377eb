"""The module rows of a finished run's timing.json (the paper's runtime figure): simulator and GT
check medians from the host loop's timers, and the jitted modules (map update, tracking, volume
refresh, the planner's own rows) timed on the run's final state."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.mapping.frame import Frame
from narutojax.timing import median_ms


def module_timing(loop, state, since: dict | None = None) -> dict:
    """Median milliseconds per module, like the paper's runtime figure. loop: the run's ``make_loop``
    loop; state: its final LoopState; since: {timer: entries} the simulator's timers held before the
    run (a reused loop's earlier runs; None: none) -> {row name: ms (or a frame count)}.

    Simulator and GT collision checks are timed in the host callbacks during the run; the
    jitted modules are timed on the run's final state after compile (medians of 3 calls), since
    inside one compiled scan step they cannot be timed separately. The planner's rows come from its
    optional ``timing(state, volumes, pose)`` hook (``planning.protocol``); none without it.
    """
    since = since or {}
    host = {name: times[since.get(name, 0) :] for name, times in getattr(loop.host, "seconds", {}).items()}
    host.setdefault("sim", [])
    host.setdefault("gt_collision", [])
    out = {
        "sim_ms_per_frame": 1e3 * float(np.median(host["sim"])) if host["sim"] else math.nan,
        "sim_frames": len(host["sim"]),  # frames the simulator cast (the first and every keyframe / map-update step)
        "gt_collision_ms": 1e3 * float(np.median(host["gt_collision"])) if host["gt_collision"] else math.nan,
    }
    if host.get("view_sim"):  # planning.counts_from="sensor": the counts' rays, cast every step
        out["view_sim_ms_per_step"] = 1e3 * float(np.median(host["view_sim"]))
        out["view_frames"] = len(host["view_sim"])
    cfg = loop.config.mapping
    frame = _last_frame(loop, state)
    update = loop.mapper.update
    key = jax.random.PRNGKey(1)
    out["mapping_update_ms"] = median_ms(lambda: jax.block_until_ready(update(state.mapper, key, frame, cfg.map_iters, state.knobs["mapping"])[0].iteration), repeats=3)
    if loop.tracker is not None:  # one frame's tracking (iters iterations) on the final map, and its cast
        tframe = _tracking_frame(loop, state)
        track = loop.tracker.track
        odometry_input = _odometry_input(loop, state)
        out["tracking_ms_per_frame"] = median_ms(lambda: jax.block_until_ready(track(state.mapper.params, tframe, state.pose, key, odometry_input)[0]), repeats=3)
        cast, grid = host.get("track_sim", []), host.get("odometry_sim", [])
        out["tracking_sim_ms_per_frame"] = 1e3 * float(np.median(cast)) if cast else math.nan  # the map tracker's pixels (backend=map)
        if grid:  # frontend=icp: the depth grid cast each tracked step
            out["odometry_sim_ms_per_frame"] = 1e3 * float(np.median(grid))
        out["tracking_frames"] = max(len(cast), len(grid))
    out["volume_refresh_ms"] = median_ms(lambda: jax.block_until_ready(loop.refresh_volumes(state.mapper.params, state.knobs["mapping"]).sdf), repeats=3)
    planner_timing = getattr(loop.planner, "timing", None)
    if planner_timing is not None:
        out.update(planner_timing(state.planner, state.volumes, state.pose))
    return out


def _odometry_input(loop, state):
    """frontend=icp: the final true pose's depth grid and the loop's last reference; else None."""
    odometry = loop.tracker.odometry
    if odometry is None:
        return None
    _, depth = _observe(loop, state.gt_pose, odometry.pixel_index)
    return jnp.asarray(np.asarray(depth, np.float32).reshape(odometry.shape)), state.odometry


def _tracking_frame(loop, state):
    tracker = loop.tracker
    if not tracker.casts_pool:
        return tracker.blank_frame()
    stencil = np.asarray(tracker.pixels(jax.random.PRNGKey(2)))
    rgb, depth = _observe(loop, state.gt_pose, stencil)
    return tracker.frame_from(jnp.asarray(stencil), jnp.asarray(rgb), jnp.asarray(depth))


def _last_frame(loop, state):
    n = loop.mapper.n_pixels
    idx = np.arange(n, dtype=np.int32) * (loop.mapper.camera.width * loop.mapper.camera.height // n)
    rgb, depth = _observe(loop, state.pose, idx)
    return Frame(c2w=state.pose, pixel_index=jnp.asarray(idx), rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))


def _observe(loop, pose, pixel_index):
    """A frame's pixels through the simulator protocol (``observe``), outside the run: its time is not
    one of the run's frames. -> (rgb (P, 3), depth (P,))."""
    seconds = getattr(loop.host, "seconds", None)
    kept = {name: list(times) for name, times in seconds.items()} if seconds else None
    rgb, depth = loop.host.observe(np.asarray(pose), np.asarray(pixel_index), np.zeros(2, np.uint32))
    if kept is not None:
        seconds.clear()
        seconds.update(kept)
    return rgb, depth
