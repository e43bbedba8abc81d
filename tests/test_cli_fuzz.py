"""A bounded, seeded fuzz test of the command line: random subcommands, flags, values
and file kinds. No traceback, no hang past the limit, an exit status of 0, 1 or 2, and
nothing written (no file created or changed) when the status is 2."""

import hashlib
import os
import signal
from pathlib import Path

import numpy as np
import pytest
from astropy.io import fits

from specutils_colorcal import ColorWavelengthSolution
from specutils_colorcal.cli import main
from specutils_colorcal.frames.io import write_bayer_frame

RUNS = 250           # commands tried
LIMIT_S = 60         # per command: past this it counts as a hang

VALUES = ["", "-1", "0", "1", "3", "nan", "inf", "1e300", "99999999999", "abc", "4700,7000",
          "7000,4700", "0:32", "5:2", "RGGB", "XTRANS", "auto", "neon", "kai11002-like",
          "--", "-", "é", "10 K", "3200K", "forward", "paper", "smooth", "none", "fits"]
FLAGS = ["--output", "--plot", "--overwrite", "--json", "--rows", "--reference", "--sensor",
         "--degree", "--pattern", "--flux", "--method", "--search-range", "--dispersion-axis",
         "--mask", "--flat", "--bias", "--dark", "--rejection-threshold", "--threshold",
         "--lines", "--arc", "--continuum", "--n-workers", "--background", "--resume",
         "--output-dir", "--filters", "--format", "--debug-nothing"]
COMMANDS = {
    "calibrate": ["{frame}", "--sensor", "kai11002-like", "--reference", "4700,7000"],
    "apply": ["{solution}", "{spectrum}", "--output", "{new}"],
    "drift": ["{summary}"],
    "characterize": ["--arc", "{frame}", "--lines", "neon", "--output", "{new}"],
    "badpix": ["{frame}", "--output", "{new}"],
    "sensors": ["show", "kai11002-like"],
    "batch": ["{frame}", "--sensor", "kai11002-like", "--reference", "4700,7000", "--serial",
              "--output-dir", "{newdir}"],
}


class _Hang(BaseException):
    pass


def _snapshot(root):
    out = {}
    for dirpath, dirnames, filenames in os.walk(root):
        for name in dirnames + filenames:
            p = Path(dirpath) / name
            if p.is_file() and not p.is_symlink():
                out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
            else:
                out[str(p)] = "node"
    return out


