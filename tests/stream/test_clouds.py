import json

import numpy as np
import pytest

from tsgrasp.stream import PointClip, read_cloud, read_recording, write_point_clip, write_recording

from .test_recording import make_rec


def make_clip() -> PointClip:
    return PointClip.from_recording(make_rec())


def test_a_depth_clip_back_projects_to_the_points_the_detector_would_see(tmp_path):
    from tsgrasp.geometry import PinholeCamera

    rec = make_rec()
    clip = PointClip.from_recording(rec)
    depth, K, _, _ = next(rec.frames())
    expected = PinholeCamera.from_matrix(K, depth.shape[1], depth.shape[0]).depth_to_points(depth)
    np.testing.assert_allclose(clip.points[0], expected, rtol=1e-6)
    assert len(clip.points[0]) == depth.size - 1  # the zero pixel is no point


def test_round_trip_through_ply(tmp_path):
    clip = make_clip()
    back = read_recording(write_point_clip(clip, tmp_path / "clip"))
    assert isinstance(back, PointClip) and len(back) == len(clip)
    for a, b in zip(back.points, clip.points, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(back.T_world_cams, clip.T_world_cams)
    np.testing.assert_allclose(back.stamps, clip.stamps)
    assert not list(tmp_path.glob(".*tmp*"))


def test_the_ply_is_readable_by_trimesh_as_a_point_cloud(tmp_path):
    import trimesh

    clip = write_point_clip(make_clip(), tmp_path / "clip")
    cloud = trimesh.load(clip / "points" / "000001.ply")
    np.testing.assert_allclose(cloud.vertices, make_clip().points[1], rtol=1e-6)


def write_pcd(path, points, kind="ascii", extra=True):
    """A PCD as PCL writes it: here with an rgb field between y and z, so fields are found by name."""
    n = len(points)
    rgb = np.arange(n, dtype=np.float32)
    fields, size, typ = ("x y rgb z", "4 4 4 4", "F F F F") if extra else ("x y z", "4 4 4", "F F F")
    header = (f"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS {fields}\nSIZE {size}\n"
              f"TYPE {typ}\nCOUNT {' '.join(['1'] * len(fields.split()))}\nWIDTH {n}\nHEIGHT 1\n"
              f"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA {kind}\n")
    cols = [points[:, 0], points[:, 1], rgb, points[:, 2]] if extra else [points[:, 0], points[:, 1], points[:, 2]]
    table = np.stack(cols, axis=1).astype("<f4")
    with open(path, "wb") as f:
        f.write(header.encode())
        if kind == "ascii":
            f.write("\n".join(" ".join(f"{v:.9g}" for v in row) for row in table).encode())
        else:
            f.write(table.tobytes())


@pytest.mark.parametrize("kind", ["ascii", "binary"])
def test_pcd_files_of_pcl_are_read_by_field_name(tmp_path, kind):
    points = np.random.default_rng(0).uniform(-1, 1, (50, 3)).astype(np.float32)
    points[3] = np.nan  # an organised cloud's hole
    write_pcd(tmp_path / "a.pcd", points, kind)
    got = read_cloud(tmp_path / "a.pcd")
    np.testing.assert_allclose(got, np.delete(points, 3, axis=0), rtol=1e-6)


def test_npy_clouds_and_a_clip_that_mixes_formats(tmp_path):
    clip = write_point_clip(make_clip(), tmp_path / "clip")
    pts = make_clip().points
    np.save(clip / "points" / "000001.npy", pts[1])
    write_pcd(clip / "points" / "000002.pcd", pts[2], "binary", extra=False)
    meta = json.loads((clip / "cameras.json").read_text())
    meta["frames"][1]["points"] = "points/000001.npy"
    meta["frames"][2]["points"] = "points/000002.pcd"
    (clip / "cameras.json").write_text(json.dumps(meta))
    back = read_recording(clip)
    for a, b in zip(back.points, pts, strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-6)


def test_npy_clouds_with_more_channels_organised_or_structured_keep_x_y_z(tmp_path):
    pts = make_clip().points[0]
    rows = np.c_[pts, np.arange(len(pts))]  # x, y, z, intensity
    organised = np.full((8, len(pts) // 8 + 1, 4), np.nan, np.float32)
    organised.reshape(-1, 4)[: len(pts)] = rows
    structured = np.zeros(len(pts), dtype=[("intensity", "<f4"), ("z", "<f4"), ("x", "<f4"), ("y", "<f4")])
    structured["x"], structured["y"], structured["z"] = pts.T
    for name, array in (("rows", rows), ("organised", organised), ("structured", structured)):
        np.save(tmp_path / f"{name}.npy", array)
        np.testing.assert_allclose(read_cloud(tmp_path / f"{name}.npy"), pts, rtol=1e-6)  # holes dropped
    np.save(tmp_path / "xy.npy", pts[:, :2])
    with pytest.raises(ValueError, match=r"xy.npy: .*expected an array of shape \(P, 3\).*got \(\d+, 2\)"):
        read_cloud(tmp_path / "xy.npy")
    np.save(tmp_path / "fields.npy", structured[["intensity", "x"]])
    with pytest.raises(ValueError, match=r"fields.npy: .*expected fields x, y, z, got \['intensity', 'x'\]"):
        read_cloud(tmp_path / "fields.npy")


def test_an_empty_ply_is_a_frame_without_points(tmp_path):
    empty = tmp_path / "empty.ply"
    empty.write_text("ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
                     "property float z\nend_header\n")
    assert read_cloud(empty).shape == (0, 3)


@pytest.mark.parametrize(
    "name, content, message",
    [
        ("a.xyz", b"1 2 3", r"a.xyz: expected a point cloud ending in .ply, .pcd, .npy, got .xyz"),
        ("a.ply", b"ply\nformat nonsense\n", r"a.ply: expected a PLY point cloud"),
        ("a.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\nend_header\n1 2\n",
         r"a.ply: .*vertex element has properties \['x', 'y'\], not x, y, z"),
        ("a.pcd", b"VERSION 0.7\nFIELDS x y\nSIZE 4 4\nTYPE F F\nPOINTS 1\nDATA ascii\n1 2\n",
         r"a.pcd: .*expected fields x, y, z, got \['x', 'y'\]"),
        ("a.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 1\nDATA binary_compressed\n",
         r"a.pcd: .*binary_compressed is not read"),
        ("a.pcd", b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 9\nDATA binary\n123",
         r"a.pcd: .*truncated"),
        ("a.pcd", b"VERSION 0.7\nFIELDS x y z\n", r"a.pcd: .*header ends before its DATA line"),
    ],
)
def test_unreadable_clouds_name_the_file_and_what_it_should_hold(tmp_path, name, content, message):
    (tmp_path / name).write_bytes(content)
    with pytest.raises(ValueError, match=message):
        read_cloud(tmp_path / name)


def test_malformed_point_clips_name_the_file(tmp_path):
    clip = write_point_clip(make_clip(), tmp_path / "clip")
    (clip / "points" / "000001.ply").unlink()
    with pytest.raises(ValueError, match=r"000001.ply: listed in cameras.json but missing"):
        read_recording(clip)
    clip = write_point_clip(make_clip(), tmp_path / "clip")  # an earlier clip is replaced
    meta = json.loads((clip / "cameras.json").read_text())
    meta["frames"][2].pop("stamp")
    (clip / "cameras.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match=r"cameras.json: frame 2 is .*point-cloud clip"):
        read_recording(clip)
    meta["frames"][0]["points"] = "../outside.ply"
    meta["frames"][2]["stamp"] = 0.2
    (clip / "cameras.json").write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="resolves outside"):
        read_recording(clip)


def test_a_point_clip_never_replaces_a_folder_of_other_files(tmp_path):
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "todo.txt").write_text("keep")
    with pytest.raises(ValueError, match="holds files that are not a clip"):
        write_point_clip(make_clip(), tmp_path / "notes")
    assert (tmp_path / "notes" / "todo.txt").read_text() == "keep"
    depth_clip = write_recording(make_rec(), tmp_path / "clip")
    write_point_clip(make_clip(), depth_clip)  # an earlier clip of the other kind is a clip too
    assert isinstance(read_recording(depth_clip), PointClip)


def test_streaming_a_point_clip_gives_the_depth_clips_grasps():
    """Same frames as points or as depth: the detector sees the same points, so returns the same grasps."""
    import tsgrasp
    from tsgrasp.stream import DetectorConfig, GraspDetector
    from tsgrasp.stream.run import demo_recording, stream_recording

    rec, _ = demo_recording()
    rec = type(rec)(rec.depth[:2], rec.K, rec.T_world_cams[:2], rec.stamps[:2], rec.depth_unit)
    model = tsgrasp.load_pretrained("tsgrasp-1")
    cfg = DetectorConfig(max_points_per_frame=4000)
    from_depth = stream_recording(GraspDetector(model, cfg), rec)
    from_points = stream_recording(GraspDetector(model, cfg), PointClip.from_recording(rec))
    assert sum(len(r) for r in from_depth) > 0
    for a, b in zip(from_depth, from_points, strict=True):
        np.testing.assert_allclose(a.confidences, b.confidences, atol=1e-5)
        np.testing.assert_allclose(a.poses_world, b.poses_world, atol=1e-5)
