"""A solution's files: ASDF (the full solution) and FITS ``-TAB`` (the WCS only).

The ASDF tree (GUIDE §3): ``wcs``, ``wavelength_uncertainty``, ``rv_precision``,
``covariance``, ``meta`` (with ``format``, ``format_version``, ``package_version``), and
``model``, ``n_pixels``, ``dispersion_axis``, ``quality``, ``samples``,
``reference_model``, ``drift`` for reading back, and ``digest`` (the SHA-256 of the
file's bytes, `~specutils_colorcal.solution.digest`: checked on every read before
anything is parsed; a file without one gets the consistency checks of
`~specutils_colorcal.solution.semantic`). Both writers are atomic (a temporary file
renamed into place); ``write`` picks ASDF or the FITS ``-TAB`` export by the suffix
(`output_format`), and `read_asdf` refuses the export (`check_not_fits`).

Format versions: 1 the keys above; 2 adds ``spectrum_flux`` and ``spectrum_uncertainty``
(the source spectrum per pixel, Quantities, NaN where unusable) when the solution has
one; 3 adds ``rv_accuracy`` (Quantity, m/s, the total zero-point error, or None when the
sensor is uncharacterised), ``systematic_covariance`` (the sensor file's share of the
parameter covariance, or None: unknown), ``sensor_sensitivity`` (how the parameters
move with the file's error modes: ``matrix``, ``modes``, ``sensor``; or None),
``sensor_uncertainty`` (``"characterised"`` or ``"uncharacterised"``) and ``nuisances``
(fitted sensor nuisances, label -> [value, sigma], or None); 4 drops
``quality["converged"]`` (always true: a fit that does not converge raises
`~specutils_colorcal.exceptions.ConvergenceError` and writes nothing) and, for
``method="paper"``, ``quality["iterations"]`` (no iterative fit), and gives the paper
method's ``quality["reduced_chi2"]`` and ``quality["dof"]`` of its cell check
(`~specutils_colorcal.paper.estimator.fit_paper_cells`). Files of versions 1 to 3
still read (systematic unknown and no nuisances before 3, no spectrum in 1; their
``quality`` as written, ``converged`` included).
"""

from __future__ import annotations

import copy
import numbers
import os
import re
from pathlib import Path

import astropy.units as u
import numpy as np
from astropy.table import Table

from .._utils.files import atomic_output, check_input
from .._version import __version__
from ..exceptions import SolutionFileError
from .digest import check_tree_digest, verify_digest
from .integrity import check_solution_tree, open_verified, write_tree
from .semantic import check_semantics
from .values import RESERVED_META_KEYS, check_meta, plain

__all__ = ["FORMAT_NAME", "FORMAT_VERSION", "SUFFIXES", "solution_tree", "output_format",
           "write_asdf", "read_asdf", "check_not_fits", "fits_hdulist", "write_fits"]

#: Value of ``meta["format"]`` in every solution file this package writes.
FORMAT_NAME = "specutils-colorcal solution"
#: Version of the solution-file layout; readers refuse files with a larger number.
FORMAT_VERSION = 4


def solution_tree(solution) -> dict:
    """The ASDF tree of a `~specutils_colorcal.ColorWavelengthSolution`."""
    check_meta(solution.meta)  # changed in place since construction, perhaps
    meta = plain(solution.meta, "meta")  # a copy: the solution's own is not touched
    meta["format"] = FORMAT_NAME
    meta["format_version"] = FORMAT_VERSION
    drift = solution.drift
    tree = {
        "wcs": solution.gwcs,
        "wavelength_uncertainty": solution.wavelength_uncertainty(),
        "rv_precision": solution.rv_precision,
        "covariance": solution.covariance,
        "meta": meta,
        "model": solution.model,
        "n_pixels": solution.n_pixels,
        "dispersion_axis": solution.dispersion_axis,
        "quality": solution.quality,
        "reference_model": solution.reference_model,
        "drift": None if drift is None else {k: list(v) for k, v in drift.items()},
    }
    systematic = solution.systematic_covariance
    nuisances = solution.nuisances
    tree["rv_accuracy"] = solution.rv_accuracy
    tree["systematic_covariance"] = systematic
    sensitivity = solution.sensor_sensitivity
    tree["sensor_sensitivity"] = None if sensitivity is None else sensitivity.as_tree()
    tree["sensor_uncertainty"] = solution.sensor_uncertainty
    tree["nuisances"] = {k: list(v) for k, v in nuisances.items()} if nuisances else None
    samples = solution.samples
    if samples is not None:
        tree["samples"] = samples
    spectrum = solution.spectrum_flux
    if spectrum is not None:
        tree["spectrum_flux"], tree["spectrum_uncertainty"] = spectrum
    return tree


