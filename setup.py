"""The package layout and the C kernels, compiled when the package is built or installed
(metadata: pyproject.toml).

Each kernel is one C source, built into plain C shared libraries beside it that ruig.native
loads with ctypes (they are not Python modules): one for the compiler's default target, and on
x86-64 one for each of the x86-64-v3 (AVX2, FMA) and x86-64-v4 (AVX-512) levels. At run time
ruig.native loads the one for the CPU it runs on, so a wheel built on one machine runs at full
speed on another. (GCC's ``target_clones`` would make one library, but it measured 1.3x slower
for FADE on an AVX2-only AMD EPYC: the cloned helpers are no longer inlined.) The SHA-256 of
the source is compiled in (``ruig_source_sha256``), so that a library left over from an
edited source is refused at load time instead of run. A library that does not compile is
skipped with a warning; RUIG then uses the next level down, or its torch code.
"""

from __future__ import annotations

import hashlib
import platform
import runpy
import tempfile
from pathlib import Path

from setuptools import Extension, find_namespace_packages, setup
from setuptools.command.build_ext import build_ext

HERE = Path(__file__).resolve().parent
# The flags live in ruig/build_flags.py (plain data), read here before the package is installed.
FLAGS = runpy.run_path(str(HERE / "ruig" / "build_flags.py"))
BASE, GCC_X86_GATHER, X86_LEVELS = list(FLAGS["BASE"]), list(FLAGS["GCC_X86_GATHER"]), FLAGS["X86_LEVELS"]
KERNELS = {name: (src, list(extra)) for name, (src, extra) in FLAGS["KERNELS"].items()}
ON_X86_64 = platform.machine().lower() in ("x86_64", "amd64")


def extensions() -> list[Extension]:
    out = []
    for name, (src, extra) in KERNELS.items():
        out.append(Extension(name, sources=[src], extra_compile_args=BASE + extra, optional=True))
        for level in X86_LEVELS if ON_X86_64 else ():
            out.append(Extension(f"{name}_{level.replace('-', '_')}", sources=[src],
                                 extra_compile_args=BASE + extra + [f"-march={level}"], optional=True))
    return out


class BuildKernels(build_ext):
    """build_ext for plain C libraries: the source's hash compiled in, and GCC's gather tuning
    where the compiler takes it."""

    def build_extension(self, ext):
        source = (HERE / ext.sources[0]).read_text().encode()  # as ruig.native hashes it (newlines read alike)
        ext.define_macros = [("RUIG_SOURCE_SHA256", '"' + hashlib.sha256(source).hexdigest() + '"')]
        if ON_X86_64 and self._accepts(GCC_X86_GATHER):
            ext.extra_compile_args = ext.extra_compile_args + GCC_X86_GATHER
        super().build_extension(ext)

    def get_export_symbols(self, ext):  # a C library: no PyInit_ function to export
        return []

    def _accepts(self, flags: list[str]) -> bool:
        """Whether this compiler takes ``flags`` (asked once per flag set)."""
        key = tuple(flags)
        cache = self.__dict__.setdefault("_accepted", {})
        if key not in cache:
            with tempfile.TemporaryDirectory() as tmp:
                probe = Path(tmp) / "probe.c"
                probe.write_text("int ruig_probe(void) { return 0; }\n")
                try:
                    self.compiler.compile([str(probe)], output_dir=tmp, extra_postargs=list(flags))
                    cache[key] = True
                except Exception:  # CompileError, or no compiler at all
                    cache[key] = False
        return cache[key]


def config_packages() -> dict[str, list[str]]:
    """``conf/`` ships as ``ruig.conf``, each folder of YAML (a config group) as a package of
    it, found here so that a new group cannot be left out of the wheel."""
    groups = sorted({p.parent for p in (HERE / "conf").rglob("*.yaml")})
    return {".".join(("ruig", "conf") + p.relative_to(HERE / "conf").parts): ["*.yaml"] for p in groups}


# data files shipped inside the ruig packages (the C sources are built, and also shipped)
PACKAGE_DATA = {
    "ruig.optics.data": ["*.csv", "*.md"],
    "ruig.metrics.data": ["*.json", "*.txt", "*.md"],
    "ruig.render": ["*.c"],
    "ruig.weights": ["*.safetensors", "*.md"],
    "ruig.metrics": ["*.c"],
    "ruig.nn": ["*.c"],
}
CONF = config_packages()
setup(package_dir={"ruig": "ruig", "ruig.conf": "conf"},
      packages=find_namespace_packages(include=["ruig", "ruig.*"], exclude=["*.__pycache__", "ruig.conf*"]) + list(CONF),
      package_data=PACKAGE_DATA | CONF, ext_modules=extensions(), cmdclass={"build_ext": BuildKernels})
