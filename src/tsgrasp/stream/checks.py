"""Checks of what a camera hands the detector: intrinsics, depth images and their units, detector settings.

A wrong unit or a K for another resolution does not crash anything downstream: it silently gives no or
wrong grasps. So each check either raises ``ValueError`` naming what was expected, what arrived and the
fix, or (where the input may be legitimate, e.g. a cropped image's off-centre principal point) returns a
warning for the caller to log once.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Sequence

import numpy as np

# A float depth image whose median valid value is beyond this (metres) is no depth camera's output; it is
# almost surely millimetres.
MAX_PLAUSIBLE_MEDIAN_M = 50.0
# A principal point further than this fraction of the image size from its centre suggests a K calibrated
# for another resolution (cropped images can be off-centre too, hence a warning, not an error).
OFF_CENTRE_FRACTION = 0.2
# How far beyond the span of its training views' median ranges a frame may lie before a model is warned to
# be out of its depth (a factor, both ways).
RANGE_SLACK = 1.25
# How much coarser than the sparsest training frame a frame's point spacing may be before the model is warned:
# on big-train the per-frame spacing spans 3.6-5.2 mrad at 12 000 points per frame (the CPU presets'), is ~5.5 at
# 6 000 (AP -5 to -9 %: not warned) and ~7.7 at 3 000 (-18 to -34 %: warned).
SPARSE_SLACK = 1.2


def is_number(v: object) -> bool:
    return isinstance(v, numbers.Real) and not isinstance(v, bool)


def check_box(box: Sequence[float] | None, name: str) -> None:
    """Raise unless ``box`` is None or six finite numbers (x/y/z minima, then maxima) with min < max."""
    if box is None:
        return
    values = tuple(box)
    if len(values) != 6 or not all(is_number(v) and math.isfinite(v) for v in values):
        raise ValueError(f"{name}: expected six finite numbers (x_min, y_min, z_min, x_max, y_max, z_max), "
                         f"got {box!r}")
    bad = [axis for axis, lo, hi in zip("xyz", values[:3], values[3:], strict=True) if not lo < hi]
    if bad:
        raise ValueError(f"{name}: expected each minimum below its maximum (order x_min, y_min, z_min, x_max, "
                         f"y_max, z_max); {', '.join(bad)} is not, got {box!r}")


def check_range(z_range: Sequence[float], name: str) -> None:
    """Raise unless ``z_range`` is two finite numbers ``0 <= min < max``."""
    values = tuple(z_range)
    if len(values) != 2 or not all(is_number(v) for v in values) or not (
            0 <= values[0] < values[1] < math.inf):
        raise ValueError(f"{name}: expected (min, max) metres with 0 <= min < max < inf, got {z_range!r}")


def check_positive(value: float, name: str, unit: str) -> None:
    if not (is_number(value) and 0 < value < math.inf):
        raise ValueError(f"{name}: expected a positive finite number of {unit}, got {value!r}")


def check_depth_image(depth: np.ndarray) -> None:
    """A depth frame is one ``(H, W)`` image."""
    if depth.ndim != 2:
        raise ValueError(f"depth: expected an (H, W) image, got shape {depth.shape}")


def check_points(points: np.ndarray) -> None:
    """A point cloud is ``(P, 3)``."""
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_cam: expected shape (P, 3), got {points.shape}")


def check_pixel_intrinsics(intrinsics: Sequence[float] | None, name: str = "intrinsics") -> None:
    """Refuse ``(fx, fy, cx, cy)`` (pixels, as ``--tum.intrinsics`` and ``--intrinsics`` take them) whose focal
    lengths are not positive or whose principal point is not finite; None passes. Raises ``ValueError``."""
    if intrinsics is None:
        return
    fx, fy, cx, cy = intrinsics
    if not (0 < fx < np.inf and 0 < fy < np.inf and np.isfinite(cx) and np.isfinite(cy)):
        raise ValueError(f"{name}: expected positive focal lengths fx fy and finite cx cy in pixels, got "
                         f"{tuple(intrinsics)}")


def pinhole_matrix(intrinsics: Sequence[float]) -> np.ndarray:
    """``K (3, 3)`` of ``(fx, fy, cx, cy)`` in pixels, without skew."""
    fx, fy, cx, cy = (float(v) for v in intrinsics)
    return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])


def check_intrinsics(K: np.ndarray, width: int, height: int) -> tuple[np.ndarray, str | None]:
    """``K`` as a float ``(3, 3)`` matrix checked against a ``width × height`` image.

    Raises for a wrong shape, non-finite entries, a bottom row other than ``[0, 0, 1]`` (with a hint when K
    looks transposed), a non-zero ``K[1, 0]``, non-positive focal lengths or a principal point outside the
    image. Returns ``(K, warning)``: the warning (or None) names a skew that is ignored or a principal point
    so far off-centre that K is probably for another resolution.
    """
    K = np.asarray(K, dtype=float)
    if K.shape != (3, 3):
        raise ValueError(f"K: expected a finite (3, 3) intrinsic matrix, got shape {K.shape}")
    if not np.isfinite(K).all():
        raise ValueError(f"K: expected a finite (3, 3) intrinsic matrix, got non-finite entries {K.tolist()}")
    if not np.allclose(K[2], [0, 0, 1], atol=1e-9) or K[1, 0] != 0:
        hint = " K looks transposed: pass K.T" if K[0, 2] == 0 and K[1, 2] == 0 and K[2, 0] != 0 else ""
        raise ValueError("K: expected [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got bottom row "
                         f"{K[2].tolist()} and K[1, 0] = {K[1, 0]:g}.{hint}")
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        raise ValueError(f"K: expected positive focal lengths, got fx={K[0, 0]:g}, fy={K[1, 1]:g}")
    cx, cy = K[0, 2], K[1, 2]
    if not (0 <= cx < width and 0 <= cy < height):
        raise ValueError(f"K: principal point ({cx:.1f}, {cy:.1f}) lies outside the {width}x{height} depth "
                         "image; depth and K are of mismatched sizes")
    warnings = []
    if K[0, 1] != 0:
        warnings.append(f"K has skew {K[0, 1]:g}, which the pinhole model ignores")
    if abs(cx - (width - 1) / 2) > OFF_CENTRE_FRACTION * width or abs(cy - (height - 1) / 2) > (
            OFF_CENTRE_FRACTION * height):
        warnings.append(f"K's principal point ({cx:.1f}, {cy:.1f}) is far from the centre of the {width}x{height} "
                        f"depth image: is K for a {2 * cx + 1:.0f}x{2 * cy + 1:.0f} image? Scale fx, fy, cx, cy by "
                        "the resolution ratio if so (a cropped image may be off-centre on purpose)")
    return K, "; ".join(warnings) or None


def depth_in_metres(depth: np.ndarray, unit: float, z_range: tuple[float, float]) -> tuple[np.ndarray, str | None]:
    """A depth image as float32 metres: float input is metres, integer input counts of ``unit`` metres.

    Raises for booleans and other non-numeric dtypes, and for float depth that is obviously millimetres.
    Returns ``(depth_m, warning)``: the warning names a ``depth_unit`` that would put the image inside
    ``z_range`` when the given unit puts (almost) none of it there.
    """
    depth = np.asarray(depth)
    if depth.dtype == np.bool_:
        raise ValueError("depth: expected float metres or integer counts of depth_unit, got a boolean mask")
    if np.issubdtype(depth.dtype, np.integer) and depth.dtype.itemsize == 1:
        raise ValueError(f"depth: expected float metres or 16/32-bit integer counts of depth_unit, got {depth.dtype} "
                         "(8-bit images are normalised pictures of depth, not measurements; pass the camera's "
                         "16-bit image or float metres)")
    if np.issubdtype(depth.dtype, np.integer):
        metres = depth.astype(np.float32) * np.float32(unit)
        return metres, negative_warning(metres) or unit_warning(metres, unit, z_range)
    if not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth: expected float metres or integer counts of depth_unit, got dtype {depth.dtype}")
    metres = depth.astype(np.float32, copy=False)
    valid = np.isfinite(metres) & (metres > 0)
    if not valid.any():
        return metres, negative_warning(metres)
    # the median only when over half the valid pixels are implausibly far: the common case stays cheap
    if 2 * np.count_nonzero(valid & (metres > MAX_PLAUSIBLE_MEDIAN_M)) > np.count_nonzero(valid):
        median = float(np.median(metres[valid]))
        if z_range[0] < median / 1000 <= z_range[1]:
            raise ValueError(f"depth: float depth must be metres, but its median valid value is {median:.1f} "
                             f"(that is {median / 1000:.3f} m if millimetres, {median / 100:.2f} m if centimetres); "
                             "divide it by 1000 (or 100), or pass the integer image with DetectorConfig.depth_unit")
    return metres, None


def negative_warning(metres: np.ndarray) -> str | None:
    """A hint when a frame has no positive depth but negative values: depth along -z (an OpenGL camera)."""
    negative = np.count_nonzero(np.isfinite(metres) & (metres < 0))
    if negative == 0 or np.count_nonzero(metres > 0) > 0:
        return None
    # no counts in the text: the detector warns each distinct message once, and a convention repeats every frame
    return ("depth: no pixel of a frame is positive but some are negative, so it has no points; depth is the "
            "distance along the camera's +z axis (looking into the scene): negate an OpenGL-style "
            "-z depth buffer before pushing it")


def unit_warning(metres: np.ndarray, unit: float, z_range: tuple[float, float]) -> str | None:
    """A hint naming a better ``depth_unit`` when under half the valid pixels fall in ``z_range`` but 90 % would
    under another power of ten (a 0.1 mm image read as millimetres lands 10x too far, beyond z_range). Only a
    hint: integer depth carries no unit, and a scene 10x nearer would look the same."""
    valid = metres[metres > 0]
    if len(valid) == 0:
        return None
    lo, hi = z_range
    inside = np.count_nonzero((valid > lo) & (valid <= hi)) / len(valid)
    if inside >= 0.5:
        return None
    for power in (-1, 1, -2, 2, -3, 3):
        scaled = valid * 10.0**power
        fits = np.count_nonzero((scaled > lo) & (scaled <= hi)) / len(valid)
        if fits >= 0.9:
            return (f"depth_unit {unit:g} m per count puts only {100 * inside:.0f}% of the depth image inside "
                    f"z_range {tuple(z_range)}; depth_unit {unit * 10.0**power:g} would put {100 * fits:.0f}% there. "
                    "If that is the camera's unit, set DetectorConfig.depth_unit (tsgrasp demo: --detector.depth-unit; "
                    "a recorded clip: fix its depth_unit or pass tsgrasp stream --depth-unit)")
    return None


def range_warning(points: np.ndarray, trained: Sequence[float] | None, model: str) -> str | None:
    """A warning when the median range of a frame's camera-frame points ``(P, 3)`` lies outside the span of
    median ranges ``trained`` = (lo, hi) metres the model's training frames had (its record's ``views``),
    widened by ``RANGE_SLACK``. Nothing fails: the model still runs, but one trained on views 2 m away is
    not a model of views 0.4 m away (reports/wrist-fingers: the shipped models' AP on wrist views is
    0.02-0.10 against 0.58-0.68 on their own)."""
    if trained is None or len(points) == 0:
        return None
    lo, hi = trained
    # it runs on every push: a strided sample of ~2 000 points gives the median to well under a centimetre
    sample = points[:: max(1, len(points) // 2000)]
    median = float(np.median(np.linalg.norm(sample, axis=1)))
    if lo / RANGE_SLACK <= median <= hi * RANGE_SLACK:
        return None
    return (f"the frame's points lie at a median {median:.2f} m from the camera, outside the {lo:.2f}-{hi:.2f} m "
            f"that {model}'s training views had: expect fewer and worse grasps (a model trained on views at this "
            "range, e.g. `scripts/wrist_fingers.sh` for wrist cameras, fits better)")


def sparse_warning(spacing: float, trained: Sequence[float] | None, model: str) -> str | None:
    """A warning when a frame's :func:`~tsgrasp.geometry.camera.angular_spacing` exceeds the sparsest of the
    model's training frames (``trained`` = (lo, hi) radians, its record's ``views``) by more than
    ``SPARSE_SLACK``: the frame samples the scene more coarsely than anything the model was trained on, and on
    such frames AP falls fast (reports/density: at a quarter of the training density the clean TSGrasp-1 lost
    32-34 % of its AP, TSGrasp-4 18-20 %)."""
    if trained is None or not math.isfinite(spacing) or spacing <= trained[1] * SPARSE_SLACK:
        return None
    return (f"{describe_spacing(spacing, trained, 'sparser', model)}: expect fewer and worse "
            "grasps (more points per frame, e.g. DetectorConfig.max_points_per_frame or a finer depth image, or a "
            "model trained for sparse frames: the shipped *-sparse models, 3 000 points per frame, or tsgrasp train "
            "--points-per-frame)")


def dense_warning(spacing: float, trained: Sequence[float] | None, model: str) -> str | None:
    """A warning when a frame's spacing is below the densest of the model's training frames (``trained`` = (lo,
    hi) radians) by more than ``SPARSE_SLACK``: a model trained on sparse frames does worse on dense ones too
    (reports/density: the *-sparse TSGrasp models, trained at 3 000 points per frame, lost 19-26 % of their AP
    at 12 000; the sparse CGN 2 %)."""
    if trained is None or not math.isfinite(spacing) or spacing * SPARSE_SLACK >= trained[0]:
        return None
    return (f"{describe_spacing(spacing, trained, 'denser', model)}; a model can lose AP on "
            "frames much denser than its training ones (the *-sparse TSGrasp nets lost 19-26 % at four times their "
            "training density, reports/density): keep its training density (DetectorConfig.max_points_per_frame, "
            "or stream.run.training_crop_config for a shipped model) or use a model trained at this density")


def describe_spacing(spacing: float, trained: Sequence[float], comparison: str, model: str) -> str:
    """The opening of a density warning: the frame's spacing, ``comparison`` ("sparser" / "denser") than the span
    of the model's training frames."""
    return (f"the frame's points are {spacing * 1e3:.1f} mrad apart (median distance to the 4th nearest point, per "
            f"metre of range), {comparison} than the {trained[0] * 1e3:.1f}-{trained[1] * 1e3:.1f} mrad of {model}'s "
            "training frames")


