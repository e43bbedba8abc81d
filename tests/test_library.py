"""The built-in sensor library: 54 names, every table loads and passes the sensor checks,
provenance and licence ship with the measured cameras, and all-zero rows are trimmed."""

import re
from importlib.resources import files

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table
from numpy.testing import assert_allclose, assert_array_equal

from specutils_colorcal.exceptions import SensorFileError
from specutils_colorcal.sensor import SensorResponse, available_sensors, library
from specutils_colorcal.sensor.cameras import camera_names

# The documented names of the shipped cameras: they must never change silently.
CAMERAS = """
arashi-vision-insta360-x5 arri-d21 canon-digital-rebel-xti canon-eos-100d
canon-eos-1d-x-mark-ii canon-eos-1ds-mark-ii canon-eos-1ds-mark-iii canon-eos-200d
canon-eos-200d-ii canon-eos-5d canon-eos-5d-mark-ii canon-eos-5d-mark-iii
canon-eos-5d-mark-iv canon-eos-5ds canon-eos-600d canon-eos-m canon-eos-r canon-eos-r10
canon-eos-r5 canon-eos-r5m2 canon-eos-r6 canon-eos-r6m2 canon-eos-rp canon-powershot-s90
fujifilm-gfx-100 fujifilm-x-t3 fujifilm-x-t4 hasselblad-l1d-20c hasselblad-l2d-20c
nikon-d200 nikon-d3300 nikon-d5300 nikon-d70 nikon-d700 nikon-d7000 nikon-d800e
nikon-d810 nikon-d850 nikon-z-f panasonic-dc-gx9 sony-dsc-rx100m4 sony-ilce-6400
sony-ilce-7cm2 sony-ilce-7m3 sony-ilce-7m4 sony-ilce-7rm2 sony-ilce-7rm3 sony-ilce-7rm4
sony-ilce-7sm2 sony-ilce-7sm3 sony-ilce-9
""".split()


def test_names_are_stable_and_complete():
    names = SensorResponse.builtin_names()
    assert names == available_sensors()
    assert len(names) == 54 == len(set(names))
    assert names[:3] == ["kai11002-like", "nikon-d5100", "sigma-sd-merrill"]
    assert camera_names() == CAMERAS == names[3:]
    assert all(re.fullmatch(r"[a-z0-9]+(-[a-z0-9]+)*", n) for n in names)


@pytest.mark.parametrize("name", SensorResponse.builtin_names())
def test_every_builtin_loads_checks_and_has_provenance(name):
    sensor = SensorResponse.builtin(name)  # the constructor's checks run on every table
    assert sensor.name == name
    assert sensor.colors == ("R", "G", "B")
    assert sensor.bayer_qe_colors() == {"R": "R", "G1": "G", "G2": "G", "B": "B"}
    lo, hi = sensor.wavelength_range.to_value(u.AA)
    assert lo <= 4700 and hi >= 6500
    lam = np.linspace(lo, hi, 500) * u.AA
    frac = sensor.color_fraction(lam)
    assert np.all(np.isfinite(frac)) and np.all((frac >= 0) & (frac <= 1))
    assert_allclose(frac.sum(axis=0), 1.0, rtol=1e-12)
    assert sensor.meta["source"]
    summary = library.summary(name)
    assert set(summary) == {"name", "manufacturer", "model", "kind", "source", "laboratory"}
    if name in CAMERAS:
        meta = sensor.meta
        assert meta["licence"] == "Apache-2.0" and "rawtoaces-data" in meta["source"]
        assert meta["source_commit"] == "e9b8503cf8a0641f40e5345d9757bde60c15f423"
        assert meta["file"].startswith("specutils_colorcal/data/camera_ssf/")
        assert meta["manufacturer"] == summary["manufacturer"] and meta["units"] == "relative"


def test_licence_and_attribution_ship_with_the_cameras():
    folder = files("specutils_colorcal") / "data" / "camera_ssf"
    licence = (folder / "LICENSE").read_text()
    assert "Apache License" in licence and "Version 2.0" in licence
    readme = (folder / "README.md").read_text()
    assert "rawtoaces-data" in readme and "e9b8503cf8a0641f40e5345d9757bde60c15f423" in readme
    assert len([p for p in folder.iterdir() if p.name.endswith(".csv")]) == 51


