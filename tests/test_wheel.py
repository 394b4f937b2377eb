"""Packaging: the wheel builds, installs into a fresh virtual environment and runs the debug config.

The fresh venv gets no downloads: the wheel is installed with ``--no-deps --no-index`` and the
dependencies are made visible through a ``.pth`` file naming this interpreter's site-packages. A
``.pth`` line only appends a directory to ``sys.path`` (``.pth`` files inside it are not processed),
so the project's editable-install hook stays inactive and ``import narutojax`` must find the
wheel's copy. The wheel is built from a copy of the source tree (the files git tracks or would
track), so no ``build/`` folder is left in the repository. The build backend (setuptools) comes
from pip's configured index, as for any ``pip wheel``.
"""

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

from narutojax.config import debug

ROOT = Path(__file__).resolve().parent.parent

SCRIPT = """
import sys
from pathlib import Path

import narutojax

here = Path(narutojax.__file__).resolve()
assert here.is_relative_to(Path(sys.prefix).resolve()), f"narutojax imported from {here}, not from the fresh venv {sys.prefix}"
scene = narutojax.scenes.load("procedural:room")
print("scene", scene.name, scene.n_faces)
sensor = narutojax.Sensor(scene, narutojax.config.debug().camera)
from narutojax.runner import start_pose
rgb, depth = sensor.render(start_pose(sensor, 0))
print("render", rgb.shape, float((depth > 0).mean()))
sensor.close()
result = narutojax.run(narutojax.config.debug(), progress=False)
print("steps", result.metrics["steps"], "completion_ratio", result.metrics["completion_ratio"])
"""


def source_files() -> list[str]:
    """Paths (relative to the repo) that git tracks or would track, and that exist."""
    out = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"], cwd=ROOT, capture_output=True, check=True)
    return sorted({p for p in out.stdout.decode().split("\0") if p and (ROOT / p).is_file()})


def source_packages() -> set[str]:
    """Dotted names of every package (folder with an __init__.py) under narutojax/ in the source."""
    return {".".join(p.parent.relative_to(ROOT).parts) for p in (ROOT / "narutojax").rglob("__init__.py") if "__pycache__" not in p.parts}


def clean_env() -> dict:
    """The environment without variables that would put the repository on sys.path."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV", "PYTHONSTARTUP")}
    env["JAX_PLATFORMS"] = env.get("JAX_PLATFORMS", "cpu")
    return env


def run(cmd, cwd, timeout=120) -> subprocess.CompletedProcess:
    """Run a command, failing the test with its output if it exits non-zero."""
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=clean_env(), capture_output=True, text=True, timeout=timeout)
    assert proc.returncode == 0, f"{' '.join(map(str, cmd))} exited {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc


@pytest.mark.integration
def test_wheel_builds_installs_and_runs_debug(tmp_path):
    src = tmp_path / "src"
    for rel in source_files():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / rel, src / rel)

    dist = tmp_path / "dist"
    run([sys.executable, "-m", "pip", "wheel", src, "--no-deps", "-w", dist], cwd=tmp_path, timeout=300)
    wheels = list(dist.glob("narutojax-*.whl"))
    assert len(wheels) == 1, wheels
    with zipfile.ZipFile(wheels[0]) as zf:
        names = zf.namelist()
    packaged = {str(Path(n).parent).replace("/", ".") for n in names if n.endswith("/__init__.py")}
    assert packaged == source_packages(), f"packages missing from the wheel: {sorted(source_packages() - packaged)}"
    assert not any(n.startswith(("tests/", "experiments/", "notebooks/")) for n in names)

    venv = tmp_path / "venv"
    run([sys.executable, "-m", "venv", "--without-pip", venv], cwd=tmp_path)
    python = venv / "bin" / "python"
    run([sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", wheels[0]], cwd=tmp_path, timeout=180)
    fresh_site = Path(run([python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], cwd=tmp_path).stdout.strip())
    deps = sorted({sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]})
    (fresh_site / "zz_narutojax_test_deps.pth").write_text("".join(f"{d}\n" for d in deps))

    cwd = tmp_path / "cwd"
    cwd.mkdir()
    where = run([python, "-c", "import narutojax; print(narutojax.__file__)"], cwd=cwd).stdout.strip()
    assert Path(where).resolve().is_relative_to(venv.resolve()), f"narutojax came from {where}, not from the wheel in {venv}"
    assert not Path(where).resolve().is_relative_to(ROOT)
    assert "usage: narutojax" in run([venv / "bin" / "narutojax", "--help"], cwd=cwd).stdout

    out = run([python, "-c", SCRIPT], cwd=cwd, timeout=600).stdout
    assert "scene procedural:room" in out and "render (" in out, out
    assert float(out.split("render ")[1].split(")")[1].split()[0]) > 0.5, out  # most pixels of a free pose hit a wall
    steps = int(out.split("steps ")[1].split()[0])
    assert steps == debug().loop.steps, out
    assert not any(cwd.iterdir()), f"run(config) with out_dir=None must write nothing, found {sorted(cwd.iterdir())}"
