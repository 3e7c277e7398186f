import pytest

from alight.config import from_dict
from alight.render.dataset import DatasetConfig

TINY = {
    "name": "tiny",
    "seed": 7,
    "rate_hz": 10.0,
    "scenario": {
        "duration": 0.3,
        "sun": {"model": "directional"},
        "approach": {"kind": "glide", "start_offset": [0.0, 0.0, 2.2], "end_offset": [0.0, 0.0, 2.0]},
        "platform": {"motion": {"speed": 0.5}},
    },
    "camera": {"width_px": 160, "height_px": 120, "fov_deg": 70.0},
    "render": {"spp": 2},
    "sweep": [{"key": "scenario.tag.print", "values": ["bw", "bluegreen"]}],
}


@pytest.fixture
def tiny_cfg() -> DatasetConfig:
    """2 sequences x 3 frames at 160x120, 2 spp: renders in about a second."""
    return from_dict(DatasetConfig, TINY)
