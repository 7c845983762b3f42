"""read_rs.sim: the read-sim benchmark's scenes, renderer, experts and execution rules.

``Scene(task, seed, resolution)`` samples a scene; ``render()`` gives its RGB-D image and
camera, ``demonstrate()`` the scripted expert's motion, ``execute(motion)`` the
``Outcome`` of running any planner's motion with the benchmark's rules.
"""

from ._read_rs import sim as _sim

Scene = _sim.Scene
Outcome = _sim.Outcome
tasks = _sim.tasks
FAR_DEPTH = _sim.FAR_DEPTH
NEAR_DEPTH = _sim.NEAR_DEPTH
HORIZON = _sim.HORIZON

__all__ = ["FAR_DEPTH", "HORIZON", "NEAR_DEPTH", "Outcome", "Scene", "tasks"]
