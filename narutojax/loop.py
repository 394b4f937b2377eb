"""The active loop (paper Algorithm 1) as one jitted step threaded through ``lax.scan``.

One step: observe the current pose through the simulator (``sim.simulator.Simulator``; a host
callback, only the pixels the mapper uses, and only on the steps that use a frame); every
``keyframe_every`` steps store a keyframe; every ``map_every`` steps run a map update of
``map_iters`` iterations and refresh the planning volumes; then the planner moves the agent
(goal search and E-RRT when a plan is required, Move / Observe / Stay otherwise). The simulator
refuses a move that would enter ground-truth geometry; the pose then stays and the planner is
told (it replans). The state is one pytree, so a chunk of steps is one compiled ``scan``.

Neural SLAM (``tracking.enabled``) and actuation noise (``noise``): the world's pose (``gt_pose``)
lives on the simulator's side of the state; the agent's pose (``pose``) is what it commanded, or what
it tracked. With tracking on, each step first casts its tracking pixels at the true pose and tracks
from the motion prior: by default ICP of a depth grid against the previous step's
(``mapping.odometry``, whose reference rides in ``LoopState.odometry``), and with
``tracking.backend=map`` against the frozen map (``mapping.tracking``); keyframes, map updates and the
planner then use the tracked pose. The commanded move is executed from the true pose with the
noise of ``actuation.executed_move`` (drawn from the step's key) and refused by the simulator if it
would enter GT geometry. With tracking off and no actuation noise the true pose is the agent's pose
and the step is the same program as before both existed.

The config's traced fields (``config.TRACED_FIELDS``: loss weights, learning rates, ...) ride in the
state as data (``LoopState.knobs``), not as constants of the compiled code: loops of configs that
differ only in them compile the same program, and a checkpoint carries them.
"""

from __future__ import annotations

import dataclasses
import functools
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from narutojax import actuation
from narutojax.config import Config, traced_values
from narutojax.host_call import BoundToChannel, HostChannel
from narutojax.mapping.frame import Frame
from narutojax.mapping.mapper import METRIC_KEYS, Mapper, MapperState, make_mapper
from narutojax.planning.volumes import Volumes, make_volumes, target_uncertainty
from narutojax.sim.simulator import Simulator, gt_move_free, host_simulator, observe_frame, stratified_pixels
from narutojax.tracking.odometry import OdometryReference
from narutojax.tracking.tracker import make_tracker, motion_prior


@struct.dataclass
class LoopState:
    """Everything the active loop carries from one step to the next."""

    mapper: MapperState  # map parameters, optimiser states, keyframe database
    volumes: Volumes  # SDF / uncertainty volumes the planner reads (refreshed every map update)
    planner: Any  # planner state (goal, path, look-at queue, mode, unreachable mask)
    pose: jax.Array  # (4, 4) camera-to-world pose the agent believes (commanded, or tracked; the prior until this step tracks it)
    gt_pose: jax.Array  # (4, 4) the true pose (the simulator's side: only the observation, the GT move check and the metrics read it)
    prev_pose: jax.Array  # (4, 4) the agent's estimate one step before (the constant-velocity prior)
    key: jax.Array  # PRNG key
    step: jax.Array  # () int32 steps done
    gt_refusals: jax.Array  # () int32 moves the simulator refused (would have entered GT geometry)
    odometry: OdometryReference  # tracking.frontend=icp: the last tracked frame's depth grid and estimated pose (else a 1 x 1 blank)
    knobs: dict  # {section: {field: () float32}} the config's traced fields (``loop_knobs``), constant through a run


def loop_knobs(config: Config) -> dict:
    """The traced fields of ``config`` as the loop carries them: {section: {field: () float32}}."""
    return jax.tree.map(jnp.float32, traced_values(config))


@struct.dataclass
class StepRecord:
    """What one step reports (stacked over a chunk by ``scan``)."""

    pose: jax.Array  # (4, 4) pose after the step (as the agent believes it: commanded)
    gt_pose: jax.Array  # (4, 4) true pose after the step (equal to ``pose`` without tracking and actuation noise)
    tracked_pose: jax.Array  # (4, 4) the agent's estimate of the pose its step's frames were taken at (tracked, or the prior)
    track_loss: jax.Array  # () tracking loss of the step's tracked pose (0 without tracking)
    track_usable: jax.Array  # () share of the step's tracking pixels the tracker used (the ICP pairs' with backend=none; 0 without tracking)
    track_kept: jax.Array  # () bool tracking found too few usable pixels and kept the prior pose
    action: jax.Array  # () int32 planner action of the step
    refused: jax.Array  # () bool the simulator refused the planned move
    uncertainty_sum: jax.Array  # () sum of sigma^2 over voxels near surfaces
    mapped: jax.Array  # () bool a map update ran this step
    map_loss: jax.Array  # () total mapping loss of the update (0 when none ran)
    finite: jax.Array  # () bool the map update (if any) stayed finite


