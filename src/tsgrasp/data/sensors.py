"""Depth-sensor models applied to clean rendered depth: a structured-light camera and an underwater stereo rig.

Both take noise-free depth ``(H, W)`` in metres (0 = no return) and a Generator, and return corrupted depth in
the same format, so they serve the sensor-consistency evaluation (paper Table I) and training augmentation.

- ``StructuredLightSensor`` (RealSense-like): axial noise growing with z², a thin band of dropped pixels at
  depth discontinuities (the projector's shadow), nothing else.
- ``UnderwaterStereoSensor`` (Trisect-like): stereo noise σ = z²·σ_d/(f·B), flying pixels that blend
  foreground and background at edges, edge bleed that dilates near surfaces over far ones, dropout blobs that
  move every frame (turbidity, low texture), per-frame flicker of the depth scale, and a smooth calibration
  warp (a fixed low-order polynomial depth bias across the image).
- ``WristFingersSensor`` (a camera on the gripper, e.g. a D435 on a Franka hand): clean depth, but the two
  fingers hide a fixed region at the bottom of every image. The camera moves, the fingers do not (in the
  image), so the region the newest frame cannot see was seen by the older frames of an approach.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy import ndimage


def depth_edges(depth: np.ndarray, jump: float) -> np.ndarray:
    """Pixels next to a depth discontinuity larger than ``jump`` metres (or to an empty pixel)."""
    d = np.where(depth > 0, depth, np.inf)
    grad = np.zeros(depth.shape, dtype=bool)
    for axis in (0, 1):
        with np.errstate(invalid="ignore"):  # inf - inf between two empty pixels is not an edge
            diff = np.abs(np.diff(d, axis=axis))
        big = ~(diff <= jump)
        pad = [(0, 0), (0, 0)]
        pad[axis] = (0, 1)
        grad |= np.pad(big, pad)
        pad[axis] = (1, 0)
        grad |= np.pad(big, pad)
    return grad & (depth > 0)


@dataclass(frozen=True)
class StructuredLightSensor:
    """A clean active-stereo / structured-light depth camera."""

    noise_at_1m: float = 0.0008
    """Axial noise std at 1 m, metres; it scales with z²."""
    edge_jump: float = 0.02
    """Depth step that counts as an edge, metres."""
    shadow_width: int = 1
    """Pixels dropped beside each edge."""

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = depth.astype(np.float32).copy()
        valid = out > 0
        out[valid] += (rng.normal(size=int(valid.sum())) * self.noise_at_1m * out[valid] ** 2).astype(np.float32)
        shadow = ndimage.binary_dilation(depth_edges(depth, self.edge_jump), iterations=self.shadow_width)
        out[shadow] = 0
        return out


@dataclass(frozen=True)
class UnderwaterStereoSensor:
    """A noisy underwater stereo rig."""

    focal_px: float = 560.0
    """Focal length of the stereo pair, pixels."""
    baseline: float = 0.1
    """Stereo baseline, metres."""
    disparity_noise_px: float = 0.25
    """Disparity noise std, pixels (σ_z = z²·σ_d / (f·B))."""
    edge_jump: float = 0.02
    """Depth step that counts as an edge, metres."""
    flying_fraction: float = 0.6
    """Share of edge pixels that take a depth between foreground and background."""
    bleed_px: int = 2
    """Near surfaces bleed this many pixels over far ones (stereo matching windows)."""
    blobs_per_frame: float = 6.0
    """Mean number of dropout blobs per frame (Poisson)."""
    blob_radius_px: tuple[float, float] = (3.0, 12.0)
    """Radius range of a dropout blob, pixels."""
    flicker: float = 0.003
    """Std of the per-frame relative depth scale."""
    warp: float = 0.004
    """Peak calibration-warp depth bias at the image corners, metres (fixed per sensor)."""
    warp_seed: int = 7
    """The warp is a property of the rig, not of the frame: fixed by this seed."""

    def noise_std(self, z: np.ndarray) -> np.ndarray:
        return z**2 * self.disparity_noise_px / (self.focal_px * self.baseline)

    def warp_field(self, shape: tuple[int, int]) -> np.ndarray:
        h, w = shape
        v, u = np.mgrid[0:h, 0:w]
        x, y = 2 * u / max(w - 1, 1) - 1, 2 * v / max(h - 1, 1) - 1
        c = np.random.default_rng(self.warp_seed).uniform(-1, 1, size=5)
        field = c[0] * x + c[1] * y + c[2] * x * y + c[3] * x**2 + c[4] * y**2
        return (self.warp * field / max(np.abs(field).max(), 1e-9)).astype(np.float32)

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        d = depth.astype(np.float32)
        valid = d > 0
        # edge bleed: a grey dilation of "nearness" spreads near depths over far neighbours
        near = np.where(valid, -d, -np.inf)
        bled = -ndimage.grey_dilation(near, size=2 * self.bleed_px + 1)
        out = np.where(np.isfinite(bled) & (bled < d - self.edge_jump) | ~valid & np.isfinite(bled), bled, d)
        out = np.where(np.isfinite(out), out, 0).astype(np.float32)
        # flying pixels: edge pixels take a random mix of the local min and max depth
        edges = depth_edges(out, self.edge_jump) & (rng.random(out.shape) < self.flying_fraction)
        lo = -ndimage.grey_dilation(np.where(out > 0, -out, -np.inf), size=3)
        hi = ndimage.grey_dilation(np.where(out > 0, out, -np.inf), size=3)
        mix = rng.random(out.shape).astype(np.float32)
        with np.errstate(invalid="ignore"):
            blend = lo + mix * (hi - lo)
        out = np.where(edges & np.isfinite(lo) & np.isfinite(hi), blend, out).astype(np.float32)
        ok = out > 0
        out[ok] += (rng.normal(size=int(ok.sum())) * self.noise_std(out[ok])).astype(np.float32)
        out[ok] *= np.float32(1 + rng.normal(0, self.flicker))
        out[ok] += self.warp_field(out.shape)[ok]
        out[self.blob_mask(out.shape, rng)] = 0
        out[out < 0] = 0
        return out

    def blob_mask(self, shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
        h, w = shape
        v, u = np.mgrid[0:h, 0:w]
        mask = np.zeros(shape, dtype=bool)
        for _ in range(rng.poisson(self.blobs_per_frame)):
            cu, cv = rng.uniform(0, w), rng.uniform(0, h)
            ru, rv = rng.uniform(*self.blob_radius_px, size=2)
            mask |= ((u - cu) / ru) ** 2 + ((v - cv) / rv) ** 2 <= 1
        return mask


@dataclass(frozen=True)
class WristFingersSensor:
    """Clean depth seen past the gripper's two fingers, which hang into the bottom of every image.

    The fingers sit closer than the camera's minimum range (~0.1 m from a D4xx on a Franka hand, minimum
    range ~0.2 m), so they return no depth: their pixels are empty, not near. Sizes are fractions of the image.
    """

    finger_width: float = 0.14
    """Width of one finger's silhouette, fraction of the image width."""
    finger_height: float = 0.4
    """How far up from the bottom edge a finger reaches, fraction of the image height."""
    gap: float = 0.22
    """Gap between the fingers' inner edges at the bottom (an open gripper), fraction of the image width."""
    taper: float = 0.3
    """A finger narrows by this fraction of its width towards its tip (perspective of a finger pointing
    away from the camera)."""

    def __post_init__(self) -> None:
        for name in ("finger_width", "finger_height", "gap"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be a fraction of the image in [0, 1], got {getattr(self, name)}")
        if 2 * self.finger_width + self.gap > 1:
            raise ValueError(f"two fingers of width {self.finger_width} and a gap of {self.gap} do not fit in "
                             "the image width (2 * finger_width + gap must be <= 1)")
        if not 0 <= self.taper < 1:
            raise ValueError(f"taper must be in [0, 1), got {self.taper}")

    def mask(self, shape: tuple[int, int]) -> np.ndarray:
        """Pixels ``(H, W)`` the fingers hide."""
        h, w = shape
        v, u = np.mgrid[0:h, 0:w]
        up = (h - 1 - v) / max(h - 1, 1)  # 0 at the bottom edge, 1 at the top
        narrow = 1 - self.taper * np.clip(up / max(self.finger_height, 1e-9), 0, 1)
        half = 0.5 * self.finger_width * narrow * w
        out = np.zeros(shape, dtype=bool)
        for side in (-1, 1):
            centre = w / 2 + side * (self.gap / 2 + self.finger_width / 2) * w
            out |= (np.abs(u + 0.5 - centre) <= half) & (up <= self.finger_height)
        return out

    def apply(self, depth: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        out = depth.astype(np.float32).copy()
        out[self.mask(out.shape)] = 0
        return out


SENSORS = {"structured-light": StructuredLightSensor, "underwater-stereo": UnderwaterStereoSensor,
           "wrist-fingers": WristFingersSensor}
SensorName = Literal["none", "structured-light", "underwater-stereo", "wrist-fingers"]
"""What a user can pass as ``--sensor`` (``none``: the stored or rendered depth as it is)."""
NOISE_SENSORS = ("structured-light", "underwater-stereo")
"""The noisy sensors that ``--sensor random`` trains on (the noisy-sensor ablation); an occlusion is a
separate question, chosen by name."""
