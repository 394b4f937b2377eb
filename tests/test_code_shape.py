"""The shape of the code: no function in narutojax/ longer than 100 lines (issue 38).

A function on the ceiling list may be longer, at most its listed length, until it is split into parts
that can be tested alone (the list is empty: every factory is split). A new function over the limit,
or a listed one that grows, fails here."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LIMIT = 100
NOT_YET_SPLIT: dict = {}  # (file, function): its length today, the most it may have (none left)


def _visit(node, rel: str, prefix: str, lengths: dict) -> None:
    for child in ast.iter_child_nodes(node):
        if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
            lengths[(rel, prefix + child.name)] = child.end_lineno - child.lineno + 1
            _visit(child, rel, prefix + child.name + ".", lengths)
        elif isinstance(child, ast.ClassDef):
            _visit(child, rel, prefix + child.name + ".", lengths)


def function_lengths():
    """{(file, qualified name): lines} of every function and method in narutojax/."""
    lengths = {}
    for path in sorted((ROOT / "narutojax").rglob("*.py")):
        _visit(ast.parse(path.read_text()), path.relative_to(ROOT).as_posix(), "", lengths)
    return lengths


def test_no_function_is_longer_than_the_limit():
    lengths = function_lengths()
    too_long = {key: n for key, n in lengths.items() if n > NOT_YET_SPLIT.get(key, LIMIT)}
    assert not too_long, f"over {LIMIT} lines (or longer than their listed ceiling): {too_long}"
    split = [key for key in NOT_YET_SPLIT if lengths.get(key, 0) <= LIMIT]
    assert not split, f"now within {LIMIT} lines: drop them from NOT_YET_SPLIT: {split}"


def test_the_measure_counts_nested_functions_and_methods():
    lengths = function_lengths()
    assert lengths[("narutojax/runner.py", "run")] <= LIMIT
    assert any(name.startswith("make_efficient_planner.") for _, name in lengths)  # the closures inside a factory
    assert any("." in name and not name.startswith("make_") for _, name in lengths)  # methods


def planner_field_reads():
    """[(file, line, field)] where code outside narutojax/planning/ reads a field of a planner's state
    (``<x>.planner.<field>``, or ``getattr(<x>.planner, "<field>")``): the host reaches a planner only
    through its protocol hooks (``planning.protocol``)."""
    import dataclasses

    from narutojax.planning.planner_state import PlannerState

    fields = {f.name for f in dataclasses.fields(PlannerState)}
    found = []
    for path in sorted((ROOT / "narutojax").rglob("*.py")):
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("narutojax/planning/"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and isinstance(node.value, ast.Attribute) and node.value.attr == "planner" and node.attr in fields:
                found.append((rel, node.lineno, node.attr))
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "getattr" and len(node.args) > 1 and isinstance(node.args[0], ast.Attribute) and node.args[0].attr == "planner":
                name = getattr(node.args[1], "value", None)  # a hook lookup (summary, timing, ...) is the protocol; a state field is not
                if name in fields:
                    found.append((rel, node.lineno, name))
    return found


def test_only_the_planning_package_reads_planner_state_fields():
    assert planner_field_reads() == []


HOST_LOOP_MODULES = ("narutojax/loop.py", "narutojax/runner.py", "narutojax/run_parts.py", "narutojax/run_finish.py", "narutojax/run_timing.py", "narutojax/passive.py", "narutojax/sequences.py")


def sensor_reaches(package: Path = ROOT / "narutojax"):
    """[(file, line, what)] where code outside narutojax/sim/ reaches the MuJoCo sensor behind a
    simulator (reads an attribute ``sensor``), or where the host loop's modules (``HOST_LOOP_MODULES``)
    import the ``Sensor`` itself instead of going through the simulator (``sim.simulator``)."""
    found = []
    for path in sorted(package.rglob("*.py")):
        rel = path.relative_to(package.parent).as_posix()
        if rel.startswith("narutojax/sim/"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Attribute) and node.attr == "sensor":
                found.append((rel, node.lineno, ast.unparse(node)))
            if rel in HOST_LOOP_MODULES and isinstance(node, ast.ImportFrom) and any(alias.name == "Sensor" for alias in node.names):
                found.append((rel, node.lineno, f"from {node.module} import Sensor"))
            if isinstance(node, ast.Call) and getattr(node.func, "id", None) == "getattr" and len(node.args) > 1 and getattr(node.args[1], "value", None) == "sensor":
                found.append((rel, node.lineno, ast.unparse(node)))
    return found


def test_nothing_outside_sim_reaches_the_sensor_behind_a_simulator():
    assert sensor_reaches() == []


def test_the_sensor_check_finds_each_kind_of_reach(tmp_path):
    package = tmp_path / "narutojax"
    (package / "sim").mkdir(parents=True)
    (package / "sim" / "simulator.py").write_text("def ok(sim):\n    return sim.sensor\n")  # sim/ may
    (package / "probe.py").write_text("def f(loop):\n    return loop.host.sensor.render_pixels\n")
    (package / "runner.py").write_text("from narutojax.sim import Sensor\n\n\ndef g(h):\n    return getattr(h, 'sensor', None)\n")
    assert sorted(sensor_reaches(package)) == [
        ("narutojax/probe.py", 2, "loop.host.sensor"),
        ("narutojax/runner.py", 1, "from narutojax.sim import Sensor"),
        ("narutojax/runner.py", 5, "getattr(h, 'sensor', None)"),
    ]
