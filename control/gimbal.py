"""Where the flight software points the camera gimbal (``GimbalConfig.pointing``).

The plant (:func:`alight.scenes.plant.gimbal_state`, :func:`~alight.scenes.plant.slew_look`)
holds the optical axis level and leaned by the look angle it has slewed to; this module
gives the command, from the flight software's own state and what it believes of the
platform, never from the truth.
"""

from __future__ import annotations

import math

import numpy as np

from ..scenes.plant import GimbalConfig

__all__ = ["look_command"]


def look_command(own_p_W, yaw: float, aim_W, cfg: GimbalConfig) -> float:
    """The flight software's look command [rad] (positive forward): the lean along the
    heading ``yaw`` [rad] that points the optical axis from ``own_p_W`` (3,) [m] at
    ``aim_W`` (3,) [m], within ``cfg.look_max_deg``; 0 for a nadir gimbal or no aim. The
    camera's offset from the body origin (centimetres) is ignored."""
    if cfg.pointing != "target" or aim_W is None:
        return 0.0
    d = np.asarray(aim_W, dtype=float) - np.asarray(own_p_W, dtype=float)
    fwd = d[0] * math.cos(yaw) + d[1] * math.sin(yaw)
    m = math.radians(cfg.look_max_deg)
    return min(max(math.atan2(fwd, max(-d[2], 0.1)), -m), m)

