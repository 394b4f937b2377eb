"""Configuration: the whole Config, presets, traced fields, JSON and ``--set`` overrides. The sections
(CameraConfig ... NoiseConfig, one field one comment) live in ``config_sections`` and are re-exported here.

Every value defaults to SPEC (``../shared/SPEC.md``). Configs are hashable, so a whole config can
be a static argument of a jitted function. Components take the sub-config they need as an argument;
nothing reads a global config.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from dataclasses import dataclass, field
from pathlib import Path

from narutojax.config_sections import (  # noqa: F401  (the sections are part of this module's API)
    TRACED_PLACEHOLDER,
    CameraConfig,
    LoopConfig,
    MappingConfig,
    NoiseConfig,
    PlanningConfig,
    SceneConfig,
    TrackingConfig,
)


@dataclass(frozen=True)
class Config:
    name: str = "replica"  # preset name
    camera: CameraConfig = field(default_factory=CameraConfig)  # the RGB-D camera
    scene: SceneConfig = field(default_factory=SceneConfig)  # which scene and how to load it
    mapping: MappingConfig = field(default_factory=MappingConfig)  # the neural map
    planning: PlanningConfig = field(default_factory=PlanningConfig)  # goals, E-RRT, motion
    loop: LoopConfig = field(default_factory=LoopConfig)  # the active loop
    tracking: TrackingConfig = field(default_factory=TrackingConfig)  # camera tracking (Neural SLAM)
    noise: NoiseConfig = field(default_factory=NoiseConfig)  # actuation and depth noise of the simulator

    def __post_init__(self):
        if _positive(self.camera.depth_noise_std) and _positive(self.noise.depth_std):
            raise ValueError(
                f"config fields camera.depth_noise_std ({self.camera.depth_noise_std}) and noise.depth_std ({self.noise.depth_std}) are both set; "
                "camera.depth_noise_std is a deprecated alias of noise.depth_std: set only noise.depth_std"
            )


def _positive(value) -> bool:
    return isinstance(value, (int, float)) and value > 0


def depth_noise(config: Config) -> tuple[float, float]:
    """The simulator's depth noise of ``config``: (std in metres, extra std per metre of depth);
    ``noise.depth_std``, or its deprecated alias ``camera.depth_noise_std``."""
    std = config.noise.depth_std if config.noise.depth_std > 0 else config.camera.depth_noise_std
    return float(std), float(config.noise.depth_std_per_m)


# ----------------------------------------------------------------------------- traced fields

# Continuous settings that change no shape, no Python branch and no static argument: the compiled
# loop takes them as data (``LoopState.knobs``), so runs that differ only in them (a sweep over a
# loss weight) share one compiled program. Each is used only arithmetically inside jitted code.
# Left out: beta1 / beta2 (optax computes 1 - beta from them: a Python float gives the
# float64-then-rounded value, a float32 tracer another rounding), the init-only values
# (hash_init_scale, uncertainty_init: the eager init reads them) and uncertainty_min (the host's
# uncertainty file reads it from the field), and every planning field (goal_search takes
# the planning config as a static argument). docs/ARCHITECTURE.md, "Traced settings".
TRACED_FIELDS: dict[str, tuple[str, ...]] = {
    "mapping": (
        "w_rgb", "w_rgb_no_depth", "w_depth", "w_sdf", "w_free", "w_smooth", "w_uncertainty",
        "lr", "eps", "decoder_eps", "decoder_weight_decay", "uncertainty_lr", "uncertainty_net_lr", "uncertainty_eps",
        "sharpness", "truncation", "smooth_spacing", "smooth_margin",
    ),
}
_SECTION_CLASSES = {
    "camera": CameraConfig, "scene": SceneConfig, "mapping": MappingConfig, "planning": PlanningConfig, "loop": LoopConfig,
    "tracking": TrackingConfig, "noise": NoiseConfig,
}


def traced_values(config: Config) -> dict[str, dict[str, float]]:
    """The values of ``config``'s traced fields: {section: {field: float}} (``TRACED_FIELDS``)."""
    return {section: {name: float(getattr(getattr(config, section), name)) for name in names} for section, names in TRACED_FIELDS.items()}


