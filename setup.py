"""Build of the two optional native CPU extensions: the hash-grid kernel
(narutojax/mapping/native_encoding.py) and the host-call target (narutojax/host_call.py).

Everything else about the package is in pyproject.toml. Each extension is a plain C++17 shared
library compiled against the XLA FFI headers that jaxlib ships (``jaxlib/include``; jaxlib is in
``build-system.requires``, so PEP 517 build isolation provides them). If there is no compiler or no
headers, the build prints one warning line and the package installs without it: the mapping then
uses the pure-JAX encoding (``mapping.encoding_backend = "auto"``), and the loop reaches the
simulator through ``io_callback`` (the same values; its compiled chunk is then not cached).
"""

import importlib.util
import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

SOURCES = {"narutojax.mapping._hashgrid_cpu": "narutojax/mapping/hashgrid_cpu.cc", "narutojax._host_call": "narutojax/host_call.cc"}
FALLBACKS = {"narutojax.mapping._hashgrid_cpu": "the mapping uses the pure-JAX encoding", "narutojax._host_call": "the loop's host calls use io_callback (not cached)"}


def ffi_include_dir() -> str | None:
    """jaxlib's header folder (holds xla/ffi/api/ffi.h), found without importing jaxlib."""
    spec = importlib.util.find_spec("jaxlib")
    folders = list(spec.submodule_search_locations or []) if spec is not None else []
    for folder in folders:
        include = os.path.join(folder, "include")
        if os.path.isfile(os.path.join(include, "xla", "ffi", "api", "ffi.h")):
            return include
    return None


class OptionalBuildExt(build_ext):
    """build_ext that warns in one line instead of failing when the kernel cannot be compiled."""

    def build_extension(self, ext):
        include = ffi_include_dir()
        if include is None:
            return self._skip(ext, "jaxlib's XLA FFI headers (jaxlib/include/xla/ffi/api/ffi.h) were not found")
        # -isystem: no warnings from the headers; -ffp-contract=off: see hashgrid_cpu.cc
        ext.extra_compile_args = ["-std=c++17", "-O3", "-ffp-contract=off", "-isystem", include]
        ext.extra_link_args = ["-pthread"]
        try:
            super().build_extension(ext)
        except Exception as err:  # compiler missing or failing: install without the kernel
            self._skip(ext, f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")

    def _skip(self, ext, why: str) -> None:
        print(f"WARNING: narutojax native extension {ext.name} not built ({why}); {FALLBACKS[ext.name]}", file=sys.stderr)


setup(
    ext_modules=[Extension(name, sources=[source], language="c++", optional=True) for name, source in SOURCES.items()],
    cmdclass={"build_ext": OptionalBuildExt},
)
