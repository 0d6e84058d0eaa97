"""The compiled kernels are only built into and loaded from private folders (ruig.native)."""

from __future__ import annotations

import os
import stat

import pytest

from ruig import native

pytestmark = pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX file owners")
SOURCE = "int ruig_answer(void) { return 42; }\n"


def _cc():
    cc = native.find_compiler()
    if cc is None:
        pytest.skip("no C compiler on this machine")
    return cc


def _mode(path) -> int:
    return stat.S_IMODE(os.lstat(path).st_mode)


def test_a_missing_folder_is_created_private_and_the_library_is_not_group_writable(tmp_path):
    old = os.umask(0o002)  # a permissive umask must not leak into the folder or the library
    try:
        lib = native.build_library(_cc(), native.flag_sets()[-1], tmp_path / "new" / "cache", "answer", SOURCE)
    finally:
        os.umask(old)
    assert _mode(tmp_path / "new" / "cache") == 0o700
    assert lib is not None and _mode(lib) & 0o022 == 0


@pytest.mark.parametrize("mode", [0o777, 0o770, 0o1777])
def test_a_folder_others_can_write_to_is_refused(tmp_path, mode):
    folder = tmp_path / "shared"
    folder.mkdir()
    folder.chmod(mode)
    with pytest.raises(native.UnsafePathError, match=f"{folder} can be written by other users"):
        native.build_library(_cc(), native.flag_sets()[-1], folder, "answer", SOURCE)
    assert not list(folder.iterdir())  # nothing built there


def test_a_folder_or_library_of_another_user_is_refused(tmp_path, monkeypatch):
    cc = _cc()
    lib = native.build_library(cc, native.flag_sets()[-1], tmp_path / "c", "answer", SOURCE)
    me = os.getuid()
    monkeypatch.setattr(native.os, "getuid", lambda: me + 1)  # as seen by someone else
    with pytest.raises(native.UnsafePathError, match=f"owned by user id {me}, not by this user"):
        native.build_library(cc, native.flag_sets()[-1], lib.parent, "answer", SOURCE)
    monkeypatch.undo()
    lib.chmod(0o777)  # a planted or loosened library in a private folder: not loaded
    with pytest.raises(native.UnsafePathError, match=f"{lib} can be written by other users"):
        native.build_library(cc, native.flag_sets()[-1], lib.parent, "answer", SOURCE)


def test_a_symbolic_link_in_place_of_the_library_is_refused(tmp_path):
    cc = _cc()
    lib = native.build_library(cc, native.flag_sets()[-1], tmp_path / "c", "answer", SOURCE)
    elsewhere = tmp_path / "elsewhere.so"
    os.replace(lib, elsewhere)
    lib.symlink_to(elsewhere)
    with pytest.raises(native.UnsafePathError, match="is a symbolic link"):
        native.build_library(cc, native.flag_sets()[-1], lib.parent, "answer", SOURCE)


def test_load_library_warns_and_uses_the_private_temp_folder(tmp_path, monkeypatch):
    cc = _cc()
    unsafe = tmp_path / "unsafe"
    unsafe.mkdir()
    unsafe.chmod(0o777)
    monkeypatch.setattr(native.tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    with pytest.warns(RuntimeWarning, match=f"ruig: {unsafe} can be written by other users"):
        path = native.load_library("answer", SOURCE, lambda p: p, cc, out_dir=unsafe)
    assert path.parent == tmp_path / "tmp" / f"ruig-{os.getuid()}" and _mode(path.parent) == 0o700


def test_vector_extensions_name_what_the_flags_compile_for():
    import platform

    cc = _cc()
    if platform.machine().lower() not in ("x86_64", "amd64"):
        pytest.skip("x86 flags")
    assert "AVX2" in native.vector_extensions(cc, ("-mavx2",))
    assert "AVX-512F" in native.vector_extensions(cc, ("-mavx512f",))
    plain = native.vector_extensions(cc, ("-march=x86-64",))
    assert "AVX2" not in plain and "AVX-512F" not in plain


def test_a_failed_faster_build_is_reported_not_silent(tmp_path):
    cc = _cc()
    source = "#ifdef RUIG_TEST_BROKEN\n#error this build is broken\n#endif\nint ruig_answer(void) { return 42; }\n"
    base = native.flag_sets(cc)[-1]
    sets = [base + ("-DRUIG_TEST_BROKEN",), base]
    for _ in range(2):  # the refusal is kept: the second load does not compile it again, but says so again
        with pytest.warns(RuntimeWarning, match=r"answer did not compile with `.*-DRUIG_TEST_BROKEN` \(.*this build is broken.*\); "
                                                r"using the build with"):
            path = native.load_library("answer", source, lambda p: p, cc, out_dir=tmp_path, flags=sets)
        assert path.suffix == ".so" and len(list(tmp_path.glob("answer-*.failed"))) == 1
    assert native.build_failure(cc, sets[0], tmp_path, "answer", source).endswith("this build is broken")
    assert native.build_failure(cc, sets[1], tmp_path, "answer", source) is None
