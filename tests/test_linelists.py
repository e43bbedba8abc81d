"""Arc-lamp line lists: the built-in lamps, combinations, media, air/vacuum conversion."""

import json
from importlib.resources import files

import astropy.units as u
import numpy as np
import pytest
from astropy.table import Table
from astropy.tests.helper import assert_quantity_allclose

from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import ColorCalWarning
from specutils_colorcal.lamps.linelists import (air_to_vacuum, available_line_lists, line_list,
                                                line_list_parts, vacuum_to_air)

DATA = files("specutils_colorcal.lamps") / "data"
LAMPS = ["neon", "mercury", "argon", "krypton", "xenon", "helium", "cadmium", "zinc", "thar",
         "hydrogen"]


def _raw(name):
    return Table.read(str(DATA / f"{name}.ecsv"), format="ascii.ecsv")


# ---------------------------------------------------------------------- built-in lists
def test_the_lamps_people_own_are_built_in():
    assert available_line_lists() == LAMPS


@pytest.mark.parametrize("name", LAMPS)
def test_each_builtin_list_is_vacuum_sorted_and_sourced(name):
    raw = _raw(name)
    assert raw.meta["medium"] == "vacuum"
    assert raw["wavelength"].unit == u.AA
    lam = np.asarray(raw["wavelength"], dtype=float)
    assert np.all(np.diff(lam) > 0)  # sorted, no duplicates
    assert lam.min() >= 3000 and lam.max() <= 11000
    inten = np.asarray(raw["intensity"], dtype=float)
    assert np.all(np.isfinite(inten)) and inten.min() > 0 and inten.max() > 10 * inten.min()
    assert all(str(ion).split()[-1] in ("I", "II", "III") for ion in raw["ion"])
    assert "NIST" in raw.meta["origin"] and raw.meta["licence"]
    if name == "hydrogen":
        assert "computed" in raw.meta["source"]
    else:
        assert "PypeIt 2.0.1" in raw.meta["source"] and "_lines.dat" in raw.meta["source"]
        assert "PypeIt Developers" in raw.meta["licence"]
    out = line_list(name)
    np.testing.assert_array_equal(out["wavelength"], raw["wavelength"])
    assert out.meta["original_medium"] == "vacuum" and out.meta["source_name"] == name
    assert set(out["lamp"]) == {name}


def test_pypeit_licence_and_readme_beside_the_lists():
    licence = (DATA / "LICENSE").read_text()
    assert "Copyright (c) 2018-2023, PypeIt Developers" in licence
    assert "Redistribution and use in source and binary forms" in licence
    readme = (DATA / "README.md").read_text()
    for name in LAMPS:
        assert f"`{name}`" in readme
    assert "LICENSE" in readme and "vacuum" in readme


@pytest.mark.parametrize("name, vacuum, air", [
    ("mercury", 5462.27, 5460.74),
    ("mercury", 4359.56, 4358.33),
    ("neon", 5854.11, 5852.49),
    ("neon", 6404.02, 6402.25),
    ("neon", 4886.28, 4884.92),  # one of the blue lines PypeIt's NeI list lacks
    ("helium", 5877.25, 5875.62),
    ("argon", 8117.54, 8115.31),
    ("cadmium", 6440.25, 6438.47),
    ("zinc", 4811.87, 4810.53),
    ("krypton", 5872.54, 5870.92),
    ("xenon", 8233.90, 8231.63),
    ("thar", 8117.54, 8115.31),
    ("hydrogen", 4862.68, 4861.33),  # H-beta
    ("hydrogen", 6564.61, 6562.80),  # H-alpha
])
def test_known_lines_at_their_nist_vacuum_wavelengths(name, vacuum, air):
    lam = line_list(name)["wavelength"].quantity
    nearest = lam[np.argmin(np.abs(lam - vacuum * u.AA))]
    assert abs(nearest - vacuum * u.AA) < 0.011 * u.AA
    assert abs(vacuum_to_air(nearest) - air * u.AA) < 0.011 * u.AA


