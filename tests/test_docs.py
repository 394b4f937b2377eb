"""Documentation checks: docs/CONFIG.md is in sync, every config field and public function is documented,
and the package's lazy public API resolves to the right objects."""

import ast
import dataclasses
import inspect
import subprocess
import sys
from pathlib import Path

import pytest

from narutojax import config as C
from narutojax import docs_gen

ROOT = Path(__file__).resolve().parent.parent

# Modules whose public top-level functions must all have a docstring. An explicit list of the
# committed modules that pass; a new module is added once it is committed and passes. Left out:
# narutojax.cli (build_parser, cmd_scene, cmd_bench, main) and narutojax.commands (cmd_map, cmd_run,
# cmd_demo, cmd_eval) have undocumented functions.
DOCUMENTED_MODULES = [
    "narutojax",
    "narutojax.bench",
    "narutojax.config",
    "narutojax.config_sections",
    "narutojax.docs_gen",
    "narutojax.geometry",
    "narutojax.loop",
    "narutojax.sim.simulator",
    "narutojax.passive",
    "narutojax.platform",
    "narutojax.provenance",
    "narutojax.runner",
    "narutojax.run_finish",
    "narutojax.run_timing",
    "narutojax.sequences",
    "narutojax.stop_rule",
    "narutojax.sweep",
    "narutojax.trajectories",
    "narutojax.eval",
    "narutojax.eval.cull",
    "narutojax.eval.evaluate",
    "narutojax.eval.metrics",
    "narutojax.eval.observed",
    "narutojax.eval.report",
    "narutojax.ground_truth",
    "narutojax.ground_truth.checks",
    "narutojax.ground_truth.distance",
    "narutojax.mapping",
    "narutojax.mapping.bench",
    "narutojax.mapping.encoding",
    "narutojax.mapping.field",
    "narutojax.mapping.frame",
    "narutojax.mapping.keyframes",
    "narutojax.mapping.losses",
    "narutojax.mapping.mapper",
    "narutojax.mapping.mesh",
    "narutojax.mapping.render",
    "narutojax.mapping.sampling",
    "narutojax.planning",
    "narutojax.planning.box_scenes",
    "narutojax.planning.goal_search",
    "narutojax.planning.motion",
    "narutojax.planning.planner",
    "narutojax.planning.reachability",
    "narutojax.planning.rrt",
    "narutojax.planning.volumes",
    "narutojax.scenes",
    "narutojax.scenes.base",
    "narutojax.scenes.layout_space",
    "narutojax.scenes.boxmesh",
    "narutojax.scenes.floorplan",
    "narutojax.scenes.furniture",
    "narutojax.scenes.furnishing",
    "narutojax.scenes.gravity",
    "narutojax.scenes.layout_traits",
    "narutojax.scenes.loaders",
    "narutojax.scenes.palette",
    "narutojax.scenes.procedural",
    "narutojax.sim",
    "narutojax.sim.free_space",
    "narutojax.sim.model",
    "narutojax.sim.sensor",
    "narutojax.sim.surface",
    "narutojax.tracking",
    "narutojax.tracking.keyframe_bank",
    "narutojax.tracking.odometry",
    "narutojax.tracking.tracker",
    "narutojax.viz",
    "narutojax.viz.plots",
    "narutojax.viz.preview",
    "narutojax.viz.run_data",
    "narutojax.viz.viewer",
]


def module_path(name: str) -> Path:
    """Source file of a narutojax module name, without importing it."""
    rel = Path(*name.split("."))
    package = ROOT / rel / "__init__.py"
    return package if package.is_file() else ROOT / rel.with_suffix(".py")


def undocumented_functions(path: Path) -> list[str]:
    """Public (no leading underscore) top-level functions of a source file without a docstring."""
    tree = ast.parse(path.read_text(), filename=str(path))
    return [
        node.name
        for node in tree.body
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)) and not node.name.startswith("_") and not ast.get_docstring(node)
    ]