def with_traced(section_cfg, values: dict):
    """A copy of one section's config (e.g. a ``MappingConfig``) whose traced fields hold ``values``
    (``{field: value}``, e.g. float32 tracers inside a jitted function; fields not given keep theirs).
    Such a copy is not hashable while it holds tracers: it must not become a static argument.
    -> the section's config; ValueError names a field that is not traced."""
    section = next((s for s, cls in _SECTION_CLASSES.items() if isinstance(section_cfg, cls)), None)
    allowed = TRACED_FIELDS.get(section, ())
    unknown = sorted(set(values) - set(allowed))
    if unknown:
        raise ValueError(f"with_traced: {type(section_cfg).__name__} field(s) {', '.join(unknown)} are not traced; traced: {', '.join(allowed) or 'none'}")
    return dataclasses.replace(section_cfg, **values)


def untraced(config: Config) -> Config:
    """``config`` with every traced field set to ``TRACED_PLACEHOLDER``: equal for configs that differ
    only in traced values (the compiled loop's cache key). Not a config to run."""
    sections = {section: dataclasses.replace(getattr(config, section), **{name: TRACED_PLACEHOLDER for name in names}) for section, names in TRACED_FIELDS.items()}
    return dataclasses.replace(config, **sections)


# ----------------------------------------------------------------------------- presets


def replica(scene: str = "office0") -> Config:
    """The paper's Replica protocol: 2000 steps, 1200 x 680 camera."""
    return Config(name="replica", scene=SceneConfig(spec=f"replica:{scene}"), loop=LoopConfig(steps=2000))


def mp3d(scene: str) -> Config:
    """The paper's Matterport3D protocol: 5000 steps."""
    return Config(name="mp3d", scene=SceneConfig(spec=f"mp3d:{scene}"), loop=LoopConfig(steps=5000))


def demo() -> Config:
    """A CPU-sized run of the full method on a built-in procedural scene, with the best planner where
    the paper's protocol does not apply (``planning.variant=efficient``; also the default preset of a
    mesh file). ``replica``, ``mp3d`` and ``debug`` keep the paper's planner."""
    return Config(
        name="demo",
        camera=CameraConfig(downsample=4),
        scene=SceneConfig(spec="procedural:room"),
        mapping=MappingConfig(first_frame_iters=100, mesh_voxel=0.03),
        planning=PlanningConfig(variant="efficient"),
        loop=LoopConfig(steps=300, chunk=25, checkpoint_every=100, snapshot_every=100),
    )


def debug() -> Config:
    """The smallest config that exercises every part; for tests and notebooks."""
    return Config(
        name="debug",
        camera=CameraConfig(downsample=10),
        scene=SceneConfig(spec="procedural:room:1"),
        mapping=MappingConfig(
            log2_table_size=12,
            n_rays=256,
            min_current_rays=32,
            first_frame_iters=20,
            map_iters=4,
            n_active=64,
            mesh_voxel=0.05,
            smooth_lattice=8,
        ),
        planning=PlanningConfig(top_k=64, rrt_max_nodes=1024, rrt_max_iters=400),
        loop=LoopConfig(steps=20, chunk=10, checkpoint_every=10, eval_points=20_000),
    )


PRESETS = {"replica": replica, "mp3d": mp3d, "demo": demo, "debug": debug}
ABLATIONS = ("", "no-active-rays", "uncertainty-net")


