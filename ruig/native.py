"""Loading RUIG's C kernels (the render's and the metrics'), shared by both.

A kernel is one C source in the package (``ruig/render/render_kernel.c``,
``ruig/metrics/metric_kernel.c``), compiled into shared libraries beside it when the package
is built or installed (``setup.py``; after editing a source, ``pip install -e .`` again): one
for the compiler's default target and, on x86-64, one each for the x86-64-v3 (AVX2, FMA) and
x86-64-v4 (AVX-512) levels. The loader takes the highest level this CPU runs
(:func:`x86_level`), so one wheel serves every x86-64 machine at its speed. Nothing is
compiled at run time.

A library is refused, with one warning naming it and the torch code that runs instead, when
it is missing (no C compiler at install time) or when it was built from another version of
its source (the source's SHA-256 is compiled in): a stale library never runs. ``RUIG_NATIVE=0``
switches every kernel off. The ctypes argument types are read from the C prototypes
(:func:`bind`), so a binding cannot disagree with the code it calls.
"""

from __future__ import annotations

import ctypes
import hashlib
import importlib.machinery
import os
import platform
import re
import shutil
import subprocess
import warnings
from importlib import resources
from pathlib import Path
from typing import Callable, TypeVar

from ruig import build_flags

ENV_SWITCH = "RUIG_NATIVE"
#: The flags of setup.py's build, for :func:`compile_library` (benchmarks and tests).
BASE_FLAGS = ("-shared", "-fPIC", *build_flags.BASE)  # the flags setup.py builds with (ruig.build_flags)

T = TypeVar("T")


class KernelUnavailable(OSError):
    """A kernel's library is missing, or was built from another version of its source."""


def switched_off() -> bool:
    return os.environ.get(ENV_SWITCH, "1").strip().lower() in ("0", "false", "no", "off")


def source_path(package: str, name: str) -> Path:
    """The C source ``name.c`` shipped in ``package``."""
    return Path(str(resources.files(package).joinpath(f"{name}.c")))


def kernel_source(package: str, name: str) -> str:
    return source_path(package, name).read_text()


#: The x86-64 levels that setup.py builds a kernel for, highest first.
X86_LEVELS = ("x86-64-v4", "x86-64-v3")


def library_path(package: str, name: str) -> Path | None:
    """The library that setup.py built from ``package/name.c`` for this CPU: ``_name_x86_64_v4``
    or ``_v3`` (plus this Python's extension suffix) up to this CPU's :func:`x86_level`, else
    the default-target ``_name``; None where none is there."""
    folder = Path(str(resources.files(package)))
    level = x86_level()
    runs = X86_LEVELS[X86_LEVELS.index(level):] if level in X86_LEVELS else ()
    for stem in [f"_{name}_{lv.replace('-', '_')}" for lv in runs] + [f"_{name}"]:
        for suffix in importlib.machinery.EXTENSION_SUFFIXES:
            if (folder / f"{stem}{suffix}").is_file():
                return folder / f"{stem}{suffix}"
    return None


def level_of(path: Path) -> str:
    """The x86-64 level a kernel library was built for (from its name), or ``"default"``."""
    return next((lv for lv in X86_LEVELS if lv.replace("-", "_") in Path(path).name), "default")


def _string(lib: ctypes.CDLL, symbol: str) -> str:
    try:
        return ctypes.c_char_p(ctypes.addressof(ctypes.c_char.in_dll(lib, symbol))).value.decode()
    except ValueError:  # no such symbol: a library of an older build
        return ""


def open_library(path: Path, source: str) -> ctypes.CDLL:
    """The library at ``path`` with its entry points typed from ``source``;
    :class:`KernelUnavailable` where it was built from another source."""
    lib = ctypes.CDLL(str(path))
    built_from = _string(lib, "ruig_source_sha256")
    if built_from != hashlib.sha256(source.encode()).hexdigest():
        raise KernelUnavailable(f"{path} was built from another version of its source; rebuild it with "
                                "`pip install -e .` or a reinstall")
    return bind(lib, source)


