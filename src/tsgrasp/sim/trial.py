"""One grasp trial in MuJoCo, and many of them over worker processes.

A trial (``SimConfig`` holds every constant):

1. the open hand is checked at the grasp pose against the table and at the start pose — 5–10 cm back along
   the approach axis, drawn from the seed — against everything; either in collision fails the trial
   without simulating (``table_collision``, ``start_collision``);
2. the objects settle, the hand moves in along the approach to the grasp pose, the fingers close with a
   bounded force, the hand lifts 0.2 m and shakes along world x, then y;
3. success = an object touches both fingers, no longer touches the table and was lifted (``held``);
   otherwise ``missed`` (the fingers closed on nothing) or ``dropped`` (something was lifted, then lost).

Each trial starts from the scene's initial state (``mj_resetData``), so trials never see each other's
pushed objects; results depend only on the scene, the grasp and ``(seed, index)``.
"""

from __future__ import annotations

import multiprocessing as mp
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .world import HAND_GEOMS, TABLE_NAME, SimConfig, SimObject, quat_wxyz, scene_xml

OUTCOMES = ("held", "missed", "dropped", "start_collision", "table_collision")


@dataclass(frozen=True)
class TrialResult:
    """What happened to one grasp."""

    success: bool
    outcome: str
    """One of ``OUTCOMES``."""
    held_object: int
    """Index of the object held at the end, -1 if none."""
    opening: float
    """Finger opening at the end, metres."""


def translate_z(T: np.ndarray, dz: float) -> np.ndarray:
    """``T`` moved by ``dz`` along its own z (approach) axis."""
    out = T.copy()
    out[:3, 3] += dz * T[:3, 2]
    return out


class GraspSimulator:
    """A compiled scene; ``trial`` runs one grasp from the scene's initial state."""

    def __init__(self, objects: list[SimObject], cfg: SimConfig = SimConfig()) -> None:
        import mujoco

        self.mj, self.cfg, self.n_objects = mujoco, cfg, len(objects)
        self.model = mujoco.MjModel.from_xml_string(scene_xml(objects, cfg))
        self.data = mujoco.MjData(self.model)
        m = self.model
        name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
        self.hand_geoms = np.array([name(mujoco.mjtObj.mjOBJ_GEOM, g) for g in HAND_GEOMS])
        self.finger_geoms = self.hand_geoms[1:]
        self.table_geom = name(mujoco.mjtObj.mjOBJ_GEOM, TABLE_NAME)
        self.hand_qpos = m.jnt_qposadr[name(mujoco.mjtObj.mjOBJ_JOINT, "hand")]
        self.finger_qpos = [m.jnt_qposadr[name(mujoco.mjtObj.mjOBJ_JOINT, s)] for s in ("left", "right")]
        self.object_bodies = np.array([name(mujoco.mjtObj.mjOBJ_BODY, f"obj{i}") for i in range(len(objects))])
        # geom -> object index (-1 for table and hand)
        self.geom_object = np.full(m.ngeom, -1)
        for i, b in enumerate(self.object_bodies):
            self.geom_object[m.geom_bodyid == b] = i

    # -- state helpers ---------------------------------------------------------------------------------

    def place_hand(self, T_world_hand: np.ndarray, half_opening: float) -> None:
        d, a = self.data, self.hand_qpos
        d.qpos[a : a + 3] = T_world_hand[:3, 3]
        d.qpos[a + 3 : a + 7] = quat_wxyz(T_world_hand[:3, :3])
        d.qvel[:] = 0
        for adr in self.finger_qpos:
            d.qpos[adr] = half_opening
        d.ctrl[:] = half_opening
        self.move_target(T_world_hand)
        self.mj.mj_forward(self.model, d)

    def move_target(self, T_world_hand: np.ndarray) -> None:
        self.data.mocap_pos[0] = T_world_hand[:3, 3]
        self.data.mocap_quat[0] = quat_wxyz(T_world_hand[:3, :3])

    def contacts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        c = self.data.contact
        n = self.data.ncon
        return np.asarray(c.geom1[:n]), np.asarray(c.geom2[:n]), np.asarray(c.dist[:n])

    def hand_penetrates(self, others: np.ndarray | None) -> bool:
        """Whether a hand geom is deeper than ``start_penetration`` into one of ``others`` (None: anything)."""
        g1, g2, dist = self.contacts()
        deep = dist < -self.cfg.start_penetration
        hand1, hand2 = np.isin(g1, self.hand_geoms), np.isin(g2, self.hand_geoms)
        pair = hand1 ^ hand2
        if others is not None:
            other = np.where(hand1, g2, g1)
            pair &= np.isin(other, others)
        return bool((deep & pair).any())

    def step(self, seconds: float) -> None:
        self.mj.mj_step(self.model, self.data, nstep=max(1, round(seconds / self.cfg.timestep)))

    def move_along(self, path: np.ndarray, seconds: float, dt: float = 0.01) -> None:
        """Drive the mocap target along ``path(s) -> (4, 4)`` for s in [0, 1] over ``seconds``."""
        n = max(1, round(seconds / dt))
        for k in range(1, n + 1):
            self.move_target(path(k / n))
            self.step(dt)

    def held_object(self) -> int:
        """The object touching both fingers and not the table, -1 if none."""
        g1, g2, _ = self.contacts()
        touching = {}
        for a, b in ((g1, g2), (g2, g1)):
            for f, o in zip(a, self.geom_object[b], strict=True):
                if o >= 0:
                    touching.setdefault(int(o), set()).add(int(f))
        on_table = set(self.geom_object[g2[g1 == self.table_geom]]) | set(self.geom_object[g1[g2 == self.table_geom]])
        for o, geoms in sorted(touching.items()):
            if set(self.finger_geoms.tolist()) <= geoms and o not in on_table:
                return o
        return -1

    # -- the trial -------------------------------------------------------------------------------------

    def trial(self, T_world_grasp: np.ndarray, opening: float | None = None, seed: int = 0,
              index: int = 0) -> TrialResult:
        """Execute the grasp ``T_world_grasp (4, 4)`` with the fingers opened to ``opening`` (default fully)."""
        cfg, mj = self.cfg, self.mj
        g = cfg.gripper
        half = min(g.max_width if opening is None else float(opening), g.max_width) / 2
        back = float(np.random.default_rng([seed, index]).uniform(*cfg.approach_back))
        mj.mj_resetData(self.model, self.data)
        self.place_hand(T_world_grasp, half)
        if self.hand_penetrates(np.array([self.table_geom])):
            return TrialResult(False, "table_collision", -1, 2 * half)
        T_start = translate_z(T_world_grasp, -back)
        self.place_hand(T_start, half)
        if self.hand_penetrates(None):
            return TrialResult(False, "start_collision", -1, 2 * half)
        self.step(cfg.settle_time)
        self.move_along(lambda s: translate_z(T_world_grasp, -back * (1 - s)), back / cfg.approach_speed)
        self.data.ctrl[:] = 0.0
        self.step(cfg.close_time)

        def lift(s: float) -> np.ndarray:
            T = T_world_grasp.copy()
            T[2, 3] += cfg.lift_height * s
            return T

        self.move_along(lift, cfg.lift_height / cfg.lift_speed)
        lifted_any = self.held_object() >= 0
        top = lift(1.0)
        duration = cfg.shake_cycles / cfg.shake_frequency
        for axis in (0, 1):
            def shake(s: float, axis: int = axis) -> np.ndarray:
                T = top.copy()
                T[axis, 3] += cfg.shake_amplitude * np.sin(2 * np.pi * cfg.shake_cycles * s)
                return T

            if cfg.shake_cycles:
                self.move_along(shake, duration)
        self.step(0.1)  # let the hand come to rest at the top before judging
        held = self.held_object()
        opening_now = float(sum(self.data.qpos[a] for a in self.finger_qpos))
        if held >= 0:
            z = self.data.xpos[self.object_bodies[held], 2]
            z0 = self.model.body_pos[self.object_bodies[held], 2]
            if z - z0 < cfg.lift_height / 2:
                held = -1
        if held >= 0:
            return TrialResult(True, "held", held, opening_now)
        return TrialResult(False, "dropped" if lifted_any else "missed", -1, opening_now)

    def object_poses(self) -> np.ndarray:
        """World poses ``(K, 4, 4)`` of the objects in the current state."""
        out = np.tile(np.eye(4), (self.n_objects, 1, 1))
        out[:, :3, :3] = self.data.xmat[self.object_bodies].reshape(-1, 3, 3)
        out[:, :3, 3] = self.data.xpos[self.object_bodies]
        return out


