"""Building and loading RUIG's C kernels (the render's and the metrics'), shared by both.

A kernel is one C source shipped as package data, compiled on first use with the C compiler
found as ``$CC``, ``cc``, ``gcc`` or ``clang`` (``-O3 -march=native`` where accepted, plain
``-O3`` otherwise) into ``$RUIG_CACHE_DIR`` (default ``$XDG_CACHE_HOME/ruig`` or
``~/.cache/ruig``), keyed by the source, the compiler, the flags and the CPU, and written
atomically, so that processes that build at once do not collide. ``RUIG_NATIVE=0`` switches
every kernel off (the torch code runs instead). Where a faster flag set does not compile and
a slower one does, every load warns with the compiler's error (the refusal is kept in the
cache folder, so it is not compiled again).

A library is code this process runs, so it is only built into and loaded from a folder that
this user owns and nobody else can write to (created private, mode 0700), and only a regular
file owned by this user and writable by nobody else is loaded. A folder or file that fails
this is refused with one warning naming it (the next folder, or the torch code, is used).
"""

from __future__ import annotations

import ctypes
import hashlib
import os
import platform
import re
import shutil
import stat
import subprocess
import tempfile
import warnings
from functools import lru_cache
from pathlib import Path
from typing import Callable, TypeVar

ENV_SWITCH = "RUIG_NATIVE"
BASE_FLAGS = ("-O3", "-shared", "-fPIC", "-fno-math-errno", "-fno-trapping-math")
# GCC's tuning for recent Intel CPUs emulates vector gathers; the hardware ones are faster for
# the render's encode table (measured 0.65 against 2.1 ms per frame).
X86_GATHER = ("-mtune-ctrl=use_gather_2parts,use_gather_4parts,use_gather",)

T = TypeVar("T")


def switched_off() -> bool:
    return os.environ.get(ENV_SWITCH, "1").strip().lower() in ("0", "false", "no", "off")


