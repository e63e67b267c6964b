"""TUM RGB-D sequences (TUM, ETH3D, ICL-NUIM layout) read as clips."""

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from tsgrasp.stream import Recording, read_recording
from tsgrasp.stream.tum import TUM_CAMERAS, TumConfig, camera_matrix, read_tum

from .test_rosbag import make_rec


def write_tum(root, rec: Recording, pose_stamps=None, calibration=True, factor=5000.0):
    """``rec`` in the TUM layout: depth PNGs at ``factor`` counts per metre, poses as groundtruth.txt."""
    (root / "depth").mkdir(parents=True)
    lines = ["# depth maps", "# timestamp filename"]
    for i, stamp in enumerate(rec.stamps):
        name = f"depth/{stamp:.6f}.png"
        counts = np.round(rec.depth[i] * rec.depth_unit * factor).astype(np.uint16)
        Image.fromarray(counts).save(root / name)
        lines.append(f"{stamp:.6f} {name}")
    (root / "depth.txt").write_text("\n".join(lines) + "\n")
    stamps = rec.stamps if pose_stamps is None else pose_stamps
    poses = rec.T_world_cams if pose_stamps is None else np.stack([rec.T_world_cams[0]] * len(stamps))
    rows = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for stamp, T in zip(stamps, poses, strict=True):
        q = Rotation.from_matrix(T[:3, :3]).as_quat()
        rows.append(" ".join(f"{v:.9f}" for v in (stamp, *T[:3, 3], *q)))
    (root / "groundtruth.txt").write_text("\n".join(rows) + "\n")
    if calibration:
        K = rec.K
        (root / "calibration.txt").write_text(f"{K[0, 0]} {K[1, 1]} {K[0, 2]} {K[1, 2]}\n")
    return root


def test_a_tum_sequence_reads_as_the_clip(tmp_path):
    rec = make_rec()
    back = read_recording(write_tum(tmp_path / "seq", rec))
    assert back.depth_unit == pytest.approx(1 / 5000)
    np.testing.assert_allclose(back.depth * back.depth_unit, rec.depth * rec.depth_unit, atol=1e-4)
    np.testing.assert_allclose(back.K, rec.K)
    np.testing.assert_allclose(back.T_world_cams, rec.T_world_cams, atol=1e-7)
    np.testing.assert_allclose(back.stamps, rec.stamps, atol=1e-6)


def test_frames_far_from_every_pose_are_skipped(tmp_path):
    rec = make_rec(4)  # frames at 100.0, 100.1, 100.2, 100.3
    seq = write_tum(tmp_path / "seq", rec, pose_stamps=np.array([99.99, 100.11, 100.5]))
    back = read_tum(seq)  # 100.2 and 100.3 lie > 0.05 s from every pose
    np.testing.assert_allclose(back.stamps, rec.stamps[:2], atol=1e-6)
    assert len(read_tum(seq, TumConfig(max_gap=0.2))) == 4
    with pytest.raises(ValueError, match=r"none of the 4 depth frames lies within 0.001 s of a pose"):
        read_tum(seq, TumConfig(max_gap=0.001))


def test_intrinsics_from_the_flag_the_calibration_or_the_freiburg_name(tmp_path):
    rec = make_rec(1)
    seq = write_tum(tmp_path / "rgbd_dataset_freiburg3_long_office_household", rec, calibration=False)
    fx, fy, cx, cy = TUM_CAMERAS["freiburg3"]
    np.testing.assert_allclose(camera_matrix(seq, None), [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    with pytest.raises(ValueError, match=r"principal point \(320.1, 247.6\) lies outside the 32x24 depth image"):
        read_tum(seq)  # this test's images are not TUM's 640x480
    np.testing.assert_allclose(read_tum(seq, TumConfig(intrinsics=(30.0, 31.0, 16.0, 12.0))).K[:2, :3],
                               [[30, 0, 16], [0, 31, 12]])
    plain = write_tum(tmp_path / "my-sequence", rec, calibration=False)
    with pytest.raises(ValueError, match=r"no intrinsics: pass --tum.intrinsics FX FY CX CY"):
        read_tum(plain)


def test_an_estimated_trajectory_and_a_millimetre_factor(tmp_path):
    rec = make_rec(2)
    seq = write_tum(tmp_path / "seq", rec, factor=1000.0)
    estimate = tmp_path / "CameraTrajectory.txt"
    (seq / "groundtruth.txt").rename(estimate)
    with pytest.raises(ValueError, match="no camera trajectory: expected .*groundtruth.txt"):
        read_tum(seq)
    back = read_tum(seq, TumConfig(trajectory=estimate, depth_factor=1000.0))
    np.testing.assert_allclose(back.depth * back.depth_unit, rec.depth * rec.depth_unit, atol=1e-9)


def test_bad_sequences_are_named_with_their_line(tmp_path):
    rec = make_rec(2)
    seq = write_tum(tmp_path / "seq", rec)
    text = (seq / "depth.txt").read_text()
    (seq / "depth.txt").write_text(text + "100.2\n")
    with pytest.raises(ValueError, match=r"depth.txt:5: expected 2 fields \(a stamp and a file\), got '100.2'"):
        read_tum(seq)
    (seq / "depth.txt").write_text(text + "100.05 depth/gone.png\n")
    with pytest.raises(ValueError, match=r"depth.txt:5: lists gone.png, which is missing"):
        read_tum(seq, TumConfig(max_gap=1.0))
    (seq / "depth.txt").write_text(text + "100.05 ../../outside.png\n")
    with pytest.raises(ValueError, match="resolves outside"):
        read_tum(seq, TumConfig(max_gap=1.0))
    (seq / "depth.txt").write_text(text)
    (seq / "groundtruth.txt").write_text("100.0 1 2 3 0 0 0\n")
    with pytest.raises(ValueError, match=r"groundtruth.txt:1: expected 8 fields \(numbers\)"):
        read_tum(seq)
    with pytest.raises(ValueError, match=r"--tum.\* options apply to TUM RGB-D sequences"):
        read_recording(tmp_path / "seq" / "depth", tum=TumConfig(depth_factor=1000.0))
    with pytest.raises(ValueError, match="depth_factor"):
        TumConfig(depth_factor=0)
    with pytest.raises(ValueError, match="intrinsics"):
        TumConfig(intrinsics=(0.0, 1.0, 1.0, 1.0))


def test_every_max_frames_and_one_image_size(tmp_path):
    rec = make_rec(5)
    seq = write_tum(tmp_path / "seq", rec)
    back = read_tum(seq, TumConfig(every=2, max_frames=2))
    np.testing.assert_allclose(back.stamps, rec.stamps[[0, 2]], atol=1e-6)
    name = (seq / "depth.txt").read_text().splitlines()[3].split()[1]
    Image.fromarray(np.zeros((10, 10), np.uint16)).save(seq / name)
    with pytest.raises(ValueError, match=r"10x10 depth, but .* is 32x24; expected one size"):
        read_tum(seq)
