"""The extraction in stages gives the numbers of the extraction in one piece (0fca7c7).

Seeded frames of every kind the stages branch on - fixed rows, a trace given (a
number, an array, a function, a specreduce trace), a trace found (and a
`~specutils_colorcal.extract.trace.TraceFit`), no trace found, a trace that fills the
frame, the dispersion along axis 0, masks, saturation and the linearity limit, hot
pixels and cosmic rays, a residual offset, a camera whose ADC clips the noise, rows of a
frame read in parts. The staged extraction matched the one-piece `extract_colors` of
0fca7c7 bit for bit on every case (the two ran side by side in this test until the old
one was removed); `data/extract_colors_0fca7c7.json` keeps the old one's numbers - per
array its shape, sum, sum of squares, NaN count and nine values spread over it (for the
background's modes, their summed squares: the variance they carry), the warnings and
the scalar fields - and the staged one must give them to 1e-12.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path

import astropy.units as u
import numpy as np
import pytest
from astropy.nddata import CCDData

from specutils_colorcal import SensorResponse
from specutils_colorcal.detector import Detector
from specutils_colorcal.extract import ExtractionOptions, extract_colors
from specutils_colorcal.extract.trace import TraceFit
from specutils_colorcal.simulate import Imperfections, distorted_solutions, simulate_bayer_frame

REFERENCE = json.loads((Path(__file__).parent / "data" / "extract_colors_0fca7c7.json")
                       .read_text())
FIELDS = ("x", "counts", "n_pixels", "weight", "label", "extra_var", "trace_center",
          "background_modes")


def _frames():
    kai = SensorResponse.builtin("kai11002-like")
    nikon = SensorResponse.builtin("nikon-d5100")
    truth = distorted_solutions(1, 400, seed=2)[0]
    plain = simulate_bayer_frame(kai, truth, seed=3)
    flawed = simulate_bayer_frame(kai, truth, seed=5, n_rows=160, trace_center=70.3,
                                  trace_sigma=2.5,
                                  imperfections=Imperfections(offset=3.0, hot_pixels=20,
                                                              cosmic_rays=10,
                                                              scattered_light=0.003))
    tilted = simulate_bayer_frame(kai, truth, seed=6, n_rows=90,
                                  trace_center=lambda c: 40.0 + 0.02 * c, trace_sigma=1.5)
    axis0 = simulate_bayer_frame(kai, truth, seed=7, n_rows=80, dispersion_axis=0)
    clipped = simulate_bayer_frame(nikon, (4720.0 + 3.8 * np.arange(400)) * u.AA,
                                   Detector(gain=2.0, read_noise=6.0, well_depth=30000.0,
                                            bits=16), n_rows=120, trace_sigma=3.0, seed=23,
                                   temperature=3200 * u.K, pedestal=2.0)
    masked = flawed.ccd.copy()
    mask = np.zeros(masked.data.shape, bool)
    mask[60:75, 100:140] = True
    masked.mask = mask
    masked.meta["LINLIMIT"] = float(np.nanpercentile(masked.data, 99.9))
    nan = plain.ccd.copy()
    nan.data = nan.data.astype(float)
    nan.data[20:30, 50:60] = np.nan
    cropped = flawed.ccd.copy()
    cropped.meta["CROPY0"] = 200
    flat = CCDData(np.full((40, 200), 100.0), unit="adu", meta={"BAYERPAT": "RGGB"})
    return {"plain": plain, "flawed": flawed, "tilted": tilted, "axis0": axis0,
            "clipped": clipped, "masked": masked, "nan": nan, "cropped": cropped,
            "flat": flat}


FRAMES = _frames()


def _ccd(name):
    frame = FRAMES[name]
    return getattr(frame, "ccd", frame)


class _SpecreduceLike:
    def __init__(self, centre):
        self.trace = centre


CASES = {
    "plain rows": ("plain", dict(rows=FRAMES["plain"].trace_rows)),
    "plain found": ("plain", {}),
    "plain rows no background": ("plain", dict(rows=slice(20, 44), background="none")),
    "flawed found": ("flawed", {}),
    "flawed rows sidebands": ("flawed", dict(rows=slice(55, 86), background="sidebands",
                                             background_gap=5)),
    "flawed trace array": ("flawed", dict(trace=70.0 + 0.002 * np.arange(400),
                                          trace_width=14, reject=False)),
    "flawed trace number": ("flawed", dict(trace=70.3, background_width=30,
                                           background_smooth=128)),
    "flawed threshold": ("flawed", dict(rejection_threshold=3.0, background="none")),
    "flawed tracefit": ("flawed", dict(trace=TraceFit(centre=np.full(400, 70.3), sigma=2.5))),
    "flawed tracefit width": ("flawed", dict(trace=TraceFit(centre=np.full(400, 70.3),
                                                            sigma=2.5), trace_width=10)),
    "tilted found": ("tilted", {}),
    "tilted rows drift": ("tilted", dict(rows=slice(30, 60))),
    "tilted rows no drift warning": ("tilted", dict(rows=slice(30, 60),
                                                    window_drift_limit=None)),
    "tilted function": ("tilted", dict(trace=lambda c: 40.0 + 0.02 * c, trace_width=12)),
    "tilted specreduce": ("tilted", dict(trace=_SpecreduceLike(40.0 + 0.02 * np.arange(400)))),
    "axis0 found": ("axis0", dict(dispersion_axis=0)),
    "axis0 rows": ("axis0", dict(dispersion_axis=0, rows=slice(20, 44))),
    "clipped found": ("clipped", {}),
    "clipped rows": ("clipped", dict(rows=slice(40, 80), background_gap=10)),
    "masked found": ("masked", {}),
    "masked rows": ("masked", dict(rows=slice(55, 86))),
    "masked saturation": ("masked", dict(rows=slice(55, 86), saturation=2000.0)),
    "nan rows": ("nan", dict(rows=slice(16, 48), pattern="RGGB")),
    "nan all rows": ("nan", dict(rows=slice(None), background="none")),
    "cropped rows": ("cropped", dict(rows=slice(55, 86))),
    "flat": ("flat", {}),
    "gain": ("plain", dict(rows=slice(20, 44), gain=3.0, read_noise=12.0)),
}

_OPTION_FIELDS = {"pattern", "rows", "trace", "trace_width", "dispersion_axis", "background",
                  "background_gap", "background_width", "background_smooth", "reject",
                  "rejection_threshold", "window_drift_limit"}


def _run(function, *args, **kwargs):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        out = function(*args, **kwargs)
    return out, [str(w.message) for w in caught]


def _stats(a):
    """The numbers the reference keeps of an array (see the module docstring)."""
    a = np.asarray(a, dtype=float)
    flat = a.ravel()
    idx = np.linspace(0, flat.size - 1, 9).astype(int)
    return [list(a.shape), float(np.nansum(a)), float(np.nansum(a * a)),
            int(np.isnan(a).sum()), [float(v) for v in flat[idx]]]


def _close(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float)
                      and np.isclose(a, b, rtol=1e-12, atol=1e-12, equal_nan=True))


def _same(a, b) -> bool:
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return isinstance(b, (list, tuple)) and len(a) == len(b) and \
            all(_same(x, y) for x, y in zip(a, b))
    return _close(a, b)


@pytest.mark.parametrize("case", sorted(CASES))
def test_the_stages_give_the_one_piece_extractions_numbers(case):
    name, kwargs = CASES[case]
    want = REFERENCE[case]
    options = ExtractionOptions(**{k: v for k, v in kwargs.items() if k in _OPTION_FIELDS})
    rest = {k: v for k, v in kwargs.items() if k not in _OPTION_FIELDS}
    new, new_warnings = _run(extract_colors, _ccd(name), options, **rest)
    assert new_warnings == want["warnings"]
    for field in FIELDS:
        value = getattr(new, field)
        if field == "background_modes" and value is not None:
            assert value.shape[0] == want["n_modes"]
            value = np.sum(value**2, axis=0)
        if want[field] is None:
            assert value is None, field
        else:
            assert _same(_stats(value), want[field]), field
    for field in ("pattern", "dispersion_axis", "n_dispersion", "profile_sigma", "n_excluded",
                  "window", "clipped_fraction", "pattern_source"):
        assert _same(getattr(new, field), want[field]), field
    assert _same(json.loads(json.dumps(new.background, default=float)), want["background"])


def test_a_changed_extraction_would_be_seen():
    """The comparison fails for an extraction one count off in one sample."""
    name, kwargs = CASES["plain rows"]
    ex = extract_colors(_ccd(name), ExtractionOptions(**kwargs))
    counts = ex.counts.copy()
    assert _same(_stats(counts), REFERENCE["plain rows"]["counts"])
    counts[1, 123] += 1.0
    assert not _same(_stats(counts), REFERENCE["plain rows"]["counts"])


def test_the_frames_reach_every_stage():
    """The cases clip, reject, subtract sidebands, warn of a drifting window and of no trace
    found: a case list that lost them would compare nothing."""
    seen = {case: _run(extract_colors, _ccd(name),
                       ExtractionOptions(**{k: v for k, v in kw.items()
                                            if k in _OPTION_FIELDS}),
                       **{k: v for k, v in kw.items() if k not in _OPTION_FIELDS})
            for case, (name, kw) in CASES.items()}
    assert seen["clipped found"][0].clipped_fraction > 1e-3
    assert seen["flawed found"][0].n_excluded["rejected"] > 0
    assert seen["masked rows"][0].n_excluded["masked"] > 0
    assert seen["masked saturation"][0].n_excluded["saturated"] > 0
    assert seen["flawed rows sidebands"][0].background["method"] == "sidebands"
    assert any("moves by" in w for w in seen["tilted rows drift"][1])
    assert not any("moves by" in w for w in seen["tilted rows no drift warning"][1])
    assert "rows 255:286" in seen["cropped rows"][0].window
    assert any("ADC's floor" in w for w in seen["clipped found"][1])
