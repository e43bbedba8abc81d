"""Start-up of the command line: what ``colorcal calibrate --rows`` imports, and the
asdf plugins a solution file is written and read with (each in a fresh interpreter)."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: Packages the ``calibrate --rows`` path does not use.
UNUSED = ("ccdproc", "matplotlib", "dask", "distributed", "ndcube", "specutils", "specreduce",
          "pandas")


def _run(code: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_calibrate_path_imports_no_unused_package():
    loaded = _run(f"""
import json, sys
from specutils_colorcal.cli.app import build_parser
args = build_parser().parse_args(["calibrate", "f.fits", "--sensor", "kai11002-like",
                                  "--reference", "4700,7000", "--rows", "0:64"])
assert args.command == "calibrate"
import specutils_colorcal.calibrate.calibrator, specutils_colorcal.frames.io, \
    specutils_colorcal.calibrate.prepare
import specutils_colorcal.solution, specutils_colorcal.bayer, specutils_colorcal.cli.calibrate
print(json.dumps([m for m in {UNUSED!r} if m in sys.modules]))
""")
    assert loaded == []


#: Packages ``calibrate`` does not import at all, with ``--rows`` or without (the whole
#: frame: the trace found without specreduce).
NOT_RUN = ("specreduce", "specutils", "ndcube", "matplotlib", "dask", "ccdproc", "pandas")


def test_import_of_the_calibrate_path_loads_no_interpolation_or_specreduce():
    loaded = _run("""
import json, sys
import specutils_colorcal.cli, specutils_colorcal.calibrate.calibrator, \
    specutils_colorcal.frames.partial
import specutils_colorcal.cli.calibrate, specutils_colorcal.extract.trace
print(json.dumps([m for m in ("specreduce", "specutils", "scipy.interpolate",
                              "scipy.ndimage", "matplotlib", "ndcube") if m in sys.modules]))
""")
    assert loaded == []


@pytest.fixture(scope="module")
def frame_file(tmp_path_factory):
    """A 144 x 1200 FITS frame, the trace in rows 40:104."""
    import numpy as np
    from astropy.io import fits

    from specutils_colorcal import SensorResponse
    from specutils_colorcal.detector import KAI11002
    from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

    sim = simulate_bayer_frame(SensorResponse.builtin("kai11002-like"),
                               distorted_solutions(1, 1200, seed=3)[0], KAI11002, n_rows=64,
                               seed=3)
    data = np.full((144, 1200), 100.0)
    data[40:104] = np.asarray(sim.ccd.data) + 100.0
    header = fits.Header({"BAYERPAT": "RGGB", "GAIN": KAI11002.gain, "RDNOISE": 30.0,
                          "BUNIT": "adu", "PEDESTAL": 100})
    path = tmp_path_factory.mktemp("startup") / "frame.fits"
    fits.PrimaryHDU(np.clip(data, 0, 65535).astype(np.uint16), header).writeto(path)
    return path


@pytest.mark.parametrize("rows", [None, "40:104"])
def test_calibrate_run_imports_no_specreduce(frame_file, rows):
    argv = ["calibrate", str(frame_file), "--sensor", "kai11002-like", "--reference",
            "4700,7000"] + (["--rows", rows] if rows else [])
    out = _run(f"""
import json, sys
from specutils_colorcal.cli import main
status = main({argv!r})
print(json.dumps([status] + [m for m in {NOT_RUN!r} if m in sys.modules]))
""")
    assert out == [0]


_WRITE = """
import json, sys
import numpy as np
from astropy import units as u
from astropy.modeling import models
from gwcs import coordinate_frames as cf
from gwcs.wcs import WCS
from specutils_colorcal.solution.integrity import open_verified, write_tree

wcs = WCS(forward_transform=models.Polynomial1D(1, c0=4000.0, c1=1.5),
          input_frame=cf.CoordinateFrame(1, ["PIXEL"], [0], unit=[u.pix], name="detector"),
          output_frame=cf.SpectralFrame(unit=[u.AA], name="spectral"))
