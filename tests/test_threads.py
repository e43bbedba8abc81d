"""Thread safety: one calibrator fitting frames from several threads at once.

`warnings.catch_warnings` swaps the process's filters, so the package collects its
own warnings per thread (`specutils_colorcal._utils.warn`); these tests check that a
fit run beside others gives the serial fit's solution and its own warnings only.
"""

import threading
import warnings
from concurrent.futures import ThreadPoolExecutor

import astropy.units as u
import numpy as np
import pytest
from astropy.io import fits
from astropy.nddata import CCDData

from specutils_colorcal import ColorFractionCalibrator, ColorWavelengthSolution
from specutils_colorcal._utils.warn import collect_warnings, warn
from specutils_colorcal.exceptions import ColorCalWarning, UncharacterisedSensorWarning
from specutils_colorcal.fit import FitOptions
from specutils_colorcal.frames import read_reduced_frame
from specutils_colorcal.frames.io import write_bayer_frame
from specutils_colorcal.simulate import distorted_solutions, simulate_bayer_frame

N_THREADS = 8


def _lines(lam):
    """A fluorescent-tube-like photon spectrum: strong lines on a 2 % continuum."""
    lam = np.asarray(getattr(lam, "value", lam), dtype=float)
    out = np.full(lam.shape, 0.02)
    for centre, height in ((4880, 0.5), (5461, 1.0), (5770, 0.3), (6113, 0.6), (6500, 0.2)):
        out = out + height * np.exp(-0.5 * ((lam - centre) / 5.0) ** 2)
    return out


def _masked_columns(ccd, columns):
    mask = np.zeros(ccd.shape, bool)
    mask[:, columns] = True
    ccd.mask = mask
    return ccd


#: (what the frame has, the start of each warning its fit gives), 1000 x 64 each
CASES = [
    ("clean", ()),
    ("line lamp", ("the lamp looks like a line source",)),
    ("no GAIN", ("the frame has no GAIN keyword",)),
    ("25 % masked", ("25% of the trace pixels were excluded",)),
    ("30 % masked", ("30% of the trace pixels were excluded",)),
    ("brighter lines", ("the lamp looks like a line source",)),
    ("clean", ()),
    ("no offset", ("7.27% of the frame's pixels sit at the ADC's floor",)),
]


@pytest.fixture(scope="module")
def frames(kai_sensor, kai_detector):
    out = []
    for i, truth in enumerate(distorted_solutions(len(CASES), 1000, seed=40)):
        lamp = {1: _lines, 5: lambda lam: 1.5 * _lines(lam) + 0.05}.get(i)
        ccd = simulate_bayer_frame(kai_sensor, truth, kai_detector, n_rows=64, seed=100 + i,
                                   lamp_spectrum=lamp,
                                   pedestal=0.0 if i == 7 else 100.0).ccd
        if i == 2:
            del ccd.meta["GAIN"]
        if i in (3, 4):
            _masked_columns(ccd, slice(0, 250) if i == 3 else slice(700, 1000))
        out.append(ccd)
    return out


def test_one_calibrator_in_eight_threads_gives_the_serial_solutions_and_warnings(
        kai_sensor, reference, frames):
    calibrator = ColorFractionCalibrator(kai_sensor, reference)
    serial, issued = [], []
    for ccd in frames:
        with warnings.catch_warnings(record=True) as caught:  # (one thread here)
            warnings.simplefilter("always")
            serial.append(calibrator.fit(ccd))
        assert all(w.filename == __file__ for w in caught)  # the user's line, as before
        # (the once-per-process note on a built-in curve is no fit's: test_absolute_accuracy)
        issued.append([str(w.message) for w in caught
                       if w.category is not UncharacterisedSensorWarning])
    for (what, starts), solution, messages in zip(CASES, serial, issued):
        # the warnings the fit issued are the ones its solution carries
        assert solution.quality["warnings"] == messages, what
        assert len(messages) == len(starts), (what, messages)
        assert all(m.startswith(s) for m, s in zip(messages, starts)), (what, messages)
    assert issued[1] != issued[5]  # each line lamp's own line fraction

    barrier = threading.Barrier(N_THREADS)

    def fit(ccd):
        barrier.wait()  # every fit starts together
        with collect_warnings() as caught:  # what the fit issues in this thread
            solution = calibrator.fit(ccd)
        return solution, [str(w.message) for w in caught], threading.get_ident()

    with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
        threaded = list(pool.map(fit, frames))
    assert len({ident for _, _, ident in threaded}) == N_THREADS
    for (what, _), solution, messages, (other, reissued, _) in zip(CASES, serial, issued,
                                                                   threaded):
        np.testing.assert_allclose(other.wavelength().to_value(u.AA),
                                   solution.wavelength().to_value(u.AA), rtol=1e-12, atol=0)
        np.testing.assert_allclose(other.rv_precision.to_value(u.m / u.s),
                                   solution.rv_precision.to_value(u.m / u.s), rtol=1e-12)
        assert other.quality["warnings"] == messages, what  # its own, no other frame's
        assert reissued == messages, what  # and issued in its own thread