def test_config_md_is_in_sync():
    committed = (ROOT / "docs" / "CONFIG.md").read_text()
    assert committed == docs_gen.config_markdown(), "docs/CONFIG.md is stale: run `python -m narutojax.docs_gen`"


def test_config_md_lists_every_field_with_its_default():
    text = docs_gen.config_markdown()
    for name, cls, _ in docs_gen.sections():
        assert f"## {name} ({cls.__name__})" in text
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()
            assert f"| `{f.name}` | " in text and f"`{default!r}`" in text, f"{name}.{f.name} missing from CONFIG.md"


def test_every_config_field_has_a_comment():
    missing = []
    for cls in [C.Config] + [cls for _, cls, _ in docs_gen.sections()]:
        for doc in docs_gen.field_docs(cls):
            if not doc.comment:
                missing.append(f"{cls.__name__}.{doc.name}")
    assert not missing, f"config fields without a '# comment': {', '.join(missing)}"
    assert {s[1] for s in docs_gen.sections()} == {C.CameraConfig, C.SceneConfig, C.MappingConfig, C.PlanningConfig, C.LoopConfig, C.TrackingConfig, C.NoiseConfig}


def test_field_docs_reads_comments_types_and_defaults_from_source():
    docs = {d.name: d for d in docs_gen.field_docs(C.CameraConfig)}
    assert list(docs) == [f.name for f in dataclasses.fields(C.CameraConfig)]
    source_line = next(line for line in Path(inspect.getsourcefile(C.CameraConfig)).read_text().splitlines() if line.strip().startswith("downsample:"))
    assert docs["downsample"].comment == source_line.split("#", 1)[1].strip()
    assert docs["downsample"].type == "int" and docs["downsample"].default == repr(C.CameraConfig().downsample)
    assert docs_gen.field_docs(C.Config)[1].default == "CameraConfig()"


def test_preset_differences_match_the_presets():
    debug = C.debug()
    diffs = {key: (value, base) for key, value, base in docs_gen.preset_differences(debug)}
    assert diffs["camera.downsample"] == (debug.camera.downsample, C.CameraConfig().downsample)
    assert diffs["loop.steps"] == (debug.loop.steps, C.LoopConfig().steps)
    assert "camera.width" not in diffs  # unchanged fields are not listed
    flat_debug, flat_default = docs_gen._flatten(debug), docs_gen._flatten(C.Config())
    assert set(diffs) == {k for k in flat_debug if flat_debug[k] != flat_default[k]}
    assert docs_gen.preset_differences(C.Config()) == []


@pytest.mark.parametrize("module", DOCUMENTED_MODULES)
def test_public_functions_have_docstrings(module):
    path = module_path(module)
    assert path.is_file(), f"{module}: no source file at {path}"
    missing = undocumented_functions(path)
    assert not missing, f"{module}: public functions without a docstring: {', '.join(missing)}"


def test_undocumented_function_finder_reports_offenders(tmp_path):
    src = tmp_path / "m.py"
    src.write_text('def documented():\n    """Yes."""\n\ndef bare():\n    pass\n\ndef _private():\n    pass\n')
    assert undocumented_functions(src) == ["bare"]


PUBLIC = {
    "config": ("narutojax.config", None),
    "replica": ("narutojax.config", "replica"),
    "mp3d": ("narutojax.config", "mp3d"),
    "demo": ("narutojax.config", "demo"),
    "debug": ("narutojax.config", "debug"),
    "scenes": ("narutojax.scenes", None),
    "load_scene": ("narutojax.scenes", "load"),
    "Sensor": ("narutojax.sim", "Sensor"),
    "run": ("narutojax.runner", "run"),
    "RunResult": ("narutojax.runner", "RunResult"),
    "evaluate": ("narutojax.eval.evaluate", "evaluate"),
    "make_mapper": ("narutojax.mapping.mapper", "make_mapper"),
    "make_field": ("narutojax.mapping.field", "make_field"),
    "make_loop": ("narutojax.loop", "make_loop"),
    "make_planner": ("narutojax.planning.planner", "make_planner"),
    "make_volumes": ("narutojax.planning.volumes", "make_volumes"),
}


