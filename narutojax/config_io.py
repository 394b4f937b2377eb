"""Configs as JSON and as ``--set section.field=value`` overrides, and ``assemble``, the one way a
run's Config is put together (re-exported by ``narutojax.config``: ``config.load``, ``config.override``...).

Every value read from a file or a command line is coerced to its field's type, and an error names
the file, the field and the value.
"""

from __future__ import annotations

import dataclasses
import json
import math
import typing
from pathlib import Path

from narutojax.config import PRESETS, Config, LoopConfig, apply_ablation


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


def assemble(spec: str | None, preset: str | None = None, overrides: typing.Iterable[str] = (), ablation: str | None = None, **loop_fields) -> Config:
    """The one way a run's Config is put together (CLI, sweep, experiments, notebooks).

    In this order: the preset (None: ``replica`` / ``mp3d`` for ``replica:`` / ``mp3d:`` specs, else
    ``demo``; ``replica`` and ``mp3d`` take the scene name after the colon), the scene ``spec``
    (None or "": the preset's own scene), ``loop_fields`` (``LoopConfig`` fields, e.g. ``steps=50``,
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
    known = {f.name for f in dataclasses.fields(LoopConfig)}
    unknown = sorted(set(loop_fields) - known)
    if unknown:
        raise ValueError(f"unknown loop field(s) {', '.join(unknown)}; LoopConfig has: {', '.join(sorted(known))}")
    loop = dataclasses.replace(config.loop, **{k: v for k, v in loop_fields.items() if v is not None})
    if ablation is not None:
        loop = dataclasses.replace(loop, ablation=ablation)
    config = override(dataclasses.replace(config, loop=loop), overrides)
    return apply_ablation(config)
