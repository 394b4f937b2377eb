"""Actuation noise: the simulator executes a commanded move with Gaussian errors (``NoiseConfig``).

The agent commands a move from the pose it believes it has (``belief``) to ``commanded``; the world
executes the same relative move from the true pose, perturbed in the camera frame after the move:

    executed = true inv(belief) commanded Exp(omega) (+ v),  omega ~ N(0, s_r^2 I3),  v ~ N(0, s_t^2 I3)

with s_t^2 = translation_std^2 + (translation_std_per_m d)^2 for a commanded translation of d metres and
s_r^2 = rotation_std_deg^2 + (rotation_std_per_deg a)^2 for a commanded rotation of a degrees (``move_std``).

A step that commands no motion (Stay, a refused plan) executes exactly (a robot standing still does
not drift). The noise comes from the step's key, so a run and its resume draw the same noise.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from narutojax import geometry
from narutojax.config import NoiseConfig


def move_std(noise: NoiseConfig, relative) -> tuple[jax.Array, jax.Array]:
    """The per-axis std of a commanded move's error: the per-step terms and those growing with the
    move's translation and rotation, added in variance. relative: (4, 4) the commanded move.
    -> (rotation std () radians, translation std () metres)."""
    distance = jnp.linalg.norm(relative[:3, 3])
    angle = jnp.linalg.norm(geometry.so3_log(relative[:3, :3]))  # radians
    rotation = jnp.hypot(math.radians(noise.rotation_std_deg), noise.rotation_std_per_deg * angle)  # std per degree: radians per radian
    return rotation, jnp.hypot(noise.translation_std, noise.translation_std_per_m * distance)


def move_noise(key, noise: NoiseConfig, relative=None) -> jax.Array:
    """One move's error in the tangent space; relative: (4, 4) the commanded move (None: the per-step
    terms only). -> (6,) = (omega (3,) radians, v (3,) metres)."""
    z = jax.random.normal(key, (6,), jnp.float32)
    if relative is None:
        scale = jnp.array([math.radians(noise.rotation_std_deg)] * 3 + [noise.translation_std] * 3, jnp.float32)
        return z * scale
    rotation, translation = move_std(noise, relative)
    return z * jnp.concatenate([jnp.full((3,), rotation), jnp.full((3,), translation)]).astype(jnp.float32)


def executed_move(key, true_pose, belief, commanded, noise: NoiseConfig) -> jax.Array:
    """The pose the world reaches when the agent at ``true_pose`` (believing ``belief``) commands
    ``commanded``. All (4, 4); -> (4, 4). Without motion (commanded == belief) it is ``true_pose``."""
    relative = geometry.pose_inverse(belief) @ commanded
    target = true_pose @ relative
    moved = jnp.any(commanded != belief)
    if noise.moves:
        proportional = noise.translation_std_per_m > 0 or noise.rotation_std_per_deg > 0
        xi = move_noise(key, noise, relative if proportional else None)
        noisy = geometry.pose_from(target[:3, :3] @ geometry.so3_exp(xi[:3]), target[:3, 3] + target[:3, :3] @ xi[3:])
        target = jnp.where(moved, noisy, target)
    return jnp.where(moved, target, true_pose)