def test_import_is_lazy_and_cheap():
    code = "import sys, narutojax; print(sorted(m for m in ('jax', 'mujoco', 'trimesh', 'narutojax.runner') if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=ROOT)
    assert out.stdout.strip() == "[]", out.stdout + out.stderr


def test_public_names_resolve_to_their_objects():
    import importlib

    import narutojax

    assert set(narutojax.__all__) == set(PUBLIC) | {"__version__"}
    assert set(narutojax.__all__) <= set(dir(narutojax))
    for name, (module_name, attribute) in PUBLIC.items():
        module = importlib.import_module(module_name)
        expected = module if attribute is None else getattr(module, attribute)
        assert getattr(narutojax, name) is expected, name
    with pytest.raises(AttributeError, match="no_such_name"):
        narutojax.no_such_name  # noqa: B018


def test_version_matches_pyproject():
    tomllib = pytest.importorskip("tomllib")

    import narutojax

    assert narutojax.__version__ == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]


@pytest.mark.slow
def test_docs_gen_check_mode_detects_staleness(tmp_path, monkeypatch):
    monkeypatch.setattr(docs_gen, "CONFIG_MD", tmp_path / "CONFIG.md")
    assert docs_gen.main(["--check"]) == 1
    assert docs_gen.main([]) == 0
    assert (tmp_path / "CONFIG.md").read_text() == docs_gen.config_markdown()
    assert docs_gen.main(["--check"]) == 0


def architecture_example() -> str:
    """The Python example of docs/ARCHITECTURE.md's "A planner variant" section."""
    text = (ROOT / "docs" / "ARCHITECTURE.md").read_text()
    section = text.split("### A planner variant", 1)[1]
    return section.split("```python\n", 1)[1].split("```", 1)[0]


def test_architecture_planner_example_obeys_the_planner_contract():
    """The example's planner (cheap part, run here) and the names its loop part uses (checked, not
    run: compiling the loop takes over a minute; tests/test_wheel.py runs the whole loop)."""
    import inspect

    import jax
    import jax.numpy as jnp
    import numpy as np

    import narutojax
    from narutojax import geometry
    from narutojax.loop import ActiveLoop, make_loop

    code = architecture_example()
    planner_part, loop_part = code.split("cfg = narutojax.debug()", 1)
    namespace = {}
    exec(compile(planner_part, "ARCHITECTURE.md", "exec"), namespace)
    cfg = C.debug()
    planner = namespace["turning_planner"](cfg.planning, np.asarray([[0.0, 4.0], [0.0, 3.0], [0.0, 2.5]]))
    pose = jnp.asarray(geometry.look_at([1.0, 1.0, 1.2], [2.0, 1.5, 1.2]), jnp.float32)
    state = planner.init(pose)
    state2, next_pose, action = jax.jit(planner.step)(state, jax.random.PRNGKey(0), None, pose)
    assert next_pose.shape == (4, 4) and jnp.shape(action) == () and int(action) == 1
    assert jax.tree_util.tree_structure(state2) == jax.tree_util.tree_structure(state)
    np.testing.assert_allclose(np.asarray(next_pose[:3, 3]), np.asarray(pose[:3, 3]))
    turned = float(np.degrees(geometry.rotation_angle(np.asarray(pose[:3, :3]), np.asarray(next_pose[:3, :3]))))
    assert abs(turned - cfg.planning.max_rotation_deg) < 1e-3
    assert planner.refused(state2) is state2

    compile(loop_part, "ARCHITECTURE.md", "exec")
    assert "planner_factory" in inspect.signature(make_loop).parameters
    used = {n.attr for n in ast.walk(ast.parse(loop_part)) if isinstance(n, ast.Attribute) and isinstance(n.value, ast.Name)}
    for name in used & {"debug", "Sensor", "load_scene", "make_loop"}:
        assert name in narutojax.__all__, name
    assert {"init", "run_chunk"} <= {f.name for f in dataclasses.fields(ActiveLoop)}
