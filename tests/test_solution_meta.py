"""A solution's ``meta``: any provenance the package (or a user) puts there is written and
read back unchanged, and it is the solution's own mapping, as ``CCDData.meta`` is."""

import re

import astropy.units as u
import numpy as np
import pytest
from astropy.modeling import models

from specutils_colorcal import ColorFractionCalibrator, SensorResponse, available_sensors
from specutils_colorcal.exceptions import SolutionFileError
from specutils_colorcal.solution import ColorWavelengthSolution
from specutils_colorcal.solution.integrity import check_yaml_expansion
from specutils_colorcal.solution.values import values_equal

N = 200


def _solution(meta=None):
    return ColorWavelengthSolution(models.Polynomial1D(1, c0=4700.0, c1=11.5),
                                   np.diag([1e-4, 1e-9]), n_pixels=N, meta=meta)


def _round_trip(solution, tmp_path, name="solution.asdf"):
    path = tmp_path / name
    solution.write(path)
    return ColorWavelengthSolution.read(path)


@pytest.fixture(scope="module")
def sensor_metas():
    """The meta of every built-in sensor (their ``source`` keys hold strings)."""
    metas = {name: SensorResponse.builtin(name).meta for name in available_sensors()}
    assert any(isinstance(m.get("source"), str) for m in metas.values())
    return metas


#: The meta of a characterised sensor (characterize/sensor.py, characterize/response.py),
#: as ``characterize_sensor`` gives it for an arc and a continuum frame.
CHARACTERIZED = {"quantity": "relative_qe", "medium": "vacuum",
                 "characterized_from": "continuum", "arc_rms_angstrom": 0.0076709957164784156,
                 "arc_degree": 3, "arc_lines": 40, "line_list": "neon",
                 "lamp_temperature_K": 3200.0, "knot_spacing_angstrom": 110.0,
                 "smoothing": "GCV", "n_exposures": 1,
                 "err_correlation_length": "43.3645 Angstrom",
                 "wavelength_scale_err": "0.00287096 Angstrom"}

#: The meta of a sequential-filter fit's samples (sequential/observation.py).
SEQUENTIAL = {"mode": "sequential", "filters": ["B", "G", "R"], "exptimes_s": [10.0, 5.0, 2.5],
              "window": "rows 0:32", "gain": [1.5, 1.5, 1.5]}


def test_the_package_s_own_metas_round_trip(sensor_metas, small_frame, kai_sensor, tmp_path):
    fitted = ColorFractionCalibrator(kai_sensor, reference=[4700, 7000] * u.AA).fit(
        small_frame.ccd, source="frame.fits")
    own = fitted.meta
    assert {"sensor", "reference", "estimator", "input", "pattern", "background"} <= set(own)
    back = _round_trip(fitted, tmp_path, "fitted.asdf")
    assert back.meta == own and back == fitted

    # every key at the top level (later ones win) and every sensor's meta nested
    merged = {}
    for meta in [*sensor_metas.values(), CHARACTERIZED, SEQUENTIAL, own]:
        merged.update(meta)
    merged["sensors"] = sensor_metas
    merged["characterized"] = CHARACTERIZED
    sol = _solution(merged)
    assert isinstance(sol.meta["source"], str)
    back = _round_trip(sol, tmp_path)
    assert back.meta == sol.meta
    assert back.meta["sensors"] == sensor_metas