def test_neon_covers_the_blue_and_green_of_a_colour_sensor():
    neon = line_list("neon")
    lam = neon["wavelength"].quantity.to_value(u.AA)
    assert lam.min() < 4600 and np.sum(lam < 5330) >= 10
    added = np.char.startswith(np.asarray(neon["origin"], dtype=str), "NIST ASD air")
    assert added.sum() == 15 and lam[added].max() < 5830


def test_line_intensities_follow_the_lamp():
    hg = line_list("mercury")
    strongest = hg["wavelength"][np.argsort(hg["intensity"])[-2:]]
    assert sorted(np.round(strongest, 1)) == [4359.6, 5462.3]
    h = line_list("hydrogen")
    assert list(h["origin"][-2:]) == ["H-beta", "H-alpha"]
    assert h["intensity"][-1] / h["intensity"][-2] == pytest.approx(2.86)


# ---------------------------------------------------------------------- combinations
def test_lamps_combine_by_name():
    neon, hg = line_list("neon"), line_list("mercury")
    both = line_list("neon+mercury")
    assert len(both) == len(neon) + len(hg)
    lam = both["wavelength"].quantity.to_value(u.AA)
    assert np.all(np.diff(lam) > 0)
    from_hg = both["lamp"] == "mercury"
    np.testing.assert_array_equal(both["wavelength"][from_hg], hg["wavelength"])
    np.testing.assert_array_equal(both["intensity"][from_hg], hg["intensity"])
    assert set(both["lamp"]) == {"neon", "mercury"}
    assert both.meta["medium"] == "vacuum" and both.meta["source_name"] == "neon+mercury"
    assert [p["name"] for p in both.meta["parts"]] == ["neon", "mercury"]
    # Chemical symbols and sequences name the same lists.
    np.testing.assert_array_equal(line_list("Ne+Hg")["wavelength"], both["wavelength"])
    np.testing.assert_array_equal(line_list(["neon", "mercury"])["wavelength"],
                                  both["wavelength"])


def test_a_builtin_combines_with_a_table_of_its_own_medium():
    mine = Table({"wavelength": [5000.0, 5100.0] * u.AA}, meta={"medium": "air", "name": "cfl"})
    both = line_list(["neon", mine])
    assert set(both["lamp"]) == {"neon", "cfl"}
    got = both["wavelength"].quantity[both["lamp"] == "cfl"]
    assert_quantity_allclose(got, air_to_vacuum([5000.0, 5100.0] * u.AA))
    assert both.meta["original_medium"] == "mixed"
    assert np.ma.is_masked(both["intensity"])  # the table gave none


def test_line_list_parts(tmp_path):
    assert line_list_parts("neon+mercury") == ["neon", "mercury"]
    assert line_list_parts("thar") == ["thar"]
    odd = tmp_path / "ne+hg.ecsv"  # an existing file is one list, '+' or not
    Table({"wavelength": [5000.0] * u.AA}, meta={"medium": "vacuum"}).write(odd)
    assert line_list_parts(odd) == [str(odd)]
    assert list(line_list(odd)["lamp"]) == ["ne+hg"]
    with pytest.raises(ValueError, match="empty name"):
        line_list("neon++mercury")
    with pytest.raises(FileNotFoundError, match="not a built-in"):
        line_list("neon+argonium")


# ---------------------------------------------------------------------- media
def test_a_medium_that_contradicts_a_builtin_list_is_an_error():
    with pytest.raises(ValueError, match=r"'neon' has vacuum wavelengths .*medium='air' was "
                                         r"given; leave medium out"):
        line_list("neon", medium="air")
    with pytest.raises(ValueError, match="'mercury' has vacuum"):  # any part of a combination
        line_list(["mercury", Table({"wavelength": [5000.0] * u.AA})], medium="air")
    # Saying what the list says is fine.
    np.testing.assert_array_equal(line_list("neon", medium="vacuum")["wavelength"],
                                  line_list("neon")["wavelength"])


