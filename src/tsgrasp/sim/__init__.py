"""Physics judge: grasp trials in MuJoCo on the generated scenes (depends only on ``geometry`` and ``data``).

- ``parts``: convex decomposition (CoACD) of concave objects, cached beside each library object;
- ``world``: a scene and a free-floating Panda hand as one MuJoCo model, ``SimConfig``;
- ``trial``: one grasp trial (approach, close, lift, shake) and many over worker processes;
- ``audit``: physics success of a library's positive and negative labels (``tsgrasp audit``).
"""

from .parts import DecompositionConfig, SceneObjects, decompose, object_parts
from .trial import GraspSimulator, TrialJob, TrialResult, iter_jobs, run_jobs
from .world import SimConfig, SimObject, scene_xml

__all__ = [
    "DecompositionConfig",
    "GraspSimulator",
    "SceneObjects",
    "SimConfig",
    "SimObject",
    "TrialJob",
    "TrialResult",
    "decompose",
    "iter_jobs",
    "object_parts",
    "run_jobs",
    "scene_xml",
]
