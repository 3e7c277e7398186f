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


@pytest.fixture
def fly_with_descent_shade():
    """``fly(name) -> (result, shade)``: fly the built-in landing ``name`` (rendered) and
    sample the tag's true shadow fraction every 20 physics steps while the quadrotor is
    0.6-1.5 m above the tag."""
    def fly(name: str):
        from alight.eval.land import load_scenario
        from alight.eval.loop import ClosedLoop, world_state

        cfg = load_scenario(name)
        loop = ClosedLoop(cfg)
        r = loop.camera.renderer
        shade = []
        while loop.tick():
            if loop.step_index % 20 == 0 and 0.6 < loop.q.p_W[2] - loop.tag_z < 1.5:
                st = world_state(cfg, loop.t, loop.ps, loop.q)
                r.set_state(st)
                shade.append(r.shadow_fraction(st, r.design.tags[0]))
        return loop.result(0.0), shade
    return fly
