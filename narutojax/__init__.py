"""narutojax: NARUTO neural active 3D reconstruction in JAX."""

__version__ = "0.1.0"
