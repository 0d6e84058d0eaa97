"""Loading the C kernels (ruig.native): built at install time, refused when missing or stale."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from ruig import native

SOURCE = "int64_t ruig_answer(int64_t x) { return x + 42; }\n"
HEADER = "#include <stdint.h>\nconst char ruig_source_sha256[] = RUIG_SOURCE_SHA256;\n"


def _compiled(tmp_path, text=SOURCE):
    src = tmp_path / "answer.c"
    src.write_text(HEADER + text)
    lib = native.compile_library(src, tmp_path / "answer.so")
    if lib is None:
        pytest.skip("no C compiler on this machine")
    return src, lib


def test_a_library_is_typed_from_its_source_and_runs(tmp_path):
    src, lib = _compiled(tmp_path)
    assert native.open_library(lib, src.read_text()).ruig_answer(2**40) == 2**40 + 42  # int64 both ways


def test_a_library_built_from_another_source_is_refused(tmp_path):
    src, lib = _compiled(tmp_path)
    edited = src.read_text().replace("42", "43")
    with pytest.raises(native.KernelUnavailable, match="answer.so was built from another version of its source; "
                                                       "rebuild it with `pip install -e .`"):
        native.open_library(lib, edited)


def test_an_installed_kernel_whose_source_was_edited_is_not_run(tmp_path, monkeypatch):
    """Editing a kernel's C source without rebuilding: one warning naming the library and the
    fix, and the torch code runs, rather than the old build."""
    src, lib = _compiled(tmp_path)
    package = tmp_path / "pkg"
    package.mkdir()
    shutil.copy(lib, package / "_answer.so")
    (package / "answer.c").write_text(src.read_text().replace("42", "43"))
    monkeypatch.setattr(native, "library_path", lambda p, n: package / "_answer.so")
    monkeypatch.setattr(native, "source_path", lambda p, n: package / "answer.c")
    with pytest.warns(RuntimeWarning, match="ruig: the answer is not available \\(.*_answer.so was built from another "
                                            "version of its source.*\\); the torch code runs"):
        assert native.load_kernel("pkg", "answer", lambda lib: lib, "the answer", "the torch code runs") is None
    (package / "answer.c").write_text(src.read_text())  # rebuilt from this source: it loads
    assert native.load_kernel("pkg", "answer", lambda lib: lib, "the answer", "-").ruig_answer(0) == 42


def test_switched_off_loads_nothing_and_warns_nothing(monkeypatch, recwarn):
    monkeypatch.setenv(native.ENV_SWITCH, "0")
    assert native.load_kernel("ruig.render", "render_kernel", lambda lib: lib, "x", "y") is None
    assert not recwarn.list


def test_x86_level_reads_the_cpu_flags(monkeypatch, tmp_path):
    cpuinfo = tmp_path / "cpuinfo"
    monkeypatch.setattr(native.platform, "machine", lambda: "x86_64")
    real_path = native.Path
    monkeypatch.setattr(native, "Path", lambda p: cpuinfo if p == "/proc/cpuinfo" else real_path(p))
    base = "fpu sse sse2 avx avx2 bmi1 bmi2 f16c fma abm movbe"
    for flags, level in ((base, "x86-64-v3"), (base + " avx512f avx512bw avx512cd avx512dq avx512vl", "x86-64-v4"),
                         ("fpu sse sse2 avx", "default"), (base.replace(" fma", ""), "default")):
        cpuinfo.write_text(f"processor\t: 0\nflags\t\t: {flags}\n")
        assert native.x86_level() == level, flags


def test_a_c_type_without_binding_is_named():
    with pytest.raises(TypeError, match="C type 'size_t' has no ctypes binding"):
        native.entry_points("size_t ruig_bad(size_t n) {\n")
    assert native.entry_points("static int64_t ruig_helper(int64_t n) {\nvoid ruig_ok(const float *restrict x) {\n") == \
        {"ruig_ok": ([native.ctypes.c_void_p], None)}


def test_the_build_for_this_cpus_level_is_loaded(monkeypatch, tmp_path):
    """setup.py builds a kernel for the default target and for x86-64-v3 and v4: the highest
    that this CPU runs is loaded, and a level whose build failed falls back to the next."""
    import importlib.machinery

    suffix = importlib.machinery.EXTENSION_SUFFIXES[0]
    for stem in ("_k", "_k_x86_64_v3", "_k_x86_64_v4"):
        (tmp_path / f"{stem}{suffix}").write_bytes(b"")
    monkeypatch.setattr(native.resources, "files", lambda package: tmp_path)
    for level, stem in (("x86-64-v4", "_k_x86_64_v4"), ("x86-64-v3", "_k_x86_64_v3"), ("default", "_k"), (None, "_k")):
        monkeypatch.setattr(native, "x86_level", lambda level=level: level)
        assert native.library_path("pkg", "k").name == f"{stem}{suffix}", level
        assert native.level_of(native.library_path("pkg", "k")) == (level if level in native.X86_LEVELS else "default")
    (tmp_path / f"_k_x86_64_v4{suffix}").unlink()  # the AVX-512 build did not compile
    monkeypatch.setattr(native, "x86_level", lambda: "x86-64-v4")
    assert native.library_path("pkg", "k").name == f"_k_x86_64_v3{suffix}"
    (tmp_path / f"_k{suffix}").unlink()
    monkeypatch.setattr(native, "x86_level", lambda: "default")
    assert native.library_path("pkg", "k") is None


def test_one_list_of_compiler_flags_for_setup_and_runtime_builds():
    # setup.py reads ruig/build_flags.py; compile_library adds only what a shared library needs
    from ruig import build_flags
    from ruig.metrics import kernel as metric_kernel

    setup_py = (Path(__file__).resolve().parents[1] / "setup.py").read_text()
    assert "build_flags.py" in setup_py and not any(f'"{flag}"' in setup_py for flag in build_flags.BASE)
    assert native.BASE_FLAGS == ("-shared", "-fPIC", *build_flags.BASE)
    assert {"-fno-wrapv", "-g0"} <= set(native.BASE_FLAGS)
    assert metric_kernel.EXTRA_FLAGS == build_flags.KERNELS["ruig.metrics._metric_kernel"][1]
