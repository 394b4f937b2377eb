"""The host-side frame source of a simulated scene (``SensorFrames``): what the observed-surface marks
(``eval.observed``, ``stop_rule``) cast again after the loop has run."""

from __future__ import annotations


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
