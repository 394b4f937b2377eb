"""The host-side frame source of a simulated scene (``SensorFrames``): what the observed-surface marks
(``eval.observed``, ``stop_rule``) cast again after the loop has run."""

from __future__ import annotations

import numpy as np


class SensorFrames:
    """The frame source of a simulated scene: frames rendered by a ``Sensor`` at the given pose.

    A frame source (the host side's frames: the observed surface, ``eval.observed``) has ``bound``
    (3, 2) (the mapping bound) and ``pixels(t, c2w, pixel_index, noise_seed, miss_depth) -> rgb (P,
    3), depth (P,)``, t the loop step (a recording's frames by step: ``sequences.SequenceSimulator.frames``)."""

    def __init__(self, sensor):
        self.sensor = sensor
        self.bound = sensor.scene.bound

    def pixels(self, t: int, c2w, pixel_index, noise_seed=None, miss_depth: float = 0.0):
        """``Sensor.render_pixels`` at c2w (4, 4) (t is not needed)."""
        return self.sensor.render_pixels(c2w, pixel_index, noise_seed=noise_seed, miss_depth=miss_depth)


class ObservedFrames:
    """The frame source of a simulator that offers none (``Simulator`` without ``frames``): its own
    ``observe`` at the given pose, the noise key from ``noise_seed`` (the simulator keeps its own miss
    depth: ``miss_depth`` is not passed on)."""

    def __init__(self, simulator):
        self.simulator = simulator
        self.bound = simulator.bound

    def pixels(self, t: int, c2w, pixel_index, noise_seed=None, miss_depth: float = 0.0):
        """``simulator.observe`` at c2w (4, 4). -> rgb (P, 3), depth (P,)."""
        key = np.array([0, 0 if noise_seed is None else int(noise_seed)], np.uint32)
        return self.simulator.observe(np.asarray(c2w), np.asarray(pixel_index), key)
