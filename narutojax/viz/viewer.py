"""The run viewer: an interactive 3D view of a run in the browser (or inline in a notebook), on viser.

``narutojax view RUN`` (``view_run``) serves a finished run folder; ``narutojax run ... --viewer``
(``LiveViewer``, the runner's chunk hook) serves the run as it goes. One ``RunViewer`` draws a
``RunData`` (``narutojax.viz.run_data``): the mesh (the latest snapshot at or before the step, the
final mesh from step T on), the trajectory up to the step, camera frustums along it and the camera at
the step, the observe stops with their look directions, the planner's goal and look-at targets (as
sampled after each chunk: ``goals.npz``), the observed grid vertices coloured by
sigma^2 (log scale, viridis), and a step slider that scrubs them all; the uncertainty-sum and
completion curves sit in the panel beside the view.

Needs the ``viewer`` extra (``pip install 'narutojax[viewer]'``); the server listens on 127.0.0.1
unless told otherwise. World z is up; cameras are OpenCV (x right, y down, z forward), as viser's
frustums are.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np

from narutojax.viz import run_data as rd

INSTALL_HINT = "pip install 'narutojax[viewer]'"
TRAJECTORY_RGB = (230, 90, 30)
CAMERA_RGB = (220, 30, 30)
HISTORY_RGB = (90, 90, 90)
STOP_RGB = (30, 120, 230)
GOAL_RGB = (20, 170, 60)
TARGET_RGB = (200, 40, 200)
MAX_HISTORY_FRUSTUMS = 60
STEP_AXIS = {"x": {"time": False}}  # uPlot reads x as time stamps unless told


def require_viser():
    """The viser module, or a ``ViewerMissing`` error that says how to install it."""
    try:
        import viser
    except ImportError as err:
        raise rd.ViewerMissing(f"the viewer needs viser, not installed here ({err}); install the extra: {INSTALL_HINT}") from err
    return viser


class RunViewer:
    """A viser server drawing one run, with a step slider. data: RunData; host/port: where to listen
    (port 0: a free one); step: the slider's first position (None: the last step)."""

    def __init__(self, data: rd.RunData, host: str = "127.0.0.1", port: int = 0, step: int | None = None):
        viser = require_viser()
        self._tf = viser.transforms
        self.data = data
        self.lock = threading.RLock()
        self.server = viser.ViserServer(host=host, port=port or free_port(host), verbose=False)
        self.host = host
        self.server.scene.set_up_direction("+z")
        self._meshes: dict = {}  # step -> scene handle (added on first use, then shown or hidden)
        self._history: list = []  # (pose index, frustum handle)
        self._uncertainty = None
        self._sigma2_key = None
        self._framed = data.sigma2 is not None  # pages framed on the scene's grid (a live run: once it comes)
        self._last_steps = data.steps  # the slider follows a growing run while it stands at the last step
        self._build_gui(step)
        self.refresh()

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return self.server.get_port()

    @property
    def url(self) -> str:
        """The page's address."""
        return f"http://{self.host}:{self.port}"

    def _build_gui(self, step: int | None) -> None:
        gui = self.server.gui
        self.title = gui.add_markdown(f"**{self.data.name}**")
        self.slider = gui.add_slider("step", min=0, max=max(self.data.steps, 1), step=1, initial_value=self.data.steps if step is None else int(step))
        self.show = {name: gui.add_checkbox(name, initial_value=True) for name in ("mesh", "trajectory", "cameras", "stops", "goal", "uncertainty")}
        self.top = gui.add_slider("most uncertain (%)", min=1, max=100, step=1, initial_value=10, hint="the share of the observed grid vertices shown: those with the largest sigma^2")
        self.status = gui.add_markdown("")
        self.curves = None
        self.completion_plot = None
        self.slider.on_update(lambda _: self.set_step(int(self.slider.value)))
        for box in self.show.values():
            box.on_update(lambda _: self.set_step(int(self.slider.value)))
        self.top.on_update(lambda _: self.refresh(uncertainty=True))

    def _update_curves(self) -> None:
        data, gui = self.data, self.server.gui
        if data.uncertainty_sum is not None and len(data.uncertainty_sum) >= 2:
            series = (np.arange(1, len(data.uncertainty_sum) + 1, dtype=np.float64), np.asarray(data.uncertainty_sum, np.float64))
            if self.curves is None:
                self.curves = gui.add_uplot(series, ({"label": "step"}, {"label": "uncertainty sum", "stroke": "#e0561e", "width": 2}), title="uncertainty sum near surfaces", aspect=1.6, scales=STEP_AXIS)
            else:
                self.curves.data = series
        steps, ratio = data.completion.get("steps", []), data.completion.get("ratio", [])
        if len(steps) >= 1:
            series = (np.asarray(steps, np.float64), np.asarray(ratio, np.float64))
            if self.completion_plot is None:
                spec = ({"label": "step"}, {"label": "completion ratio (%)", "stroke": "#1e78e6", "width": 2, "points": {"show": True}})
                self.completion_plot = gui.add_uplot(series, spec, title="completion ratio (%)", aspect=1.6, scales=STEP_AXIS)
            else:
                self.completion_plot.data = series

    def replace_data(self, data: rd.RunData) -> None:
        """Show another RunData (a new trial, the finished folder): drop the old meshes and cameras, redraw."""
        with self.lock:
            if data.steps < self._last_steps:  # a new run: follow it from its start
                self._last_steps = 0
            for handle in list(self._meshes.values()) + [h for _, h in self._history]:
                handle.remove()
            self._meshes, self._history, self._sigma2_key = {}, [], None
            if self._uncertainty is not None:
                self._uncertainty.remove()
                self._uncertainty = None
            self.data = data
            self.title.content = f"**{data.name}**"
            self.refresh()

    def refresh(self, uncertainty: bool = False) -> None:
        """Redraw after ``data`` changed (a new chunk, the finished run): slider range, camera
        history, uncertainty points (also when ``uncertainty``), curves, then the scene at the slider's
        step (the last step when the slider stood at the last one)."""
        with self.lock:
            data = self.data
            follow = int(self.slider.value) >= self._last_steps
            if uncertainty:
                self._sigma2_key = None
            self.slider.max = max(data.steps, 1)
            self._set_initial_camera()
            every = max(1, int(np.ceil(data.steps / MAX_HISTORY_FRUSTUMS)))
            for i in range(len(self._history) * every, data.steps + 1, every):
                pose = data.poses[i]
                handle = self.server.scene.add_camera_frustum(f"/cameras/{i:05d}", fov=data.fov, aspect=data.aspect, scale=0.12, thickness=0.006, color=HISTORY_RGB, wxyz=self._wxyz(pose), position=pose[:3, 3])
                self._history.append((i, handle))
            if data.sigma2 is not None and self._sigma2_key != id(data.sigma2):
                points, values = rd.uncertainty_points(data.sigma2, top_share=float(self.top.value) / 100.0)
                self._sigma2_key = id(data.sigma2)
                if self._uncertainty is not None:
                    self._uncertainty.remove()
                    self._uncertainty = None
                if len(points):
                    voxel = float(data.sigma2["voxel"])
                    self._uncertainty = self.server.scene.add_point_cloud("/uncertainty", points, rd.colour_map(values), point_size=0.3 * voxel, point_shape="circle")
            self._update_curves()
            self._last_steps = data.steps
            self.set_step(data.steps if follow else min(int(self.slider.value), data.steps))

    def _set_initial_camera(self) -> None:
        positions = self.data.poses[:, :3, 3]
        centre = positions.mean(axis=0)
        extent = max(float(np.ptp(positions[:, :2], axis=0).max()), 2.0)
        if self.data.sigma2 is not None:  # the grid covers the scene: frame it
            shape = np.asarray(self.data.sigma2["sigma2"].shape, np.float64)
            lo = np.asarray(self.data.sigma2["origin"], np.float64)
            hi = lo + (shape - 1) * float(self.data.sigma2["voxel"])
            centre, extent = 0.5 * (lo + hi), max(float(np.max(hi[:2] - lo[:2])), 1.0)
        position = centre + np.array([0.0, -0.6 * extent, 0.85 * extent])
        camera = self.server.initial_camera
        camera.look_at, camera.position, camera.up = tuple(centre), tuple(position), (0.0, 0.0, 1.0)
        if self.data.sigma2 is not None and not self._framed:  # a live run's grid came: frame the open pages once
            self._framed = True
            for client in self.server.get_clients().values():
                client.camera.position = tuple(position)  # first: setting it moves look_at along
                client.camera.look_at = tuple(centre)
                client.camera.up_direction = (0.0, 0.0, 1.0)

    def _wxyz(self, pose: np.ndarray) -> np.ndarray:
        return self._tf.SO3.from_matrix(np.asarray(pose[:3, :3], np.float64)).wxyz

    def _mesh(self, step: int):
        if step not in self._meshes:
            self._meshes[step] = self.server.scene.add_mesh_trimesh(f"/mesh/step_{step:05d}", rd.read_mesh(self.data.meshes[step]))
        return self._meshes[step]

    def set_step(self, t: int) -> None:
        """Show the run at step ``t`` (0: the start pose; clipped to 0..T): the mesh, the path, the
        cameras and the stops up to it, the camera at it."""
        with self.lock:
            data, scene, show = self.data, self.server.scene, {k: bool(v.value) for k, v in self.show.items()}
            t = int(np.clip(t, 0, data.steps))
            if int(self.slider.value) != t:
                self.slider.value = t  # the callback comes back here with the same t
            mesh_step = data.mesh_step_at(t)
            for step in list(data.meshes):
                if step == mesh_step and show["mesh"]:
                    self._mesh(step).visible = True
                elif step in self._meshes:
                    self._meshes[step].visible = False
            positions = data.poses[: t + 1, :3, 3]
            if t >= 1 and show["trajectory"]:
                scene.add_line_segments("/trajectory", np.stack([positions[:-1], positions[1:]], axis=1).astype(np.float32), TRAJECTORY_RGB, thickness=0.02)
            else:
                scene.add_line_segments("/trajectory", np.zeros((0, 2, 3), np.float32), TRAJECTORY_RGB, visible=False)
            pose = data.poses[t]
            scene.add_camera_frustum("/camera", fov=data.fov, aspect=data.aspect, scale=0.3, thickness=0.015, color=CAMERA_RGB, wxyz=self._wxyz(pose), position=pose[:3, 3], visible=show["cameras"])
            for i, handle in self._history:
                handle.visible = show["cameras"] and i <= t
            stops, looks = data.stops()
            keep = stops <= t
            stops, looks = stops[keep], looks[keep]
            if len(stops) and show["stops"]:
                at = data.poses[stops, :3, 3].astype(np.float32)
                scene.add_point_cloud("/stops/points", at, STOP_RGB, point_size=0.12, point_shape="circle")
                scene.add_line_segments("/stops/look", np.stack([at, at + 0.6 * looks.astype(np.float32)], axis=1), STOP_RGB, thickness=0.015)
            else:
                scene.add_point_cloud("/stops/points", np.zeros((0, 3), np.float32), STOP_RGB, visible=False)
                scene.add_line_segments("/stops/look", np.zeros((0, 2, 3), np.float32), STOP_RGB, visible=False)
            self._draw_goal(data.goal_at(t) if show["goal"] else None)
            if self._uncertainty is not None:
                self._uncertainty.visible = show["uncertainty"]
            self.status.content = self._status(t, mesh_step, len(stops))

    def _draw_goal(self, sample: dict | None) -> None:
        scene = self.server.scene
        goal = None if sample is None else sample["goal"]
        targets = np.zeros((0, 3)) if sample is None else sample["targets"]
        at = np.zeros((0, 3), np.float32) if goal is None else goal[None].astype(np.float32)
        scene.add_point_cloud("/goal/point", at, GOAL_RGB, point_size=0.2, point_shape="diamond", visible=goal is not None)
        scene.add_point_cloud("/goal/targets", targets.astype(np.float32), TARGET_RGB, point_size=0.1, point_shape="circle", visible=len(targets) > 0)
        lines = np.stack([np.repeat(at, len(targets), axis=0), targets], axis=1).astype(np.float32) if goal is not None and len(targets) else np.zeros((0, 2, 3), np.float32)
        scene.add_line_segments("/goal/look", lines, TARGET_RGB, thickness=0.008, visible=len(lines) > 0)

    def _status(self, t: int, mesh_step: int | None, n_stops: int) -> str:
        from narutojax.planning.protocol import action_name

        data = self.data
        parts = [f"step **{t}** of {data.steps}" + ("" if data.final else " (running)")]
        if data.actions is not None and 1 <= t <= len(data.actions):
            parts.append(f"action {action_name(int(data.actions[t - 1]))}")
        if data.uncertainty_sum is not None and 1 <= t <= len(data.uncertainty_sum):
            parts.append(f"uncertainty sum {data.uncertainty_sum[t - 1]:.4g}")
        parts.append(f"mesh of step {mesh_step}" if mesh_step is not None else "no mesh yet")
        parts.append(f"{n_stops} stops")
        sample = data.goal_at(t)
        if sample is not None and sample["goal"] is not None:
            parts.append(f"goal {np.round(sample['goal'], 2).tolist()} (planned by step {sample['step']}), {len(sample['targets'])} look-at targets")
        return " · ".join(parts)

    def show_inline(self, height: int = 560):
        """The live page inline in a notebook (an IFrame on this server; the server runs in its own
        threads, so the cell returns at once). -> the IPython display object."""
        from IPython.display import IFrame

        return IFrame(self.url, width="100%", height=height)

    def close(self) -> None:
        """Stop the server."""
        self.server.stop()


