"""The prepared GPU check (issue 39, ``make gpu-check`` on a machine with a GPU): one JSON of what the
same code does there, for docs/RESULTS.md beside the CPU's figures.

It records the machine (JAX's backend and devices, the Python and package versions), runs the tests
marked ``gpu`` (``tests/test_gpu.py``: skipped without a GPU), ``narutojax bench --json`` and a
demo-preset run (``--steps``, 300 by default) on the built-in room, each in a subprocess with its own
time limit, and writes ``<out>/<device>.json`` (``--out``, default experiments/results/gpu_check).
On a CPU-only machine it runs the same steps (the device is then "cpu"), which is how the script
itself is checked here.

    python experiments/gpu_check.py --steps 300 --out experiments/results/gpu_check
"""

from __future__ import annotations

import argparse
import json
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def machine() -> dict:
    """The backend, devices and versions this process sees."""
    import jax
    import jaxlib
    import mujoco

    devices = jax.devices()
    return {
        "backend": jax.default_backend(),
        "devices": [str(d) for d in devices],
        "device_kind": devices[0].device_kind if devices else None,
        "python": platform.python_version(),
        "jax": jax.__version__,
        "jaxlib": jaxlib.__version__,
        "mujoco": mujoco.__version__,
    }


def timed_run(name: str, argv: list[str], limit_s: float) -> dict:
    """Run ``argv`` (a subprocess, ``limit_s`` at most). -> {"rc", "seconds", "tail"} (the output's last
    lines) and "json": the JSON object its stdout ends with, if any (bench --json prints one)."""
    start = time.perf_counter()
    try:
        done = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=limit_s)
        rc, stdout, text = done.returncode, done.stdout, done.stdout + done.stderr
    except subprocess.TimeoutExpired as expired:
        stdout = (expired.stdout or b"").decode() if isinstance(expired.stdout, bytes) else (expired.stdout or "")
        rc, text = 124, f"{name}: over its {limit_s:.0f} s limit\n" + stdout
    print(f"gpu_check: {name} rc={rc} in {time.perf_counter() - start:.1f} s", flush=True)
    return {"rc": rc, "seconds": round(time.perf_counter() - start, 1), "tail": text.strip().splitlines()[-15:], "json": last_json(stdout)}


def last_json(text: str) -> dict | None:
    """The JSON object (its opening brace at a line's start) that ends ``text``, or None."""
    start = text.rfind("\n{") + 1 if "\n{" in text else text.find("{")
    if start < 0:
        return None
    try:
        return json.loads(text[start:])
    except ValueError:
        return None


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=300, help="steps of the demo-preset run")
    p.add_argument("--out", default=str(ROOT / "experiments" / "results" / "gpu_check"), help="folder of the JSON")
    p.add_argument("--limit", type=float, default=280.0, help="seconds the three steps may take together")
    args = p.parse_args(argv)
    info = machine()
    budget = args.limit
    python = sys.executable
    report = {"machine": info, "started": time.strftime("%Y-%m-%dT%H:%M:%S")}
    report["tests"] = timed_run("tests", [python, "-m", "pytest", "-q", "-m", "gpu", "-p", "no:cacheprovider", "tests/test_gpu.py"], 0.1 * budget)
    report["tests"].pop("json")
    report["bench"] = timed_run("bench", [python, "-m", "narutojax.cli", "bench", "--json"], 0.35 * budget)
    report["bench"]["figures"] = report["bench"].pop("json")
    with tempfile.TemporaryDirectory() as folder:
        run = [python, "-m", "narutojax.cli", "run", "procedural:room", "--preset", "demo", "--steps", str(args.steps), "--out", folder, "--no-progress"]
        report["demo"] = timed_run("demo", run, 0.55 * budget)
        report["demo"].pop("json")
        metrics, timing = Path(folder) / "metrics.json", Path(folder) / "timing.json"
        if metrics.is_file():
            m, t = json.loads(metrics.read_text()), json.loads(timing.read_text())
            keys = ("completion_ratio", "accuracy_cm", "gt_collisions", "outside_poses", "steps", "wall_time_s", "encoding_kernel", "code_fingerprint")
            report["demo"]["metrics"] = {k: m.get(k) for k in keys}
            report["demo"]["timing"] = {k: t.get(k) for k in ("loop_ms_per_step", "loop_compile_s", "init_and_first_frame_s", "mapping_update_ms", "evaluate_s")}
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    name = (info["device_kind"] or info["backend"]).lower().replace(" ", "_")
    (out / f"{name}.json").write_text(json.dumps(report, indent=1) + "\n")
    print(f"gpu_check: wrote {out / (name + '.json')}")
    return 0 if all(report[k]["rc"] == 0 for k in ("tests", "bench", "demo")) else 1


if __name__ == "__main__":
    sys.exit(main())
