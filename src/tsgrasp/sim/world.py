"""A scene (objects + poses + table) and a free-floating Panda hand as one MuJoCo model.

The hand is a palm box and two finger boxes with the dimensions of ``geometry.PandaGripper`` (so the
simulator's gripper is the one the labels and the collision checks assume). The palm is a free body welded to
a mocap body: a trial moves the mocap target and the weld pulls the hand after it, so the hand is stopped by
what it hits instead of passing through it. Each finger slides on a prismatic joint (``q`` = half the
opening); the two are coupled like the real hand's rack, and closed by position actuators whose force is
clipped to ``SimConfig.grip_force``.

Every constant is a field of ``SimConfig`` with the reason for its value.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..geometry import PandaGripper

TABLE_NAME = "table"
HAND_GEOMS = ("palm", "finger_left", "finger_right")


@dataclass(frozen=True)
class SimConfig:
    """Physics constants and the grasp-trial motion.

    The motion timings are the shortest that changed nothing measured: on 32 scene grasps of 4 stored test
    scenes, settle 0.2 s, close 0.4 s, lift at 0.25 m/s and two shake cycles per axis gave the same outcomes
    as these defaults at 3.9x the cost per trial (653 vs 169 ms in a 10-object scene).
    """

    timestep: float = 0.002
    """Seconds per physics step: 2 ms resolves a 40 N grip on a 50 g finger without jitter; contacts use
    MuJoCo's soft-contact time constant of 4 ms (twice the step, the stable minimum)."""
    friction: float = 0.5
    """Sliding friction of every contact (MuJoCo takes the larger of the two geoms'): rubber finger pads on
    plastic or cardboard are 0.5–1; 0.5 is the conservative end, close to the labels' μ = 0.4 cone."""
    torsional_friction: float = 0.005
    """Torsional friction (m): without it a grasped object spins freely about the closing axis."""
    density: float = 400.0
    """Object density, kg/m³ (solid volume of the mesh): household objects are mostly hollow plastic,
    cardboard or filled containers, 150–1000; 400 gives a 150–600 g object at our sizes."""
    grip_force: float = 40.0
    """Force each finger closes with at most, N: below the Panda hand's 70 N continuous rating."""
    finger_kp: float = 5000.0
    """Finger position gain, N/m: saturates at grip_force once the fingers are 8 mm short of closed."""
    finger_damping: float = 20.0
    """Finger joint damping, N·s/m: closing speed ≈ grip_force / damping = 2 m/s at most, settled in ~50 ms."""
    hand_mass: float = 0.73
    """Hand mass, kg (Franka Hand datasheet)."""
    finger_mass: float = 0.05
    """Effective mass of each finger with its share of the drive, kg. MuJoCo's soft contacts are set in
    acceleration, so a lighter finger sinks deeper into what it squeezes: 15 g (the bare finger) sank 2 mm
    per side at 40 N, 50 g sinks 0.25 mm."""
    weld_timeconst: float = 0.01
    """Time constant of the mocap weld, s: stiff enough to lift 1 kg with millimetres of sag."""
    approach_back: tuple[float, float] = (0.05, 0.10)
    """The hand starts this far back along the approach axis (drawn per trial from the seed), metres."""
    approach_speed: float = 0.2
    """Approach speed along the approach axis, m/s (a careful Cartesian move)."""
    settle_time: float = 0.1
    """Time the objects settle on the table before the hand moves, s (stored poses already rest on it)."""
    close_time: float = 0.3
    """Time given to closing the fingers, s (they close in ~50 ms; the rest lets the grip settle)."""
    lift_height: float = 0.2
    """Lift after closing, metres (straight up in the world)."""
    lift_speed: float = 0.4
    """Lift speed, m/s (0.5 s for the lift)."""
    shake_amplitude: float = 0.02
    """Shake: sinusoidal displacement amplitude along world x, then y, metres."""
    shake_frequency: float = 2.0
    """Shake frequency, Hz: peak acceleration A·(2πf)² ≈ 3.2 m/s² (a third of g) on each axis."""
    shake_cycles: int = 1
    """Shake cycles per axis."""
    start_penetration: float = 0.001
    """A hand geom deeper than this into anything at the start pose (or into the table at the grasp pose)
    rejects the trial without simulating, metres."""
    gripper: PandaGripper = field(default_factory=PandaGripper)
    table_size: tuple[float, float, float] = (1.0, 1.2, 0.6)
    """Table box (x, y, z) with its top at z = 0, as ``data.scenes.SceneConfig``."""

    def __post_init__(self) -> None:
        lo, hi = self.approach_back
        if not 0 < lo <= hi:
            raise ValueError(f"approach_back must be 0 < min <= max, got {self.approach_back}")
        for name in ("timestep", "friction", "density", "grip_force", "finger_kp", "approach_speed",
                     "close_time", "lift_height", "lift_speed", "hand_mass", "finger_mass", "weld_timeconst"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.shake_cycles < 0 or self.shake_amplitude < 0 or self.shake_frequency <= 0:
            raise ValueError("shake_cycles and shake_amplitude must be >= 0 and shake_frequency > 0")


@dataclass
class SimObject:
    """One object of a simulated scene: its convex parts (mesh frame) and world pose."""

    name: str
    parts: list[np.ndarray]  # each (V_k, 3)
    T_world_obj: np.ndarray  # (4, 4)


def quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternion (w, x, y, z) of a rotation matrix, as MuJoCo stores it."""
    import mujoco

    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=np.float64).reshape(9))
    return q


TINY = 1e-12
"""Magnitudes written as 0 in MJCF (a picometre). Why: CoACD's float32 parts hold denormals (1.6e-43 seen),
and MuJoCo 3.x's XML parser rejects such a number ("number is too large in attribute 'vertex'")."""


def fmt(values: np.ndarray) -> str:
    """Numbers for an MJCF attribute: 7 significant digits, magnitudes below :data:`TINY` as 0."""
    a = np.asarray(values, dtype=np.float64).ravel()
    return " ".join(f"{v:.7g}" for v in np.where(np.abs(a) < TINY, 0.0, a))


def pose_attrs(T: np.ndarray) -> str:
    return f'pos="{fmt(T[:3, 3])}" quat="{fmt(quat_wxyz(T[:3, :3]))}"'


def object_xml(i: int, obj: SimObject, cfg: SimConfig) -> tuple[list[str], str]:
    """Mesh assets and the free body of object ``i``."""
    assets = [f'<mesh name="o{i}_{k}" vertex="{fmt(v)}"/>' for k, v in enumerate(obj.parts)]
    # mesh geoms are placed by their own vertices (pos/quat zero), so the body frame is the mesh frame
    geoms = "".join(f'<geom name="o{i}_{k}" type="mesh" mesh="o{i}_{k}" density="{cfg.density}"/>'
                    for k in range(len(obj.parts)))
    body = f'<body name="obj{i}" {pose_attrs(obj.T_world_obj)}><freejoint name="obj{i}"/>{geoms}</body>'
    return assets, body


def hand_xml(cfg: SimConfig) -> str:
    """The palm + two fingers, open at ``max_width``; the body frame is the grasp frame."""
    g = cfg.gripper
    px, py, pz = g.palm_size
    half_len = (g.finger_tip_z - g.finger_base_z) / 2
    zc = g.finger_base_z + half_len
    t, b = g.finger_thickness / 2, g.finger_breadth / 2
    q_max = g.max_width / 2
    fm = cfg.finger_mass
    finger = (
        '<body name="{side}" gravcomp="1"><joint name="{side}" type="slide" axis="{axis} 0 0" '
        f'range="0 {q_max}" damping="{cfg.finger_damping}"/>'
        '<geom name="finger_{side}" type="box" pos="{x} 0 ' + f'{zc}" size="{t} {b} {half_len}" mass="{fm}" '
        f'condim="4"/></body>'
    )
    return (
        f'<body name="hand" pos="0 0 2" gravcomp="1"><freejoint name="hand"/>'
        f'<geom name="palm" type="box" pos="0 0 {pz / 2}" size="{px / 2} {py / 2} {pz / 2}" mass="{cfg.hand_mass}"/>'
        + finger.format(side="left", axis=-1, x=-t)
        + finger.format(side="right", axis=1, x=t)
        + "</body>"
    )


def scene_xml(objects: list[SimObject], cfg: SimConfig = SimConfig()) -> str:
    """MJCF text of the table, the objects and the hand (no external files: meshes are inline vertices)."""
    assets, bodies = [], []
    for i, obj in enumerate(objects):
        a, b = object_xml(i, obj, cfg)
        assets += a
        bodies.append(b)
    sx, sy, sz = cfg.table_size
    q_max = cfg.gripper.max_width / 2
    actuators = "".join(
        f'<position name="{s}" joint="{s}" kp="{cfg.finger_kp}" ctrlrange="0 {q_max}" '
        f'forcerange="{-cfg.grip_force} {cfg.grip_force}"/>' for s in ("left", "right"))
    return (
        '<mujoco model="tsgrasp-trial"><compiler angle="radian" autolimits="true"/>'
        f'<option timestep="{cfg.timestep}" integrator="implicitfast" cone="elliptic" impratio="10"/>'
        f'<default><geom friction="{cfg.friction} {cfg.torsional_friction} 0.0001" solref="0.004 1"/></default>'
        f'<asset>{"".join(assets)}</asset>'
        f'<worldbody><geom name="{TABLE_NAME}" type="box" pos="0 0 {-sz / 2}" size="{sx / 2} {sy / 2} {sz / 2}"/>'
        f'{"".join(bodies)}<body name="hand_target" mocap="true" pos="0 0 2"/>{hand_xml(cfg)}</worldbody>'
        '<equality><weld body1="hand_target" body2="hand" '
        f'solref="{cfg.weld_timeconst} 1"/><joint joint1="left" joint2="right"/></equality>'
        f"<actuator>{actuators}</actuator></mujoco>"
    )