# -- many trials over processes -------------------------------------------------------------------------


@dataclass
class TrialJob:
    """Grasps ``(M, 4, 4)`` to try in one scene; trial ``k`` is seeded by ``(seed, first_index + k)``."""

    objects: list[SimObject]
    grasps: np.ndarray
    openings: np.ndarray | None = None  # (M,) metres; None opens fully
    seed: int = 0
    first_index: int = 0


def run_job(job: TrialJob, cfg: SimConfig = SimConfig()) -> list[TrialResult]:
    sim = GraspSimulator(job.objects, cfg)
    return [
        sim.trial(T, None if job.openings is None else float(job.openings[k]), job.seed, job.first_index + k)
        for k, T in enumerate(job.grasps)
    ]


def _run_job_star(args: tuple[TrialJob, SimConfig]) -> list[TrialResult]:
    return run_job(*args)


def iter_jobs(jobs: list[TrialJob], cfg: SimConfig = SimConfig(), workers: int = 1) -> Iterator[list[TrialResult]]:
    """Results of every job, in job order; ``workers > 1`` uses that many spawned processes (MuJoCo runs
    one model per process). The results are identical for any worker count."""
    if workers <= 1 or len(jobs) <= 1:
        for job in jobs:
            yield run_job(job, cfg)
        return
    with mp.get_context("spawn").Pool(min(workers, len(jobs))) as pool:
        yield from pool.imap(_run_job_star, [(j, cfg) for j in jobs])


def run_jobs(jobs: list[TrialJob], cfg: SimConfig = SimConfig(), workers: int = 1,
             progress: Callable[[int, int], None] | None = None) -> list[list[TrialResult]]:
    """All results of ``iter_jobs`` as a list; ``progress(done, total)`` is called after each job."""
    out: list[list[TrialResult]] = []
    for res in iter_jobs(jobs, cfg, workers):
        out.append(res)
        if progress:
            progress(len(out), len(jobs))
    return out
