"""The simulator protocol and its host callbacks inside jitted code (RGB-D pixels, GT moves).

A simulator (``Simulator``) is what the active loop observes the world through:

- ``bound`` (3, 2) and ``camera`` (``CameraConfig``): the one place that pairs the scene's bound
  with the camera the frames come from (``make_loop`` takes both from here);
- ``observe(pose (4, 4), pixel_index (P,), key) -> (rgb (P, 3) float32, depth (P,) float32)``: the
  given pixels of the downsampled image, depth as in ``mapping.frame`` (> 0 return, 0 invalid,
  ``MISS_DEPTH`` no return); sensor noise is drawn from ``key`` (a raw uint32 key), so the same pose,
  pixels and key give the same frame and a resumed run sees the same frames;
- ``move_free(p0 (3,), p1 (3,)) -> bool``: the agent sphere moves p0 -> p1 without entering
  ground-truth geometry and without leaving the scene (egress guard); the loop refuses it otherwise.

Optional parts the host uses when a simulator has them: ``frames`` (a host-side frame source,
``sim.frames``; without it the host re-renders through ``observe``), ``ground_truth`` (the GT oracle
for audits and start sampling: ``gt_collisions``, ``outside_poses``, the floor plan), ``close()``.

``HostSimulator`` implements it all on a MuJoCo ``Sensor`` (``scene_simulator`` builds one for a
run's config); nothing outside ``narutojax.sim`` reaches the sensor behind it.

The jitted loop crosses to the host only through ``observe_frame`` and ``gt_move_free`` (``narutojax.host_call``: one XLA FFI call on the
loop's ``HostChannel``, which the persistent compilation cache can keep, or ``io_callback`` without
a channel; unordered either way: they keep their place in the program and are never dropped or
repeated; under ``vmap`` they run sequentially). Their wall-clock time is recorded on the host
object (``seconds``) for timing.json.
"""

from __future__ import annotations

import time
from typing import Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from narutojax.host_call import HostChannel, host_call
from narutojax.mapping.frame import MISS_DEPTH, Frame
from narutojax.sim.free_space import egress_ok


@runtime_checkable
class Simulator(Protocol):
    """What the active loop needs of a simulator (see the module docstring)."""

    bound: np.ndarray
    camera: object

    def observe(self, pose, pixel_index, key) -> tuple[np.ndarray, np.ndarray]: ...

    def move_free(self, p0, p1) -> bool: ...


@runtime_checkable
class RecordedSimulator(Simulator, Protocol):
    """A simulator that plays a recording (``recorded`` True): step t of the loop observes frame
    t - 1 (the start observes frame 0) whatever the pose, ``observe(pose, pixel_index, key,
    frame_index) -> (rgb, depth)``; the true pose after a move is the replay's next pose, and no
    move is refused (``move_free`` is not called)."""

    recorded: bool

    def observe(self, pose, pixel_index, key, frame_index: int = 0) -> tuple[np.ndarray, np.ndarray]: ...


def stratified_pixels(key, n_total: int, n: int) -> jax.Array:
    """n distinct pixel indices, one uniformly in each of n equal runs of [0, n_total). -> (n,) int32.

    Cheaper than a random permutation of the whole image and covers it evenly.
    """
    if n > n_total:
        raise ValueError(f"cannot take {n} distinct pixels from {n_total}")
    step = n_total / n
    starts = jnp.floor(jnp.arange(n, dtype=jnp.float32) * step).astype(jnp.int32)
    ends = jnp.minimum(jnp.floor(jnp.arange(1, n + 1, dtype=jnp.float32) * step).astype(jnp.int32), n_total)
    offsets = jax.random.randint(key, (n,), 0, jnp.maximum(ends - starts, 1))
    return (starts + offsets).astype(jnp.int32)


def noise_seed(key) -> list[int]:
    """A numpy seed from raw key data (uint32 array) or a typed key. -> list of ints."""
    data = key
    if hasattr(key, "dtype") and jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key):
        data = jax.random.key_data(key)
    return [int(v) for v in np.asarray(data, np.uint32).ravel()]


