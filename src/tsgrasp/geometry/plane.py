"""The support plane (a table top) from one depth frame's points, by RANSAC, with no height given (the
camera pose, where known, only says which way is up).

A plane is ``(4,)`` ``[n_x, n_y, n_z, d]`` with unit ``n``: a point ``x`` lies ``n · x + d`` above it. Planes
fitted here are oriented towards the camera (the origin of the points' frame is above them, ``d > 0``).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class SupportFitConfig:
    """What counts as the support plane of a frame."""

    inlier_distance: float = 0.005
    """A point within this distance of a plane lies on it, metres: clean depth puts 90 % of a table's points
    within 2 mm, and a bin's floor stands 6-12 mm above the table, which a wider band would merge into one
    tilted plane."""
    score_distance: float = 0.002
    """Squared distances are capped here when planes are compared (MSAC): tight enough that a plane tilted
    across two parallel surfaces 6-12 mm apart (a bin's floor and the table) scores worse than either one."""
    min_inlier_fraction: float = 0.2
    """The plane must hold at least this share of the points (a table fills most of a tabletop frame)."""
    max_below_fraction: float = 0.05
    """At most this share of the points may lie on surfaces parallel to the plane (local normals within 30°)
    between ``3 × inlier_distance`` and ``below_reach`` beyond it: what stands on a table is seen above it, so
    an object's top face, with the table visible beyond it, is not taken for the support. Surfaces across the
    plane (the table's own side faces, which a camera at a low elevation sees a lot of) do not count."""
    below_reach: float = 0.3
    """Parallel surfaces further beyond than this do not count against a plane (a floor seen under the
    table: objects are at most a few tens of centimetres tall), metres."""
    probe: int = 512
    """Sample points whose local normals are estimated for that test."""
    max_tilt_deg: float = 20.0
    """Where the world's up direction is known (``fit_support_plane(..., up=)``), only planes within this
    angle of horizontal are candidates: a wall, or a table's side face seen at a low elevation, is not what
    objects stand on."""
    iterations: int = 256
    """Random point triples tried."""
    sample: int = 2048
    """Points the triples are scored on (a fixed-seed subsample; the result is reproducible)."""

    def __post_init__(self) -> None:
        if not (self.inlier_distance > 0 and self.score_distance > 0):
            raise ValueError(f"inlier_distance and score_distance must be > 0 metres, got {self.inlier_distance} "
                             f"and {self.score_distance}")
        for name in ("min_inlier_fraction", "max_below_fraction"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if not 0 < self.max_tilt_deg < 90:
            raise ValueError(f"max_tilt_deg must be in (0, 90) degrees, got {self.max_tilt_deg}")
        if not self.below_reach > 3 * self.inlier_distance:
            raise ValueError(f"below_reach must exceed 3 × inlier_distance, got {self.below_reach}")
        if self.iterations < 1 or self.sample < 3 or self.probe < 3:
            raise ValueError(f"iterations must be >= 1, sample and probe >= 3, got {self.iterations}, {self.sample} "
                             f"and {self.probe}")


def plane_from_height(T_world_cam: np.ndarray, z: float) -> np.ndarray:
    """The world plane ``z = const`` in the camera frame: a camera-frame point's height above it is row 2 of
    ``T_world_cam (4, 4)`` applied to the point, minus ``z``."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    return np.concatenate([T[2, :3], [T[2, 3] - z]])


def plane_to_world(plane: np.ndarray, T_world_cam: np.ndarray) -> np.ndarray:
    """The camera-frame ``plane (4,)`` in the world frame of ``T_world_cam (4, 4)``: a world point's height
    above it is its camera-frame point's height above ``plane``."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    n = T[:3, :3] @ np.asarray(plane[:3], dtype=np.float64)
    return np.concatenate([n, [float(plane[3]) - float(n @ T[:3, 3])]])


def heights(points: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Signed height of ``points (M, 3)`` above each of ``planes (P, 4)``: ``(P, M)``."""
    return planes[:, :3] @ points.T + planes[:, 3:]


def plane_through(triples: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Planes through ``triples (P, 3, 3)`` oriented with the origin above them, and which are well defined
    (three points not on one line): ``(P, 4)``, ``(P,)``."""
    n = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    norm = np.linalg.norm(n, axis=1)
    ok = norm > 1e-9
    n = n / np.where(ok, norm, 1.0)[:, None]
    d = -np.einsum("pi,pi->p", n, triples[:, 0])
    flip = np.where(d < 0, -1.0, 1.0)
    return np.concatenate([n, d[:, None]], axis=1) * flip[:, None], ok


def refit(points: np.ndarray) -> np.ndarray:
    """Least-squares plane through ``points (M, 3)`` (M ≥ 3), oriented with the origin above it."""
    centre = points.mean(axis=0)
    n = np.linalg.svd(points - centre, full_matrices=False)[2][-1]
    d = -float(n @ centre)
    plane = np.concatenate([n, [d]])
    return plane if d >= 0 else -plane


class Probe:
    """Sample points for the test of what lies beyond a plane, with their local unit normals (the least
    principal axis of each point's ``k`` nearest neighbours in ``cloud``), each estimated the first time a
    plane's band beyond it holds the point: the normals only decide whether a point in some band is parallel,
    and a table's band holds few points, so most are never needed (the eager estimate of all 512 was half
    of the fit's time)."""

    def __init__(self, points: np.ndarray, cloud: np.ndarray, k: int = 10):
        self.points, self.cloud, self.k = points, cloud, min(k, len(cloud))
        self._normals = np.zeros_like(points)
        self._known = np.zeros(len(points), dtype=bool)
        self._tree: cKDTree | None = None

    def normals_at(self, cols: np.ndarray) -> np.ndarray:
        """Unit normals of the probe points ``cols (C,)`` (indices): ``(C, 3)``, sign arbitrary."""
        new = cols[~self._known[cols]]
        if len(new):
            if self._tree is None:
                self._tree = cKDTree(self.cloud)
            self._normals[new] = local_normals(self.points[new], self.cloud, self.k, self._tree)
            self._known[new] = True
        return self._normals[cols]

    @property
    def estimated(self) -> int:
        """How many of the probe points' normals have been estimated so far."""
        return int(self._known.sum())


def fit_support_plane(points: np.ndarray, cfg: SupportFitConfig = SupportFitConfig(),
                      up: np.ndarray | None = None) -> np.ndarray | None:
    """The support plane of ``points (N, 3)`` (one frame, camera at the origin), ``(4,)``, or None where no
    plane holds ``min_inlier_fraction`` of the points with at most ``max_below_fraction`` on a parallel
    surface beyond it. ``up (3,)``: the world's up direction in the points' frame, if known (row 2 of the
    rotation of ``T_world_cam`` for a z-up world), which limits the candidates to near-horizontal planes."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must be (N, 3), got {points.shape}")
    points = points[np.isfinite(points).all(axis=1)]
    if len(points) < 3:
        return None
    rng = np.random.default_rng(0)
    # drawn with replacement: a permutation of every point costs more than the rest of the fit
    sample = points[rng.integers(0, len(points), cfg.sample)] if len(points) > cfg.sample else points
    planes, ok = plane_through(sample[rng.integers(0, len(sample), (cfg.iterations, 3))])
    if up is not None:
        up = np.asarray(up, dtype=np.float64)
        if up.shape != (3,) or not np.linalg.norm(up) > 1e-9:
            raise ValueError(f"up must be a non-zero (3,) direction, got {up!r}")
        up = up / np.linalg.norm(up)
        ok &= np.abs(planes[:, :3] @ up) > np.cos(np.radians(cfg.max_tilt_deg))
    probe = Probe(sample[: cfg.probe], sample)
    best = best_plane(sample, planes[ok], probe, cfg)
    if best is None:
        return None
    plane, (fits, cost) = best, score(sample, best[None], probe, cfg)
    for _ in range(2):
        # least squares on the points within the scoring band only: a wider band reaches a parallel surface
        # nearby (a bin's floor) and tilts the plane towards it; kept only where it fits better
        near = sample[np.abs(heights(sample, plane[None])[0]) < cfg.score_distance]
        if len(near) < 3:
            break
        candidate = refit(near)
        c_fits, c_cost = score(sample, candidate[None], probe, cfg)
        if c_cost[0] > cost[0]:
            break
        plane, fits, cost = candidate, c_fits, c_cost
    return plane if fits[0] else None


def score(sample: np.ndarray, planes: np.ndarray, probe: Probe, cfg: SupportFitConfig) -> tuple[np.ndarray, np.ndarray]:
    """For each of ``planes (P, 4)``: whether it qualifies as the support (enough of ``sample (M, 3)`` on it,
    few probe points on a parallel surface within reach beyond it) and how badly it fits the sample (squared
    distances capped at ``score_distance``, summed: MSAC). ``(P,)`` each."""
    holds, cost = fit_terms(sample, planes, cfg)
    return holds & (below_fraction(planes, probe, cfg) <= cfg.max_below_fraction), cost


def fit_terms(sample: np.ndarray, planes: np.ndarray, cfg: SupportFitConfig) -> tuple[np.ndarray, np.ndarray]:
    """Whether each of ``planes (P, 4)`` holds ``min_inlier_fraction`` of ``sample (M, 3)``, and its MSAC cost:
    ``(P,)`` each; float32 heights, as millimetres are all that is compared."""
    h = heights(sample.astype(np.float32), planes.astype(np.float32))
    inliers = (np.abs(h) < cfg.inlier_distance).mean(axis=1)
    cost = np.minimum(h * h, np.float32(cfg.score_distance**2)).sum(axis=1, dtype=np.float64)
    return inliers >= cfg.min_inlier_fraction, cost


def below_fraction(planes: np.ndarray, probe: Probe, cfg: SupportFitConfig) -> np.ndarray:
    """Share of the probe points on a surface parallel to each of ``planes (P, 4)`` (local normal within 30°)
    between ``3 × inlier_distance`` and ``below_reach`` beyond it: ``(P,)``."""
    hp = heights(probe.points, planes)
    band = (hp < -3 * cfg.inlier_distance) & (hp > -cfg.below_reach)
    cols = np.flatnonzero(band.any(axis=0))
    parallel = np.abs(planes[:, :3] @ probe.normals_at(cols).T) > np.cos(np.radians(30.0))
    return (band[:, cols] & parallel).sum(axis=1) / len(probe.points)


def local_normals(points: np.ndarray, cloud: np.ndarray, k: int = 10, tree: cKDTree | None = None) -> np.ndarray:
    """Unit normal at each of ``points (M, 3)``: the least principal axis of its ``k`` nearest neighbours in
    ``cloud (N, 3)`` (sign arbitrary); ``tree``: a ``cKDTree`` of ``cloud`` already built."""
    _, nb = (tree if tree is not None else cKDTree(cloud)).query(points, k=min(k, len(cloud)))
    nb = nb.reshape(len(points), -1)  # k = 1 returns one index per point, not a row
    local = cloud[nb] - cloud[nb].mean(axis=1, keepdims=True)
    return np.linalg.eigh(np.einsum("mki,mkj->mij", local, local))[1][:, :, 0]


def best_plane(sample: np.ndarray, planes: np.ndarray, probe: Probe, cfg: SupportFitConfig) -> np.ndarray | None:
    """The qualifying plane among ``planes (P, 4)`` that fits ``sample (M, 3)`` best, or None. The fit is
    scored by squared distance capped at ``score_distance`` (MSAC), not by counting inliers: a plane tilted
    across a table and a bin's floor beside it can hold as many points in its band as either surface, but
    few of them lie on it."""
    if not len(planes):
        return None
    holds, cost = fit_terms(sample, planes, cfg)
    if not holds.any():
        return report_no_plane(len(planes), cfg)
    # the cheapest plane that holds enough points is the answer unless too much lies beyond it; testing it
    # alone first leaves most probe normals unestimated (Probe)
    first = int(np.where(holds, cost, np.inf).argmin())
    if below_fraction(planes[first : first + 1], probe, cfg)[0] <= cfg.max_below_fraction:
        return planes[first]
    ok = holds & (below_fraction(planes, probe, cfg) <= cfg.max_below_fraction)
    if not ok.any():
        return report_no_plane(len(planes), cfg)
    return planes[int(np.where(ok, cost, np.inf).argmin())]


def report_no_plane(n: int, cfg: SupportFitConfig) -> None:
    """Log (debug) that none of ``n`` candidate planes qualified; returns None, the fit's answer then."""
    logger.debug("no support plane: none of %d planes holds %.0f %% of the points with at most %.0f %% below",
                 n, 100 * cfg.min_inlier_fraction, 100 * cfg.max_below_fraction)