HOSTILE = {
    "source": "a camera database, 2024",
    "source_list": {"source": ["a", "b", {"source": "c"}]},
    "nested": {"source": {"source": {"source": "deep", "n": 1}}},
    "in_lists": [{"source": "x"}, [{"source": ["y", {"source": "z"}]}]],
    "numeric_strings": {"source": "7", "negative": {"source": "-1"}, "float": "1e3"},
    "int_source": {"source": 3},
    "!core/ndarray-1.1.0": {"source": "looks like an array"},
    "!<tag:stsci.edu:asdf/core/ndarray-1.1.0>": "a key that looks like a tag",
    "tag:stsci.edu:asdf/core/ndarray-1.0.0": {"source": "other.asdf", "shape": [3],
                                              "datatype": "float64"},
    "yaml": {"$ref": "other.asdf#/meta", "<<": "merge", "&anchor": "*alias",
             "%TAG": "! tag:stsci.edu:asdf/", "---": "...", "? key": "- item"},
    "special_words": ["null", "true", "~", "no", "0x1A", ".inf", ": ", "# comment"],
    "unicode": {"Ünïcødé ключ 鍵": "λ ≈ 5000 Å ✓ 🔭 עברית", "\u00d3BLK": "\u00d3BLK"},
    "control": "tab\there\nnew line\r\n\x07bell",
    "long": "λ" * 300_000 + "x" * 700_000,
    "long_key_" + "k" * 5000: 1,
    "numbers": {"inf": float("inf"), "tiny": 5e-324, "big": 2**62, "bool": True,
                "none": None},
}


@pytest.mark.parametrize("key", sorted(HOSTILE), ids=lambda key: key[:24])
def test_hostile_metas_round_trip(key, tmp_path):
    sol = _solution({key: HOSTILE[key]})
    back = _round_trip(sol, tmp_path)
    assert back.meta == sol.meta
    assert back.meta[key] == HOSTILE[key]


def test_all_hostile_metas_at_once_round_trip(tmp_path):
    sol = _solution({"all": HOSTILE, **HOSTILE})
    assert _round_trip(sol, tmp_path).meta == sol.meta


# ---------------------------------------------------------------------- block references
def _edited(solution_file, tmp_path, replacement, *, keep_digest=False):
    """The file with the covariance's ``source: N`` line replaced (and its digest line
    removed, as in a file of another writer, unless ``keep_digest``)."""
    text = solution_file.read_bytes()
    end = text.index(b"\xd3BLK")
    head = text[:end].decode()
    if not keep_digest:
        head = re.sub(r"^digest: sha256:[0-9a-f]{64}\n", "", head, count=1, flags=re.M)
    line = head.index("source:", head.index("covariance: !core/ndarray-1.1.0"))
    eol = head.index("\n", line)
    bad = tmp_path / "edited.asdf"
    bad.write_bytes((head[:line] + replacement + head[eol:]).encode() + text[end:])
    return bad


@pytest.mark.parametrize("replacement, shown", [
    ("source: ext.asdf", "'ext.asdf'"),
    ('source: "0"', "'0'"),  # a string: asdf would open a file named 0
    ("source: !!str 0", "'0'"),
    ("source: [ext.asdf]", "'sequencestart'"),
    ("source: {file: ext.asdf}", "'mappingstart'"),
    ("source: *id001", "'alias'"),
])
def test_an_array_whose_source_is_not_a_block_is_refused(replacement, shown, tmp_path):
    path = tmp_path / "solution.asdf"
    _solution({"source": "kept"}).write(path)
    head = path.read_bytes()[:path.read_bytes().index(b"\xd3BLK")].decode()
    if "*id001" in replacement:
        assert "&id001" in head  # the model's domain and window share an anchor
    with pytest.raises(SolutionFileError, match=f"another file \\(source: {shown}\\)"):
        ColorWavelengthSolution.read(_edited(path, tmp_path, replacement))
    with pytest.raises(SolutionFileError, match="changed after it was written"):
        ColorWavelengthSolution.read(_edited(path, tmp_path, replacement, keep_digest=True))


def test_a_merge_key_in_an_array_is_refused():
    text = ("%TAG ! tag:stsci.edu:asdf/\n--- \nbase: &b {source: ext.asdf}\n"
            "x: !core/ndarray-1.1.0 {<<: *b, shape: [3]}\n")
    with pytest.raises(SolutionFileError, match="merges a YAML mapping into an array"):
        check_yaml_expansion(text)


