"""Denoising the RENDER (Monte Carlo grain) before the sensor model adds the camera's noise.

Intel Open Image Denoise (``pyoidn``, CPU) with Mitsuba's albedo and shading-normal AOVs
as auxiliary images (``RenderConfig.denoise = "oidn"``): besides its path-traced frame the
renderer renders the guides with an ``aov`` integrator (``albedo:albedo, nn:sh_normal``,
primary hits only: ~2 ms at 320x240; wrapping the path integrator in ``aov`` instead had
doubled the frame's cost), and OIDN's RT filter (HDR: the radiance is linear and unbounded)
returns the cleaned radiance. The guides are themselves Monte Carlo estimates
(pixel-averaged over their samples, so antialiased edges), so OIDN prefilters them
(``clean_aux = False``).

Why before the sensor: the renderer's grain is an artefact no real camera has; the
camera's own shot and read noise (render/sensor.py) is physics and is added afterwards,
to the clean radiance. What it costs and buys (per-corner error, ms per frame, edges
moved or invented): bench/bench_denoise.py, bench/RESULTS.md.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DENOISERS", "QUALITIES", "denoise", "status"]

DENOISERS = ("none", "oidn")
QUALITIES = ("high", "balanced", "fast")


def denoise(color: np.ndarray, albedo: np.ndarray, normal: np.ndarray, quality: str = "high") -> np.ndarray:
    """Denoised linear radiance (H, W, 3) float32 from ``color`` (H, W, 3) and its guides
    ``albedo`` (H, W, 3) in [0, 1] and ``normal`` (H, W, 3) in [-1, 1]."""
    if quality not in QUALITIES:
        raise ValueError(f"render.denoise_quality: {quality!r} is not one of {QUALITIES}")
    try:
        import pyoidn
    except ImportError as e:   # pinned in pyproject.toml; a broken install says so here
        raise RuntimeError("render.denoise = 'oidn' needs the pyoidn package (pip install pyoidn)") from e
    c = np.ascontiguousarray(np.maximum(color, 0.0), dtype=np.float32)
    a = np.ascontiguousarray(np.clip(albedo, 0.0, 1.0), dtype=np.float32)
    n = np.ascontiguousarray(np.clip(normal, -1.0, 1.0), dtype=np.float32)
    out = pyoidn.denoise(c, a, n, hdr=True, quality=quality)
    return np.asarray(out, dtype=np.float32)


def status() -> str:
    """One line: whether ``render.denoise = "oidn"`` can run here (for ``alight doctor``)."""
    import importlib.metadata

    try:
        import pyoidn  # noqa: F401 - imported to check that it loads
    except ImportError as e:
        return f"unavailable: pyoidn cannot be imported ({e})"
    return f"Intel Open Image Denoise via pyoidn {importlib.metadata.version('pyoidn')} (CPU)"