def free_port(host: str = "127.0.0.1") -> int:
    """A TCP port free on ``host`` now."""
    import socket

    with socket.socket() as sock:
        sock.bind((host, 0))
        return int(sock.getsockname()[1])


def view_run(run_dir, host: str = "127.0.0.1", port: int = 8080, step: int | None = None, block: bool = True) -> RunViewer:
    """Serve a finished run folder (``narutojax view``). block: serve until Ctrl-C (then stop);
    else return the running viewer (a notebook, a test). -> RunViewer."""
    require_viser()
    viewer = RunViewer(rd.load_run(run_dir), host=host, port=port, step=step)
    if block:
        serve_until_interrupt(f"narutojax view: {run_dir} at {viewer.url} (Ctrl-C to stop)", viewer.close)
    return viewer


def serve_until_interrupt(message: str, close) -> None:
    """Print ``message``, keep the process (and the viewer's server threads) up until Ctrl-C, then call ``close()``."""
    print(message, flush=True)
    try:
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        close()


class LiveViewer:
    """The runner's chunk hook for ``narutojax run ... --viewer``: a RunViewer grown after each chunk.

    The runner calls ``begin`` once, ``update`` after each chunk and ``end`` after the run's files are
    written, and times the three (timing.json ``viewer_s``, ``viewer_share`` of the wall time).
    """

    def __init__(self, host: str = "127.0.0.1", port: int = 8080):
        require_viser()
        self.host, self.port = host, port
        self.viewer: RunViewer | None = None
        self.out_dir: Path | None = None

    def begin(self, out_dir, first_pose: np.ndarray, config) -> None:
        """A run starts: out_dir its folder (or None), first_pose (4, 4), config its Config."""
        import dataclasses

        fov, aspect = rd.camera_view(dataclasses.asdict(config.camera))
        data = rd.RunData(poses=np.asarray(first_pose, np.float64)[None], fov=fov, aspect=aspect, name=f"{config.scene.spec} (live)", final=False)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        if self.viewer is None:
            self.viewer = RunViewer(data, host=self.host, port=self.port)
            print(f"narutojax: live viewer at {self.viewer.url}", flush=True)
        else:
            self.viewer.replace_data(data)
        from narutojax.mapping.uncertainty_file import initial_sigma2

        self._initial = initial_sigma2(config.mapping)

    def update(self, done: int, records: dict, state, goals: dict | None = None) -> None:
        """After a chunk: records the chunk's host StepRecord arrays (pose (C, 4, 4), action (C,),
        uncertainty_sum (C,)), state the LoopState (its planner volumes give the live sigma^2), goals
        the planner's goal sample (its ``goal_sample`` hook; None without one)."""
        data = self.viewer.data
        data.extend(records["pose"], records.get("action"), records.get("uncertainty_sum"))
        if self.out_dir is not None:
            data.meshes.update(rd.snapshot_meshes(self.out_dir))
        if goals is not None:
            data.add_goal(done, goals)
        volumes = getattr(state, "volumes", None)
        if volumes is not None:
            data.sigma2 = {"sigma2": np.asarray(volumes.uncertainty), "origin": np.asarray(volumes.origin), "voxel": float(volumes.voxel), "initial_sigma2": self._initial}
        self.viewer.refresh()

    def end(self, out_dir) -> None:
        """The run's files are written: show the finished folder (final mesh, sigma^2, completion)."""
        if out_dir is not None and (Path(out_dir) / "trajectory.txt").is_file():
            self.viewer.replace_data(rd.load_run(out_dir))
        else:
            self.viewer.data.final = True
        self.viewer.refresh()

    def close(self) -> None:
        """Stop the server."""
        if self.viewer is not None:
            self.viewer.close()