def test_measured_values_are_the_files_values():
    sony = SensorResponse.builtin("sony-ilce-7m3")
    assert_allclose(sony.wavelength.to_value(u.nm), np.arange(380, 781, 5))
    # the file's row "600,0.57075263,0.21331047,0.0073281226"
    row = np.flatnonzero(np.isclose(sony.wavelength.to_value(u.nm), 600))[0]
    at600 = [sony.qe_table(c)[row] for c in "RGB"]
    assert_allclose(at600, [0.57075263, 0.21331047, 0.0073281226])


def test_unknown_name_suggests_the_nearest():
    with pytest.raises(SensorFileError, match="did you mean .*'canon-eos-5d-mark-iii'"):
        SensorResponse.builtin("canon-eos-5d-mark-ii1")
    with pytest.raises(SensorFileError, match="lists all 54"):
        library.summary("nope")


# ----------------------------------------------------------------------------- trimming
def _canon_with_zero_tails(tmp_path):
    canon = SensorResponse.builtin("canon-eos-5d-mark-iii")
    table = canon.to_table()
    nm = np.round(u.Quantity(table["wavelength"]).to_value(u.nm), 6)
    dark = (nm < 400) | (nm > 750)  # 4 rows at the short end, 6 at the long end
    for c in "RGB":
        table[c][dark] = 0.0
    path = tmp_path / "canon-zero-tails.ecsv"
    table.write(path, format="ascii.ecsv")
    return canon, path


def test_zero_tail_rows_of_a_measured_curve_are_trimmed_with_a_note(tmp_path):
    canon, path = _canon_with_zero_tails(tmp_path)
    trimmed = SensorResponse.read(path)
    assert_allclose(trimmed.wavelength_range.to_value(u.AA), [4000, 7500])
    note = trimmed.meta["trimmed"]
    assert "4 at the short end (3800-3950 Angstrom)" in note
    assert "6 at the long end (7550-7800 Angstrom)" in note
    lam = np.round(canon.wavelength.to_value(u.AA), 6)
    inside = (lam >= 4000) & (lam <= 7500)
    for c in "RGB":
        assert_array_equal(trimmed.qe_table(c), canon.qe_table(c)[inside])


def test_trimming_keeps_uncertainties_aligned():
    lam = np.arange(400, 451, 5.0) * u.nm
    qe = {"R": np.r_[0, 0, np.linspace(0.1, 0.5, 8), 0], "G": np.r_[0, 0, np.full(8, 0.3), 0]}
    err = {"R": np.arange(11.0), "G": np.arange(11.0) + 100}
    s = SensorResponse(lam, qe, uncertainty=err)
    assert_allclose(s.wavelength.to_value(u.nm), np.arange(410, 446, 5.0))
    assert_array_equal(s.qe_uncertainty("R"), np.arange(2.0, 10.0))
    assert "2 at the short end" in s.meta["trimmed"] and "1 at the long end" in s.meta["trimmed"]
    assert "trimmed" not in SensorResponse(lam[2:10], {c: v[2:10] for c, v in qe.items()}).meta


def test_interior_zero_row_stays_an_error(tmp_path):
    canon = SensorResponse.builtin("canon-eos-5d-mark-iii").to_table()
    row = np.flatnonzero(np.round(u.Quantity(canon["wavelength"]).to_value(u.nm), 6) == 550)[0]
    for c in "RGB":
        canon[c][row] = 0.0
    path = tmp_path / "hole.ecsv"
    canon.write(path, format="ascii.ecsv")
    with pytest.raises(SensorFileError, match="zero QE at 5500 Angstrom, inside the table"):
        SensorResponse.read(path)


def test_too_few_lit_rows_and_no_light_at_all():
    lam = np.arange(400, 441, 5.0) * u.nm
    few = np.r_[0, 0, 0.1, 0.2, 0.3, 0, 0, 0, 0]
    with pytest.raises(SensorFileError, match="only 3 wavelength"):
        SensorResponse(lam, {"R": few, "G": few})
    with pytest.raises(SensorFileError, match="every colour has zero QE at every wavelength"):
        SensorResponse(lam, {"R": np.zeros(9), "G": np.zeros(9)})


def test_trimmed_file_round_trips(tmp_path):
    _, path = _canon_with_zero_tails(tmp_path)
    once = SensorResponse.read(path)
    once.write(tmp_path / "again.ecsv")
    again = SensorResponse.read(tmp_path / "again.ecsv")
    assert again.meta["trimmed"] == once.meta["trimmed"]
    assert_allclose(again.wavelength.value, once.wavelength.value)
    assert isinstance(Table.read(tmp_path / "again.ecsv").meta["trimmed"], str)