@pytest.fixture
def sandbox(tmp_path, small_frame):
    files = {"frame": write_bayer_frame(small_frame.ccd, tmp_path / "frame.fits")}
    files["solution"] = tmp_path / "sol.asdf"
    from astropy.modeling import models

    ColorWavelengthSolution(models.Chebyshev1D(3, c0=5850.0, c1=1150.0, domain=[0, 999]),
                            1e-6 * np.eye(4), n_pixels=1000).write(files["solution"])
    files["spectrum"] = tmp_path / "spec.fits"
    fits.PrimaryHDU(np.ones(1000)).writeto(files["spectrum"])
    files["summary"] = tmp_path / "summary.ecsv"
    files["summary"].write_text("# %ECSV 1.0\n# ---\n# datatype:\n# - {name: a, datatype: "
                                "int64}\na\n1\n")
    files["text"] = tmp_path / "notes.txt"
    files["text"].write_text("not a table\n")
    data = files["frame"].read_bytes()
    files["half"] = tmp_path / "half.fits"
    files["half"].write_bytes(data[: len(data) // 2])
    files["dir"] = tmp_path / "adir"
    files["dir"].mkdir()
    if hasattr(os, "mkfifo"):
        files["fifo"] = tmp_path / "pipe.fits"
        os.mkfifo(files["fifo"])
    files["devzero"] = Path("/dev/zero")
    files["missing"] = tmp_path / "missing.fits"
    return tmp_path, files


def _options(command):
    """The option strings the subcommand really has."""
    from specutils_colorcal.cli import build_parser

    sub = build_parser()._subparsers._group_actions[0].choices[command]
    if command == "sensors":
        sub = sub._subparsers._group_actions[0].choices["show"]
    return sorted(o for o in sub._option_string_actions
                  if o.startswith("--") and o not in ("--help", "--debug"))  # tracebacks asked


def _random_argv(rng, files, root):
    command = str(rng.choice(sorted(COMMANDS)))
    flags = _options(command) if rng.uniform() < 0.8 else FLAGS
    names = {k: str(v) for k, v in files.items()}
    names["new"] = str(root / f"out{rng.integers(1000)}.dat")
    names["newdir"] = str(root / f"outdir{rng.integers(1000)}")
    argv = [command] + [a.format(**names) for a in COMMANDS[command]]
    paths = [str(v) for v in files.values()]
    for _ in range(int(rng.integers(0, 4))):
        kind = rng.integers(5)
        if kind == 4:  # an output onto one of the files, allowed to overwrite
            outs = [f for f in ("--output", "--plot") if f in _options(command)] or ["--plot"]
            given = [a for a in argv if a in paths] or paths  # preferably one of its inputs
            argv += [str(rng.choice(outs)), str(rng.choice(given)), "--overwrite"]
            continue
        where = [i for i, a in enumerate(argv) if a in paths or a.startswith(str(root))]
        if kind == 3 and where:  # a file argument becomes another kind of file
            argv[int(rng.choice(where))] = str(rng.choice(paths))
        elif kind == 0 and len(argv) > 1:  # an argument becomes a hostile value or path
            i = int(rng.integers(1, len(argv)))
            argv[i] = str(rng.choice(VALUES + paths))
        elif kind == 1:  # add a flag with a value
            argv += [str(rng.choice(flags)), str(rng.choice(VALUES + paths))]
        else:  # add a bare flag
            argv.append(str(rng.choice(flags)))
    return argv


def test_cli_fuzz(sandbox, capsys, monkeypatch):
    root, files = sandbox
    monkeypatch.chdir(root)  # relative paths among the values land in the sandbox
    rng = np.random.default_rng(20261220)

    def alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, alarm)
    problems = []
    inputs = {k: v for k, v in _snapshot(root).items()}
    saved = {p: Path(p).read_bytes() for p, d in inputs.items() if d != "node"}
    try:
        for _ in range(RUNS):
            argv = _random_argv(rng, files, root)
            before = _snapshot(root)
            signal.alarm(LIMIT_S)
            try:
                code = main(argv)
            except SystemExit as exc:  # argparse usage errors
                code = exc.code
            except _Hang:
                problems.append((argv, f"no answer within {LIMIT_S} s"))
                continue
            finally:
                signal.alarm(0)
            out, err = capsys.readouterr()
            if "Traceback" in out + err or "internal error" in err:
                problems.append((argv, err.strip()[-300:]))
            if code not in (0, 1, 2):
                problems.append((argv, f"exit status {code}"))
            if code == 2:
                after = _snapshot(root)
                if after != before:
                    changed = sorted(set(after.items()) ^ set(before.items()))
                    problems.append((argv, f"written on an error path: {changed[:3]}"))
                lines = err.strip().splitlines()
                if not lines or not lines[-1].startswith("colorcal: error:"):
                    problems.append((argv, f"no one-line error: {err.strip()[-300:]}"))
            now = _snapshot(root)
            read = {a for i, a in enumerate(argv)
                    if i == 0 or argv[i - 1] not in ("--output", "--plot", "--output-dir")}
            touched = [p for p, d in inputs.items() if now.get(p) != d]
            if [p for p in touched if p in read]:  # an input of the command: never
                problems.append((argv, f"input changed: {touched}"))
                break
            for p in touched:  # a file the command was told to overwrite: restore it
                if p in saved:
                    Path(p).write_bytes(saved[p])
            if code != 2:  # a success may write: start the next run from the same files
                for path in set(_snapshot(root)) - set(before):
                    p = Path(path)
                    if p.is_file():
                        p.unlink()
                for path in sorted(set(_snapshot(root)) - set(before), reverse=True):
                    Path(path).rmdir()
    finally:
        signal.signal(signal.SIGALRM, old)
    assert not problems, "\n".join(f"{' '.join(a)}: {p}" for a, p in problems)


#: The options each checked by one parser of a kind (`specutils_colorcal.cli._parse`),
#: with the subcommands that take them, and values to try on them.
VALIDATED = {
    ("sensors", "predict"): ["--reference", "--range", "--fill", "--bits", "--rows",
                             "--well-depth", "--well", "--read-noise", "--exposures",
                             "--lamp-temperature", "--lamp"],
    ("sensors", "rank"): ["--sensors", "--fill", "--bits", "--rows", "--lamp-temperature"],
    ("simulate-frame",): ["--seed", "--rows", "--reference", "--lamp-temperature",
                          "--temperature", "--exptime", "--velocity", "--date-obs"],
    ("calibrate",): ["--search-range", "--rows", "--reference"],
    ("simulate",): ["--seed", "--bits", "--well-depth", "--lamp-temperature"],
}
BASE = {
    ("sensors", "predict"): ["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000",
                             "--pixels", "100"],
    ("sensors", "rank"): ["sensors", "rank", "--reference", "4700,7000", "--pixels", "100",
                          "--sensors", "sony-ilce-7m3"],
    ("simulate-frame",): ["simulate-frame", "--kind", "dark", "--output", "{new}.fits",
                          "--pixels", "64", "--rows", "0:8"],
    ("calibrate",): ["calibrate", "{frame}", "--sensor", "kai11002-like", "--reference",
                     "4700,7000", "--rows", "0:32"],
    ("simulate",): ["simulate", "--runs", "2"],
}
HOSTILE = ["", " ", "-1", "-5", "0", "2", "64", "0.5", "1", "nan", "inf", "-inf", "1e300",
           "1e-300", "0:16", "16", "5:2", "-3:4", ":", "a:b", "4700,7000", "7000,4700",
           "4700", "4700,4700", ",", "a,b", "5nm", "3200K", "3200m", "10 K", "1e9K", "é",
           "2024-01-15T22:00:00", "yesterday", "sony-ilce-7m3,", ",,", "sony-ilce-7m9"]


def test_cli_fuzz_of_the_value_parsers(sandbox, capsys, monkeypatch):
    """Each validated option given hostile values, one to three at a time: exit 0 or 2,
    never a traceback; a refusal is one line naming an option of the command line, and
    writes nothing."""
    root, files = sandbox
    monkeypatch.chdir(root)
    rng = np.random.default_rng(20261225)
    problems = []
    for run in range(120):
        key = sorted(VALIDATED)[int(rng.integers(len(VALIDATED)))]
        names = {"frame": str(files["frame"]), "new": str(root / f"v{run}")}
        argv = [a.format(**names) for a in BASE[key]]
        for _ in range(int(rng.integers(1, 4))):
            argv += [str(rng.choice(VALIDATED[key])), str(rng.choice(HOSTILE))]
        # a value starting with '-' is given as --flag=value (how shells pass it)
        fixed = []
        for a in argv:
            if fixed and fixed[-1].startswith("--") and a.startswith("-") and a[1:2] != "-":
                fixed[-1] = f"{fixed[-1]}={a}"
            else:
                fixed.append(a)
        before = _snapshot(root)
        code = main(fixed)
        out, err = capsys.readouterr()
        if "Traceback" in out + err or "internal error" in err or code not in (0, 1, 2):
            problems.append((fixed, f"{code}: {err.strip()[-300:]}"))
        if code == 2:
            last = err.strip().splitlines()[-1] if err.strip() else ""
            if not last.startswith("colorcal: error:"):
                problems.append((fixed, f"no one-line error: {err.strip()[-300:]}"))
            if _snapshot(root) != before:
                problems.append((fixed, "written on an error path"))
            named = [w for w in last.replace(":", " ").split() if w.startswith("--")]
            if "argument" in last and not any(n in " ".join(fixed) for n in named):
                problems.append((fixed, f"names no option of the command: {last}"))
        for path in sorted(set(_snapshot(root)) - set(before), reverse=True):
            p = Path(path)
            p.unlink() if p.is_file() else p.rmdir()
    assert not problems, "\n".join(f"{' '.join(a)}: {p}" for a, p in problems)