@dataclass(frozen=True)
class ActiveLoop:
    """Pure functions of one configured run (see ``make_loop``)."""

    config: Config
    mapper: Mapper
    planner: Any
    host: Simulator  # the simulator observed through (``HostSimulator`` on a MuJoCo sensor)
    tracker: Any  # ``mapping.tracking.Tracker`` when tracking.enabled, else None
    refresh_volumes: Callable  # (field params, mapping knobs) -> Volumes  [jitted]
    init: Callable  # (key, start_pose, knobs=None) -> (LoopState, first-frame metrics); knobs None: ``loop_knobs(config)``
    state_template: Callable  # (key, start_pose) -> LoopState of ShapeDtypeStructs
    step: Callable  # (LoopState, handle=None) -> (LoopState, StepRecord); host calls through io_callback unless given the channel's traced handle
    run_chunk: Callable  # (LoopState, n_steps static) -> (LoopState, StepRecord stacked)  [jitted, the loop's host channel bound; persistently cached]
    compiled_chunks: dict = dataclasses.field(default_factory=dict)  # n_steps -> run_chunk compiled ahead (runner.compiled_chunk)


def simulator_for(config: Config, sensor) -> Simulator:
    """The loop's simulator: ``sensor`` itself when it implements ``Simulator``, else a
    ``sim.simulator.host_simulator`` on it (a MuJoCo ``Sensor``). Its camera must be ``config.camera``."""
    sim = sensor if isinstance(sensor, Simulator) else host_simulator(config, sensor)
    if sim.camera != config.camera:
        raise ValueError(f"make_loop: the simulator's camera {sim.camera} differs from config.camera {config.camera}; build the sensor with config.camera")
    return sim


def world_move(config: Config, host: Simulator, link, recorded: bool, sim_side: bool, state: LoopState, pose, next_pose, key):
    """The planner's move from the agent's pose (4, 4) to next_pose (4, 4) in the world. link: the
    loop's (HostChannel, traced handle); recorded: the simulator plays a recording (its next frame's
    pose is the replay's command, never refused); sim_side: the true pose can differ from the agent's
    (tracking, actuation noise, bundle adjustment: the relative move is executed from the true pose
    with the noise drawn from ``key``). The agent then believes the command or, with tracking, the
    motion prior's pose. -> (free () bool: the simulator took the move, true pose after, agent's pose after)."""
    prior = config.tracking.motion_prior if config.tracking.enabled else "command"
    if recorded:
        gt_next, free, believed = next_pose, jnp.ones((), bool), next_pose
    elif sim_side:
        executed = actuation.executed_move(key, state.gt_pose, pose, next_pose, config.noise)
        free = gt_move_free(host, state.gt_pose[:3, 3], executed[:3, 3], *link)
        gt_next, believed = jnp.where(free, executed, state.gt_pose), jnp.where(free, next_pose, pose)
    else:  # the world is where the agent believes it is
        free = gt_move_free(host, state.pose[:3, 3], next_pose[:3, 3], *link)
        return free, jnp.where(free, next_pose, state.pose), jnp.where(free, next_pose, state.pose)
    return free, gt_next, believed if prior == "command" else motion_prior(prior, pose, state.prev_pose, pose, believed)


@dataclass(frozen=True)
class LoopParts:
    """What one configured loop's step functions read (``make_loop`` builds it; ``loop_step`` and its
    parts take it first, so each can be called alone)."""

    config: Config
    host: Simulator
    mapper: Mapper
    planner: Any
    tracker: Any  # ``tracking.tracker.Tracker`` when tracking.enabled, else None
    channel: HostChannel  # the compiled chunk reaches the simulator through it
    recorded: bool  # the simulator plays a recording: step t observes frame t - 1, whatever the pose
    sim_side: bool  # the true pose can differ from the agent's (tracking, actuation noise, bundle adjustment)

    @property
    def odometry(self):
        """The tracker's depth odometry (tracking.frontend=icp), else None."""
        return self.tracker.odometry if self.tracker is not None else None

    @property
    def n_total(self) -> int:
        """Pixels of one full (downsampled) image."""
        return self.mapper.camera.width * self.mapper.camera.height


