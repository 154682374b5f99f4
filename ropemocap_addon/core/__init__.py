"""The bpy-free core: formats, session model, tracker, synthesis, benchmarks.

Nothing under this package may import bpy or mathutils; it runs and is tested
in plain Python with numpy only (plus the bundled pure-Python `c3d` wheel).
"""

from .session import ReadError, Session

__all__ = ["ReadError", "Session"]
