"""Procedural object families that look like household objects. Each maker takes a Generator and returns a
watertight mesh in metres, in its own frame; ``objects.fit_to_gripper`` then scales it into the gripper's range.

The family is recorded with every object (``object/family`` in its library file), so a whole family can be
held out of training (``tsgrasp generate --holdout-family NAME``) and results can be split by it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import trimesh


def make_box(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=rng.uniform([0.03, 0.03, 0.03], [0.07, 0.15, 0.2]))


def make_cylinder(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.cylinder(radius=rng.uniform(0.015, 0.035), height=rng.uniform(0.05, 0.2), sections=32)


def make_capsule(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.capsule(height=rng.uniform(0.03, 0.12), radius=rng.uniform(0.015, 0.033))


def make_sphere(rng: np.random.Generator) -> trimesh.Trimesh:
    return trimesh.creation.icosphere(subdivisions=3, radius=rng.uniform(0.02, 0.036))


def make_superquadric(rng: np.random.Generator) -> trimesh.Trimesh:
    """Convex superellipsoid (exponents in (0.3, 1.8]): hull of its parametric surface."""
    a = rng.uniform([0.015, 0.02, 0.02], [0.035, 0.06, 0.09])
    e1, e2 = rng.uniform(0.3, 1.8, size=2)
    eta, omega = np.meshgrid(np.linspace(-np.pi / 2, np.pi / 2, 24), np.linspace(-np.pi, np.pi, 48))

    def spow(x: np.ndarray, e: float) -> np.ndarray:
        return np.sign(x) * np.abs(x) ** e

    pts = np.stack(
        [
            a[0] * spow(np.cos(eta), e1) * spow(np.cos(omega), e2),
            a[1] * spow(np.cos(eta), e1) * spow(np.sin(omega), e2),
            a[2] * spow(np.sin(eta), e1),
        ],
        axis=-1,
    ).reshape(-1, 3)
    return trimesh.convex.convex_hull(pts)


def make_convex_hull(rng: np.random.Generator) -> trimesh.Trimesh:
    pts = rng.normal(size=(rng.integers(8, 30), 3)) * rng.uniform([0.01, 0.02, 0.02], [0.025, 0.05, 0.07])
    return trimesh.convex.convex_hull(pts)


def make_mug(rng: np.random.Generator) -> trimesh.Trimesh:
    r, h = rng.uniform(0.03, 0.045), rng.uniform(0.07, 0.11)
    wall = rng.uniform(0.004, 0.008)
    body = trimesh.creation.cylinder(radius=r, height=h, sections=40)
    cavity = trimesh.creation.cylinder(radius=r - wall, height=h, sections=40).apply_translation([0, 0, wall + 1e-3])
    handle = trimesh.creation.torus(major_radius=h * 0.3, minor_radius=rng.uniform(0.005, 0.008))
    handle.apply_transform(trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0]))
    handle.apply_translation([r + h * 0.18, 0, 0])
    return trimesh.boolean.union([trimesh.boolean.difference([body, cavity]), handle])


def make_bowl(rng: np.random.Generator) -> trimesh.Trimesh:
    r = rng.uniform(0.05, 0.08)
    wall = rng.uniform(0.005, 0.01)
    outer = trimesh.creation.icosphere(subdivisions=3, radius=r)
    inner = trimesh.creation.icosphere(subdivisions=3, radius=r - wall)
    cut = trimesh.creation.box(extents=[3 * r, 3 * r, 2 * r]).apply_translation([0, 0, r * rng.uniform(0.7, 1.0)])
    return trimesh.boolean.difference([outer, inner, cut])


def make_bottle(rng: np.random.Generator) -> trimesh.Trimesh:
    r, h = rng.uniform(0.025, 0.037), rng.uniform(0.1, 0.16)
    neck_r, neck_h = r * rng.uniform(0.35, 0.5), rng.uniform(0.03, 0.05)
    body = trimesh.creation.cylinder(radius=r, height=h, sections=32)
    shoulder = trimesh.creation.cone(radius=r, height=r * 1.2, sections=32).apply_translation([0, 0, h / 2 - 1e-3])
    neck = trimesh.creation.cylinder(radius=neck_r, height=neck_h, sections=24)
    neck.apply_translation([0, 0, h / 2 + r * 0.9 + neck_h / 2 - 0.01])
    return trimesh.boolean.union([body, shoulder, neck])


def make_bracket(rng: np.random.Generator) -> trimesh.Trimesh:
    """L, T or U profile made of boxes, boolean-unioned."""
    t = rng.uniform(0.012, 0.025)
    length, depth = rng.uniform(0.06, 0.15), rng.uniform(0.02, 0.05)
    arm = rng.uniform(0.04, 0.1)
    shape = rng.choice(["L", "T", "U"])
    base = trimesh.creation.box(extents=[length, depth, t])
    parts = [base]
    xs = {"L": [-length / 2 + t / 2], "T": [0.0], "U": [-length / 2 + t / 2, length / 2 - t / 2]}[shape]
    for x in xs:
        parts.append(trimesh.creation.box(extents=[t, depth, arm]).apply_translation([x, 0, arm / 2 - t / 2]))
    return trimesh.boolean.union(parts)


def make_can(rng: np.random.Generator) -> trimesh.Trimesh:
    """A drink or food can: a cylinder whose top is recessed inside a rim and whose bottom is bevelled."""
    r, h = rng.uniform(0.026, 0.042), rng.uniform(0.06, 0.16)
    rim = rng.uniform(0.002, 0.004)
    body = trimesh.creation.cylinder(radius=r, height=h, sections=40)
    recess = trimesh.creation.cylinder(radius=r - rim, height=0.01, sections=40).apply_translation([0, 0, h / 2])
    bevel = trimesh.creation.cone(radius=r, height=2 * r, sections=40)
    bevel.apply_transform(trimesh.transformations.rotation_matrix(np.pi, [1, 0, 0]))
    bevel.apply_translation([0, 0, -h / 2 + 2 * r - 0.006])
    base = trimesh.creation.cylinder(radius=r, height=h - 0.006, sections=40).apply_translation([0, 0, 0.003])
    return trimesh.boolean.difference([trimesh.boolean.union([base, trimesh.boolean.intersection([body, bevel])]),
                                       recess])


def make_tool(rng: np.random.Generator) -> trimesh.Trimesh:
    """A hand tool: a round handle with a hammer head, a screwdriver shaft or a spatula blade at one end."""
    handle_r, handle_len = rng.uniform(0.009, 0.016), rng.uniform(0.08, 0.13)
    handle = trimesh.creation.cylinder(radius=handle_r, height=handle_len, sections=24)
    kind = rng.choice(["hammer", "screwdriver", "spatula"])
    top = handle_len / 2
    if kind == "hammer":
        shaft = trimesh.creation.cylinder(radius=handle_r * 0.7, height=0.05, sections=20)
        shaft.apply_translation([0, 0, top + 0.02])
        head = trimesh.creation.box(extents=[rng.uniform(0.07, 0.11), rng.uniform(0.018, 0.028),
                                             rng.uniform(0.02, 0.03)]).apply_translation([0, 0, top + 0.05])
        parts = [handle, shaft, head]
    elif kind == "screwdriver":
        length = rng.uniform(0.05, 0.1)
        shaft = trimesh.creation.cylinder(radius=rng.uniform(0.002, 0.004), height=length, sections=12)
        parts = [handle, shaft.apply_translation([0, 0, top + length / 2 - 0.002])]
    else:
        blade = trimesh.creation.box(extents=[rng.uniform(0.04, 0.07), rng.uniform(0.003, 0.006),
                                              rng.uniform(0.05, 0.08)])
        parts = [handle, blade.apply_translation([0, 0, top + blade.extents[2] / 2 - 0.003])]
    return trimesh.boolean.union(parts)


def make_plate(rng: np.random.Generator) -> trimesh.Trimesh:
    """A thin flat object (book, board, phone, coaster): a slab or disc 6–20 mm thick."""
    thickness = rng.uniform(0.006, 0.02)
    if rng.random() < 0.5:
        return trimesh.creation.box(extents=[rng.uniform(0.06, 0.16), rng.uniform(0.06, 0.2), thickness])
    return trimesh.creation.cylinder(radius=rng.uniform(0.03, 0.09), height=thickness, sections=40)


def make_blob(rng: np.random.Generator) -> trimesh.Trimesh:
    """An irregular, non-convex lump (stone, fruit, toy): a sphere with smooth random radial bumps and dents."""
    sphere = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
    dirs = sphere.vertices
    radius = np.ones(len(dirs))
    for _ in range(int(rng.integers(4, 9))):  # a few low-frequency lobes, each a bump or a dent
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        radius += rng.uniform(-0.35, 0.35) * np.exp(-(1 - dirs @ axis) / rng.uniform(0.08, 0.3))
    stretch = rng.uniform([0.018, 0.022, 0.03], [0.03, 0.045, 0.07])
    return trimesh.Trimesh(dirs * np.clip(radius, 0.4, None)[:, None] * stretch, sphere.faces, process=True)


FAMILIES: dict[str, Callable[[np.random.Generator], trimesh.Trimesh]] = {
    "bottle": make_bottle,
    "bowl": make_bowl,
    "box": make_box,
    "bracket": make_bracket,
    "capsule": make_capsule,
    "cylinder": make_cylinder,
    "hull": make_convex_hull,
    "mug": make_mug,
    "sphere": make_sphere,
    "superquadric": make_superquadric,
    "can": make_can,
    "tool": make_tool,
    "plate": make_plate,
    "blob": make_blob,
}
"""Family name → maker. Procedural object ``i`` is of family ``i mod len(FAMILIES)`` in this order: the first
ten are alphabetical (the order before the last four were added), so earlier objects keep their family."""


def procedural_family(index: int) -> str:
    """The family of procedural object number ``index``."""
    return list(FAMILIES)[index % len(FAMILIES)]