def refresh_volumes(parts: LoopParts, params, knobs) -> Volumes:
    """The planning volumes of the map ``params`` (mapping knobs: the traced mapping fields)."""
    field = parts.mapper.field
    return make_volumes(
        lambda p: field.sdf_and_color_batch(params, p)[0],
        lambda p: field.uncertainty_batch(params, p),
        np.asarray(parts.host.bound, np.float64),
        parts.config.planning.voxel,
        sdf_scale=knobs["truncation"],
    )


def frame_at(parts: LoopParts, key, pose, handle, frame_index) -> Frame:
    """The mapper's frame at ``pose`` (4, 4): ``mapper.n_pixels`` stratified pixels observed through the
    simulator (handle: the channel's traced handle, or None; frame_index: a recording's frame)."""
    k_pix, k_noise = jax.random.split(key)
    pixels = stratified_pixels(k_pix, parts.n_total, parts.mapper.n_pixels)
    return observe_frame(parts.host, pose, pixels, k_noise, channel=parts.channel, handle=handle, frame_index=frame_index)


def track_step(parts: LoopParts, state: LoopState, k_pix, handle, frame_index):
    """The agent's pose for this step's frames: the prior, tracked (ICP from the last frame's depth
    grid with frontend=icp, then against the frozen map); first step: known. -> (pose (4, 4),
    tracking loss (), the OdometryReference for the next step, the share of the cast pixels (the
    ICP pairs' with backend=none) the tracker used (), whether it kept the prior ())."""
    tracker, odometry, host = parts.tracker, parts.odometry, parts.host
    if tracker is None:
        return state.pose, jnp.zeros((), jnp.float32), state.odometry, jnp.zeros((), jnp.float32), jnp.zeros((), bool)
    link = {"channel": parts.channel, "handle": handle, "frame_index": frame_index}
    k_tpix, k_tobs, k_track = jax.random.split(jax.random.fold_in(k_pix, 1), 3)
    if tracker.casts_pool:
        stencil = tracker.pixels(k_tpix)
        cast = observe_frame(host, state.gt_pose, stencil, k_tobs, timer="track_sim", **link)
        frame = tracker.frame_from(stencil, cast.rgb, cast.depth)
    else:
        frame = tracker.blank_frame()
    odometry_input = None
    if odometry is not None:
        grid = observe_frame(host, state.gt_pose, jnp.asarray(odometry.pixel_index), jax.random.fold_in(k_tobs, 3), timer="odometry_sim", **link).depth
        odometry_input = (grid.reshape(odometry.shape), state.odometry)
    tracked, metrics = tracker.track_fn(state.mapper.params, frame, state.pose, k_track, odometry_input)
    first = state.step == 1  # the start pose is known
    pose = jnp.where(first, state.pose, tracked)
    reference = state.odometry if odometry is None else odometry.next_reference(state.odometry, odometry_input[0], pose, first | metrics["odometry_ok"])
    usable = metrics["usable"] if tracker.casts_pool else metrics.get("matched", metrics["usable"])  # backend=none: the ICP pairs' share
    return pose, jnp.where(first, 0.0, metrics["loss"]), reference, jnp.where(first, 1.0, usable).astype(jnp.float32), ~first & ~metrics["tracked"]


def map_step(parts: LoopParts, state: LoopState, k_pix, k_map, pose, handle, frame_index):
    """The step's keyframe and map update at the agent's ``pose`` (4, 4): only keyframe and map-update
    steps cast a frame (observed at the true pose, mapped at the agent's). -> (MapperState, Volumes,
    map loss (), finite (), the pose the planner plans from (4, 4): bundle adjustment's refinement of
    ``pose`` when it ran, else ``pose``; whether a map update ran ())."""
    mapper, cfg, t = parts.mapper, parts.config.mapping, state.step
    used = (t % cfg.keyframe_every == 0) | (t % cfg.map_every == 0)
    n_pix = mapper.n_pixels
    blank = Frame(c2w=pose, pixel_index=jnp.zeros((n_pix,), jnp.int32), rgb=jnp.zeros((n_pix, 3), jnp.float32), depth=jnp.zeros((n_pix,), jnp.float32))
    if parts.sim_side:
        frame = jax.lax.cond(used, lambda: frame_at(parts, k_pix, state.gt_pose, handle, frame_index).replace(c2w=pose), lambda: blank)
    else:
        frame = jax.lax.cond(used, lambda: frame_at(parts, k_pix, state.pose, handle, frame_index), lambda: blank)
    mapper_state = jax.lax.cond(t % cfg.keyframe_every == 0, lambda s: mapper.add_keyframe(s, frame), lambda s: s, state.mapper)
    do_map = t % cfg.map_every == 0

    def mapped(s):
        s, metrics = mapper.update(s, k_map, frame, cfg.map_iters, state.knobs["mapping"])
        refined = metrics["frame_c2w"] if cfg.bundle_adjust else pose  # bundle adjustment refined this frame's pose
        return s, refresh_volumes(parts, s.params, state.knobs["mapping"]), metrics["loss"], metrics["finite"], refined

    def unmapped(s):
        return s, state.volumes, jnp.zeros((), jnp.float32), jnp.ones((), bool), pose

    return (*jax.lax.cond(do_map, mapped, unmapped, mapper_state), do_map)


