"""Inks and surfaces as measured spectral reflectances, with their RGB equivalents.

The spectra are colour-science's ColorChecker N Ohta patches (measured, 380-780 nm).
The RGB variants of the renderer need one linear-sRGB reflectance per surface: we
integrate the spectrum against the CIE 1931 2-degree observer under illuminant D65 and
convert XYZ to linear sRGB (D65 white point, so a spectrally flat grey maps to equal
RGB). The spectral camera (``camera.model = "spectral"``) renders with the spectra
themselves (``reflectance_spectrum``): every diffuse surface (inks, paper, ground, deck,
vehicle, quadrotor, casters) gets its measured curve as a Mitsuba 'irregular' spectrum,
so a channel sees the product of illuminant, reflectance and its own sensitivity at
every wavelength, not the product of three RGB numbers.
"""

from __future__ import annotations

import functools
import warnings
from dataclasses import dataclass

import numpy as np

# name -> ColorChecker N Ohta patch. "white" paper is the white 9.5 patch; "black" ink
# the black 2 patch. Ground and deck defaults use neutral greys and foliage.
INKS: dict[str, str] = {
    "white": "white 9.5 (.05 D)",
    "black": "black 2 (1.5 D)",
    "blue": "blue",
    "green": "green",
    "neutral8": "neutral 8 (.23 D)",
    "neutral6.5": "neutral 6.5 (.44 D)",
    "neutral5": "neutral 5 (.70 D)",
    "neutral3.5": "neutral 3.5 (1.05 D)",
    "foliage": "foliage",
}

# Which inks a print uses: (dark cells, light cells and quiet zone).
PRINTS: dict[str, tuple[str, str]] = {
    "bw": ("black", "white"),
    # Dark cells blue ink, light cells and the quiet zone green ink; under the
    # log-chromaticity invariant white paper reads like blue, hence green light cells.
    "bluegreen": ("blue", "green"),
}


@dataclass(frozen=True)
class Spectrum:
    """Sampled spectral reflectance: ``wavelengths_nm`` (N,) and ``values`` (N,) in [0, 1]."""

    wavelengths_nm: tuple[float, ...]
    values: tuple[float, ...]


def _check(name: str) -> str:
    if name not in INKS:
        raise ValueError(f"unknown ink/surface {name!r}; known: {', '.join(INKS)}")
    return INKS[name]


@functools.lru_cache(maxsize=None)
def reflectance_spectrum(name: str) -> Spectrum:
    """Measured reflectance spectrum of ink/surface ``name`` (see ``INKS``)."""
    import colour

    sd = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"][_check(name)]
    return Spectrum(tuple(float(w) for w in sd.wavelengths), tuple(float(v) for v in sd.values))


@functools.lru_cache(maxsize=None)
def reflectance_rgb(name: str) -> tuple[float, float, float]:
    """Linear sRGB reflectance (3,) of ink/surface ``name`` under D65, clipped to [0, 1]."""
    import colour

    sd = colour.SDS_COLOURCHECKERS["ColorChecker N Ohta"][_check(name)]
    cmfs = colour.MSDS_CMFS["CIE 1931 2 Degree Standard Observer"]
    ill = colour.SDS_ILLUMINANTS["D65"]
    with warnings.catch_warnings():
        # colour-science warns that it re-samples the shapes to a common range: expected.
        warnings.simplefilter("ignore")
        XYZ = colour.sd_to_XYZ(sd, cmfs, ill) / 100.0  # reflectance: Y of the perfect white is 1
    rgb = colour.XYZ_to_RGB(XYZ, colour.RGB_COLOURSPACES["sRGB"], apply_cctf_encoding=False)
    rgb = np.clip(np.asarray(rgb, dtype=float), 0.0, 1.0)
    return (float(rgb[0]), float(rgb[1]), float(rgb[2]))


def print_inks(print_name: str) -> tuple[str, str]:
    """(dark ink, light ink) of a print (``"bw"`` or ``"bluegreen"``)."""
    if print_name not in PRINTS:
        raise ValueError(f"unknown print {print_name!r}; known: {', '.join(PRINTS)}")
    return PRINTS[print_name]
