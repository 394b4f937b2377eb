"""When a run is done: its observed surface has stopped growing (``loop.stop_when_done``).

A run cannot see its completion ratio (that needs the GT), but it can see what completion measures:
the surface its rays returned from. ``SurfaceProgress`` marks, on the host after each chunk, the
returns of the frames the map used (``narutojax.eval.observed.SurfaceMarks``; the frames of keyframe
and map-update steps, at the true pose, laid out from the map's pose) and keeps the count of 20 cm
cells holding one after each chunk. The run is done when that count grew by fewer than
``loop.done_cells`` cells (or, with ``loop.done_growth`` > 0, by less than that share of itself) over
the last ``loop.done_window`` steps (``surface_stalled``). An absolute count, not a share: a large
scene's surface grows by a small share of itself while whole rooms are still being seen (the
12 x 11 m apartment: by the share rule it stopped 200 steps early, 1.8 points short). The
rule needs no target to fall below a threshold, so it holds on open, holey and large scenes, where
some sigma^2 never falls (space beyond an opening, surface the sensor cannot resolve). The planner's
``targets_left`` below ``loop.done_sigma2`` also ends a run (the first rule, kept).

The final mesh's observed space (``mapping.mesh_observed_only``) is these marks with the other
steps' frames added (``SurfaceProgress.every_frame_space``): what the camera saw, as the evaluation's
culling counts it; the rule itself watches the map's frames only.
"""

from __future__ import annotations

import copy

import numpy as np

from narutojax.eval.observed import ObservedSpace, SurfaceMarks


def surface_stalled(steps, counts, window: int, min_growth: float = 0.0, min_cells: float = 0.0) -> bool:
    """Whether the observed surface grew by fewer than ``min_cells`` cells, or by less than
    ``min_growth`` of its last count, over the last ``window`` steps (0 turns either test off).

    steps: (K,) increasing step numbers at which counts (K,) were taken. False until the history spans
    ``window`` steps, and while nothing is observed. The reference count is the last one taken at or
    before ``steps[-1] - window``."""
    steps, counts = np.asarray(steps), np.asarray(counts, np.float64)
    if len(steps) == 0 or counts[-1] <= 0 or steps[-1] - steps[0] < window:
        return False
    new = cells_gained(steps, counts, window)
    return bool(new < min_cells or new < min_growth * counts[-1])


def cells_gained(steps, counts, window: int) -> float:
    """What the count gained over the last ``window`` steps: the last count less the last one taken at
    or before ``steps[-1] - window`` (the first, when none is that old). steps, counts: (K,), K >= 1."""
    steps = np.asarray(steps)
    return float(counts[-1] - counts[max(np.searchsorted(steps, steps[-1] - window, side="right") - 1, 0)])


def frame_used(step, keyframe_every: int, map_every: int):
    """Whether step ``step`` (>= 1; array or int) casts frames that the map takes in (a keyframe or a
    map update step, as ``loop.make_loop``)."""
    step = np.asarray(step)
    return (step % keyframe_every == 0) | (step % map_every == 0)


class SurfaceProgress:
    """The observed surface of an active run, chunk by chunk (host side; see the module docstring).

    source: the run's frame source (``passive.SensorFrames``); config: the run's Config; bound: (3, 2)
    the mapping bound; first_pose: (4, 4) the start, whose frame the map's first update used."""

    def __init__(self, source, config, bound, first_pose, miss_depth: float):
        self.source, self.camera, self.miss_depth = source, config.camera, miss_depth
        self.keyframe_every, self.map_every = config.mapping.keyframe_every, config.mapping.map_every
        self.window, self.min_growth, self.min_cells = config.loop.done_window, config.loop.done_growth, config.loop.done_cells
        self.marks = SurfaceMarks(bound, config.mapping.truncation)
        self.marks.mark(source, self.camera, np.asarray(first_pose)[None], miss_depth=miss_depth)
        self.steps, self.counts = [0], [self.marks.count]
        self.last_true = self.first_true = np.asarray(first_pose, np.float64)
        self.stalled_at: int | None = None  # the first step after which the rule held

    def add(self, records: dict, first_step: int) -> bool:
        """Mark a chunk's frames. records: its host records (``tracked_pose`` and ``gt_pose`` (n, 4, 4));
        first_step: the step number of its first record (steps count from 1). -> whether the run is done
        by the surface rule (also kept as ``stalled_at``, the first step it held)."""
        steps = self._mark_steps(self.marks, records, first_step, self.last_true, used=True)
        self.last_true = np.asarray(records["gt_pose"][-1], np.float64)
        self.steps.append(int(steps[-1]))
        self.counts.append(self.marks.count)
        done = surface_stalled(self.steps, self.counts, self.window, self.min_growth, self.min_cells)
        if done and self.stalled_at is None:
            self.stalled_at = int(steps[-1])
        return done

    def growth(self) -> float:
        """Share by which the count grew over the last ``window`` steps (of the last count; 0 when empty)."""
        counts = np.asarray(self.counts, np.float64)
        return float(self.new_cells() / counts[-1]) if len(counts) and counts[-1] > 0 else 0.0

    def new_cells(self) -> int:
        """Cells the count gained over the last ``window`` steps (0 when empty)."""
        return int(cells_gained(self.steps, self.counts, self.window)) if self.steps else 0

    def every_frame_space(self, records: dict) -> ObservedSpace:
        """The observed surface space of every frame the camera took, the output mesh's (``mapping.
        mesh_observed_only``): the marks of the map's frames (the rule's) with the other steps' frames
        added (each cast at the true pose before the step's move, laid out from the agent's pose), as
        the evaluation culls the GT by every pose of the run. records: the run's host records from step
        1 (``tracked_pose``, ``gt_pose`` (N, 4, 4)). -> ObservedSpace."""
        marks = copy.copy(self.marks)
        marks.mask = self.marks.mask.copy()
        self._mark_steps(marks, records, 1, self.first_true, used=False)
        return marks.space()

    def _mark_steps(self, marks: SurfaceMarks, records: dict, first_step: int, true_before_first, used: bool) -> np.ndarray:
        """Mark on ``marks`` the frames of the records' steps (first_step, first_step + 1, ...) that the
        map takes in (used) or the others (not used): each cast at the true pose before its step's move
        (true_before_first (4, 4) for the first), laid out from the agent's pose. -> the steps (n,)."""
        steps = first_step + np.arange(len(records["gt_pose"]))
        true_before = np.concatenate([np.asarray(true_before_first, np.float64)[None], np.asarray(records["gt_pose"][:-1], np.float64)])
        taken = frame_used(steps, self.keyframe_every, self.map_every)
        for index in np.flatnonzero(taken if used else ~taken):
            marks.mark(self.source, self.camera, records["tracked_pose"][index][None], true_before[index][None], int(steps[index]), self.miss_depth)
        return steps

    def curve(self) -> dict:
        """{"steps", "cells"}: the count after each chunk (metrics.json ``observed_surface_curve``)."""
        return {"steps": list(self.steps), "cells": list(self.counts)}


__all__ = ["SurfaceProgress", "cells_gained", "frame_used", "surface_stalled"]