def loop_step(parts: LoopParts, state: LoopState, handle=None):
    """One step of the loop (observe, track, keyframe and map, act). handle: the traced ``channel``
    handle (``run_chunk``); None: host calls through io_callback. -> (LoopState, StepRecord)."""
    config, host, planner = parts.config, parts.host, parts.planner
    key, k_pix, k_map, k_plan = jax.random.split(state.key, 4)
    t = state.step
    frame_index = t - 1 if parts.recorded else None  # the moves so far: a recording's frame
    pose, track_loss, reference, track_usable, track_kept = track_step(parts, state, k_pix, handle, frame_index)
    mapper_state, volumes, loss, finite, pose, do_map = map_step(parts, state, k_pix, k_map, pose, handle, frame_index)
    sensed_pixels = getattr(planner, "sensed_pixels", None)  # pixels the planner wants measured every step
    if sensed_pixels is None:
        planner_state, next_pose, action = planner.step(state.planner, k_plan, volumes, pose)
    else:  # cast at the true pose, read at the agent's (like the frames)
        at = state.gt_pose if parts.sim_side else state.pose
        view = observe_frame(host, at, jnp.asarray(sensed_pixels), jax.random.fold_in(k_plan, 2), timer="view_sim", channel=parts.channel, handle=handle, frame_index=frame_index)
        planner_state, next_pose, action = planner.step(state.planner, k_plan, volumes, pose, sensed=view.depth)
    free, gt_next, next_pose = world_move(config, host, (parts.channel, handle), parts.recorded, parts.sim_side, state, pose, next_pose, jax.random.fold_in(k_plan, 1))
    planner_state = jax.lax.cond(free, lambda p: p, planner.refused, planner_state)
    new_state = LoopState(
        mapper=mapper_state,
        volumes=volumes,
        planner=planner_state,
        pose=next_pose,
        gt_pose=gt_next,
        prev_pose=pose,
        key=key,
        step=t + 1,
        gt_refusals=state.gt_refusals + (~free).astype(jnp.int32),
        odometry=reference,
        knobs=state.knobs,
    )
    record = StepRecord(
        pose=next_pose,
        gt_pose=gt_next,
        tracked_pose=pose,
        track_loss=track_loss,
        track_usable=track_usable,
        track_kept=track_kept,
        action=jnp.asarray(action, jnp.int32),
        refused=~free,
        uncertainty_sum=jnp.sum(target_uncertainty(volumes, config.planning.surface_band)),
        mapped=do_map,
        map_loss=loss,
        finite=finite,
    )
    return new_state, record