def apply_ablation(config: Config) -> Config:
    """Fold ``loop.ablation`` into the mapping config: no-active-rays turns active ray sampling
    off, uncertainty-net swaps the uncertainty grid for the MLP (the paper's ablation rows)."""
    ablation = config.loop.ablation
    if ablation not in ABLATIONS:
        raise ValueError(f"loop.ablation: unknown ablation {ablation!r}; known: no-active-rays, uncertainty-net")
    if ablation == "no-active-rays":
        return dataclasses.replace(config, mapping=dataclasses.replace(config.mapping, active_rays=False))
    if ablation == "uncertainty-net":
        return dataclasses.replace(config, mapping=dataclasses.replace(config.mapping, uncertainty="net"))
    return config


# ----------------------------------------------------------------------------- (de)serialisation


def to_dict(config) -> dict:
    """A JSON-ready nested dict of a config dataclass."""
    return dataclasses.asdict(config)


def _coerce(value, annotation, where: str):
    """Convert a JSON / command-line value to the field's type, or raise naming the field."""
    origin = typing.get_origin(annotation)
    try:
        if annotation is bool:
            if isinstance(value, str):
                low = value.strip().lower()
                if low in ("1", "true", "yes", "on"):
                    return True
                if low in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if annotation is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(value)
        if annotation is float:
            out = float(value)
            if not math.isfinite(out):
                raise ValueError(value)
            return out
        if annotation is str:
            return str(value)
        if annotation is tuple or origin is tuple:
            if isinstance(value, str):
                value = json.loads(value) if value.strip() else []
            return _to_tuple(value)
    except (TypeError, ValueError, json.JSONDecodeError) as err:
        hint = " (a JSON list, e.g. [1.0, 2.0])" if annotation is tuple or typing.get_origin(annotation) is tuple else ""
        raise ValueError(f"config field {where}: cannot use {value!r} as {getattr(annotation, '__name__', annotation)}{hint}") from err
    return value


def _to_tuple(value):
    if isinstance(value, (list, tuple)):
        return tuple(_to_tuple(v) for v in value)
    return value


def from_dict(data: dict, cls=Config, where: str = ""):
    """Build a config dataclass from a (possibly partial) nested dict; unknown keys are errors."""
    hints = typing.get_type_hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    kwargs = {}
    for key, value in data.items():
        path = f"{where}{key}"
        if key not in known:
            raise ValueError(f"unknown config field {path!r}; known: {', '.join(sorted(known))}")
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            if not isinstance(value, dict):
                raise ValueError(f"config field {path} must be a mapping, got {value!r}")
            kwargs[key] = from_dict(value, hint, path + ".")
        else:
            kwargs[key] = _coerce(value, hint, path)
    return cls(**kwargs)


DERIVED_KEY = "derived"  # config.json's section of values a run derived (not read back as config)


def save(config: Config, path: str | Path, derived: dict | None = None) -> None:
    """Write a config as JSON; ``derived`` (JSON-ready, e.g. the scene's applied 4x4
    ``scene_to_world``) goes under the top-level key ``derived``, which ``load`` skips."""
    data = to_dict(config)
    if derived:
        data[DERIVED_KEY] = derived
    Path(path).write_text(json.dumps(data, indent=2) + "\n")


def load_derived(path: str | Path) -> dict:
    """The ``derived`` section of a config.json ({} when it has none)."""
    return dict(json.loads(Path(path).read_text()).get(DERIVED_KEY, {}))


