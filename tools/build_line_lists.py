"""Build the package's arc-lamp line lists (``specutils_colorcal/lamps/data/*.ecsv``).

Not part of the installed package: run it again only to rebuild the lists, from the
files of PypeIt's wheel (BSD-3-Clause)::

    pip download --no-deps pypeit==2.0.1 -d /tmp/pypeit
    cd /tmp/pypeit && unzip -q pypeit-2.0.1-py3-none-any.whl
    python tools/build_line_lists.py /tmp/pypeit

What it does, for every lamp but hydrogen: reads PypeIt's
``pypeit/data/arc_lines/lists/<ION>_lines.dat`` (vacuum wavelengths in Å that PypeIt
keeps only when they are in the NIST Atomic Spectra Database, with a peak amplitude),
keeps the lines flagged ``NIST = 1`` between `LOW` and `HIGH`, drops the lines that
PypeIt's ``rejected_lines.yaml`` rejects for every instrument, writes the ion in
spectroscopic notation (``NeI`` -> ``Ne I``), sorts by wavelength and writes an ECSV
whose meta names the source. No wavelength or amplitude is changed.

Neon is PypeIt's ``NeI_lines.dat`` plus the Ne I lines it lacks below 5332 Å and
between its lines (`NEON_SUPPLEMENT`): PypeIt's list starts at 5039 Å and has nothing
in 5040-5331 Å, where a colour sensor's blue and green channels need lines. Their
wavelengths are NIST ASD air values (those of the package's former built-in neon list,
0.01 Å), converted to vacuum (Morton 2000 through specutils); their intensities are the
NIST relative intensities in PypeIt's ``spec2d_lamp_NIST.dat`` times the median ratio
of PypeIt's amplitude to that intensity over the lines both files hold (see
`neon_supplement`).

Hydrogen (the Balmer lines Hα-H10) is computed, not copied: see `balmer_lines`.
"""

from __future__ import annotations

import argparse
import re
import sys
from math import factorial, sqrt
from pathlib import Path

import astropy.constants as const
import astropy.units as u
import numpy as np
from astropy.table import Table, vstack

LOW, HIGH = 3000.0, 11000.0  # Angstrom, vacuum
PYPEIT_VERSION = "2.0.1"
LISTS = "pypeit/data/arc_lines/lists"
OUT = Path(__file__).resolve().parent.parent / "specutils_colorcal" / "lamps" / "data"
NIST = ("NIST Atomic Spectra Database (Kramida, Ralchenko, Reader and NIST ASD Team, "
        "https://physics.nist.gov/asd): PypeIt keeps a line only when its vacuum "
        "wavelength is in NIST (its column NIST = 1)")
LICENCE = ("BSD-3-Clause, Copyright (c) 2018-2023, PypeIt Developers; the licence text is "
           "in LICENSE beside this file")
INTENSITY = ("PypeIt's 'amplitude': the line's peak in the reference arc of the "
             "instrument named in 'origin' (arbitrary units), or a round value for lines "
             "added from NIST; relative within this list only, and only indicative (lamps, "
             "currents and detectors differ)")

# name: (PypeIt file stem, lamp, minimum amplitude kept)
LAMPS = {
    "neon": ("NeI", "neon (Ne I)", 0),
    "mercury": ("HgI", "mercury (Hg I)", 0),
    "argon": ("ArI", "argon (Ar I)", 0),
    "krypton": ("KrI", "krypton (Kr I)", 0),
    "xenon": ("XeI", "xenon (Xe I)", 0),
    "helium": ("HeI", "helium (He I)", 0),
    "cadmium": ("CdI", "cadmium (Cd I)", 0),
    "zinc": ("ZnI", "zinc (Zn I)", 0),
    "thar": ("ThAr", "thorium-argon hollow-cathode lamp (Th I, Th II, Ar I, Ar II)", 100),
}


def _ion(name: str) -> str:
    """``NeI`` -> ``Ne I``; ``Th II`` unchanged."""
    name = name.strip()
    match = re.fullmatch(r"([A-Z][a-z]?)\s*([IVX]+)", name)
    return f"{match.group(1)} {match.group(2)}" if match else name


def _rejected(root: Path) -> dict[str, set[float]]:
    """Lines PypeIt rejects for every instrument (``'all'``), by ion."""
    import yaml

    data = yaml.safe_load((root / "pypeit/data/arc_lines/rejected_lines.yaml").read_text())
    return {ion: {float(w) for w, where in lines.items() if where == "all"}
            for ion, lines in data.items()}