def make_loop(config: Config, sensor, planner_factory: Callable | None = None) -> ActiveLoop:
    """Build the active loop of ``config`` on a simulator.

    sensor: a ``narutojax.sim.Sensor`` (wrapped in ``HostSimulator``) or any ``sim.simulator.Simulator``;
    the bound comes from it, its camera must equal ``config.camera``.
    planner_factory: (planning_cfg, bound) -> planner with pure ``init(pose) -> state``,
    ``step(state, key, volumes, pose) -> (state, next_pose (4, 4), action ())`` and
    ``refused(state) -> state``; None: the NARUTO planner.

    The compiled functions read the traced fields of ``config`` (``config.TRACED_FIELDS``) only from
    ``LoopState.knobs``: ``init(key, pose, loop_knobs(other))`` runs this loop as a config ``other``
    that differs from ``config`` only in traced values would, without compiling anything again.
    """
    from narutojax.planning.planner import make_planner

    cfg = config.mapping
    host = simulator_for(config, sensor)
    recorded = bool(getattr(host, "recorded", False))  # a recording: step t observes frame t - 1, whatever the pose
    bound = np.asarray(host.bound, np.float64)
    capacity = cfg.keyframe_capacity or config.loop.steps // cfg.keyframe_every + 1
    mapper = make_mapper(cfg, config.camera, bound, capacity=capacity)
    planner = planner_factory(config.planning, bound) if planner_factory else make_planner(config.planning, bound, camera=config.camera)
    if not callable(getattr(planner, "refused", None)):  # the planner protocol requires it: the loop cannot know another planner's state
        raise TypeError(f"the planner from {getattr(planner_factory, '__name__', planner_factory)!r} has no refused(state) -> state (narutojax.planning.protocol.Planner): the loop calls it when the simulator refuses a move")
    tracker = make_tracker(config.tracking, config.camera, mapper.field, config.camera.far, config.noise) if config.tracking.enabled else None
    sim_side = config.tracking.enabled or config.noise.moves or cfg.bundle_adjust  # the true pose can differ from the agent's
    parts = LoopParts(config=config, host=host, mapper=mapper, planner=planner, tracker=tracker, channel=HostChannel(), recorded=recorded, sim_side=sim_side)
    refresh_jit = jax.jit(functools.partial(refresh_volumes, parts))

    def blank_reference() -> OdometryReference:
        odometry = parts.odometry
        return odometry.blank_reference() if odometry is not None else OdometryReference(depth=jnp.zeros((1, 1), jnp.float32), pose=jnp.eye(4, dtype=jnp.float32))

    def first_pixels(key):
        return stratified_pixels(jax.random.split(key, 4)[1], parts.n_total, mapper.n_pixels)

    def init_from_frame(key, start_pose, frame, knobs):
        k_map, _, k_first, k_loop = jax.random.split(key, 4)
        mapper_state = mapper.init(k_map)
        mapper_state, metrics = mapper.first_frame(mapper_state, k_first, frame, knobs["mapping"])
        state = LoopState(
            mapper=mapper_state,
            volumes=refresh_jit(mapper_state.params, knobs["mapping"]),
            planner=planner.init(start_pose),
            pose=start_pose,
            gt_pose=start_pose,
            prev_pose=start_pose,
            key=k_loop,
            step=jnp.int32(1),
            gt_refusals=jnp.int32(0),
            odometry=blank_reference(),
            knobs=knobs,
        )
        return state, metrics

    def init(key, start_pose, knobs=None):
        # composed on the host from jitted parts (the first-frame update is the same compiled
        # ``mapper.update`` the timing report reuses), so no separate fused program compiles
        start_pose = jnp.asarray(start_pose, jnp.float32)
        pixel_index = first_pixels(key)
        observed_at = (0,) if recorded else ()  # a recording's frame 0
        rgb, depth = host.observe(np.asarray(start_pose), np.asarray(pixel_index), np.asarray(jax.random.fold_in(key, 7)), *observed_at)
        frame = Frame(c2w=start_pose, pixel_index=pixel_index, rgb=jnp.asarray(rgb), depth=jnp.asarray(depth))
        return init_from_frame(key, start_pose, frame, loop_knobs(config) if knobs is None else knobs)

    def state_template(key, start_pose):
        """The LoopState's shapes and dtypes (for restoring a checkpoint), without running."""
        start_pose = jnp.asarray(start_pose, jnp.float32)
        n = mapper.n_pixels
        frame = Frame(c2w=start_pose, pixel_index=jnp.zeros((n,), jnp.int32), rgb=jnp.zeros((n, 3)), depth=jnp.zeros((n,)))
        return jax.eval_shape(init_from_frame, key, start_pose, frame, loop_knobs(config))[0]

    step = functools.partial(loop_step, parts)

    def run_chunk(state: LoopState, handle, n_steps: int):
        return jax.lax.scan(lambda s, _: step(s, handle), state, None, length=n_steps)

    return ActiveLoop(
        config=config,
        mapper=mapper,
        planner=planner,
        host=host,
        tracker=tracker,
        refresh_volumes=refresh_jit,
        init=init,
        state_template=state_template,
        step=step,
        run_chunk=BoundToChannel(jax.jit(run_chunk, static_argnums=2), parts.channel),
    )


__all__ = ["METRIC_KEYS", "ActiveLoop", "LoopParts", "LoopState", "StepRecord", "loop_knobs", "loop_step", "make_loop", "map_step", "track_step", "world_move"]