@pytest.mark.parametrize("text", [
    "%TAG ! tag:stsci.edu:asdf/\n--- !core/ndarray-1.1.0 {source: 12, shape: [3]}\n",
    "%TAG ! tag:stsci.edu:asdf/\n--- !core/ndarray-1.0.0 {source: -1, shape: ['*']}\n",
    "--- !<tag:stsci.edu:asdf/core/ndarray-1.2.0> {source: !!int 4, shape: [3]}\n",
    "meta: {source: ext.asdf, list: [{source: [1, 2]}], map: {source: {a: 1}}}\n",
])
def test_block_indices_and_sources_outside_arrays_are_accepted(text):
    assert check_yaml_expansion(text) > 0


# ---------------------------------------------------------------------- a mapping of its own
def test_meta_assignment_is_kept_and_written(tmp_path):
    sol = _solution({"sensor": "kai11002-like"})
    sol.meta["note"] = "moon rising"
    sol.meta["sensor_meta"] = {"source": "a database"}
    assert sol.meta["note"] == "moon rising"
    back = _round_trip(sol, tmp_path)
    assert back.meta["note"] == "moon rising" and back.meta == sol.meta and back == sol
    back.meta["note"] = "changed after reading"
    assert sol.meta["note"] == "moon rising"  # two solutions never share a meta


def test_meta_replaced_by_a_mapping_is_copied_and_written(tmp_path):
    sol = _solution()
    given = {"observer": "A. N. Other", "nested": {"a": [1, 2]}, "path": tmp_path}
    sol.meta = given
    given["nested"]["a"].append(3)
    assert sol.meta["nested"]["a"] == [1, 2] and "package_version" not in given
    assert sol.meta["path"] == str(tmp_path)  # made ASDF-friendly, as in the constructor
    assert "package_version" in sol.meta
    assert _round_trip(sol, tmp_path).meta == sol.meta
    sol.meta = None
    assert list(sol.meta) == ["package_version"]


def test_the_solution_does_not_keep_the_caller_s_dict():
    given = {"sensor": "x"}
    sol = _solution(given)
    sol.meta["sensor"] = "y"
    assert given == {"sensor": "x"}
    assert sol.meta is sol.meta  # one mapping, not a copy per access


def test_writing_does_not_change_meta(tmp_path):
    sol = _solution({"sensor": "x"})
    before = dict(sol.meta)
    sol.write(tmp_path / "s.asdf")
    assert sol.meta == before and "format" not in sol.meta


@pytest.mark.parametrize("value, error, needle", [
    (["not", "a", "mapping"], TypeError, "meta must be a mapping"),
    ({"format": "mine"}, ValueError, r"meta\['format'\] is reserved"),
    ({"format_version": 9}, ValueError, r"meta\['format_version'\] is reserved"),
    ({"nested": {1: "int key"}}, TypeError, r"meta\['nested'\] has the key 1 \(int\)"),
])
def test_bad_meta_is_refused_at_construction_and_assignment(value, error, needle):
    with pytest.raises(error, match=needle):
        _solution(value)
    sol = _solution()
    with pytest.raises(error, match=needle):
        sol.meta = value


@pytest.mark.parametrize("key, value, error, needle", [
    ("format", "mine", ValueError, "reserved"),
    (3, "int key", TypeError, "has the key 3"),
])
def test_bad_meta_changed_in_place_is_refused_by_write(key, value, error, needle, tmp_path):
    sol = _solution()
    sol.meta[key] = value
    with pytest.raises(error, match=needle):
        sol.write(tmp_path / "s.asdf")
    assert list(tmp_path.iterdir()) == []


def test_equality_follows_meta():
    a, b = _solution({"x": 1}), _solution({"x": 1})
    assert a == b
    b.meta["x"] = 2
    assert a != b
    assert values_equal(a.meta, {"x": 1, "package_version": a.meta["package_version"]})
