"""``colorcal sensors`` (list, show, predict, rank) and ``colorcal filters design``:
reports, JSON, files written, and one-line errors that leave existing files alone."""

import hashlib
import json
from pathlib import Path

import pytest

from specutils_colorcal.cli import main
from specutils_colorcal.sequential import FilterSet


def _run(argv, capsys):
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse usage errors
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, err


def test_list_shows_all_54(capsys):
    code, out, err = _run(["sensors", "list"], capsys)
    assert code == 0 and err == ""
    lines = out.strip().splitlines()
    assert lines[0].startswith("54 built-in sensors") and len(lines) == 2 + 54
    assert any(line.split()[0] == "canon-eos-5d-mark-iii" for line in lines[2:])
    code, out, _ = _run(["sensors", "list", "--json"], capsys)
    data = json.loads(out)
    assert data["n_sensors"] == 54 and data["sensors"][3]["source"].startswith("rawtoaces")


def test_show_prints_provenance_and_plots(tmp_path, capsys):
    plot = tmp_path / "sony.png"
    code, out, _ = _run(["sensors", "show", "sony-ilce-7m3", "--plot", str(plot)], capsys)
    assert code == 0 and plot.read_bytes()[:4] == b"\x89PNG"
    assert "licence: Apache-2.0" in out and "F_R maximum at 6389 Å" in out
    code, out, _ = _run(["sensors", "show", "sony-ilce-7m3", "--json"], capsys)
    data = json.loads(out)
    assert data["meta"]["source_commit"].startswith("e9b8503") and data["samples"] == 81


def test_predict_reports_both_flux_models_and_unusable_ranges(tmp_path, capsys):
    plot = tmp_path / "p.png"
    code, out, _ = _run(["sensors", "predict", "canon-eos-5d-mark-iii", "--reference",
                         "4700,7000", "--lamp-temperature", "3200K", "--pixels", "1000",
                         "--plot", str(plot)], capsys)
    assert code == 0 and plot.is_file()
    assert "per-position flux" in out and "smooth flux" in out
    assert "unusable" in out and "F_R maximum at 6421 Å" in out
    code, out, _ = _run(["sensors", "predict", "canon-eos-5d-mark-iii", "--reference", "4700,7000",
                         "--pixels", "1000", "--json", "--flux", "smooth"], capsys)
    data = json.loads(out)
    assert data["zero_point_smooth_m_s"] > 0 and "zero_point_per_position_m_s" not in data
    assert data["usable_angstrom"][0][0] == 4700.0


def test_rank_tables_sensors_best_first(capsys):
    code, out, _ = _run(["sensors", "rank", "--reference", "4700,7000", "--pixels", "500",
                         "--sensors", "sony-ilce-7m3,kai11002-like,sigma-sd-merrill"], capsys)
    assert code == 0
    rows = [line.split()[1] for line in out.strip().splitlines()[2:]]
    assert rows == ["kai11002-like", "sony-ilce-7m3", "sigma-sd-merrill"]
    assert "covers 4000-6800" in out
    code, out, _ = _run(["sensors", "rank", "--reference", "4700,7000", "--pixels", "500",
                         "--sensors", "sony-ilce-7m3,kai11002-like", "--json"], capsys)
    assert [r["name"] for r in json.loads(out)["ranking"]] == ["kai11002-like", "sony-ilce-7m3"]


def test_filters_design_writes_the_set(tmp_path, capsys):
    out_file, plot = tmp_path / "filters.ecsv", tmp_path / "filters.png"
    cands = tmp_path / "cands.ecsv"
    FilterSet.broadband().write(cands)
    code, out, _ = _run(["filters", "design", "--n", "2", "--reference", "4700,6500",
                         "--families", "", "--candidates", str(cands), "--pixels", "400",
                         "--output", str(out_file), "--plot", str(plot)], capsys)
    assert code == 0, out
    chosen = FilterSet.read(out_file)
    assert len(chosen.colors) == 2 and set(chosen.colors) <= {"B", "G", "R", "I"}
    assert "broadband" in out and "sigma-sd-merrill" in out and plot.is_file()
    code, out, _ = _run(["filters", "design", "--n", "2", "--reference", "4700,6500",
                         "--families", "", "--candidates", str(cands), "--pixels", "400",
                         "--output", str(out_file), "--overwrite", "--json", "--no-drift"],
                        capsys)
    data = json.loads(out)
    assert data["fit_drift"] is False and set(data["comparison_m_s"]) == {
        "designed", "broadband", "sigma-sd-merrill"}


def _digest(path):
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.mark.parametrize("argv, needle", [
    (["sensors", "show", "canon-eos-5d-mark-3"], "did you mean"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700"], "--reference: '4700'"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "3000,7000"], "covers 3800-7800"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--lamp-temperature",
      "3200m"],
     "--lamp-temperature"),
    (["sensors", "predict", "sony-ilce-7m3", "--reference", "4700,7000", "--plot", "{exists}"],
     "--overwrite"),
    (["sensors", "show", "sony-ilce-7m3", "--plot", "{exists}"], "--overwrite"),
    (["sensors", "rank", "--reference", "4700,7000", "--sensors", "sony-ilce-7m9"],
     "neither a built-in"),
    (["filters", "design", "--n", "4", "--reference", "4700,7000", "--output", "{exists}"],
     "--overwrite"),
    (["filters", "design", "--n", "1", "--reference", "4700,7000", "--output", "{tmp}/f.ecsv"],
     "at least 2 filters"),
    (["filters", "design", "--n", "2", "--reference", "4700,7000", "--families", "prism",
      "--output", "{tmp}/f.ecsv"], "families"),
    (["sensors"], "required"),
], ids=["unknown", "range", "coverage", "lamp-unit", "predict-plot-exists",
        "show-plot-exists", "rank-unknown", "design-output-exists", "design-n", "families",
        "usage"])
def test_errors_are_one_line_and_touch_nothing(argv, needle, tmp_path, capsys):
    exists = tmp_path / "exists.out"
    exists.write_text("keep me")
    argv = [a.format(exists=exists, tmp=tmp_path) for a in argv]
    before = _digest(exists)
    code, out, err = _run(argv, capsys)
    assert code == 2
    lines = err.strip().splitlines()
    errors = [line for line in lines if line.startswith("colorcal: error:")]
    assert len(errors) == 1 and lines[-1] == errors[0] and needle in errors[0], err
    assert "Traceback" not in err and "internal error" not in err
    assert _digest(exists) == before and not (tmp_path / "f.ecsv").exists()
