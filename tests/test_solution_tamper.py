"""A written solution changed in any way is refused, or reads to the same wavelengths.

Every scalar of the YAML tree is changed in turn, and seeded random bits of the file are
flipped: a file with its digest is then always refused ("changed after it was written",
or a damage found before); a file without one (older versions, other writers) is refused
with the field named or reads to the very same wavelengths - never a different one.
"""

import re

import asdf
import astropy.units as u
import numpy as np
import pytest
import yaml
from astropy.io import fits
from astropy.modeling import models

from specutils_colorcal import ColorWavelengthSolution
from specutils_colorcal.cli import main
from specutils_colorcal.exceptions import SolutionFileError

N = 200
_DIGEST_LINE = re.compile(rb"^digest: sha256:[0-9a-f]{64}\n", re.MULTILINE)
CHANGED = "the file was changed after it was written"


def _solution():
    model = models.Chebyshev1D(3, c0=5850.0, c1=1150.0, c2=0.6, c3=-0.15, domain=(0, N - 1))
    rng = np.random.default_rng(5)
    a = rng.normal(size=(4, 4))
    flux = np.linspace(100.0, 200.0, N) * u.electron
    return ColorWavelengthSolution(
        model, 1e-6 * (a @ a.T / 4 + 0.1 * np.eye(4)), n_pixels=N,
        quality={"dof": 196, "reduced_chi2": 1.05, "iterations": 5, "method": "forward"},
        meta={"sensor": "kai11002-like"}, spectrum=(flux, np.sqrt(flux.value) * u.electron))


@pytest.fixture(scope="module")
def written(tmp_path_factory):
    path = tmp_path_factory.mktemp("tamper") / "sol.asdf"
    sol = _solution()
    sol.write(path)
    return path, sol.wavelength().to_value(u.AA)


def _scalars(data: bytes) -> list[tuple[int, int, str, str]]:
    """(start, stop, text, top-level key) of every scalar of the file's YAML tree."""
    end = data.index(b"\xd3BLK")
    text = data[:end].decode("ascii")
    tops = [(m.start(), m.group(1)) for m in re.finditer(r"^([a-z_]+):", text, re.M)]
    return [(e.start_mark.index, e.end_mark.index, e.value,
             [key for at, key in tops if at <= e.start_mark.index][-1])
            for e in yaml.parse(text) if isinstance(e, yaml.ScalarEvent)
            and e.start_mark.index > tops[0][0]]


def _changed(value: str) -> str:
    if re.fullmatch(r"-?[0-9]+", value):
        return str(int(value) + 1)
    try:
        number = float(value)
    except ValueError:
        return {"true": "false", "false": "true", "null": "1"}.get(value, value + "x")
    return repr(number * 1.5 + 1.0)


def _mutations(data: bytes, *, sample_wcs: int | None = None):
    """(scalar, file with it changed) for every scalar; with ``sample_wcs``, all of the
    solution's own but only a seeded ``sample_wcs`` of the ``wcs``'s (its inverse has
    hundreds, each slow to read) and none of asdf's ``history`` and ``asdf_library``."""
    scalars = _scalars(data)
    if sample_wcs is not None:
        wcs = [s for s in scalars if s[3] == "wcs"]
        keep = np.random.default_rng(7).choice(len(wcs), sample_wcs, replace=False)
        scalars = [s for s in scalars if s[3] not in ("wcs", "history", "asdf_library")]
        scalars += [wcs[i] for i in sorted(keep)]
    for start, stop, value, _ in scalars:
        raw = data[start:stop].decode("ascii")
        quote = raw[0] if raw[:1] in ("'", '"') else ""
        yield value, data[:start] + f"{quote}{_changed(value)}{quote}".encode() + data[stop:]


def _read_or_refused(path, expected):
    """None when refused, else whether the wavelengths read are the written ones."""
    try:
        back = ColorWavelengthSolution.read(path)
    except SolutionFileError:
        return None
    lam = back.wavelength().to_value(u.AA)
    return lam.shape == expected.shape and bool(np.array_equal(lam, expected))


def test_every_scalar_changed_is_refused(written, tmp_path):
    path, expected = written
    data = path.read_bytes()
    mutations = list(_mutations(data))
    assert len(mutations) > 60  # the whole tree: model, quality, meta, history...
    bad = tmp_path / "bad.asdf"
    for value, changed in mutations:
        bad.write_bytes(changed)
        if value == "digest":  # its key: a file without a digest, the same otherwise
            assert _read_or_refused(bad, expected) is True
            continue
        with pytest.raises(SolutionFileError, match=f"bad.asdf: {CHANGED}"):
            ColorWavelengthSolution.read(bad)