def pypeit_list(root: Path, name: str) -> Table:
    stem, lamp, min_amplitude = LAMPS[name]
    path = root / LISTS / f"{stem}_lines.dat"
    raw = Table.read(path, format="ascii.fixed_width", comment="#")
    wave = np.asarray(raw["wave"], dtype=float)
    amp = np.asarray(raw["amplitude"], dtype=float)
    rejected = sorted(set(wave) & _rejected(root).get(stem, set()))
    keep = ((np.asarray(raw["NIST"]) == 1) & (wave >= LOW) & (wave <= HIGH)
            & (amp >= min_amplitude) & ~np.isin(wave, rejected))
    raw = raw[keep]
    order = np.argsort(np.asarray(raw["wave"], dtype=float), kind="stable")
    raw = raw[order]
    table = Table()
    table["wavelength"] = np.asarray(raw["wave"], dtype=float) * u.AA
    table["intensity"] = np.asarray(raw["amplitude"], dtype=float)
    table["ion"] = [_ion(str(s)) for s in raw["ion"]]
    table["origin"] = [str(s).strip() for s in raw["Source"]]
    selection = f"NIST = 1, {LOW:g}-{HIGH:g} Angstrom (vacuum)"
    if min_amplitude:
        selection += f", amplitude >= {min_amplitude:g}"
    if rejected:
        selection += (", without the lines PypeIt's rejected_lines.yaml rejects for every "
                      f"instrument ({', '.join(f'{w:g}' for w in rejected)})")
    table.meta.update({
        "name": name, "lamp": lamp, "medium": "vacuum",
        "source": (f"PypeIt {PYPEIT_VERSION} (https://github.com/pypeit/PypeIt), file "
                   f"{LISTS}/{stem}_lines.dat of the wheel pypeit-{PYPEIT_VERSION}-py3-none-"
                   "any.whl from PyPI"),
        "origin": NIST, "licence": LICENCE, "selection": selection,
        "columns": {"wavelength": "vacuum wavelength (Angstrom), as in PypeIt's 'wave'",
                    "intensity": INTENSITY, "ion": "emitting ion (PypeIt's 'ion')",
                    "origin": "PypeIt's 'Source': the arc or list the line was taken from"},
    })
    return table


#: Ne I lines (NIST ASD observed air wavelengths, Å) that PypeIt's NeI_lines.dat lacks,
#: with a NIST intensity in PypeIt's spec2d_lamp_NIST.dat.
NEON_SUPPLEMENT = (4537.75, 4752.73, 4788.93, 4827.34, 4884.92, 5080.38, 5144.94,
                   5188.61, 5203.90, 5298.19, 5689.82, 5719.23, 5748.30, 5804.45, 5820.16)


def _spec2d_neon(root: Path) -> tuple[np.ndarray, np.ndarray]:
    """(air wavelength, NIST intensity) of the Ne lines of spec2d_lamp_NIST.dat."""
    rows = [line.split() for line in
            (root / "pypeit/data/arc_lines/spec2d_lamp_NIST.dat").read_text().splitlines()
            if not line.startswith("#")]
    rows = [r for r in rows if len(r) == 4 and r[3] == "Ne"]
    return (np.array([float(r[0]) for r in rows]), np.array([float(r[1]) for r in rows]))