def test_user_lists_take_their_medium_from_meta_or_need_it():
    air = Table({"wavelength": [500.0, 600.0] * u.nm}, meta={"medium": "air"})
    out = line_list(air)
    assert out.meta["original_medium"] == "air"
    assert_quantity_allclose(out["wavelength"].quantity, air_to_vacuum([5000, 6000] * u.AA))
    assert air["wavelength"].unit == u.nm  # input untouched
    with pytest.raises(ValueError, match=r"meta says medium: air\) but medium='vacuum'.*"
                                         r"correct the list's meta"):
        line_list(air, medium="vacuum")
    bare = Table({"wavelength": [5000.0, 6000.0] * u.AA})
    with pytest.raises(ValueError, match="does not say whether its wavelengths are in air or "
                                         "vacuum.*medium='air' or 'vacuum'"):
        line_list(bare)
    assert_quantity_allclose(line_list(bare, medium="air")["wavelength"].quantity,
                             air_to_vacuum([5000, 6000] * u.AA))
    assert list(line_list(bare, medium="vacuum")["wavelength"]) == [5000.0, 6000.0]
    with pytest.raises(ValueError, match="meta\\['medium'\\] must be"):
        line_list(Table({"wavelength": [5000.0] * u.AA}, meta={"medium": "water"}))
    with pytest.raises(ValueError, match="medium must be"):
        line_list(bare, medium="water")
    with pytest.raises(TypeError, match="medium must be"):
        line_list(bare, medium=1)


def test_line_list_units_and_errors():
    t = Table({"wavelength": [6000.0, 5000.0]}, meta={"medium": "vacuum"})
    with pytest.warns(ColorCalWarning, match="no unit"):
        out = line_list(t)
    assert out["wavelength"].unit == u.AA and list(out["wavelength"]) == [5000.0, 6000.0]
    with pytest.raises(ValueError, match="no 'wavelength' column"):
        line_list(Table({"lam": [1.0]}))  # said before the medium is asked for
    with pytest.raises(u.UnitsError, match="spectral length"):
        line_list(Table({"wavelength": [1.0] * u.s}, meta={"medium": "vacuum"}))
    with pytest.raises(FileNotFoundError, match="not a built-in"):
        line_list("argonium")
    with pytest.raises(TypeError, match="Table, a file path or a built-in name"):
        line_list(5)


def test_a_file_without_a_medium_needs_one_on_the_command_line(tmp_path, capsys):
    path = tmp_path / "mine.ecsv"
    Table({"wavelength": [5000.0, 6000.0] * u.AA}).write(path)
    code = main(["simulate-frame", "--kind", "arc", "--lines", str(path), "--output",
                 str(tmp_path / "arc.fits"), "--pixels", "300", "--rows", "0:8"])
    err = capsys.readouterr().err
    assert code == 2 and "--medium air|vacuum" in err
    assert not (tmp_path / "arc.fits").exists()
    assert main(["simulate-frame", "--kind", "arc", "--lines", str(path), "--medium", "air",
                 "--output", str(tmp_path / "arc.fits"), "--pixels", "300", "--rows",
                 "8"]) == 0
    capsys.readouterr()


def test_characterize_refuses_a_contradicting_medium(tmp_path, capsys):
    assert main(["simulate-frame", "--kind", "arc", "--output", str(tmp_path / "arc.fits"),
                 "--pixels", "300", "--rows", "0:8"]) == 0
    capsys.readouterr()
    code = main(["characterize", "--arc", str(tmp_path / "arc.fits"), "--lines", "neon",
                 "--medium", "air", "--reference", "4700,7000", "--output",
                 str(tmp_path / "s.ecsv")])
    err = capsys.readouterr().err
    assert code == 2 and "'neon' has vacuum wavelengths" in err and "leave medium out" in err
    assert not (tmp_path / "s.ecsv").exists()


