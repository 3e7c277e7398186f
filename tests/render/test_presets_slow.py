"""Heavier checks of the built-in presets at full resolution (``pytest -m slow``)."""

import numpy as np
import pytest

from alight import config
from alight.detector.backends.apriltag3 import AprilTag3Backend
from alight.render.dataset import expand, load_config, render_frames
from alight.render.imageio import read_png
from alight.render.manifest import FrameRecord

pytestmark = pytest.mark.slow


def test_shadow_sweep_geometry(tmp_path):
    """Sequence 0 (b/w, sun at 15 deg): lit at frame 0, partly shadowed mid-way, fully
    shadowed at the end; the lit tag is found by AprilTag 3 within 0.5 px of the truth."""
    cfg = load_config(preset="shadow-sweep")
    lines = render_frames(str(tmp_path), config.dumps_toml(cfg), 0, [0, 15, 29])
    recs = [FrameRecord.from_json(x) for x in lines]
    fr = [r.tags[0].shadow_fraction for r in recs]
    assert fr[0] == 0.0 and 0.2 < fr[1] < 0.8 and fr[2] == 1.0
    gray = read_png(tmp_path / recs[0].png).astype(float) @ [0.299, 0.587, 0.114]
    dets = AprilTag3Backend(families=("tag36h11",)).detect(np.round(gray).astype(np.uint8))
    assert [d.tag_id for d in dets] == [0]
    assert np.abs(dets[0].corners_px - recs[0].tags[0].corners()).max() < 0.5


def test_own_shadow_crosses_the_tag(tmp_path):
    cfg = load_config(preset="own-shadow")
    seq = expand(cfg)[0]
    ks = list(range(0, seq.n_frames, 3))
    recs = [FrameRecord.from_json(x) for x in render_frames(str(tmp_path), config.dumps_toml(cfg), 0, ks)]
    fr = np.array([r.tags[0].shadow_fraction for r in recs])
    assert fr[0] == 0.0 and fr.max() > 0.05  # the quadrotor's shadow passes over the tag