tree = {"wcs": wcs, "reference": [4700.0, 7000.0] * u.AA, "x": np.arange(5.0)}
write_tree(tree, "restricted.asdf")
with open_verified("restricted.asdf") as af:
    value = float(af.tree["wcs"](2.0))
loaded = [m for m in ("ndcube", "specutils", "matplotlib", "dask") if m in sys.modules]
import asdf
asdf.get_config().extensions  # every installed plugin, as a program using asdf has them
write_tree(tree, "full.asdf")
same = open("restricted.asdf", "rb").read() == open("full.asdf", "rb").read()
print(json.dumps({"loaded": loaded, "same": same, "value": value}))
"""


def test_solution_file_written_without_unused_plugins(tmp_path):
    pytest.importorskip("gwcs")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-c", _WRITE], env=env, capture_output=True,
                            text=True, cwd=tmp_path, timeout=300)
    assert result.returncode == 0, result.stderr
    out = json.loads(result.stdout.strip().splitlines()[-1])
    assert out["loaded"] == []
    assert out["same"]  # the same bytes as with every plugin loaded
    assert out["value"] == pytest.approx(4003.0, abs=1e-12)


def test_solution_config_keeps_asdf_config_once_loaded():
    import asdf

    from specutils_colorcal.solution.plugins import solution_config

    everything = {e.package_name for e in asdf.get_config().extensions}
    with solution_config() as config:
        inside = {e.package_name for e in config.extensions}
    assert inside == everything
    assert "gwcs" in inside


def test_bayer_steps_load_on_first_use():
    import specutils_colorcal.bayer as bayer
    from specutils_colorcal.bayer import crop_bayer, steps

    assert crop_bayer is steps.crop_bayer
    assert "crop_bayer" in dir(bayer) and "crop_bayer" in bayer.__all__
    assert "add_keyword" in crop_bayer.__doc__  # ccdproc's logging, as before
    with pytest.raises(AttributeError, match="no_such_step"):
        bayer.no_such_step


def _fresh(code: str, env_update: dict) -> object:
    env = {k: v for k, v in os.environ.items()
           if k not in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    env.update(env_update, PYTHONPATH=str(ROOT))
    result = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                            text=True, cwd=ROOT, timeout=300)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize("chosen, expected", [({}, "1"), ({"OMP_NUM_THREADS": "3"}, None),
                                              ({"OPENBLAS_NUM_THREADS": "2"}, "2")])
def test_command_line_uses_one_blas_thread_unless_chosen(chosen, expected):
    code = ("import json, os, sys\n"
            "from specutils_colorcal.cli import main\n"
            "assert 'numpy' not in sys.modules\n"
            "status = main(['--version'])\n"
            "assert status == 0 and 'numpy' in sys.modules\n"
            "print(json.dumps(os.environ.get('OPENBLAS_NUM_THREADS')))")
    assert _fresh(code, chosen) == expected


def test_importing_the_command_line_leaves_the_environment_alone():
    code = ("import json, os, sys\n"
            "before = dict(os.environ)\n"
            "import specutils_colorcal.cli\n"
            "light = 'numpy' not in sys.modules\n"
            "import specutils_colorcal.cli.app, specutils_colorcal.cli.calibrate\n"
            "from specutils_colorcal.cli import EXIT_USAGE, build_parser\n"
            "build_parser()\n"
            "print(json.dumps([light, dict(os.environ) == before, EXIT_USAGE]))")
    assert _fresh(code, {}) == [True, True, 2]


def test_main_keeps_the_blas_of_a_program_that_imported_numpy():
    code = ("import json, os, numpy\n"
            "from specutils_colorcal.cli import main\n"
            "main(['--version'])\n"
            "print(json.dumps(os.environ.get('OPENBLAS_NUM_THREADS')))")
    assert _fresh(code, {}) is None


def test_cli_main_is_the_command_and_app_the_module():
    import importlib
    import inspect
    import tomllib

    import specutils_colorcal.cli as cli

    assert inspect.isfunction(cli.main) and cli.main.__module__ == "specutils_colorcal.cli"
    app = importlib.import_module("specutils_colorcal.cli.app")
    assert inspect.ismodule(app) and cli.build_parser is app.build_parser
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts == {"colorcal": "specutils_colorcal.cli:main"}
    with pytest.raises(AttributeError, match="no_such_name"):
        cli.no_such_name


_EXTENSIONS = """
import hashlib, json, re, sys
import numpy as np
import yaml
from astropy import units as u
from astropy.modeling import models
from gwcs import coordinate_frames as cf
from gwcs.wcs import WCS

