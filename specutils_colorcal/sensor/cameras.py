"""The 51 measured cameras shipped with the package (rawtoaces-data, Apache-2.0).

``specutils_colorcal/data/camera_ssf/`` holds one CSV per camera: relative raw R, G, B
spectral sensitivities from 380 to 780 nm every 5 nm (the peak of the three is 1), with
a ``#`` header naming the source repository, file and commit, the licence, the
laboratory and the measurement date, then ``wavelength_nm,R,G,B``. They come from the
Academy Software Foundation's ``rawtoaces-data`` repository (``data/camera/*.json``,
commit e9b8503cf8a0641f40e5345d9757bde60c15f423), converted from JSON to CSV without
changing a value; the directory keeps the licence (``LICENSE``) and a ``README.md``
with the attribution.

Each camera's built-in name is its file name in lower case with ``_`` replaced by
``-`` (``Canon_EOS_5D_Mark_III.csv`` -> ``canon-eos-5d-mark-iii``); `camera_names`
lists them from the directory, without reading any table, and `camera_entry` reads
one camera's file when it is asked for.

Written by hand: the CSV reader (a header of ``key: value`` comments and four numeric
columns is all it needs to handle); the arrays are numpy's.
"""

from __future__ import annotations

import functools
from importlib.resources import files

import numpy as np

from ..exceptions import SensorFileError

__all__ = ["CAMERA_SOURCE", "camera_names", "camera_header", "camera_table", "DATA_DIR",
           "NOT_BAYER"]

#: Where the camera files live inside the package.
DATA_DIR = ("data", "camera_ssf")

#: The attribution every camera's meta carries.
CAMERA_SOURCE = ("Academy Software Foundation rawtoaces-data (github.com/"
                 "AcademySoftwareFoundation/rawtoaces-data), Apache-2.0; shipped in "
                 "specutils_colorcal/data/camera_ssf with its LICENSE")


#: Cameras whose colour-filter array is not a 2x2 Bayer mosaic (the calibrator reads
#: 2x2 mosaics only; the planner says so when it predicts them as Bayer sensors).
NOT_BAYER = {"fujifilm-x-t3": "X-Trans (6x6)", "fujifilm-x-t4": "X-Trans (6x6)"}


def _directory():
    root = files("specutils_colorcal")
    for part in DATA_DIR:
        root = root / part
    return root


def _slug(stem: str) -> str:
    return stem.lower().replace("_", "-")


@functools.lru_cache(maxsize=1)
def _files() -> dict[str, str]:
    """Built-in name -> CSV file name, in name order (the directory listing only)."""
    stems = sorted(p.name[:-4] for p in _directory().iterdir() if p.name.endswith(".csv"))
    return {_slug(stem): f"{stem}.csv" for stem in sorted(stems, key=_slug)}


def camera_names() -> list[str]:
    """The built-in names of the shipped cameras (sorted).

    Examples
    --------
    >>> from specutils_colorcal.sensor.cameras import camera_names
    >>> len(camera_names()), camera_names()[:2]
    (51, ['arashi-vision-insta360-x5', 'arri-d21'])
    """
    return list(_files())


def _read(name: str, *, header_only: bool):
    try:
        filename = _files()[name]
    except KeyError:
        raise SensorFileError(f"unknown built-in camera {name!r}; choose one of "
                              f"{camera_names()}") from None
    text = (_directory() / filename).read_text(encoding="utf-8")
    meta: dict[str, str] = {}
    rows: list[str] = []
    columns: list[str] | None = None
    for line in text.splitlines():
        line = line.strip()
        if not line:
            continue
        if line.startswith("#"):
            key, _, value = line[1:].partition(":")
            meta[key.strip()] = value.strip()
        elif header_only:
            break
        elif columns is None:
            columns = [c.strip() for c in line.split(",")]
        else:
            rows.append(line)
    return filename, meta, columns, rows


def camera_header(name: str) -> dict[str, str]:
    """The ``#`` header of a camera's file (source, licence, laboratory, ...)."""
    filename, meta, _, _ = _read(name, header_only=True)
    return {**meta, "file": "/".join(("specutils_colorcal", *DATA_DIR, filename))}


def camera_table(name: str):
    """``(wavelength in nm, {"R": ..., "G": ..., "B": ...}, meta)`` of a camera.

    The meta holds the file's header (manufacturer, model, source repository, path and
    commit, licence, laboratory, measurement equipment, date, units) with the package
    file and the attribution (``source``).
    """
    filename, header, columns, rows = _read(name, header_only=False)
    where = "/".join(("specutils_colorcal", *DATA_DIR, filename))
    if columns != ["wavelength_nm", "R", "G", "B"]:
        raise SensorFileError(f"{where}: expected the columns wavelength_nm,R,G,B, got "
                              f"{columns}")
    try:
        values = np.array([[float(v) for v in row.split(",")] for row in rows])
    except ValueError as exc:
        raise SensorFileError(f"{where}: a row is not numeric ({exc})") from None
    if values.ndim != 2 or values.shape[1] != 4:
        raise SensorFileError(f"{where}: every row needs 4 values")
    meta = {"source": CAMERA_SOURCE, "file": where}
    meta.update({k: v for k, v in header.items() if k != "name"})
    meta["source_name"] = header.get("name", filename[:-4])
    meta["description"] = (f"{header.get('manufacturer', '')} {header.get('model', '')}: "
                           "measured relative raw R, G, B sensitivities").strip()
    if name in NOT_BAYER:
        meta["cfa"] = NOT_BAYER[name]
    qe = {c: values[:, i + 1] for i, c in enumerate(("R", "G", "B"))}
    return values[:, 0], qe, meta
