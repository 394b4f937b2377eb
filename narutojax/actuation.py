"""Actuation noise: the simulator executes a commanded move with Gaussian errors (``NoiseConfig``).

The agent commands a move from the pose it believes it has (``belief``) to ``commanded``; the world
executes the same relative move from the true pose, perturbed in the camera frame after the move:

    executed = true inv(belief) commanded Exp(omega) (+ v),  omega ~ N(0, rotation_std^2 I3),  v ~ N(0, translation_std^2 I3)

A step that commands no motion (Stay, a refused plan) executes exactly (a robot standing still does
not drift). The noise comes from the step's key, so a run and its resume draw the same noise.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from narutojax import geometry
from narutojax.config import NoiseConfig


def move_noise(key, noise: NoiseConfig) -> jax.Array:
    """One move's error in the tangent space. -> (6,) = (omega (3,) radians, v (3,) metres)."""
    z = jax.random.normal(key, (6,), jnp.float32)
    scale = jnp.array([math.radians(noise.rotation_std_deg)] * 3 + [noise.translation_std] * 3, jnp.float32)
    return z * scale


def executed_move(key, true_pose, belief, commanded, noise: NoiseConfig) -> jax.Array:
    """The pose the world reaches when the agent at ``true_pose`` (believing ``belief``) commands
    ``commanded``. All (4, 4); -> (4, 4). Without motion (commanded == belief) it is ``true_pose``."""
    relative = geometry.pose_inverse(belief) @ commanded
    target = true_pose @ relative
    moved = jnp.any(commanded != belief)
    if noise.moves:
        xi = move_noise(key, noise)
        noisy = geometry.pose_from(target[:3, :3] @ geometry.so3_exp(xi[:3]), target[:3, 3] + target[:3, :3] @ xi[3:])
        target = jnp.where(moved, noisy, target)
    return jnp.where(moved, target, true_pose)