#: The formats of a solution's files, by the suffixes that name them.
SUFFIXES = {"asdf": (".asdf",), "fits": (".fits", ".fit", ".fts")}


def output_format(path: str | os.PathLike, format: str | None = None) -> str:
    """The format (``"asdf"`` or ``"fits"``) to write ``path`` in: ``format`` if given,
    else the one its suffix names (ASDF for any other suffix); a `ValueError` for a
    ``format`` its suffix contradicts, or for a compressed name.

    Examples
    --------
    >>> from specutils_colorcal.solution.files import output_format
    >>> output_format("night1.fits"), output_format("night1.asdf"), output_format("n.sol")
    ('fits', 'asdf', 'asdf')
    >>> output_format("night1.fits", "asdf")
    Traceback (most recent call last):
    ...
    ValueError: night1.fits: format='asdf' but the suffix .fits names the FITS export; \
name the file night1.asdf, or give format='fits' (or no format)
    """
    if format is not None and format not in SUFFIXES:
        raise ValueError(f"format={format!r}: give 'asdf' (the solution) or 'fits' (its "
                         "FITS -TAB export), or None to choose by the file's suffix")
    name = Path(path).name
    suffix = Path(name).suffix.lower()
    if suffix in (".gz", ".bz2", ".xz", ".zip"):
        raise ValueError(f"{path}: a compressed solution is not written; name it .asdf "
                         "(or .fits for the FITS export) and compress it afterwards")
    named = next((kind for kind, suffixes in SUFFIXES.items() if suffix in suffixes), None)
    if format is not None and named is not None and named != format:
        stem = Path(name).stem
        what = "the ASDF solution" if named == "asdf" else "the FITS export"
        raise ValueError(f"{path}: format={format!r} but the suffix {suffix} names {what}; "
                         f"name the file {stem}{SUFFIXES[format][0]}, or give "
                         f"format={named!r} (or no format)")
    return format or named or "asdf"