def check_stamp(stamp: object) -> float:
    """A push's timestamp as a float; a clear error for anything that is not a finite number of seconds."""
    try:
        value = float(stamp)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        value = math.nan
    if isinstance(stamp, str | bytes) or not math.isfinite(value):
        raise ValueError(f"stamp: expected a finite time in seconds (a number), got {stamp!r}")
    return value


def all_far_warning(points: np.ndarray, max_range: float) -> str:
    """Every point of a frame lay beyond ``max_range``: most often depth or points in millimetres."""
    nearest = float(np.linalg.norm(points, axis=1).min())
    return (f"all {len(points)} points of a frame lie beyond max_range {max_range:g} m (nearest at {nearest:.3g} m), "
            "so it has no grasps: are the depth or points in metres? (integer depth: set DetectorConfig.depth_unit)")


def all_outside_warning(world: np.ndarray, box: Sequence[float]) -> str:
    """The workspace crop removed every point of a frame: most often a pose in another frame, inverted, or in mm."""
    lo, hi = world.min(0), world.max(0)
    span = ", ".join(f"{a:.2f}..{b:.2f}" for a, b in zip(lo, hi, strict=True))
    return (f"the workspace {tuple(round(float(v), 3) for v in box)} removed all {len(world)} points of a frame "
            f"(their world x, y, z span {span} m), so it has no grasps: is T_world_cam the camera's pose in the "
            "workspace's frame (camera to world, not its inverse, in metres)? Set DetectorConfig.workspace to "
            "your table's box in that frame, or None")
