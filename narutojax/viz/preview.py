"""Scene previews: a top-down floor-plan image by ray casting, and RGB-D pair figures."""

from __future__ import annotations

import numpy as np


def floor_plan(sensor, resolution: float = 0.02, below_ceiling: float = 0.15) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """Orthographic top view: rays straight down from just below the ceiling.

    -> image (H, W, 3) float in [0, 1] (row 0 at max y), extent (xmin, xmax, ymin, ymax) for imshow.
    Walls appear as the scene's outline (where nothing below is hit, white).
    """
    bound = np.asarray(sensor.scene.bound, np.float64)
    top = float(sensor.scene.vertices[:, 2].max()) - below_ceiling
    xs = np.arange(bound[0, 0], bound[0, 1], resolution) + resolution / 2
    ys = np.arange(bound[1, 1], bound[1, 0], -resolution) - resolution / 2
    gx, gy = np.meshgrid(xs, ys)
    origins = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, top)], axis=1)
    dirs = np.broadcast_to(np.array([0.0, 0.0, -1.0]), origins.shape)
    image = np.ones((origins.shape[0], 3), np.float32)
    hits = sensor.cast(origins, dirs)
    hit = hits.depth > 0
    height = top - hits.depth
    shade = np.clip(0.55 + 0.45 * (height - bound[2, 0]) / max(bound[2, 1] - bound[2, 0], 1e-6), 0, 1)
    image[hit] = hits.rgb[hit] * shade[hit, None]
    extent = (float(bound[0, 0]), float(bound[0, 1]), float(bound[1, 0]), float(bound[1, 1]))
    return image.reshape(gx.shape + (3,)), extent


def save_rgbd(path, rgb: np.ndarray, depth: np.ndarray, title: str = "") -> None:
    """Write an RGB (H, W, 3) and depth (H, W) pair side by side as a PNG."""
    from narutojax.viz.plots import new_figure

    fig = new_figure((10, 3.2))
    axes = fig.subplots(1, 2)
    axes[0].imshow(np.clip(rgb, 0, 1))
    axes[0].set_title("RGB")
    im = axes[1].imshow(np.where(depth > 0, depth, np.nan), cmap="viridis")
    axes[1].set_title("depth (m), invalid = white")
    fig.colorbar(im, ax=axes[1], fraction=0.03)
    for ax in axes:
        ax.axis("off")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def save_floor_plan(path, image: np.ndarray, extent, title: str = "", trajectory: np.ndarray | None = None, estimate: np.ndarray | None = None) -> None:
    """Write a floor plan PNG, optionally with a trajectory (T, 3) drawn on top, and the agent's
    estimate of it (T, 3; drawn dashed when it differs from the trajectory)."""
    from narutojax.viz.plots import new_figure

    fig = new_figure((8, 8 * (extent[3] - extent[2]) / max(extent[1] - extent[0], 1e-6) + 0.5))
    ax = fig.subplots()
    ax.imshow(image, extent=extent)
    if trajectory is not None and len(trajectory):
        ax.plot(trajectory[:, 0], trajectory[:, 1], "-", color="crimson", lw=1.5, label="trajectory" if estimate is None else "trajectory (true)")
        if estimate is not None and len(estimate) and not np.array_equal(estimate, trajectory):
            ax.plot(estimate[:, 0], estimate[:, 1], "--", color="royalblue", lw=1.2, label="estimate")
        ax.plot(trajectory[0, 0], trajectory[0, 1], "o", color="lime", ms=8, label="start")
        ax.plot(trajectory[-1, 0], trajectory[-1, 1], "s", color="black", ms=7, label="end")
        ax.legend(loc="upper right")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if title:
        ax.set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
