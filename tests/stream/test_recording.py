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


@pytest.mark.parametrize("name", ["clip", "clip.npz"])
def test_a_skewed_camera_keeps_its_skew(tmp_path, name):
    rec = make_rec()
    K = rec.K.copy()
    K[0, 1] = 0.7
    back = read_recording(write_recording(Recording(rec.depth, K, rec.T_world_cams, rec.stamps, rec.depth_unit),
                                          tmp_path / name))
    np.testing.assert_allclose(back.K, K)


def test_colour_png_is_named_as_colour_not_as_a_size_mismatch(tmp_path):
    from PIL import Image

    clip = write_recording(make_rec(), tmp_path / "clip")
    Image.fromarray(np.zeros((24, 32, 3), np.uint8)).save(clip / "depth" / "000001.png")
    with pytest.raises(ValueError, match=r"000001.png: expected a single-channel 16-bit depth PNG, got 3 channels "
                                         r"\(RGB"):
        read_recording(clip)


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


def edit_cameras(clip, change) -> None:
    import json

    meta = json.loads((clip / "cameras.json").read_text())
    change(meta)
    (clip / "cameras.json").write_text(json.dumps(meta))


@pytest.mark.parametrize("name", ["../outside.png", "depth/../../outside.png", "ABSOLUTE"])
def test_depth_files_outside_the_clip_are_refused(tmp_path, name):
    import shutil

    clip = write_recording(make_rec(), tmp_path / "clip")
    outside = tmp_path / "outside.png"
    shutil.copy(clip / "depth" / "000000.png", outside)  # a readable file: only the path rule can refuse it
    target = str(outside) if name == "ABSOLUTE" else name
    edit_cameras(clip, lambda m: m["frames"][0].update(depth=target))
    with pytest.raises(ValueError, match="absolute path" if name == "ABSOLUTE" else "resolves outside") as err:
        read_recording(clip)
    assert "cameras.json" in str(err.value)


def test_a_symlink_out_of_the_clip_is_refused(tmp_path):
    clip = write_recording(make_rec(), tmp_path / "clip")
    (clip / "depth" / "000000.png").rename(tmp_path / "real.png")
    (clip / "depth" / "000000.png").symlink_to(tmp_path / "real.png")
    with pytest.raises(ValueError, match="resolves outside"):
        read_recording(clip)


@pytest.mark.parametrize(
    "damage, message",
    [
        (lambda c: (c / "cameras.json").write_text("{not json"), r"cameras.json: expected a clip .* does not parse"),
        (lambda c: edit_cameras(c, lambda m: m.pop("intrinsics")), r"cameras.json: expected \{"),
        (lambda c: edit_cameras(c, lambda m: m["intrinsics"].pop("fx")), r"cameras.json: intrinsics lack \['fx'\]"),
        (lambda c: edit_cameras(c, lambda m: m["frames"][1].pop("stamp")), r"cameras.json: frame 1 is"),
        (lambda c: edit_cameras(c, lambda m: m["frames"][0].update(T_world_cam=[1, 2])), r"frame 0's T_world_cam"),
        (lambda c: edit_cameras(c, lambda m: m.update(frames=[])), r"clip: the recording holds no frames"),
        (lambda c: edit_cameras(c, lambda m: m.update(depth_unit=-1)), r"cameras.json: Recording: depth_unit"),
        (lambda c: (c / "depth" / "000001.png").unlink(), r"000001.png: listed in cameras.json but missing"),
        (lambda c: (c / "depth" / "000001.png").write_bytes(b"\x89PNG trunc"), r"000001.png: expected a 16-bit"),
    ],
)
def test_malformed_clip_directories_name_the_file(tmp_path, damage, message):
    clip = write_recording(make_rec(), tmp_path / "clip")
    damage(clip)
    with pytest.raises(ValueError, match=message):
        read_recording(clip)


def test_files_that_are_not_clips_name_the_file(tmp_path):
    np.save(tmp_path / "depth.npy", np.zeros((2, 4, 4), np.uint16))
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(ValueError, match=r"notes.txt: expected a recording \(.npz archive"):
        read_recording(tmp_path / "notes.txt")
    with pytest.raises(ValueError, match=r"depth.npy: looks like depth \(uint16 array of shape \(2, 4, 4\)\)"):
        read_recording(tmp_path / "depth.npy")  # a lone .npy is a cloud (stream.single), unless it looks like this
    good = write_recording(make_rec(), tmp_path / "clip.npz")
    (tmp_path / "cut.npz").write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match=r"cut.npz: .*(corrupt|truncated|not a zip)"):
        read_recording(tmp_path / "cut.npz")
    rec = make_rec()
    np.savez(tmp_path / "empty.npz", depth=np.zeros((0, 24, 32), np.uint16), K=rec.K,
             T_world_cams=np.zeros((0, 4, 4)), stamps=np.zeros(0), depth_unit=0.001)
    with pytest.raises(ValueError, match="empty.npz: the recording holds no frames"):
        read_recording(tmp_path / "empty.npz")
    np.savez(tmp_path / "bad_k.npz", depth=rec.depth, K=rec.K.T, T_world_cams=rec.T_world_cams, stamps=rec.stamps)
    with pytest.raises(ValueError, match="bad_k.npz: K: .*transposed"):
        read_recording(tmp_path / "bad_k.npz")


