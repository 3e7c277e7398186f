"""Image files: linear EXR (OpenEXR) and 8-bit / 16-bit PNG (OpenCV), written atomically.

Every writer writes to a temporary name in the same folder and renames it
(:func:`alight.runtime.atomic_path`), so a killed run never leaves a half-written
image under the final name.
"""

from __future__ import annotations

import contextlib
import io
import os
import sys
from pathlib import Path

import numpy as np

from ..config import InputError
from ..runtime import atomic_path


def write_exr(path, rgb: np.ndarray) -> None:
    """Write a linear float image (H, W, 3) as a 32-bit float, ZIP-compressed RGB EXR."""
    import OpenEXR

    rgb = np.ascontiguousarray(rgb, dtype=np.float32)
    if rgb.ndim != 3 or rgb.shape[2] != 3:
        raise ValueError(f"write_exr: expected (H, W, 3), got {rgb.shape}")
    with atomic_path(path, ".exr") as tmp:
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}, {"RGB": rgb}).write(str(tmp))


@contextlib.contextmanager
def _c_output_captured():
    """Capture what C libraries write to file descriptors 1 and 2 during the block
    (OpenEXR prints a line or more per corrupt chunk, and a warning, before raising);
    yields a list that holds the captured text once the block is done. alight's own
    one-line error then says what matters."""
    import tempfile

    sys.stdout.flush()
    sys.stderr.flush()
    captured: list[str] = []
    saved = {fd: os.dup(fd) for fd in (1, 2)}
    py = io.StringIO()    # the bindings' own prints go through sys.stdout / sys.stderr
    with tempfile.TemporaryFile(mode="w+b") as tmp, contextlib.redirect_stdout(py), contextlib.redirect_stderr(py):
        for fd in saved:
            os.dup2(tmp.fileno(), fd)
        try:
            yield captured
        finally:
            for fd, keep in saved.items():
                os.dup2(keep, fd)
                os.close(keep)
            tmp.seek(0)
            captured.append(tmp.read().decode(errors="replace") + py.getvalue())


def read_exr(path) -> np.ndarray:
    """Read an EXR's RGB (or Y, broadcast to RGB) as float32 (H, W, 3)."""
    import OpenEXR

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no EXR file at {path}")
    with _c_output_captured() as chatter:
        try:
            f = OpenEXR.File(str(path))
            ch = f.channels()
            err = None
        except Exception as e:  # OpenEXR raises plain exceptions on corrupt files
            err = e
    if err is not None:
        first = next((line for line in chatter[0].splitlines() if line.strip()), "")
        detail = f"{err}" + (f"; OpenEXR: {first.removeprefix(str(path) + ': ')}" if first else "")
        raise InputError(f"{path}: not a readable EXR file ({detail})") from err
    if "RGB" in ch:
        return np.asarray(ch["RGB"].pixels, dtype=np.float32)
    if "RGBA" in ch:
        return np.asarray(ch["RGBA"].pixels, dtype=np.float32)[..., :3]
    if "Y" in ch:
        y = np.asarray(ch["Y"].pixels, dtype=np.float32)
        return np.repeat(y[..., None], 3, axis=2)
    raise InputError(f"{path}: EXR has no RGB or Y channels (has {sorted(ch)})")


def write_png(path, img: np.ndarray) -> None:
    """Write uint8 or uint16 (H, W) or (H, W, 3) RGB image as PNG (channel order RGB on disk)."""
    import cv2

    img = np.asarray(img)
    if img.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_png: expected uint8 or uint16, got {img.dtype}")
    with atomic_path(path, ".png") as tmp:
        out = img[..., ::-1] if img.ndim == 3 else img  # OpenCV writes BGR
        if not cv2.imwrite(str(tmp), np.ascontiguousarray(out)):
            raise OSError(f"cv2.imwrite failed for {path}")


def read_png(path) -> np.ndarray:
    """Read a PNG/JPEG as RGB (H, W, 3) or grey (H, W), keeping its bit depth."""
    import cv2

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no image file at {path}")
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise InputError(f"{path}: not a readable image")
    if img.ndim == 3:
        img = img[..., 2::-1] if img.shape[2] >= 3 else img
    return np.ascontiguousarray(img)
