"""Synthetic rope captures with ground truth (pure numpy; also runs inside Blender).

A physical rope (XPBD particle chain, :mod:`.rope`) held by a procedural
character (:mod:`.skeleton`, :mod:`.scenarios`) or by the real hand markers of
a Vicon capture (:mod:`.hybrid`), seen through a simulated passive optical
system (:mod:`.corruption`). Entry points:

- ``generate(scenario, seed=0, fps=120.0, seconds=None, units="mm", corruption=None) -> (Session, Truth)``
- ``simulate_scene(scenario, seed=0, fps=120.0, seconds=None) -> (Scene, RopeRun, fps)``: the clean
  take before corruption (metres, Y up), e.g. to corrupt it several ways with ``generate.package``
- ``write_bvh(skeleton_motion, path, units="m")`` for ``truth.skeleton``
- ``Truth.load(path)`` for a saved ``.truth.npz``
- ``random_take.generate_random(seed) -> (Session, Truth)``: a take with everything drawn from the seed
  (rope, frame rate, units, motion, init frame, corruption), for ``bench generalise``
"""

from .bvh import write_bvh
from .corruption import Corruption
from .generate import SCENARIO_NAMES, generate, simulate_scene
from .truth import Truth

__all__ = ["SCENARIO_NAMES", "Corruption", "Truth", "generate", "simulate_scene", "write_bvh"]