calls = []
original = yaml.safe_load
yaml.safe_load = lambda stream: calls.append(1) or original(stream)  # asdf's own parser

import asdf
from specutils_colorcal.solution.plugins import SOLUTION_PLUGIN_PACKAGES, solution_config
from specutils_colorcal.solution.integrity import write_tree

if sys.argv[1] == "asdf":  # every plugin, loaded by asdf itself
    extensions = [e for e in asdf.get_config().extensions
                  if re.sub(r"[-_.]+", "-", e.package_name).lower() in SOLUTION_PLUGIN_PACKAGES]
with solution_config() as config:
    if sys.argv[1] == "ours":
        extensions = config.extensions
    manifests = [uri for uri in config.resource_manager if "/manifests/" in uri]
    same_parse = all(yaml.load(config.resource_manager[uri], Loader=yaml.CSafeLoader)
                     == original(config.resource_manager[uri]) for uri in manifests)


def name(t):
    return t if isinstance(t, str) else f"{t.__module__}.{t.__qualname__}"


described = [{"package": e.package_name, "uri": e.extension_uri,
              "class": e.class_name, "standard": str(e.asdf_standard_requirement),
              "legacy": list(e.legacy_class_names),
              "tags": [[t.tag_uri, list(t.schema_uris), t.title, t.description]
                       for t in e.tags],
              "converters": [[sorted(name(t) for t in c.types), list(c.tags)]
                             for c in e.converters],
              "manifest": json.dumps(getattr(e.delegate, "_manifest", None), default=str,
                                     sort_keys=True)}
             for e in extensions]
wcs = WCS(forward_transform=models.Chebyshev1D(3, c0=5000.0, c1=1200.0, c2=-3.0),
          input_frame=cf.CoordinateFrame(1, ["PIXEL"], [0], unit=[u.pix], name="detector"),
          output_frame=cf.SpectralFrame(unit=[u.AA], name="spectral"))
write_tree({"wcs": wcs, "reference": [4700.0, 7000.0] * u.AA, "x": np.arange(5.0)},
           "solution.asdf")
print(json.dumps({"extensions": described, "manifests": len(manifests),
                  "same_parse": same_parse, "python_parses": len(calls),
                  "restored": asdf.extension._manifest.yaml is yaml,
                  "sha256": hashlib.sha256(open("solution.asdf", "rb").read()).hexdigest()}))
