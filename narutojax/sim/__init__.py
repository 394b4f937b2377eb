"""The simulator: a MuJoCo model of a Scene, RGB-D rendering by ray casting, ground-truth queries."""

from narutojax.sim.model import build_model
from narutojax.sim.sensor import RayHits, Sensor

__all__ = ["RayHits", "Sensor", "build_model"]
