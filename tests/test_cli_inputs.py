"""Bad input files: arbitrary bytes as images give one line naming the file, never a traceback."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alight.cli import main
from alight.render.imageio import read_exr, read_png


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.binary(max_size=4096), suffix=st.sampled_from([".png", ".jpg", ".exr"]))
def test_arbitrary_bytes_to_alight_detect_give_one_line_naming_the_file(tmp_path, capsys, data, suffix):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(data)
    rc = main(["detect", str(path)])
    err = capsys.readouterr().err
    assert rc == 2
    lines = [x for x in err.splitlines() if x.strip()]
    assert len(lines) == 1 and str(path) in lines[0] and lines[0].startswith("alight detect: error:"), err


@settings(max_examples=25, deadline=None)
@given(data=st.binary(max_size=2048))
def test_image_readers_raise_a_value_error_naming_the_file(tmp_path_factory, data):
    d = tmp_path_factory.mktemp("bytes")
    for name, reader in (("x.png", read_png), ("x.exr", read_exr)):
        p = d / name
        p.write_bytes(data)
        try:
            img = reader(p)
        except ValueError as e:
            assert str(p) in str(e)
        else:   # some byte strings are valid images (e.g. a tiny PNG): then it is an array
            assert isinstance(img, np.ndarray)


def test_a_missing_image_is_named(tmp_path, capsys):
    assert main(["detect", str(tmp_path / "nope.png")]) == 2
    assert "nope.png" in capsys.readouterr().err
    with pytest.raises(FileNotFoundError, match="nope.exr"):
        read_exr(tmp_path / "nope.exr")


def _tag_image(tmp_path, layout: str):
    """A rendered-free test image: a tag36h11 id 0 drawn by OpenCV, in the given layout."""
    import cv2

    d = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_APRILTAG_36h11)
    tag = cv2.aruco.generateImageMarker(d, 0, 160)
    img = np.full((320, 320), 255, np.uint8)
    img[80:240, 80:240] = tag
    if layout == "gray+alpha":
        img = np.dstack([img, np.full_like(img, 255)])
    elif layout == "rgba":
        img = np.dstack([img, img, img, np.full_like(img, 255)])
    elif layout == "rgba16":
        img = np.dstack([img, img, img, np.full_like(img, 255)]).astype(np.uint16) * 257
    path = tmp_path / f"{layout}.png"
    if layout == "gray+alpha":   # OpenCV writes no 2-channel PNG
        from PIL import Image

        Image.fromarray(img, mode="LA").save(path)
    else:
        cv2.imwrite(str(path), img)
    return path


@pytest.mark.parametrize("layout", ["gray", "gray+alpha", "rgba", "rgba16"])
def test_alight_detect_reads_every_png_layout(tmp_path, capsys, layout):
    import json

    path = _tag_image(tmp_path, layout)
    assert main(["detect", str(path), "--json", "--ids", "0"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["id"] for r in rows] == [0]
    centre = np.asarray(rows[0]["corners_px"]).mean(axis=0)
    assert np.allclose(centre, [159.5, 159.5], atol=1.0)   # the square spans pixels 80..239


def test_tag_size_without_a_camera_is_refused_and_with_one_gives_the_pose(tmp_path, capsys):
    import json

    path = _tag_image(tmp_path, "gray")
    assert main(["detect", str(path), "--tag-size", "0.5"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("alight detect: error: --tag-size:") and "--K" in err and "--fov-deg" in err
    # 90 deg over 320 px: f = 160 px; the detected black square is the whole 160 px marker
    # (OpenCV draws 8 cells: 6x6 data and a 1-cell black border, no white margin) and
    # 0.5 m wide, so the tag is 0.5 * 160 / 160 = 0.5 m away
    assert main(["detect", str(path), "--tag-size", "0.5", "--fov-deg", "90", "--json", "--ids", "0"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert rows[0]["distance_m"] == pytest.approx(0.5, rel=0.02)


def test_input_errors_are_one_line_and_bugs_show_their_traceback(tmp_path, capsys, monkeypatch):
    import alight.cli as cli
    from alight.config import InputError

    def bad_input(args):
        raise InputError("frames.jsonl:3: corrupt frame record")

    def bug(args):
        raise ValueError("an internal invariant broke")

    for fn, rc in ((bad_input, 2), (bug, cli.EXIT_INTERNAL)):
        monkeypatch.setattr(cli, "cmd_doctor", fn)
        assert main(["doctor"]) == rc
        err = capsys.readouterr().err
        if rc == 2:
            assert err == "alight doctor: error: frames.jsonl:3: corrupt frame record\n"
        else:
            assert "Traceback (most recent call last)" in err and "an internal invariant broke" in err
            assert err.rstrip().splitlines()[-1].startswith("alight doctor: internal error (ValueError)")


def test_a_ctrl_c_wrapped_in_another_error_exits_130_without_a_traceback(capsys, monkeypatch):
    """Mitsuba re-raises a KeyboardInterrupt from inside a render as another exception, and
    an import cut by Ctrl-C surfaces as an ImportError: both are the user's Ctrl-C."""
    import alight.cli as cli

    def wrapped(args):
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as e:
            raise ImportError("cannot import name 'x' from partially initialized module 'y'") from e

    monkeypatch.setattr(cli, "cmd_doctor", wrapped)
    assert main(["doctor"]) == 130
    assert "Traceback" not in capsys.readouterr().err
