"""Execute every notebook here in place, headless (nbclient), and keep its outputs (``make notebooks``).

The notebooks are committed with their outputs so that a reader on a code host sees the plots; they run
at their defaults (the debug preset, 20 steps; ``NARUTOJAX_NOTEBOOK_SIZE`` / ``_STEPS`` change that).
The kernel's working folder is a scratch folder: the runs' files do not land in the checkout.

    python notebooks/refresh.py [NAME.ipynb ...]
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import nbformat
from nbclient import NotebookClient

HERE = Path(__file__).resolve().parent


def refresh(path: Path) -> int:
    """Execute one notebook and write it back with its outputs. -> the number of PNG outputs."""
    nb = nbformat.read(path, as_version=4)
    with tempfile.TemporaryDirectory(prefix="narutojax_nb_") as scratch:
        NotebookClient(nb, timeout=900, kernel_name="python3", resources={"metadata": {"path": scratch}}).execute()
    for cell in nb.cells:  # execution counts and timings change every run; the outputs are what a reader needs
        cell.get("metadata", {}).pop("execution", None)
    nbformat.write(nb, path)
    return sum(1 for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if "image/png" in o.get("data", {}))


def main(argv: list[str]) -> int:
    paths = [HERE / name for name in argv] if argv else sorted(HERE.glob("*.ipynb"))
    for path in paths:
        print(f"{path.name}: {refresh(path)} figure(s)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