def load_kernel(package: str, name: str, loader: Callable[[ctypes.CDLL], T], what: str, fallback: str) -> T | None:
    """``loader(library)`` of ``package/name.c``'s library, or None, with one RuntimeWarning
    naming ``what`` and its ``fallback``, where it is missing or stale; None, silently, where
    ``RUIG_NATIVE`` switches the kernels off."""
    if switched_off():
        return None
    path = library_path(package, name)
    try:
        if path is None:
            raise KernelUnavailable("it was not built when RUIG was installed, for want of a C compiler or "
                                    "because it did not compile; with a compiler, `pip install -e .` or a "
                                    "reinstall builds it")
        return loader(open_library(path, kernel_source(package, name)))
    except OSError as err:
        warnings.warn(f"ruig: {what} is not available ({err}); {fallback} (set {ENV_SWITCH}=0 to silence this)",
                      RuntimeWarning, stacklevel=3)
        return None


def x86_level() -> str | None:
    """The highest x86-64 level whose instructions this CPU has (``/proc/cpuinfo``):
    ``"x86-64-v4"`` (AVX-512), ``"x86-64-v3"`` (AVX2, FMA) or ``"default"``; None off x86-64
    or where the CPU's flags cannot be read (the default-target build is used)."""
    if platform.machine().lower() not in ("x86_64", "amd64"):
        return None
    try:
        flags = next(set(line.split(":", 1)[1].split()) for line in Path("/proc/cpuinfo").read_text().splitlines()
                     if line.startswith("flags"))
    except (OSError, StopIteration):
        return None
    if {"avx512f", "avx512bw", "avx512cd", "avx512dq", "avx512vl"} <= flags:
        return "x86-64-v4"
    if {"avx", "avx2", "bmi1", "bmi2", "f16c", "fma", "abm", "movbe"} <= flags:
        return "x86-64-v3"
    return "default"


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform``): for benchmark reports."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def compile_library(source: Path, out: Path, flags: tuple[str, ...] = ()) -> Path | None:
    """Compile ``source`` as setup.py does, with ``flags`` added (none: the compiler's default
    target, as a CPU without AVX runs), into ``out``; None where no C compiler is found or it
    refuses. For benchmarks and tests."""
    cc = next((shutil.which(c) for c in (os.environ.get("CC"), "cc", "gcc", "clang") if c and shutil.which(c)), None)
    if cc is None:
        return None
    sha = hashlib.sha256(source.read_text().encode()).hexdigest()
    run = subprocess.run([cc, *BASE_FLAGS, *flags, f'-DRUIG_SOURCE_SHA256="{sha}"', "-o", str(out),
                          str(source)], capture_output=True, text=True, timeout=300)
    return out if run.returncode == 0 and out.is_file() else None


#: ctypes of the C types that the kernels' entry points use (any pointer is ``c_void_p``).
C_TYPES = {"void": None, "int": ctypes.c_int, "int32_t": ctypes.c_int32, "int64_t": ctypes.c_int64,
           "float": ctypes.c_float, "double": ctypes.c_double}
_ENTRY = re.compile(r"^([A-Za-z_][\w \t]*?[\s*]+)(ruig_\w+)\s*\(([^)]*)\)\s*\{", re.MULTILINE)
_QUALIFIERS = ("const", "restrict", "static", "inline")


def _ctype(decl: str, what: str):
    words = [w for w in decl.replace("*", " * ").split() if w not in _QUALIFIERS]
    if "*" in words:
        return ctypes.c_void_p
    name = " ".join(words[:-1]) if len(words) > 1 else words[0]
    if name not in C_TYPES:
        raise TypeError(f"{what}: C type {name!r} has no ctypes binding here")
    return C_TYPES[name]


def entry_points(source: str) -> dict[str, tuple[list, object]]:
    """The ``ruig_*`` functions that a kernel source defines (not ``static``), each as its
    ctypes (argument types, result type), read from the C prototypes themselves, so that a
    binding can never disagree with the code it calls."""
    out = {}
    for m in _ENTRY.finditer(source):
        ret, name, params = m.group(1), m.group(2), m.group(3).strip()
        if "static" in ret.split():
            continue
        args = [] if params in ("", "void") else [_ctype(p, f"{name} argument {p.strip()!r}") for p in params.split(",")]
        out[name] = (args, _ctype(ret + " x", f"{name} result"))
    return out


def bind(lib: ctypes.CDLL, source: str) -> ctypes.CDLL:
    """``lib`` with the argument and result types of every entry point of ``source`` set."""
    for name, (args, res) in entry_points(source).items():
        fn = getattr(lib, name)
        fn.argtypes, fn.restype = args, res
    return lib