def cache_dir() -> Path:
    if os.environ.get("RUIG_CACHE_DIR"):
        return Path(os.environ["RUIG_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or (Path.home() / ".cache")
    return Path(base) / "ruig"


class UnsafePathError(OSError):
    """A cache folder or library that another user could have written."""


def _check_private(path: Path, folder: bool) -> None:
    """Raise :class:`UnsafePathError` unless ``path`` is a real folder (or regular file),
    not a symbolic link, owned by this user and not writable by group or others."""
    if not hasattr(os, "getuid"):  # no POSIX owners (Windows): the user's profile folders are private
        return
    st = os.lstat(path)
    kind_ok = stat.S_ISDIR(st.st_mode) if folder else stat.S_ISREG(st.st_mode)
    if stat.S_ISLNK(st.st_mode):
        problem = "is a symbolic link"
    elif not kind_ok:
        problem = "is not a folder" if folder else "is not a regular file"
    elif st.st_uid != os.getuid():
        problem = f"is owned by user id {st.st_uid}, not by this user ({os.getuid()})"
    elif st.st_mode & (stat.S_IWGRP | stat.S_IWOTH):
        problem = f"can be written by other users (mode {stat.filemode(st.st_mode)}; chmod go-w it)"
    else:
        return
    raise UnsafePathError(f"{path} {problem}; RUIG does not load compiled kernels from it")


def private_folder(folder: Path) -> Path:
    """``folder``, created private (0700) where missing; :class:`UnsafePathError` where it
    exists but another user owns it or can write to it."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    _check_private(folder, folder=True)
    return folder


def find_compiler() -> str | None:
    for name in (os.environ.get("CC"), "cc", "gcc", "clang"):
        if name and shutil.which(name):
            return shutil.which(name)
    return None


def flag_sets(cc: str | None = None) -> list[tuple[str, ...]]:
    """Flag sets to try, fastest first (GCC's x86 tuning flags only where ``cc`` is GCC)."""
    native = ("-march=native",)
    sets = [BASE_FLAGS + native, BASE_FLAGS]
    if platform.machine().lower() in ("x86_64", "amd64") and (cc is None or _is_gcc(cc)):
        sets.insert(0, BASE_FLAGS + native + X86_GATHER)
    return sets


@lru_cache(maxsize=None)
def _compiler_version(cc: str) -> str:
    """``cc --version`` (asked once per process): part of every build key."""
    try:
        return subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError):
        return ""


def _is_gcc(cc: str) -> bool:
    out = _compiler_version(cc).lower()
    return "clang" not in out and ("gcc" in out or "free software foundation" in out)


def cpu_name() -> str:
    """The CPU's model name (``/proc/cpuinfo``, else ``platform``): for benchmark reports."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cpu_identity() -> str:
    """What a ``-march=native`` library depends on: the machine and its CPU's feature flags."""
    ident = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith(("flags", "Features", "model name")):
                ident += "|" + line
    except OSError:
        pass
    return ident


def build_library(cc: str, flags: tuple[str, ...], out_dir: Path, name: str, source: str) -> Path | None:
    """Compile ``source`` with ``cc flags`` into ``out_dir/name-KEY.so`` (reused when already
    there); returns the library's path, or None when the compiler refused. A refusal is kept
    as ``name-KEY.failed`` (the compiler's first error line), so it is not retried for the
    same source, compiler, flags and CPU; :func:`build_failure` reads it."""
    lib = private_folder(out_dir) / f"{name}-{_build_key(cc, flags, source)}.so"
    if os.path.lexists(lib):
        _check_private(lib, folder=False)
        return lib
    failed = lib.with_suffix(".failed")
    if failed.is_file():
        return None
    with tempfile.TemporaryDirectory(dir=out_dir) as tmp:
        src = Path(tmp) / f"{name}.c"
        src.write_text(source)
        built = Path(tmp) / "kernel.so"
        run = subprocess.run([cc, *flags, "-o", str(built), str(src)], capture_output=True, text=True, timeout=120)
        if run.returncode != 0 or not built.is_file():
            lines = [ln for ln in (run.stderr or "").splitlines() if "error" in ln.lower()] or (run.stderr or "").splitlines()
            note = Path(tmp) / "failed"
            note.write_text((lines[0].strip() if lines else f"exit status {run.returncode}")[:300] + "\n")
            os.replace(note, failed)
            return None
        built.chmod(0o755)  # whatever the umask: writable by this user only
        os.replace(built, lib)  # atomic: a concurrent builder's identical file may be replaced
    return lib


def _build_key(cc: str, flags: tuple[str, ...], source: str) -> str:
    ident = [source, _compiler_version(cc), " ".join(flags), _cpu_identity()]
    return hashlib.sha256("\0".join(ident).encode()).hexdigest()[:20]


def build_failure(cc: str, flags: tuple[str, ...], out_dir: Path, name: str, source: str) -> str | None:
    """The compiler's first error line where ``build_library`` was refused with these flags."""
    failed = Path(out_dir) / f"{name}-{_build_key(cc, flags, source)}.failed"
    return failed.read_text().strip() if failed.is_file() else None


def load_library(name: str, source: str, loader: Callable[[Path], T], cc: str | None,
                 out_dir: Path | None = None, flags: list[tuple[str, ...]] | None = None,
                 extra_flags: tuple[str, ...] = ()) -> T | None:
    """Build (or find) ``source`` and open it with ``loader``; None where there is no compiler
    or no flag set works. The cache folder is tried first, then a private per-user folder in
    the temp folder; an unsafe one (:func:`private_folder`) is skipped with a warning."""
    if cc is None:
        return None
    try:
        first = cache_dir() if out_dir is None else out_dir
    except RuntimeError:  # no home folder to cache in
        first = None
    dirs = [first, Path(tempfile.gettempdir()) / f"ruig-{getattr(os, 'getuid', lambda: 'user')()}"]
    for d in filter(None, dirs):
        refused = []
        for fl in flag_sets(cc) if flags is None else flags:
            try:
                path = build_library(cc, tuple(fl) + tuple(extra_flags), d, name, source)
                if path is None:
                    refused.append((fl, build_failure(cc, tuple(fl) + tuple(extra_flags), d, name, source)))
                    continue
                if refused:  # a faster build failed: say so, every time, rather than run slower silently
                    bad, why = refused[0]
                    warnings.warn(f"ruig: {name} did not compile with `{' '.join(bad)}` ({why}); using the build "
                                  f"with `{' '.join(fl)}`, which may be slower", RuntimeWarning, stacklevel=2)
                loaded = loader(path)
                try:  # what the library was built with, for reports
                    loaded.build_flags = tuple(fl) + tuple(extra_flags)
                except AttributeError:  # a loader result without attributes
                    pass
                return loaded
            except UnsafePathError as err:
                warnings.warn(f"ruig: {err}", RuntimeWarning, stacklevel=2)
                break
            except (OSError, subprocess.SubprocessError):
                break  # this folder cannot be written (or the library not loaded): try the next
        else:
            if refused:  # every flag set refused: the source (or the compiler) is broken; say how
                bad, why = refused[-1]
                warnings.warn(f"ruig: {name} did not compile with `{cc} {' '.join(bad)}`: {why}", RuntimeWarning,
                              stacklevel=2)
                return None
    return None


#: ctypes of the C types that the kernels' entry points use (any pointer is ``c_void_p``).
C_TYPES = {"void": None, "int": ctypes.c_int, "int32_t": ctypes.c_int32, "int64_t": ctypes.c_int64,
           "float": ctypes.c_float, "double": ctypes.c_double}
_ENTRY = re.compile(r"^([A-Za-z_][\w \t]*?[\s*]+)(ruig_\w+)\s*\(([^)]*)\)\s*\{", re.MULTILINE)


def _ctype(decl: str, what: str):
    words = [w for w in decl.replace("*", " * ").split() if w not in ("const", "restrict", "static", "inline")]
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


def vector_extensions(cc: str, flags: tuple[str, ...]) -> list[str]:
    """The x86/ARM vector extensions that ``cc flags`` compiles for (its predefined macros),
    e.g. ``["AVX2", "FMA"]``: which loops a kernel built with these flags contains."""
    run = subprocess.run([cc, *flags, "-dM", "-E", "-x", "c", os.devnull], capture_output=True, text=True, timeout=30)
    names = {"__AVX512F__": "AVX-512F", "__AVX2__": "AVX2", "__FMA__": "FMA", "__AVX__": "AVX", "__SSE4_2__": "SSE4.2",
             "__ARM_NEON": "NEON", "__ARM_FEATURE_SVE": "SVE"}
    defined = {line.split()[1] for line in run.stdout.splitlines() if line.startswith("#define ")}
    return [v for k, v in names.items() if k in defined]


def load_or_warn(load: Callable[[], T | None], what: str, fallback: str) -> T | None:
    """``load()`` unless ``RUIG_NATIVE`` switches the kernels off; one RuntimeWarning naming
    ``what`` and its ``fallback`` where no compiler could build it."""
    if switched_off():
        return None
    k = load()
    if k is None:
        why = "no C compiler was found" if find_compiler() is None else "it did not build"
        warnings.warn(f"ruig: {what} is not available ({why}); {fallback} (set {ENV_SWITCH}=0 to silence this)",
                      RuntimeWarning, stacklevel=4)
    return k
