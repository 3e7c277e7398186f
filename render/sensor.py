"""From linear radiance to the image a camera delivers.

This is where the physical camera model plugs in: a ``Sensor`` turns the renderer's
noiseless linear RGB image into the delivered image. The built-in ``IdealSensor``
applies a fixed exposure (chosen once per sequence from the scene's brightness, see
``render.scene.SceneRenderer.metering_exposure``), clips and encodes 8-bit sRGB; no
noise, no auto-exposure, no lens distortion (the physical camera issue adds them).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


def srgb_encode(linear: np.ndarray) -> np.ndarray:
    """IEC 61966-2-1 sRGB transfer function on values in [0, 1]."""
    x = np.clip(linear, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1.0 / 2.4) - 0.055)


class Sensor(Protocol):
    def deliver(self, linear_rgb: np.ndarray, exposure: float, rng: np.random.Generator) -> np.ndarray:
        """(H, W, 3) float linear radiance -> delivered image (uint8 sRGB (H, W, 3))."""


class IdealSensor:
    """Fixed exposure, clip, 8-bit sRGB (rounded to nearest)."""

    def deliver(self, linear_rgb: np.ndarray, exposure: float, rng: np.random.Generator | None = None) -> np.ndarray:
        enc = srgb_encode(np.asarray(linear_rgb, dtype=np.float64) * exposure)
        return np.round(enc * 255.0).astype(np.uint8)