def test_frames_are_metres_in_the_clips_own_unit(tmp_path):
    rec = make_rec()
    depth_m = rec.depth.astype(np.float32) * 1e-3
    fine = read_recording(write_recording(Recording.from_metres(depth_m, rec.K, rec.T_world_cams, depth_unit=1e-4),
                                          tmp_path / "fine"))
    assert fine.depth_unit == 1e-4 and fine.depth.max() > 10_000  # 0.1 mm counts
    for (a, *_), (b, *_) in zip(fine.frames(), rec.frames(), strict=True):
        assert a.dtype == np.float32
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_export_replaces_an_earlier_clip_but_never_a_directory_with_other_files(tmp_path):
    rec = make_rec()
    clip = tmp_path / "clip"
    write_recording(rec, clip)
    write_recording(rec, clip)  # an earlier clip: replaced
    assert len(read_recording(clip)) == len(rec)
    work = tmp_path / "mywork"
    work.mkdir()
    (work / "notes.txt").write_text("important")
    with pytest.raises(ValueError, match="not a clip"):
        write_recording(rec, work)
    assert (work / "notes.txt").read_text() == "important"
    (clip / "depth" / "notes.txt").write_text("mine")
    with pytest.raises(ValueError, match="not a clip"):
        write_recording(rec, clip)
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        write_recording(rec, afile)
    empty = tmp_path / "empty"
    empty.mkdir()
    assert len(read_recording(write_recording(rec, empty))) == len(rec)


def test_exporting_from_a_directory_that_is_not_a_data_set_says_so(tmp_path):
    from tsgrasp.stream import recording_from_dataset

    with pytest.raises(ValueError, match="expected a data set .*found no such directory"):
        recording_from_dataset(tmp_path / "nope")
    with pytest.raises(ValueError, match="expected a data set .*found no shards"):
        recording_from_dataset(tmp_path)


def write_float_clip(tmp_path, rec, suffix, scale=1.0, name="float-clip"):
    """``rec`` rewritten as a clip of float depth files (``.tiff`` or ``.npy``), no return as NaN."""
    import json

    from PIL import Image

    clip = write_recording(rec, tmp_path / name)
    meta = json.loads((clip / "cameras.json").read_text())
    for (depth_m, *_), frame in zip(rec.frames(), meta["frames"], strict=True):
        depth_m = np.where(depth_m > 0, depth_m * scale, np.nan).astype(np.float32)
        (clip / frame["depth"]).unlink()
        frame["depth"] = frame["depth"].replace(".png", suffix)
        if suffix == ".npy":
            np.save(clip / frame["depth"], depth_m)
        else:
            Image.fromarray(depth_m, mode="F").save(clip / frame["depth"])
    (clip / "cameras.json").write_text(json.dumps(meta))
    return clip


@pytest.mark.parametrize("suffix", [".tiff", ".npy"])
def test_float_depth_files_are_read_as_metres(tmp_path, suffix):
    rec = make_rec()
    back = read_recording(write_float_clip(tmp_path, rec, suffix))
    assert back.from_float and back.depth_unit == 1e-4 and back.depth[0, 0, 0] == 0  # NaN: no return
    for (a, *_), (b, *_) in zip(back.frames(), rec.frames(), strict=True):
        np.testing.assert_allclose(a, b, atol=6e-5)  # within the 0.1 mm counts
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams)
    again = read_recording(write_recording(back, tmp_path / "again"))  # an exported float clip is a PNG clip
    np.testing.assert_array_equal(again.depth, back.depth)
    assert again.depth_unit == 1e-4


def test_float_depth_past_the_fine_range_is_read_in_millimetres(tmp_path):
    rec = make_rec()
    far = read_recording(write_float_clip(tmp_path, rec, ".npy", scale=5.0))  # up to 10 m: past 6.55 m
    assert far.depth_unit == 1e-3
    for (a, *_), (b, *_) in zip(far.frames(), rec.frames(), strict=True):
        np.testing.assert_allclose(a, 5 * b, atol=6e-4)


def test_float_depth_in_millimetres_and_mixed_kinds_are_refused(tmp_path):
    rec = make_rec()
    with pytest.raises(ValueError, match=r"frame 0: depth: float depth must be metres.*if millimetres"):
        read_recording(write_float_clip(tmp_path, rec, ".npy", scale=1000.0, name="mm"))
    clip = write_float_clip(tmp_path, rec, ".npy", name="mixed")
    from PIL import Image

    Image.fromarray(rec.depth[1]).save(clip / "depth" / "000001.png")
    meta = (clip / "cameras.json").read_text().replace("000001.npy", "000001.png")
    (clip / "cameras.json").write_text(meta)
    with pytest.raises(ValueError, match="one kind; 000000.npy holds float metres but 000001.png holds integer"):
        read_recording(clip)
    np.save(clip / "depth" / "000001.npy", np.zeros((24, 32, 3), np.float32))
    (clip / "cameras.json").write_text(meta.replace("000001.png", "000001.npy"))
    with pytest.raises(ValueError, match=r"000001.npy: expected an \(H, W\) depth array, got shape \(24, 32, 3\)"):
        read_recording(clip)
    np.save(clip / "depth" / "000001.npy", np.full((24, 32), 70_000, np.int32))
    with pytest.raises(ValueError, match=r"000001.npy: expected 16-bit depth counts \(0-65535\), got values"):
        read_recording(clip)


def test_a_float_npz_is_metres(tmp_path):
    rec = make_rec()
    depth_m = np.stack([d for d, *_ in rec.frames()])
    np.savez(tmp_path / "f.npz", depth=depth_m, K=rec.K, T_world_cams=rec.T_world_cams, stamps=rec.stamps)
    back = read_recording(tmp_path / "f.npz")
    assert back.from_float
    np.testing.assert_allclose(np.stack([d for d, *_ in back.frames()]), depth_m, atol=6e-5)
