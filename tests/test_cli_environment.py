"""The command line in a hostile environment, each case in a fresh interpreter: a stream
that cannot encode Å, a deleted working directory, a cache directory that is a file."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from specutils_colorcal.cli import main

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def lamp(tmp_path_factory):
    path = tmp_path_factory.mktemp("lamp") / "lamp.fits"
    assert main(["simulate-frame", "--kind", "lamp", "--output", str(path), "--pixels", "400",
                 "--rows", "0:32", "--json"]) == 0
    return path


def test_units_print_in_ascii_where_the_stream_cannot_encode_them():
    env = {**os.environ, "PYTHONIOENCODING": "ascii", "PYTHONPATH": str(ROOT)}
    run = subprocess.run([sys.executable, "-m", "specutils_colorcal.cli", "sensors",
                          "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--pixels",
                          "500"], capture_output=True, env=env, timeout=120)
    assert run.returncode == 0, run.stderr
    text = run.stdout.decode("ascii")
    assert "4700-7000 Angstrom over 500 pixels" in text
    assert "Cramer-Rao" in text and "sigma(lambda)" in text


def test_a_deleted_working_directory_is_said_so(lamp, tmp_path):
    gone = tmp_path / "gone"
    gone.mkdir()
    script = ("import os, sys; os.chdir(sys.argv[1]); os.rmdir(sys.argv[1]); "
              "from specutils_colorcal.cli import main; "
              "sys.exit(main(['calibrate', sys.argv[2], '--sensor', 'kai11002-like', "
              "'--reference', '4700,7000', '--output', 'x.asdf']))")
    run = subprocess.run([sys.executable, "-c", script, str(gone), str(lamp)],
                         capture_output=True, text=True, timeout=120,
                         env={**os.environ, "PYTHONPATH": str(ROOT)})
    assert run.returncode == 2
    assert "the current directory no longer exists" in run.stderr
    assert "[Errno" not in run.stderr


def test_a_bad_cache_directory_is_one_line(tmp_path):
    (tmp_path / "cache").write_text("a file, not a directory\n")
    env = {k: v for k, v in os.environ.items() if k != "MPLCONFIGDIR"}
    env.update(XDG_CACHE_HOME=str(tmp_path / "cache"), PYTHONPATH=str(ROOT))
    run = subprocess.run([sys.executable, "-m", "specutils_colorcal.cli", "sensors", "show",
                          "kai11002-like", "--plot", str(tmp_path / "qa.png")],
                         capture_output=True, text=True, timeout=300, env=env)
    assert run.returncode == 0, run.stderr
    lines = [x for x in run.stderr.splitlines() if "matplotlib" in x.lower()]
    assert len(lines) == 1 and lines[0].startswith("colorcal: warning:"), run.stderr
    assert "XDG_CACHE_HOME" in lines[0] and (tmp_path / "qa.png").stat().st_size > 1000
