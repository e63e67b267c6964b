import numpy as np
import pytest

from tsgrasp.geometry import PinholeCamera, look_at
from tsgrasp.stream import Recording, read_recording, write_recording


def make_rec() -> Recording:
    cam = PinholeCamera.from_fov(32, 24, 45.0)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 2.0, (3, 24, 32)).astype(np.float32)
    depth[0, 0, 0] = 0
    poses = np.stack([look_at([1.0, 0.1 * i, 1.0], [0, 0, 0]) for i in range(3)])
    return Recording.from_metres(depth, cam.K, poses)


@pytest.mark.parametrize("name", ["clip", "clip.npz"])
def test_round_trip(tmp_path, name):
    rec = make_rec()
    back = read_recording(write_recording(rec, tmp_path / name))
    np.testing.assert_array_equal(back.depth, rec.depth)
    np.testing.assert_allclose(back.K, rec.K)
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams)
    np.testing.assert_allclose(back.stamps, rec.stamps)
    assert back.depth.dtype == np.uint16 and back.depth[0, 0, 0] == 0
    assert not list(tmp_path.glob(".*tmp*"))


def test_png_directory_is_plain_16_bit(tmp_path):
    from PIL import Image

    write_recording(make_rec(), tmp_path / "clip")
    img = Image.open(tmp_path / "clip" / "depth" / "000001.png")
    assert img.mode.startswith("I") and img.size == (32, 24)


def test_bad_recordings(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        read_recording(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="cameras.json"):
        read_recording(tmp_path / "empty")
    np.savez(tmp_path / "bad.npz", depth=np.zeros((1, 2, 2)))
    with pytest.raises(ValueError, match="missing"):
        read_recording(tmp_path / "bad.npz")