"""


def test_solution_plugins_parsed_with_c_yaml_are_asdfs_own(tmp_path):
    """The solution's plugins, their manifests parsed with libyaml, are the extensions
    asdf builds itself (pure-Python ``yaml.safe_load``), and write the same bytes."""
    pytest.importorskip("gwcs")
    yaml = pytest.importorskip("yaml")
    if not yaml.__with_libyaml__:
        pytest.skip("PyYAML without libyaml: asdf's own path is used")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = {}
    for mode in ("ours", "asdf"):
        (tmp_path / mode).mkdir()
        result = subprocess.run([sys.executable, "-c", _EXTENSIONS, mode], env=env,
                                capture_output=True, text=True, cwd=tmp_path / mode,
                                timeout=300)
        assert result.returncode == 0, result.stderr
        out[mode] = json.loads(result.stdout.strip().splitlines()[-1])
    ours, theirs = out["ours"], out["asdf"]
    assert ours["python_parses"] == 0  # no manifest went through the pure-Python parser
    assert theirs["python_parses"] >= 40
    assert ours["restored"] and theirs["restored"]
    assert ours["manifests"] >= 30 and ours["same_parse"]  # every manifest, both parsers
    assert len(ours["extensions"]) >= 40
    assert {e["package"] for e in ours["extensions"]} >= {"asdf", "asdf-astropy", "gwcs"}
    assert ours["extensions"] == theirs["extensions"]
    assert ours["sha256"] == theirs["sha256"]


def test_apply_run_imports_what_calibrate_does_not_either(frame_file, tmp_path):
    """``apply`` writes its table with astropy (importing specutils, ndcube and
    matplotlib took most of its start-up), the file specutils reads back."""
    import numpy as np
    from astropy.io import fits

    solution = tmp_path / "sol.asdf"
    spectrum = tmp_path / "spec.fits"
    fits.PrimaryHDU(np.ones(1200)).writeto(spectrum)
    out = _run(f"""
import json, sys
from specutils_colorcal.cli import main
status = main(["calibrate", {str(frame_file)!r}, "--sensor", "kai11002-like", "--reference",
               "4700,7000", "--rows", "40:104", "--output", {str(solution)!r}, "--json"])
print(json.dumps([status] + [m for m in {NOT_RUN!r} if m in sys.modules]))
""")
    assert out == [0]
    out = _run(f"""
import json, sys
from specutils_colorcal.cli import main
status = main(["apply", {str(solution)!r}, {str(spectrum)!r}, "--output",
               {str(tmp_path / "out.fits")!r}, "--json"])
print(json.dumps([status] + [m for m in {NOT_RUN!r} if m in sys.modules]))
""")
    assert out == [0]
    from specutils import Spectrum

    from specutils_colorcal import ColorWavelengthSolution

    read = Spectrum.read(tmp_path / "out.fits", format="tabular-fits")
    expected = ColorWavelengthSolution.read(solution).wavelength()
    assert np.allclose(read.spectral_axis.to_value("Angstrom"), expected.to_value("Angstrom"))


#: What ``drift`` does not import: the calibrator, the frames and the batch runner
#: (its parser is built from the modules of ``calibrate`` and ``batch``).
NOT_IN_DRIFT = NOT_RUN + ("specutils_colorcal.batch.run", "specutils_colorcal.calibrate",
                          "specutils_colorcal.frames", "specutils_colorcal.extract",
                          "scipy.interpolate", "scipy.ndimage")


def test_drift_run_imports_neither_the_calibrator_nor_the_frames(frame_file, tmp_path):
    from astropy.io import fits

    from specutils_colorcal.batch import calibrate_files

    frames = []
    with fits.open(frame_file) as hdul:
        for hour in (1, 2):
            header = hdul[0].header.copy()
            header["DATE-OBS"] = f"2026-01-01T0{hour}:00:00"
            frames.append(tmp_path / f"f{hour}.fits")
            data = hdul[0].data.copy()
            data[0, 0] += hour  # another exposure, not a copy
            fits.PrimaryHDU(data, header).writeto(frames[-1])
    calibrate_files(frames, _calibrator(), output_dir=tmp_path / "night", serial=True)
    out = _run(f"""
import json, sys
from specutils_colorcal.cli import main
status = main(["drift", {str(tmp_path / "night")!r}, "--json"])
print(json.dumps([status] + [m for m in {NOT_IN_DRIFT!r} if m in sys.modules]))
""")
    assert out == [0]


def _calibrator():
    import astropy.units as u

    from specutils_colorcal import ColorFractionCalibrator, ExtractionOptions, SensorResponse

    return ColorFractionCalibrator(SensorResponse.builtin("kai11002-like"),
                                   [4700.0, 7000.0] * u.AA,
                                   extraction=ExtractionOptions(rows=slice(40, 104)))
