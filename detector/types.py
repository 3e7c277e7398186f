"""Detector stage outputs and the backend interface.

Pixel convention everywhere in alight: OpenCV's pixel-centre convention. Integer
coordinates are pixel centres, so the image's top-left corner is (-0.5, -0.5) and
pixel (row r, column c) covers [c - 0.5, c + 0.5) x [r - 0.5, r + 0.5). ``u`` runs
right (columns), ``v`` down (rows).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Mapping, Protocol, Union, runtime_checkable

import numpy as np

__all__ = ["Detection", "Backend", "TagSizes"]

#: Tag sizes for pose estimation: one size [m] for every tag, or one per
#: ``(family, tag_id)`` (AprilTag "tag size": edge of the detected black/white
#: square, see :class:`alight.scenes.tags.TagSpec`). A tag missing from the mapping
#: gets no pose.
TagSizes = Union[Mapping[tuple[str, int], float], float, None]


@dataclass(frozen=True, eq=False)
class Detection:
    """One decoded tag in one image.

    family:      tag family name, e.g. ``"tag36h11"``.
    tag_id:      decoded id.
    corners_px:  (4, 2) float64 [px], OpenCV pixel-centre convention (see module
                 doc), in the order of :func:`alight.scenes.tags.tag_corners_F`:
                 the corners at F = (-s/2, +s/2), (+s/2, +s/2), (+s/2, -s/2),
                 (-s/2, -s/2), i.e. bottom-left, bottom-right, top-right, top-left
                 of the tag as printed (upright). This is also the order
                 ``cv2.SOLVEPNP_IPPE_SQUARE`` requires.
    center_px:   (2,) [px], the image of the tag centre (F origin), same convention.
    hamming:     number of code bits that had to be corrected (0 = exact code).
    margin:      decision margin: AprilTag's mean distance of the sampled code bits
                 from the black/white threshold, in 8-bit grey levels (0..255); higher
                 is a more confident decode. (The aruco backend computes the same
                 quantity itself.)
    T_CF:        (4, 4) pose of the tag frame F in the camera frame C (OpenCV
                 camera axes), metres; ``None`` when K or the tag's size was not
                 given.
    """

    family: str
    tag_id: int
    corners_px: np.ndarray
    center_px: np.ndarray
    hamming: int
    margin: float
    T_CF: np.ndarray | None = None

    def __post_init__(self) -> None:
        c = np.array(self.corners_px, dtype=np.float64).reshape(4, 2)
        m = np.array(self.center_px, dtype=np.float64).reshape(2)
        c.flags.writeable = False
        m.flags.writeable = False
        object.__setattr__(self, "corners_px", c)
        object.__setattr__(self, "center_px", m)
        if self.T_CF is not None:
            T = np.array(self.T_CF, dtype=np.float64).reshape(4, 4)
            T.flags.writeable = False
            object.__setattr__(self, "T_CF", T)


@runtime_checkable
class Backend(Protocol):
    """A tag detector: grey image in, decoded tags out.

    ``gray``: (H, W) uint8 image (backends may also accept float images in [0, 1],
    see each backend). ``K``: (3, 3) pinhole intrinsics [px] of the (undistorted)
    image, OpenCV convention; ``tag_sizes``: see :data:`TagSizes`. Poses are filled
    in only when both K and the tag's size are known.
    """

    def detect(
        self,
        gray: np.ndarray,
        K: np.ndarray | None = None,
        tag_sizes: TagSizes = None,
    ) -> list[Detection]:
        ...