def neon_supplement(root: Path, neon: Table) -> tuple[Table, str]:
    """`NEON_SUPPLEMENT` as rows of ``neon``'s columns (vacuum, PypeIt's scale)."""
    from specutils.utils.wcs_utils import air_to_vac, vac_to_air

    air, nist = _spec2d_neon(root)

    def nearest(lam):  # spec2d's air wavelengths differ from NIST's by up to 0.02 A
        k = int(np.argmin(np.abs(air - lam)))
        return k if abs(air[k] - lam) < 0.05 else None

    ratios = []
    for lam, amp in zip(vac_to_air(neon["wavelength"].quantity, method="Morton2000").value,
                        neon["intensity"]):
        k = nearest(lam)
        if k is not None:
            ratios.append(amp / nist[k])
    scale = float(np.median(ratios))
    rows = Table()
    lam_air = np.array(NEON_SUPPLEMENT) * u.AA
    rows["wavelength"] = np.round(air_to_vac(lam_air, scheme="Piskunov").to_value(u.AA), 4) * u.AA
    found = [nearest(lam) for lam in NEON_SUPPLEMENT]
    if any(k is None for k in found):
        raise RuntimeError("a supplementary neon line is not in spec2d_lamp_NIST.dat")
    rows["intensity"] = np.round(nist[found] * scale)
    rows["ion"] = ["Ne I"] * len(rows)
    if np.min(np.abs(rows["wavelength"][:, None] - neon["wavelength"][None, :])) < 0.05:
        raise RuntimeError("a supplementary neon line is in PypeIt's list already")
    rows["origin"] = [f"NIST ASD air {lam:.2f} A; intensity NIST {nist[k]:g} x {scale:.3g} "
                      "(spec2d_lamp_NIST.dat)" for lam, k in zip(NEON_SUPPLEMENT, found)]
    note = (f"plus {len(rows)} Ne I lines PypeIt's list lacks (mostly below 5332 A, where it "
            "has one line): NIST ASD air wavelengths (0.01 A) converted to vacuum (Morton "
            "2000, Piskunov's inversion, specutils), intensities the NIST relative "
            "intensities of PypeIt's spec2d_lamp_NIST.dat times "
            f"{scale:.3g}, the median ratio of PypeIt's amplitude to that intensity over the "
            f"{len(ratios)} lines both hold (10-90 % range of that ratio: "
            f"{np.percentile(ratios, 10):.2g}-{np.percentile(ratios, 90):.2g})")
    return rows, note


# ---------------------------------------------------------------------- hydrogen
def _radial(n1: int, l1: int, n2: int, l2: int) -> float:
    """<n1 l1 | r | n2 l2> of hydrogen in Bohr radii."""
    from scipy.integrate import quad
    from scipy.special import genlaguerre

    def rnl(n, lq, x):
        norm = sqrt((2 / n) ** 3 * factorial(n - lq - 1) / (2 * n * factorial(n + lq)))
        rho = 2 * x / n
        return norm * np.exp(-rho / 2) * rho ** lq * genlaguerre(n - lq - 1, 2 * lq + 1)(rho)

    return quad(lambda x: rnl(n1, l1, x) * rnl(n2, l2, x) * x ** 3, 0, np.inf, limit=500)[0]


def _sixj(a, b, c, d, e, f) -> float:
    """Wigner 6-j symbol {a b c; d e f} (Racah's formula)."""
    def delta(x, y, z):
        return (factorial(round(x + y - z)) * factorial(round(x - y + z))
                * factorial(round(-x + y + z)) / factorial(round(x + y + z + 1)))

    for x, y, z in ((a, b, c), (a, e, f), (d, b, f), (d, e, c)):
        if z > x + y or z < abs(x - y) or (x + y + z) % 1:
            return 0.0
    pre = sqrt(delta(a, b, c) * delta(a, e, f) * delta(d, b, f) * delta(d, e, c))
    sums = (a + b + c, a + e + f, d + b + f, d + e + c)
    tops = (a + b + d + e, b + c + e + f, c + a + f + d)
    total = 0.0
    for t in range(round(max(sums)), round(min(tops)) + 1):
        den = 1
        for v in [t - s for s in sums] + [s - t for s in tops]:
            den *= factorial(round(v))
        total += (-1) ** t * factorial(t + 1) / den
    return pre * total


def _dirac_level(n: int, j: float) -> float:
    """Energy (cm^-1, negative) of hydrogen's level n, j: Dirac, with the reduced mass."""
    alpha = const.alpha.value
    mu = 1.0 / (1.0 + (const.m_e / const.m_p).value)
    mc2 = (const.m_e * const.c ** 2 / (const.h * const.c)).to_value(1 / u.cm)
    k = j + 0.5
    return mu * mc2 * ((1 + (alpha / (n - k + sqrt(k * k - alpha * alpha))) ** 2) ** -0.5 - 1)