class HostSimulator:
    """The ``Simulator`` on a ``narutojax.sim.Sensor``: renders pixels and checks moves against ground truth.

    sensor: the MuJoCo sensor (its scene's bound and its camera are this simulator's);
    agent_radius: the sphere ``move_free`` checks (metres); miss_depth: the depth of a ray without a
    return (``MISS_DEPTH``: free-space evidence; 0: indistinguishable from an invalid return);
    max_escape: the egress guard (``sim.free_space.egress_ok``): a move may not end outside the bound
    or where more than this share of the horizontal panorama's rays escape (1: bound only).
    """

    def __init__(self, sensor, agent_radius: float = 0.05, miss_depth: float = MISS_DEPTH, max_escape: float = 1.0):
        self.sensor = sensor
        self.agent_radius = float(agent_radius)
        self.miss_depth = float(miss_depth)
        self.max_escape = float(max_escape)
        self.seconds = {"sim": [], "gt_collision": []}

    @property
    def bound(self) -> np.ndarray:
        """(3, 2) the scene's axis-aligned bound."""
        return np.asarray(self.sensor.scene.bound, np.float64)

    @property
    def camera(self):
        """The ``CameraConfig`` the frames come from."""
        return self.sensor.camera

    @property
    def frames(self):
        """The host-side frame source of the sensor (``sim.frames.SensorFrames``: ``pixels(t, c2w,
        pixel_index, noise_seed, miss_depth)``), for the host loop's re-renders."""
        from narutojax.sim.frames import SensorFrames

        return SensorFrames(self.sensor)

    @property
    def ground_truth(self):
        """The ground-truth oracle behind the simulator (the MuJoCo ``Sensor``: its ``scene``, ray casts
        and collision queries) for the host's audits and start sampling (``ground_truth.checks``,
        ``sim.free_space``); a simulator without one gets neither (the run says so)."""
        return self.sensor

    @property
    def depth_noise(self) -> tuple:
        """The sensor's depth-noise parameters (``config.depth_noise``)."""
        return tuple(getattr(self.sensor, "depth_noise", ()))

    def close(self) -> None:
        """Release the sensor's MuJoCo model and threads."""
        self.sensor.close()

    def observe(self, pose, pixel_index, key):
        start = time.perf_counter()
        seed = noise_seed(key)
        rgb, depth = self.sensor.render_pixels(np.asarray(pose), np.asarray(pixel_index), noise_seed=seed, miss_depth=self.miss_depth)
        self.seconds["sim"].append(time.perf_counter() - start)
        return rgb.astype(np.float32), depth.astype(np.float32)

    def move_free(self, p0, p1):
        start = time.perf_counter()
        p0, p1 = np.asarray(p0, np.float64), np.asarray(p1, np.float64)
        free = self.sensor.segment_free(p0, p1, self.agent_radius)
        if free and np.any(p1 != p0):  # a turn in place is never an egress
            free = egress_ok(self.sensor, p1, self.max_escape)
        self.seconds["gt_collision"].append(time.perf_counter() - start)
        return np.asarray(free, np.bool_)


def scene_simulator(config, scene) -> HostSimulator:
    """The ``HostSimulator`` of a run's ``config`` (``narutojax.config.Config``) on ``scene``: a MuJoCo
    ``Sensor`` of ``config.camera`` with the config's depth noise, its agent radius, miss depth rule
    (``mapping.miss_free_space``) and egress guard (``loop.egress_max_escape``)."""
    from narutojax.config import depth_noise
    from narutojax.sim.sensor import Sensor

    return host_simulator(config, Sensor(scene, config.camera, depth_noise=depth_noise(config)))


def host_simulator(config, sensor) -> HostSimulator:
    """A ``HostSimulator`` of ``config`` on a built MuJoCo ``sensor``; ValueError when the sensor's
    depth noise is not the config's (the frames would not be the run's)."""
    from narutojax.config import depth_noise

    miss = MISS_DEPTH if config.mapping.miss_free_space else 0.0
    sim = HostSimulator(sensor, config.planning.agent_radius, miss, config.loop.egress_max_escape)
    if sim.depth_noise != depth_noise(config):
        raise ValueError(f"make_loop: the sensor's depth noise {sim.depth_noise} differs from the config's {depth_noise(config)}; build it with Sensor(scene, config.camera, depth_noise=config.depth_noise(config))")
    return sim


def observe_frame(sim: Simulator, c2w, pixel_index, key, timer: str | None = None, channel: HostChannel | None = None, handle=None, frame_index=None) -> Frame:
    """Observe the given pixels of pose c2w (4, 4) through the host. pixel_index: (P,), key: PRNG key -> Frame.

    timer: the name under which the simulator's ``seconds`` record this call (None: its own "sim"),
    e.g. "track_sim" for the tracking frames; channel / handle: the loop's ``HostChannel`` and its
    traced handle (``host_call``; None: ``io_callback``); frame_index: () int32, a recorded
    simulator's frame (``RecordedSimulator``: ``observe(pose, pixel_index, key, frame_index)``), None
    for a simulator that renders the pose."""
    n = pixel_index.shape[0]
    shapes = (jax.ShapeDtypeStruct((n, 3), jnp.float32), jax.ShapeDtypeStruct((n,), jnp.float32))
    data = jax.random.key_data(key) if jax.dtypes.issubdtype(key.dtype, jax.dtypes.prng_key) else key

    def observe(p, i, k, *frame):
        out = sim.observe(p, i, k, *(int(f) for f in frame))
        seconds = getattr(sim, "seconds", None)
        if timer is not None and seconds and seconds.get("sim"):
            seconds.setdefault(timer, []).append(seconds["sim"].pop())
        return out

    frame = () if frame_index is None else (jnp.asarray(frame_index, jnp.int32),)
    rgb, depth = host_call(channel, handle, f"observe:{timer}", observe, shapes, c2w, pixel_index, data, *frame)
    return Frame(c2w=c2w, pixel_index=pixel_index, rgb=rgb, depth=depth)


def gt_move_free(sim: Simulator, p0, p1, channel: HostChannel | None = None, handle=None) -> jax.Array:
    """Whether the agent moves p0 -> p1 (3,) without entering GT geometry (the simulator's check);
    channel / handle as in ``observe_frame``. -> () bool."""
    free = lambda a, b: (np.asarray(sim.move_free(a, b), np.bool_),)
    return host_call(channel, handle, "move_free", free, (jax.ShapeDtypeStruct((), jnp.bool_),), p0, p1)[0]