def test_without_a_digest_a_changed_scalar_never_gives_other_wavelengths(written, tmp_path):
    path, expected = written
    data = _DIGEST_LINE.sub(b"", path.read_bytes(), count=1)
    bare = tmp_path / "bare.asdf"
    bare.write_bytes(data)
    assert _read_or_refused(bare, expected) is True  # read by the semantic check
    outcomes = {}
    bad = tmp_path / "bad.asdf"
    for value, changed in _mutations(data, sample_wcs=15):
        bad.write_bytes(changed)
        outcome = _read_or_refused(bad, expected)
        assert outcome is not False, f"{value!r} changed: other wavelengths read"
        outcomes[outcome] = outcomes.get(outcome, 0) + 1
    assert outcomes.get(None, 0) > 10 and outcomes.get(True, 0) > 10, outcomes


def test_twenty_random_bit_flips_are_refused(written, tmp_path):
    path, expected = written
    data = path.read_bytes()
    rng = np.random.default_rng(20261225)
    bad = tmp_path / "flipped.asdf"
    refused = 0
    for position, bit in zip(rng.integers(0, len(data), 20), rng.integers(0, 8, 20)):
        flipped = bytearray(data)
        flipped[position] ^= 1 << int(bit)
        bad.write_bytes(bytes(flipped))
        outcome = _read_or_refused(bad, expected)
        assert outcome is not False, f"byte {position} flipped: other wavelengths read"
        refused += outcome is None
    assert refused >= 19  # only a flip of the key 'digest' itself may read (unchanged)


def _rewrite(path, out, *, keep_digest=True, **changes):
    """The file's tree written again by asdf itself, with ``changes``."""
    with asdf.open(path, lazy_load=False, memmap=False) as af:
        tree = dict(af.tree)
        for key, value in changes.items():
            parent, _, leaf = key.rpartition(".")
            target = tree[parent] if parent else tree
            target[leaf] = value
        if not keep_digest:
            del tree["digest"]
        asdf.AsdfFile(tree).write_to(out)
    return out


@pytest.mark.parametrize("key, value, field", [
    ("quality.dof", float("inf"), "quality['dof']"),
    ("quality.dof", 196.5, "quality['dof']"),
    ("quality.reduced_chi2", float("inf"), "quality['reduced_chi2']"),
    ("spectrum_flux", np.full(N, np.inf) * u.electron, "spectrum_flux"),
    ("wavelength_uncertainty", np.full(N - 1, 0.01) * u.AA, "wavelength_uncertainty"),
    ("model", models.Chebyshev1D(3, c0=5850.0, c1=1150.0, domain=(0, 199.0 - 160)),
     "model.domain"),
    ("n_pixels", N - 20, "model.domain"),
])
def test_an_edited_tree_is_refused_naming_the_field(written, tmp_path, key, value, field):
    path, _ = written
    with pytest.raises(SolutionFileError, match=CHANGED):
        ColorWavelengthSolution.read(_rewrite(path, tmp_path / "kept.asdf",
                                              **{key: value}))
    with pytest.raises(SolutionFileError, match=re.escape(field)):
        ColorWavelengthSolution.read(_rewrite(path, tmp_path / "bare.asdf",
                                              keep_digest=False, **{key: value}))


def test_the_model_and_its_wcs_must_agree_without_a_digest(written, tmp_path):
    path, _ = written
    other = models.Chebyshev1D(3, c0=5851.0, c1=1150.0, c2=0.6, c3=-0.15, domain=(0, N - 1))
    bad = _rewrite(path, tmp_path / "bare.asdf", keep_digest=False, model=other)
    with pytest.raises(SolutionFileError, match="model and wcs give different wavelengths"):
        ColorWavelengthSolution.read(bad)


def test_apply_refuses_a_changed_file_with_exit_2(written, tmp_path, capsys):
    path, _ = written
    data = path.read_bytes()
    changed = data.replace(f"[0, {N - 1}]".encode(), f"[0, {N - 101}]".encode(), 1)
    assert changed != data
    bad = tmp_path / "domain.asdf"
    bad.write_bytes(changed)
    spectrum = tmp_path / "spec.fits"
    fits.PrimaryHDU(np.ones(N)).writeto(spectrum)
    out = tmp_path / "out.fits"
    assert main(["apply", str(bad), str(spectrum), "--output", str(out)]) == 2
    err = capsys.readouterr().err
    assert CHANGED in err and "domain.asdf" in err and err.count("\n") == 1
    assert not out.exists()