# ---------------------------------------------------------------------- simulated arcs
def test_simulated_mercury_arc_has_its_lines_and_intensities(tmp_path, capsys):
    from astropy.io import fits
    from astropy.table import QTable

    code = main(["simulate-frame", "--kind", "arc", "--lines", "mercury", "--reference",
                 "4000,6000", "--pixels", "2000", "--rows", "0:16", "--json", "--output",
                 str(tmp_path / "hg.fits")])
    outputs = json.loads(capsys.readouterr().out)["outputs"]
    assert code == 0
    data = fits.getdata(outputs["frame"]).astype(float) - 100.0  # the pedestal
    spectrum = data.sum(axis=0)
    truth = QTable.read(outputs["truth"], format="ascii.ecsv")["wavelength"].to_value(u.AA)
    hg = line_list("mercury")
    inside = (hg["wavelength"] > 4000) & (hg["wavelength"] < 6000)
    peaks = {}
    for lam in np.asarray(hg["wavelength"][inside], dtype=float):
        x = np.interp(lam, truth, np.arange(truth.size))
        window = slice(int(x) - 3, int(x) + 5)
        assert abs(window.start + np.argmax(spectrum[window]) - x) <= 1.0
        peaks[round(lam, 1)] = spectrum[window].max()
    # 4359.56 (38125) against 4078.99 (884): far brighter, whatever the colour response.
    assert peaks[4359.6] > 10 * peaks[4079.0]
    assert max(peaks, key=peaks.get) in (4359.6, 5462.3)


@pytest.mark.parametrize("lines", ["neon+mercury"])
def test_a_combined_lamp_characterizes_from_the_command_line(lines, tmp_path, capsys):
    assert main(["simulate-frame", "--kind", "arc", "--lines", lines, "--output",
                 str(tmp_path / "arc.fits"), "--pixels", "1000"]) == 0
    capsys.readouterr()
    code = main(["characterize", "--arc", str(tmp_path / "arc.fits"), "--lines", lines,
                 "--reference", "4700,7000", "--output", str(tmp_path / "s.ecsv"), "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    summary = json.loads(out)
    assert summary["arc"]["rms_angstrom"] < 0.05
    assert summary["arc"]["n_lines"] > np.sum((line_list("neon")["wavelength"] > 4700)
                                              & (line_list("neon")["wavelength"] < 7000)) // 2


# ---------------------------------------------------------------------- air and vacuum
def _morton_today(lam):
    """The conversion the package wrote by hand before it used specutils (Morton 2000)."""
    s2 = (1e4 / lam) ** 2
    return lam / (1.0 + 8.34254e-5 + 2.406147e-2 / (130.0 - s2) + 1.5998e-4 / (38.9 - s2))


def _piskunov_today(lam):
    s2 = (1e4 / lam) ** 2
    return lam * (1.0 + 8.336624212083e-5 + 2.408926869968e-2 / (130.1065924522 - s2)
                  + 1.599740894897e-4 / (38.92568793293 - s2))


def test_air_vacuum_round_trip_and_the_numbers_of_before():
    lam = np.linspace(2010.0, 25000, 2001) * u.AA
    assert_quantity_allclose(vacuum_to_air(air_to_vacuum(lam)), lam, rtol=0, atol=1e-6 * u.AA)
    assert_quantity_allclose(air_to_vacuum(vacuum_to_air(lam)), lam, rtol=0, atol=1e-6 * u.AA)
    assert_quantity_allclose(vacuum_to_air(lam), _morton_today(lam.value) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)
    assert_quantity_allclose(air_to_vacuum(lam), _piskunov_today(lam.value) * u.AA, rtol=0,
                             atol=1e-9 * u.AA)
    # Standard values: the Na D2 line, 5889.950 air = 5891.583 vacuum.
    assert_quantity_allclose(air_to_vacuum(5889.950 * u.AA), 5891.583 * u.AA, atol=2e-3 * u.AA)
    assert_quantity_allclose(air_to_vacuum(589.0 * u.nm), air_to_vacuum(5890 * u.AA))
    # Below 2000 Angstrom wavelengths are vacuum by convention, untouched.
    assert_quantity_allclose(air_to_vacuum([1215.67, 5000.0] * u.AA)[0], 1215.67 * u.AA)
    assert_quantity_allclose(vacuum_to_air(1215.67 * u.AA), 1215.67 * u.AA)
    with pytest.raises(TypeError, match="Quantity"):
        air_to_vacuum(5000.0)