def load(path: str | Path) -> Config:
    """Read a config written by ``save``; a clear error names the file on bad content."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"config file {path} does not exist")
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ValueError(f"config file {path} is not valid JSON: {err}") from err
    if isinstance(data, dict):
        data = {k: v for k, v in data.items() if k != DERIVED_KEY}
    try:
        return from_dict(data)
    except ValueError as err:
        raise ValueError(f"config file {path}: {err}") from err


def override(config, assignments: typing.Iterable[str]):
    """Apply ``section.field=value`` strings, e.g. ``camera.downsample=4``; returns a new config."""
    for assignment in assignments:
        if "=" not in assignment:
            raise ValueError(f"override {assignment!r} must look like section.field=value")
        key, raw = assignment.split("=", 1)
        config = _set_path(config, key.strip().split("."), raw, key.strip())
    return config


def _set_path(obj, parts: list[str], raw: str, full: str):
    name = parts[0]
    known = {f.name for f in dataclasses.fields(obj)}
    if name not in known:
        raise ValueError(f"unknown config field {full!r}; {type(obj).__name__} has: {', '.join(sorted(known))}")
    current = getattr(obj, name)
    if len(parts) == 1:
        if dataclasses.is_dataclass(current):
            raise ValueError(f"config field {full!r} is a section; set one of its fields")
        hint = typing.get_type_hints(type(obj))[name]
        return dataclasses.replace(obj, **{name: _coerce(raw, hint, full)})
    if not dataclasses.is_dataclass(current):
        raise ValueError(f"config field {'.'.join(full.split('.')[:1])!r} has no sub-fields")
    return dataclasses.replace(obj, **{name: _set_path(current, parts[1:], raw, full)})


# ----------------------------------------------------------------------------- assembly


BUILT_IN_KINDS = ("procedural", "replica", "mp3d")  # scene spec kinds that are not a mesh file path


def is_mesh_file_spec(spec: str) -> bool:
    """Whether a scene spec names a mesh file (not ``procedural:`` / ``replica:`` / ``mp3d:``), as
    ``scenes.load`` reads it."""
    return bool(spec) and spec.split(":", 1)[0] not in BUILT_IN_KINDS


def assemble(spec: str | None, preset: str | None = None, overrides: typing.Iterable[str] = (), ablation: str | None = None, **loop_fields) -> Config:
    """The one way a run's Config is put together (CLI, sweep, experiments, notebooks).

    In this order: the preset (None: ``replica`` / ``mp3d`` for ``replica:`` / ``mp3d:`` specs, else
    ``demo``; ``replica`` and ``mp3d`` take the scene name after the colon), the scene ``spec``
    (None or "": the preset's own scene; a mesh file also sets ``loop.stop_when_done``: a run on a
    user's scan stops when done, whatever the preset), ``loop_fields`` (``LoopConfig`` fields, e.g. ``steps=50``,
    ``seed=1``; None values are skipped, so absent command-line flags can be passed through),
    ``ablation`` (None: keep ``loop.ablation``), then the ``--set`` ``overrides``
    (``section.field=value``; they come last, so they win), and ``apply_ablation`` folds
    ``loop.ablation`` into the mapping fields. -> Config; ValueError names an unknown preset,
    loop field, override or ablation.
    """
    kind = spec.split(":", 1)[0] if spec else ""
    preset = preset or (kind if kind in ("replica", "mp3d") else "demo")
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; known: {', '.join(PRESETS)}")
    if preset in ("replica", "mp3d"):
        if not spec and preset == "mp3d":
            raise ValueError("the mp3d preset needs a scene: give a spec such as mp3d:<id>")
        config = PRESETS[preset](spec.split(":", 1)[-1]) if spec else PRESETS[preset]()
    else:
        config = PRESETS[preset]()
    if spec:
        config = dataclasses.replace(config, scene=dataclasses.replace(config.scene, spec=spec))
    if is_mesh_file_spec(config.scene.spec):  # a user's scan: a budget, not a protocol (issue 37)
        config = dataclasses.replace(config, loop=dataclasses.replace(config.loop, stop_when_done=True))
    known = {f.name for f in dataclasses.fields(LoopConfig)}
    unknown = sorted(set(loop_fields) - known)
    if unknown:
        raise ValueError(f"unknown loop field(s) {', '.join(unknown)}; LoopConfig has: {', '.join(sorted(known))}")
    loop = dataclasses.replace(config.loop, **{k: v for k, v in loop_fields.items() if v is not None})
    if ablation is not None:
        loop = dataclasses.replace(loop, ablation=ablation)
    config = override(dataclasses.replace(config, loop=loop), overrides)
    return apply_ablation(config)
