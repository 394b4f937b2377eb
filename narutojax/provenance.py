"""Which code produced a result: a fingerprint of the package's own source files.

Sweeps reuse finished jobs across sessions, and a table that pairs a row run today with a baseline
run sessions ago compares two programs, not one switch. Every run records ``code_fingerprint`` in
metrics.json, and the experiment tables say where paired runs do not share it.
"""

from __future__ import annotations

import functools
import hashlib
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parent
SOURCE_SUFFIXES = (".py", ".cc", ".h")


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """12 hex digits of SHA-256 over the package's source files (``SOURCE_SUFFIXES``; relative path and
    bytes, in sorted path order; caches and built extensions left out). The same sources give the same
    fingerprint on every machine and checkout; a comment changes it too. -> str."""
    digest = hashlib.sha256()
    files = sorted(p for p in PACKAGE.rglob("*") if p.is_file() and p.suffix in SOURCE_SUFFIXES and "__pycache__" not in p.parts)
    for path in files:
        digest.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()[:12]


def run_provenance(encoding_backend: str) -> dict:
    """What metrics.json records about the program behind a run: ``code_fingerprint`` and
    ``encoding_kernel`` (what ``mapping.encoding_backend`` resolved to, native or xla: the two kernels
    agree up to float rounding, which over an active run changes the trajectory). -> dict."""
    from narutojax.mapping.encoding import encoding_kernel

    return {"code_fingerprint": code_fingerprint(), "encoding_kernel": encoding_kernel(encoding_backend)}


def warn_kernel_fallback(encoding_backend: str) -> None:
    """Print ``kernel_fallback_notice`` to stderr where it is not empty (the runs' entry points call it)."""
    notice = kernel_fallback_notice(encoding_backend)
    if notice:
        print(notice, file=sys.stderr)


def kernel_fallback_notice(encoding_backend: str) -> str:
    """A one-line notice when ``encoding_backend="auto"`` falls back to the XLA hash-encoding kernel on
    the CPU because the native one is not built (an uninstalled checkout, a failed build), else ''.
    Such a run is valid but slower, and its trajectory differs from a native run's (float rounding),
    so a user comparing numbers should know. -> str."""
    import jax

    from narutojax.mapping import native_encoding

    if encoding_backend != "auto" or jax.default_backend() != "cpu" or native_encoding.available():
        return ""
    hint = native_encoding.build_hint()
    return (
        f"narutojax: mapping.encoding_backend='auto' runs the XLA hash-encoding kernel: the native CPU kernel is not "
        f"available ({native_encoding.unavailable_reason()}); the run is valid but slower, and its numbers differ from a "
        f"native run's by float rounding (metrics.json encoding_kernel says which ran). {hint[0].upper() + hint[1:]}"
    )
