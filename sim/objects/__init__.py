"""Scene objects: each contributes MJCF fragments to the arena, binds to the compiled model and exposes its nodes."""

from .rigid import Cube
from .rope import Rope

__all__ = ["Cube", "Rope"]
