"""Atomic outputs: nothing half-written, nothing overwritten without permission."""

import os

import pytest

from specutils_colorcal._utils.files import atomic_output, check_output
from specutils_colorcal.exceptions import OutputExistsError


def test_success_writes_and_leaves_no_temporaries(tmp_path):
    target = tmp_path / "out.txt"
    with atomic_output(target) as tmp:
        assert os.path.dirname(tmp) == str(tmp_path)     # same filesystem: atomic rename
        assert not os.path.exists(tmp)                   # writers may refuse existing files
        assert not target.exists()                       # nothing visible until success
        with open(tmp, "w") as fh:
            fh.write("done")
    assert target.read_text() == "done"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_body_raising_leaves_no_file(tmp_path):
    target = tmp_path / "out.txt"
    with pytest.raises(RuntimeError, match="interrupted"):
        with atomic_output(target) as tmp:
            with open(tmp, "w") as fh:
                fh.write("half")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_existing_output_is_refused_and_kept(tmp_path):
    target = tmp_path / "out.txt"
    target.write_text("original")
    with pytest.raises(OutputExistsError, match="exists; pass overwrite=True") as info:
        with atomic_output(target) as tmp:
            pytest.fail("the body must not run")    # pragma: no cover
    assert isinstance(info.value, FileExistsError)
    assert str(target) in str(info.value)
    assert target.read_text() == "original"
    # A failed overwrite keeps the original too.
    with pytest.raises(ValueError):
        with atomic_output(target, overwrite=True) as tmp:
            with open(tmp, "w") as fh:
                fh.write("new")
            raise ValueError("boom")
    assert target.read_text() == "original"
    with atomic_output(target, overwrite=True) as tmp:
        with open(tmp, "w") as fh:
            fh.write("replaced")
    assert target.read_text() == "replaced"
    assert [p.name for p in tmp_path.iterdir()] == ["out.txt"]


def test_check_output(tmp_path):
    assert check_output(str(tmp_path / "a.png"), overwrite=False) == tmp_path / "a.png"
    with pytest.raises(FileNotFoundError, match="does not exist"):
        check_output(tmp_path / "missing" / "a.png", overwrite=False)
    (tmp_path / "a.png").write_bytes(b"x")
    assert check_output(tmp_path / "a.png", overwrite=True) == tmp_path / "a.png"


def test_unwritable_directory(tmp_path, monkeypatch):
    # Simulated: permission bits do not stop the root user this suite may run as.
    import specutils_colorcal._utils.files as fileio

    monkeypatch.setattr(fileio.os, "access", lambda path, mode: False)
    with pytest.raises(PermissionError, match=f"{tmp_path} is not writable"):
        with atomic_output(tmp_path / "a.txt"):
            pytest.fail("the body must not run")    # pragma: no cover
    assert list(tmp_path.iterdir()) == []
