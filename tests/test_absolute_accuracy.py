"""What a built-in sensor curve means for absolute wavelengths, said once and plainly."""

import json
import warnings

import numpy as np
import pytest
from astropy.table import Table

from specutils_colorcal import ColorFractionCalibrator, SensorResponse
from specutils_colorcal.calibrate import diagnostics
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import UncharacterisedSensorWarning
from specutils_colorcal.frames import write_bayer_frame
from specutils_colorcal.simulate import simulate_bayer_frame


@pytest.fixture
def fresh_process(monkeypatch):
    """As in a new process: no sensor warned about yet."""
    monkeypatch.setattr(diagnostics, "_WARNED", set())


@pytest.fixture(scope="module")
def frame(kai_sensor_module, small_truth_module):
    return simulate_bayer_frame(kai_sensor_module, small_truth_module, n_rows=16, seed=7).ccd


@pytest.fixture(scope="module")
def kai_sensor_module():
    return SensorResponse.builtin("kai11002-like")


@pytest.fixture(scope="module")
def small_truth_module():
    from specutils_colorcal.simulate import distorted_solutions
    return distorted_solutions(1, 1000, seed=11)[0]


def _characterised(sensor):
    table = sensor.to_table()
    for c in sensor.colors:
        table[f"{c}_err"] = 0.01 * np.asarray(table[c])
    table.meta["name"] = "my-own-unit"
    return SensorResponse.from_table(table)


def test_a_built_in_curve_warns_once_per_process(fresh_process, frame, kai_sensor_module,
                                                 reference):
    cal = ColorFractionCalibrator(kai_sensor_module, reference)
    with pytest.warns(UncharacterisedSensorWarning) as caught:
        first = cal.fit(frame)
    texts = [str(w.message) for w in caught if w.category is UncharacterisedSensorWarning]
    assert len(texts) == 1
    assert "'kai11002-like'" in texts[0] and "10-14 Å rms" in texts[0]
    assert "colorcal characterize" in texts[0] and "relative_to, drift" in texts[0]
    assert first.rv_accuracy is None  # and the error bar does not pretend to know
    # a note on the session, not a fault of this fit: never in a fit's quality
    assert not any("not characterised" in m for m in first.quality["warnings"])
    with warnings.catch_warnings(record=True) as again:  # the second fit: nothing of it
        warnings.simplefilter("always")
        second = cal.fit(frame)
    assert not any(w.category is UncharacterisedSensorWarning for w in again)
    assert not any("not characterised" in m for m in second.quality["warnings"])


def test_a_characterised_or_users_own_file_is_not_warned_about(fresh_process, frame,
                                                               kai_sensor_module, reference):
    own = _characterised(kai_sensor_module)
    assert diagnostics.warn_uncharacterised(own) is False
    table = kai_sensor_module.to_table()
    table.meta["name"] = "a-file-without-errors"
    assert diagnostics.warn_uncharacterised(SensorResponse.from_table(Table(table))) is False
    with pytest.warns(UncharacterisedSensorWarning):
        assert diagnostics.warn_uncharacterised(kai_sensor_module) is True
    assert diagnostics.warn_uncharacterised(kai_sensor_module) is False


def test_sensors_show_says_it(capsys):
    assert main(["sensors", "show", "canon-eos-600d"]) == 0
    out = capsys.readouterr().out
    assert "not characterised" in out and "colorcal characterize" in out
    assert main(["sensors", "show", "canon-eos-600d", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["characterised"] is False and "10-14 Å" in info["absolute_accuracy"]


def test_calibrate_prints_it_once(fresh_process, tmp_path, frame, capsys):
    path = tmp_path / "lamp.fits"
    write_bayer_frame(frame, path)
    code = main(["calibrate", str(path), "--sensor", "kai11002-like",
                 "--reference", "4700,7000", "--json"])
    err = capsys.readouterr().err
    assert code == 0
    assert err.count("is not characterised") == 1 and "colorcal characterize" in err
