"""The documentation's Python examples run and print what the pages say."""

import doctest
import shutil
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parent.parent / "docs"
# Pages whose examples are self-contained (the Bayer page reads the user's own files);
# those whose examples take more than 5 s are marked slow (pytest --fast leaves them out).
_SLOW = pytest.mark.slow
PAGES = [pytest.param("calibrate.rst", marks=_SLOW), pytest.param("simulate.rst", marks=_SLOW),
         "sensors.rst", "sequential.rst", "cli.rst", "specreduce_pipeline.rst",
         pytest.param("planner.rst", marks=_SLOW), "filter_design.rst",
         pytest.param("rv.rst", marks=_SLOW), "real_frames.rst", "accuracy.rst",
         pytest.param("amateur.rst", marks=_SLOW),
         pytest.param("characterize_your_camera.rst", marks=_SLOW)]


@pytest.mark.skipif(not DOCS.is_dir(), reason="documentation sources not present")
@pytest.mark.parametrize("page", PAGES)
def test_page_examples(page, tmp_path, monkeypatch):
    for example in (DOCS / "examples").glob("*"):
        shutil.copy(example, tmp_path)
    monkeypatch.chdir(tmp_path)  # examples that write files write them here
    result = doctest.testfile(str(DOCS / page), module_relative=False, verbose=False,
                              optionflags=doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE,
                              report=True)
    assert result.attempted > 0
    assert result.failed == 0