def write_asdf(solution, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Write ``solution`` to an ASDF file, atomically."""
    write_tree(solution_tree(solution), path, overwrite=overwrite, digest=True)


#: What the first header of the package's FITS export names its layout with.
_FITS_EXPORT_CARD = re.compile(rb"CCFORMAT= '" + FORMAT_NAME.encode() + rb" *'")


def check_not_fits(path: Path) -> None:
    """Refuse a FITS file given as a solution: the package's own export ("this is a FITS
    export; read the ASDF solution") or any other FITS file (`SolutionFileError`)."""
    with open(path, "rb") as fh:
        head = fh.read(4 * 2880)
    if not head.startswith(b"SIMPLE  ="):
        return
    if _FITS_EXPORT_CARD.search(head):
        raise SolutionFileError(
            f"{path}: this is a FITS export; read the ASDF solution (the .asdf file of "
            "ColorWavelengthSolution.write or 'colorcal calibrate --output'): the export "
            "holds the wavelengths for FITS readers, not the fit")
    raise SolutionFileError(f"{path} is a FITS file, not a solution; a solution is the "
                            "ASDF file of ColorWavelengthSolution.write or 'colorcal "
                            "calibrate --output'")


def _check_format(path: Path, meta) -> None:
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise SolutionFileError(
            f"{path} is not a specutils-colorcal solution (meta.format is {found!r}, "
            f"expected {FORMAT_NAME!r}); create one with ColorWavelengthSolution.write "
            "or 'colorcal calibrate --output'")
    version = meta.get("format_version")
    if isinstance(version, bool) or not isinstance(version, numbers.Integral):
        raise SolutionFileError(f"{path} has no valid meta.format_version "
                                f"(found {version!r}); the file is damaged, write it again")
    if version < 1:
        raise SolutionFileError(
            f"{path} claims solution format version {version}, which no "
            "specutils-colorcal release wrote (versions start at 1); the file is "
            "damaged or not ours, write it again")
    if version > FORMAT_VERSION:
        raise SolutionFileError(
            f"{path} uses solution format version {version}, newer than version "
            f"{FORMAT_VERSION} read by specutils-colorcal {__version__} "
            f"(file written by {meta.get('package_version', 'an unknown version')}); "
            "upgrade specutils-colorcal to read it")


def _quantity(value):
    return None if value is None else u.Quantity(value, copy=True)


def _array(value):
    return None if value is None else np.array(value, dtype=float)


def read_asdf(cls, path: str | os.PathLike):
    """Read a solution of class ``cls`` from an ASDF file written by `write_asdf`."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"solution file {path} does not exist")
    check_input(path, what="solution file")  # a regular file, before its bytes are read
    check_not_fits(path)
    found = verify_digest(path)  # every byte as written, before anything is parsed
    with open_verified(path) as af:  # checksums, truncation, alias bombs: integrity.py
        tree = af.tree
        meta = tree.get("meta")
        _check_format(path, meta)
        missing = [k for k in ("model", "covariance", "n_pixels") if k not in tree]
        if missing:
            raise SolutionFileError(f"{path} lacks the solution keys {missing}; the file "
                                    "is damaged, write it again")
        check_solution_tree(path, tree)
        check_tree_digest(path, tree, found)
        if found is None:
            check_semantics(path, tree)  # older versions, other writers
        meta = {k: v for k, v in meta.items() if k not in RESERVED_META_KEYS}
        samples = tree.get("samples")
        sensitivity = copy.deepcopy(tree.get("sensor_sensitivity"))
        systematic = _array(tree.get("systematic_covariance")) if sensitivity is None \
            else sensitivity  # (whose covariance the file's systematic one is)
        covariance = np.array(tree["covariance"], dtype=float)
        flux = _quantity(tree.get("spectrum_flux"))
        try:
            return cls(
                tree["model"], covariance if systematic is None else (covariance, systematic),
                n_pixels=int(tree["n_pixels"]),
                dispersion_axis=int(tree.get("dispersion_axis", 1)),
                samples=None if samples is None else Table(samples, copy=True),
                quality=copy.deepcopy(dict(tree.get("quality") or {})),
                meta=copy.deepcopy(meta),
                reference_model=tree.get("reference_model"),
                drift=tree.get("drift"),
                spectrum=None if flux is None and tree.get("spectrum_uncertainty") is None
                else (flux, _quantity(tree.get("spectrum_uncertainty"))),
                nuisances=tree.get("nuisances"),
            )
        except (TypeError, ValueError) as exc:
            raise SolutionFileError(f"{path} holds an invalid solution ({exc}); "
                                    "write it again") from exc


def fits_hdulist(solution, *, sampling: float = 1.0):
    """The FITS ``-TAB`` export of a solution (see ``ColorWavelengthSolution.to_fits``)."""
    from astropy.io import fits
    from gwcs import coordinate_frames as cf
    from gwcs import wcs as gwcs_wcs

    # gwcs names the unit with the VOUnit formatter, which deprecates 'Angstrom' (a
    # warning only the process-wide filters could silence); FITS itself accepts it. The
    # -TAB table holds the transform's numbers whatever the frame's unit is called: export
    # a copy whose frame says 0.1 nm, then name it 'Angstrom'.
    wcs = solution.gwcs
    world = cf.SpectralFrame(unit=u.Unit("0.1 nm"), axes_names=wcs.output_frame.axes_names,
                             name=wcs.output_frame.name)
    export = gwcs_wcs.WCS(wcs.forward_transform, input_frame=wcs.input_frame,
                          output_frame=world)
    header, tables = export.to_fits(bounding_box=(0, solution.n_pixels - 1), sampling=sampling)
    header["CUNIT1"] = "Angstrom"
    primary = fits.PrimaryHDU(solution.wavelength_uncertainty().to_value(u.AA), header=header)
    primary.header["BUNIT"] = ("Angstrom", "1-sigma wavelength uncertainty")
    primary.header["RVPREC"] = (solution.rv_precision.to_value(u.m / u.s),
                                "[m/s] velocity zero-point error of the solution")
    accuracy = solution.rv_accuracy
    primary.header["RVACC"] = (None if accuracy is None else accuracy.to_value(u.m / u.s),
                               "[m/s] incl. sensor file; blank: unknown")
    primary.header["CCFORMAT"] = (FORMAT_NAME, "file layout")
    primary.header["CCFMTVER"] = (FORMAT_VERSION, "file layout version")
    primary.header["CCVERS"] = (str(solution.meta.get("package_version")),
                                "specutils-colorcal version")
    quality = solution.quality
    method = quality.get("method")
    if isinstance(method, str):
        primary.header["CCMETHOD"] = (method, "estimator")
    tables = tables if isinstance(tables, list) else [tables]
    return fits.HDUList([primary, *tables])


def write_fits(solution, path: str | os.PathLike, *, overwrite: bool = False,
               sampling: float = 1.0) -> None:
    """Write the FITS ``-TAB`` export of a solution, atomically."""
    output_format(path, "fits")  # not into an .asdf name
    hdul = fits_hdulist(solution, sampling=sampling)
    with atomic_output(path, overwrite=overwrite) as tmp:
        hdul.writeto(tmp)
