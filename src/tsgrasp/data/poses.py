"""Resting poses of an object on a plane, from its convex hull (all that contact with a flat table sees).

Each hull triangle is a way the object can land. A triangle is a resting face when the centre of mass
projects inside it; otherwise the object topples across the edge the projection lies beyond, onto the
neighbouring triangle, until it reaches a resting face. A resting face's probability is the solid angle,
seen from the centre of mass, of all triangles that topple onto it (a uniformly random drop direction),
summed over the coplanar triangles of one facet. This is the quasi-static model trimesh implements with a
topple graph and sampling in Python; done as array operations on qhull's hull it costs ~5 ms per object
instead of ~0.4 s (a sphere's or capsule's hull has thousands of triangles), a third of the object stage.
"""

from __future__ import annotations

import numpy as np
import trimesh


def solid_angles(triangles: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Solid angle ``(n,)`` of each triangle ``(n, 3, 3)`` seen from ``origin`` (Van Oosterom–Strackee)."""
    r = triangles - origin
    a, b, c = r[:, 0], r[:, 1], r[:, 2]
    la, lb, lc = (np.linalg.norm(v, axis=1) for v in (a, b, c))
    numer = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    denom = (la * lb * lc + np.einsum("ij,ij->i", a, b) * lc + np.einsum("ij,ij->i", a, c) * lb
             + np.einsum("ij,ij->i", b, c) * la)
    return 2 * np.arctan2(numer, denom)


def solid_hull(points: np.ndarray):
    """scipy's convex hull of ``points`` (triangulated facets, outward plane equations, the facet across from
    each corner); unlike ``trimesh.convex_hull``, whose vertex merging left a few superquadric hulls with open
    edges, qhull's own triangulation is always closed."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        return ConvexHull(np.asarray(points, dtype=np.float64), qhull_options="Qt")
    except QhullError as err:
        raise ValueError(f"expected a solid object (at least 4 vertices not in one plane), qhull failed: "
                         f"{str(err).splitlines()[0]}") from err


def hull_centre_of_mass(triangles: np.ndarray, inside: np.ndarray) -> np.ndarray:
    """Centre of mass ``(3,)`` of the solid convex hull bounded by ``triangles``, from tetrahedra on ``inside``."""
    a, b, c = triangles[:, 0] - inside, triangles[:, 1] - inside, triangles[:, 2] - inside
    volume = np.abs(np.einsum("ij,ij->i", a, np.cross(b, c)))
    centroids = inside + (a + b + c) / 4
    return (volume[:, None] * centroids).sum(0) / volume.sum()


def topple_targets(triangles: np.ndarray, normals: np.ndarray, neighbours: np.ndarray,
                   com: np.ndarray, eps: float = 1e-9) -> np.ndarray:
    """The resting face ``(n,)`` each face ends on (itself when the centre of mass projects inside it);
    ``neighbours[f, i]`` is the face across the edge opposite corner ``i`` of face ``f``."""
    v0, v1, v2 = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    q = com - np.einsum("ij,ij->i", com - v0, normals)[:, None] * normals
    # barycentric coordinates of q: lam[:, i] < 0 means q lies beyond the edge opposite vertex i (the ratio
    # of two signed areas, so a face wound against its normal gives the same coordinates)
    area = np.einsum("ij,ij->i", np.cross(v1 - v0, v2 - v0), normals)
    lam = np.stack([np.einsum("ij,ij->i", np.cross(vb - q, vc - q), normals) / area
                    for vb, vc in ((v1, v2), (v2, v0), (v0, v1))], axis=1)
    worst = lam.argmin(axis=1)
    resting = lam.min(axis=1) >= -eps
    target = np.where(resting, np.arange(len(lam)), neighbours[np.arange(len(lam)), worst])
    for _ in range(int(np.ceil(np.log2(len(target) + 1))) + 2):  # pointer jumping: path length halves
        target = target[target]
    # a numerical cycle (faces toppling onto each other) cannot rest: each of its faces rests where it is
    stuck = target[target] != target
    target[stuck] = np.arange(len(target))[stuck]
    return target


def rest_on_plane(normal: np.ndarray, vertices: np.ndarray, com: np.ndarray) -> np.ndarray:
    """``T (4, 4)`` turning outward ``normal`` to -z, the lowest vertex onto z = 0, the centre of mass over xy 0."""
    R = trimesh.geometry.align_vectors(normal, [0.0, 0.0, -1.0])[:3, :3]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [-(R @ com)[0], -(R @ com)[1], -(vertices @ R.T)[:, 2].min()]
    return T


def compute_stable_poses(mesh: trimesh.Trimesh, min_prob: float = 0.005) -> tuple[np.ndarray, np.ndarray]:
    """Resting poses ``T_table_obj (S, 4, 4)`` of ``mesh`` on z = 0 and their probabilities ``(S,)``, most
    likely first; poses below ``min_prob`` are dropped (the most likely one is always kept)."""
    hull = solid_hull(mesh.vertices)
    triangles = hull.points[hull.simplices]
    normals = hull.equations[:, :3]
    com = hull_centre_of_mass(triangles, hull.points[hull.vertices].mean(axis=0))
    target = topple_targets(triangles, normals, hull.neighbors, com)
    weight = np.bincount(target, weights=solid_angles(triangles, com), minlength=len(triangles))
    sinks = np.flatnonzero(weight > 0)
    # coplanar resting triangles (one facet, the projection on their shared edge) are one pose
    _, first, group = np.unique(np.round(normals[sinks], 6), axis=0, return_index=True, return_inverse=True)
    probs = np.bincount(group.ravel(), weights=weight[sinks])
    probs /= probs.sum()
    first = sinks[first]
    order = np.argsort(-probs, kind="stable")
    keep = order[probs[order] > min_prob] if (probs > min_prob).any() else order[:1]
    poses = np.stack([rest_on_plane(normals[first[g]], hull.points[hull.vertices], com) for g in keep])
    return poses, probs[keep] / probs[keep].sum()
