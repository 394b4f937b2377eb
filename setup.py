"""Build of the optional native CPU hash-grid kernel (narutojax/mapping/native_encoding.py).

Everything else about the package is in pyproject.toml. The extension is a plain C++17 shared
library compiled against the XLA FFI headers that jaxlib ships (``jaxlib/include``; jaxlib is in
``build-system.requires``, so PEP 517 build isolation provides them). If there is no compiler or no
headers, the build prints one warning line and the package installs without it; the mapping then
uses the pure-JAX encoding (``mapping.encoding_backend = "auto"``).
"""

import importlib.util
import os
import sys

from setuptools import Extension, setup
from setuptools.command.build_ext import build_ext

SOURCE = "narutojax/mapping/hashgrid_cpu.cc"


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
            return self._skip("jaxlib's XLA FFI headers (jaxlib/include/xla/ffi/api/ffi.h) were not found")
        # -isystem: no warnings from the headers; -ffp-contract=off: see hashgrid_cpu.cc
        ext.extra_compile_args = ["-std=c++17", "-O3", "-ffp-contract=off", "-isystem", include]
        ext.extra_link_args = ["-pthread"]
        try:
            super().build_extension(ext)
        except Exception as err:  # compiler missing or failing: install without the kernel
            self._skip(f"{type(err).__name__}: {str(err).splitlines()[0] if str(err) else ''}")

    def _skip(self, why: str) -> None:
        print(f"WARNING: narutojax native hash-grid kernel not built ({why}); the mapping uses the pure-JAX encoding", file=sys.stderr)


setup(
    ext_modules=[Extension("narutojax.mapping._hashgrid_cpu", sources=[SOURCE], language="c++", optional=True)],
    cmdclass={"build_ext": OptionalBuildExt},
)
