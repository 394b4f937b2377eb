"""Run figures: curves over steps and volume slices (PNG files).

Figures are made with ``matplotlib.figure.Figure`` directly, never through pyplot, so writing
them leaves the caller's backend (e.g. a notebook's inline one) untouched.
"""

from __future__ import annotations

import numpy as np


def new_figure(figsize):
    """A pyplot-free figure. figsize: (width, height) inches."""
    from matplotlib.figure import Figure

    return Figure(figsize=figsize)


def save_curves(path, steps: np.ndarray, uncertainty_sum: np.ndarray, completion: dict | None = None, title: str = "", final: tuple | None = None) -> None:
    """Uncertainty sum (log scale) over steps, and completion ratio over steps when given.

    steps: (T,); uncertainty_sum: (T,); completion: {"steps": (K,), "ratio": (K,) in %} or None: the
    snapshot meshes' ratios (5 cm marching cubes of the whole map against the uncropped GT, no
    culling); final: (step, ratio %) of the run's own evaluation (metrics.json: the output mesh,
    culled by the run's cameras), drawn apart and labelled so the two are not read as one curve.
    """
    ncols = 2 if completion else 1
    fig = new_figure((5.5 * ncols, 3.8))
    axes = fig.subplots(1, ncols, squeeze=False)
    ax = axes[0, 0]
    ax.semilogy(steps, np.maximum(uncertainty_sum, 1e-12), color="tab:purple")
    ax.set_xlabel("step")
    ax.set_ylabel("uncertainty sum near surfaces")
    ax.grid(True, alpha=0.3)
    if completion:
        ax = axes[0, 1]
        ax.plot(completion["steps"], completion["ratio"], "o-", color="tab:green", label="snapshot mesh (5 cm, whole map, not culled)")
        if final is not None:
            ax.plot([final[0]], [final[1]], "D", color="black", label=f"metrics.json: {final[1]:.2f} % (output mesh, culled)")
        ax.legend(loc="lower right", fontsize=8)
        ax.set_xlabel("step")
        ax.set_ylabel("completion ratio @5 cm (%)")
        ax.set_ylim(0, 100)
        ax.grid(True, alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def save_slices(path, sdf: np.ndarray, uncertainty: np.ndarray, bound, heights=(0.5, 1.2, 2.0), title: str = "") -> None:
    """Horizontal slices of the SDF (metres) and uncertainty volumes at heights above the floor.

    sdf, uncertainty: (X, Y, Z) voxel volumes over ``bound`` (3, 2).
    """
    bound = np.asarray(bound, np.float64)
    nz = sdf.shape[2]
    fig = new_figure((4.2 * len(heights), 6.5))
    axes = fig.subplots(2, len(heights), squeeze=False)
    extent = (bound[0, 0], bound[0, 1], bound[1, 0], bound[1, 1])
    for col, h in enumerate(heights):
        k = int(np.clip(round(h / (bound[2, 1] - bound[2, 0]) * nz), 0, nz - 1))
        im = axes[0, col].imshow(sdf[:, :, k].T, origin="lower", extent=extent, cmap="RdBu", vmin=-0.3, vmax=0.3)
        axes[0, col].set_title(f"SDF (m), z index {k}")
        fig.colorbar(im, ax=axes[0, col], fraction=0.04)
        im = axes[1, col].imshow(np.log10(np.maximum(uncertainty[:, :, k].T, 1e-6)), origin="lower", extent=extent, cmap="magma")
        axes[1, col].set_title("log10 uncertainty")
        fig.colorbar(im, ax=axes[1, col], fraction=0.04)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