def test_solution_files_from_four_threads(tmp_path, kai_sensor, reference):
    # (four: an ASDF write takes half a second, mostly holding the GIL)
    calibrator = ColorFractionCalibrator(kai_sensor, reference, fit=FitOptions(degree=2))
    solutions = [calibrator.fit(simulate_bayer_frame(kai_sensor, truth, n_rows=16,
                                                     seed=80 + k).ccd)
                 for k, truth in enumerate(distorted_solutions(4, 300, seed=8))]
    barrier = threading.Barrier(4)

    def round_trip(k):
        barrier.wait()
        path = tmp_path / f"s{k}.asdf"
        solutions[k].write(path)
        solutions[k].write_fits(tmp_path / f"s{k}.fits")
        return ColorWavelengthSolution.read(path)

    with ThreadPoolExecutor(max_workers=4) as pool:
        back = list(pool.map(round_trip, range(4)))
    assert back == solutions
    for k, solution in enumerate(solutions):
        with fits.open(tmp_path / f"s{k}.fits") as hdul:
            assert hdul[0].header["CUNIT1"] == "Angstrom"
            np.testing.assert_allclose(hdul[1].data["coordinates"].ravel(),
                                       solution.wavelength().to_value(u.AA), rtol=1e-12)


def test_warnings_are_collected_per_thread():
    barrier = threading.Barrier(N_THREADS)

    def work(k):
        with collect_warnings() as caught:
            barrier.wait()  # every thread inside its block
            for i in range(20):
                warn(f"thread {k} warning {i}")
                barrier.wait()  # ... and the warnings interleaved
        barrier.wait()  # every block left after all were entered
        return [str(w.message) for w in caught]

    with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
        results = list(pool.map(work, range(N_THREADS)))
    for k, messages in enumerate(results):
        assert messages == [f"thread {k} warning {i}" for i in range(20)]
    with pytest.warns(ColorCalWarning, match="outside"):  # outside a block: issued
        warn("outside")


def test_calibration_files_are_shared_read_only_across_threads(tmp_path, kai_sensor,
                                                               kai_detector):
    truth = distorted_solutions(1, 200, seed=3)[0]
    paths = []
    for i in range(N_THREADS):
        sim = simulate_bayer_frame(kai_sensor, truth, kai_detector, n_rows=32, seed=60 + i)
        paths.append(write_bayer_frame(sim.ccd, tmp_path / f"frame{i}.fits"))
    rng = np.random.default_rng(7)
    meta = {"BAYERPAT": "RGGB", "EXPTIME": 1.0}
    calibration = {}
    for name, level in (("bias", 5.0), ("dark", 2.0), ("flat", 1.0)):
        data = level + 0.05 * rng.standard_normal((32, 200))
        calibration[name] = write_bayer_frame(CCDData(data, unit="adu", meta=meta),
                                              tmp_path / f"{name}.fits")
    first = read_reduced_frame(paths[0], **calibration)
    serial = [read_reduced_frame(p, **calibration) for p in paths]
    barrier = threading.Barrier(N_THREADS)

    def read(path):
        barrier.wait()
        return read_reduced_frame(path, **calibration)

    with ThreadPoolExecutor(max_workers=N_THREADS) as pool:
        threaded = list(pool.map(read, paths))
    for one, other in zip(serial, threaded):
        np.testing.assert_array_equal(one.data, other.data)
        assert np.any(one.data != first.data) or one is serial[0]  # (distinct frames)
    # the cached master frames are as read: a reduction that changed them in place
    # would give another result now
    np.testing.assert_array_equal(read_reduced_frame(paths[0], **calibration).data,
                                  first.data)
