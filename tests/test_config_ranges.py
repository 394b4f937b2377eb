"""Every setting declares what it accepts (an interval for each number, the choices of each fixed-option
string) and a section refuses anything else when it is built, naming the field, the value and the range."""

import dataclasses
import math
import typing

import jax.numpy as jnp
import pytest

from narutojax import cli
from narutojax import config as C
from narutojax.config_sections import TRACED_PLACEHOLDER, parse_interval

FREE_STRINGS = {"scene.spec", "scene.data_root"}  # a scene spec and a folder: any text


def leaf_fields():
    """(section, class, field, type) of every leaf field of every section."""
    for section, cls in C._SECTION_CLASSES.items():
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            yield section, cls, f, hints[f.name]


def outside(interval):
    """Values just outside each finite end of an interval (the end itself where it is open), and nan."""
    values = [float("nan")]
    if math.isfinite(interval.lo):
        values.append(interval.lo - 1.0 if interval.lo_closed else interval.lo)
    if math.isfinite(interval.hi):
        values.append(interval.hi + 1.0 if interval.hi_closed else interval.hi)
    return values


NUMERIC = [(s, f.name, t) for s, _, f, t in leaf_fields() if t in (int, float)]
CHOICES = [(s, f.name) for s, _, f, t in leaf_fields() if t is str and f"{s}.{f.name}" not in FREE_STRINGS]


def test_every_number_declares_an_interval_and_every_fixed_string_its_choices():
    assert len(NUMERIC) > 150
    for section, _cls, f, kind in leaf_fields():
        if kind in (int, float):
            assert "range" in f.metadata, f"{section}.{f.name} declares no range"
            assert f.default in f.metadata["range"], f"{section}.{f.name}: default {f.default} outside {f.metadata['range'].text}"
        if kind is str and f"{section}.{f.name}" not in FREE_STRINGS:
            assert f.default in f.metadata.get("choices", ()), f"{section}.{f.name} declares no choices holding its default"


@pytest.mark.parametrize("section,name,kind", NUMERIC, ids=[f"{s}.{n}" for s, n, _ in NUMERIC])
def test_a_value_outside_each_range_is_refused_naming_field_value_and_range(section, name, kind):
    cls = C._SECTION_CLASSES[section]
    interval = next(f for f in dataclasses.fields(cls) if f.name == name).metadata["range"]
    for value in outside(interval):
        if kind is int and not math.isfinite(value):
            continue
        value = int(value) if kind is int else value
        with pytest.raises(ValueError) as err:
            dataclasses.replace(cls(), **{name: value})
        message = str(err.value)
        assert f"{section}.{name}" in message and interval.text in message and repr(value) in message, message
    for end, closed in ((interval.lo, interval.lo_closed), (interval.hi, interval.hi_closed)):
        if closed and math.isfinite(end):  # a closed end is accepted
            dataclasses.replace(cls(), **{name: int(end) if kind is int else end})


@pytest.mark.parametrize("section,name", CHOICES, ids=[f"{s}.{n}" for s, n in CHOICES])
def test_a_string_outside_its_choices_is_refused_naming_them(section, name):
    cls = C._SECTION_CLASSES[section]
    choices = next(f for f in dataclasses.fields(cls) if f.name == name).metadata["choices"]
    with pytest.raises(ValueError, match=rf"config field {section}\.{name} must be one of .*got 'bogus'"):
        C.override(C.Config(), [f"{section}.{name}=bogus"])
    for option in choices:
        C.override(C.Config(), [f"{section}.{name}={option}"])


@pytest.mark.parametrize(
    "assignment,message",
    [
        ("mapping.lr=-1", "config field mapping.lr must be in (0, inf), got -1.0"),
        ("mapping.w_sdf=-3", "config field mapping.w_sdf must be in [0, inf), got -3.0"),
        ("mapping.map_iters=0", "config field mapping.map_iters must be in [1, inf), got 0"),
        ("planning.collision_margin=-1", "config field planning.collision_margin must be in [0, inf), got -1.0"),
        ("loop.egress_max_escape=2", "config field loop.egress_max_escape must be in [0, 1], got 2.0"),
        ("camera.downsample=0", "config field camera.downsample must be in [1, inf), got 0"),
    ],
)
def test_the_bad_values_a_new_user_tried_are_refused_in_one_line(assignment, message, capsys):
    status = cli.main(["run", "procedural:room", "--preset", "debug", "--steps", "2", "--set", assignment, "--out", "/nonexistent/never-written"])
    err = capsys.readouterr().err
    assert status == 2 and err.strip() == f"narutojax run: error: {message}"


def test_traced_placeholders_tracers_and_presets_pass():
    for build in (C.demo, C.debug, C.replica, lambda: C.mp3d("x"), C.Config):
        C.untraced(build())  # every traced field holds the placeholder string
    assert C.untraced(C.demo()).mapping.lr == TRACED_PLACEHOLDER
    traced = C.with_traced(C.demo().mapping, {"lr": jnp.float32(-1.0)})  # data inside a jitted loop is not checked here
    assert float(traced.lr) == -1.0
    with pytest.raises(ValueError, match=r"config field mapping.lr must be in \(0, inf\), got '<nope>'"):
        dataclasses.replace(C.demo().mapping, lr="<nope>")


def test_intervals_parse_and_contain():
    half_open = parse_interval("(0, 1]")
    assert 1.0 in half_open and 0.5 in half_open and 0.0 not in half_open and 1.5 not in half_open
    assert float("inf") not in parse_interval("[0, inf)") and float("inf") in parse_interval("[0, inf]")
    for bad in ("0, 1", "[1, 0]", "[0; 1]", "[a, b]"):
        with pytest.raises(ValueError):
            parse_interval(bad)
