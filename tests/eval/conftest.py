"""Shared fixtures of the eval tests."""

import pytest

from alight.config import from_dict

TINY_EST = {
    "name": "tiny-estimate",
    "seed": 11,
    "rate_hz": 10.0,
    "scenario": {
        "duration": 1.0,
        "sun": {"model": "directional"},
        "approach": {"kind": "glide", "start_offset": [-0.3, 0.0, 2.2], "end_offset": [0.0, 0.0, 2.0]},
        "platform": {"motion": {"profile": "straight", "speed": 1.0}},
        "camera_mount": {"pitch_deg": 5.0},
    },
    "camera": {"width_px": 160, "height_px": 120, "fov_deg": 70.0},
    "render": {"spp": 2},
    "sweep": [{"key": "scenario.camera_mount.mount", "values": ["gimbal", "body"]}],
}


@pytest.fixture(scope="session")
def scored(tmp_path_factory):
    """(dataset folder, its scores folder) for TINY_EST scored with 'gray'."""
    from alight.eval.score import score
    from alight.render.dataset import DatasetConfig, generate

    ds = tmp_path_factory.mktemp("est") / "ds"
    generate(from_dict(DatasetConfig, TINY_EST), ds, workers=1, progress=False)
    score(ds, ["gray"], ds / "scores", progress=False)
    return ds, ds / "scores"