def balmer_lines(n_max: int = 10) -> Table:
    """The Balmer lines n -> 2 (n = 3 .. ``n_max``), vacuum wavelengths.

    Each line is the line-strength-weighted mean wavelength of its seven fine-structure
    components (2s, 2p1/2, 2p3/2 to n s, p, d), the levels from Dirac's formula with the
    reduced mass (astropy's CODATA constants), the strengths from the hydrogen radial
    integrals and 6-j symbols (statistical populations of the upper sublevels). The
    Lamb shift (<= 0.035 cm^-1, < 0.02 Angstrom) is left out. Intensities: Case B
    recombination at 10^4 K, low density (Hummer & Storey 1987; Osterbrock & Ferland
    2006, Table 4.2), relative to H-beta.
    """
    case_b = {3: 2.86, 4: 1.0, 5: 0.468, 6: 0.259, 7: 0.159, 8: 0.105, 9: 0.0731, 10: 0.0530}
    names = {3: "H-alpha", 4: "H-beta", 5: "H-gamma", 6: "H-delta", 7: "H-epsilon"}
    rows = []
    for n in range(3, n_max + 1):
        lam, strength = [], []
        for l1 in (0, 1):
            for l2 in (l1 - 1, l1 + 1):
                if l2 < 0 or l2 >= n:
                    continue
                r2 = _radial(2, l1, n, l2) ** 2
                for j1 in (l1 - 0.5, l1 + 0.5):
                    for j2 in (l2 - 0.5, l2 + 0.5):
                        if j1 < 0 or j2 < 0 or abs(j2 - j1) > 1:
                            continue
                        s = ((2 * j1 + 1) * (2 * j2 + 1) * _sixj(l1, j1, 0.5, j2, l2, 1) ** 2
                             * max(l1, l2) * r2)
                        if s > 0:
                            sigma = _dirac_level(n, j2) - _dirac_level(2, j1)
                            lam.append(1e8 / sigma)
                            strength.append(s)
        lam, strength = np.array(lam), np.array(strength)
        rows.append((round(float(np.sum(lam * strength) / strength.sum()), 3), case_b[n],
                     "H I", names.get(n, f"H{n}"), round(float(np.ptp(lam)), 3)))
    table = Table(rows=rows, names=("wavelength", "intensity", "ion", "origin",
                                    "fine_structure_span"))
    table["wavelength"].unit = u.AA
    table["fine_structure_span"].unit = u.AA
    table.sort("wavelength")
    table.meta.update({
        "name": "hydrogen", "lamp": "hydrogen spectrum tube (H I Balmer lines)",
        "medium": "vacuum",
        "source": ("computed by tools/build_line_lists.py of specutils-colorcal: each line "
                   "the line-strength-weighted mean of its 7 fine-structure components, "
                   "levels from Dirac's formula with the reduced mass (CODATA constants "
                   "from astropy), Lamb shift neglected (< 0.02 Angstrom); this reproduces "
                   "the standard vacuum values H-alpha 6564.61, H-beta 4862.68, H-gamma "
                   "4341.68, H-delta 4102.89 Angstrom to 0.01 Angstrom"),
        "origin": ("hydrogen's level structure as compiled by the NIST Atomic Spectra "
                   "Database (Kramida 2010, ADNDT 96, 586); intensities: Case B "
                   "recombination, 10^4 K, low density (Hummer & Storey 1987, MNRAS 224, "
                   "801; Osterbrock & Ferland 2006, Table 4.2), relative to H-beta"),
        "licence": "computed values (facts); distributed under the package's BSD-3-Clause",
        "selection": f"n = 3 .. {n_max} -> 2 (H-alpha .. H{n_max}), vacuum",
        "columns": {"wavelength": "vacuum wavelength (Angstrom), the blend's centroid",
                    "intensity": ("Case B energy ratio to H-beta; a discharge tube's Balmer "
                                  "decrement differs"),
                    "ion": "H I", "origin": "the line's name",
                    "fine_structure_span": "spread of the fine-structure components"},
    })
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pypeit", type=Path, help="directory holding the unpacked wheel")
    parser.add_argument("--output", type=Path, default=OUT)
    args = parser.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    for name in LAMPS:
        table = pypeit_list(args.pypeit, name)
        if name == "neon":
            extra, note = neon_supplement(args.pypeit, table)
            meta = table.meta
            table = vstack([table, extra])
            table.sort("wavelength", kind="stable")
            table.meta = meta
            table.meta["selection"] += "; " + note
        table.write(args.output / f"{name}.ecsv", format="ascii.ecsv", overwrite=True)
        print(f"{name}: {len(table)} lines, {table['wavelength'].min():.2f}-"
              f"{table['wavelength'].max():.2f} Angstrom")
    table = balmer_lines()
    table.write(args.output / "hydrogen.ecsv", format="ascii.ecsv", overwrite=True)
    print(f"hydrogen: {len(table)} lines")
    return 0


if __name__ == "__main__":
    sys.exit(main())
