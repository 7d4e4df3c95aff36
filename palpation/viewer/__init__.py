"""The clinician's view: the skin in 3D, the stylus point, its proxy and the force, live.

Modules: :mod:`.mesh` and :mod:`.camera` are numpy only; :mod:`.gl_scene` draws them with
OpenGL 3.3 core through pyglet; :mod:`.app` is the pyglet window (events, HUD, mouse stylus);
:mod:`.offscreen` renders frames without a display (pyglet headless / EGL) for tests and
``palpate view --screenshot``; :mod:`.sources` supplies the state each frame shows (the live
servo process, or a recorded trace replayed).

pyglet is imported only by :func:`import_pyglet`, never when this package is imported, so the
``palpate`` command starts fast and works without a display.
"""

from __future__ import annotations

import os
from types import ModuleType

__all__ = ["import_pyglet", "ViewerUnavailable"]


class ViewerUnavailable(OSError):
    """No OpenGL context could be made (no display and no EGL, or pyglet missing)."""


def import_pyglet(headless: bool | None = None) -> ModuleType:
    """Import pyglet, choosing headless (EGL, offscreen) or windowed mode on first import.

    ``headless=None`` picks headless when there is no ``DISPLAY``/``WAYLAND_DISPLAY``.  The
    mode is fixed by the first import in a process (pyglet's rule), so a later call with a
    different wish gets the mode already chosen.
    """
    import sys

    if "pyglet.window" not in sys.modules:
        try:
            import pyglet
        except ImportError as exc:  # pragma: no cover - pyglet is a dependency
            raise ViewerUnavailable(f"the viewer needs pyglet: {exc}") from exc
        if headless is None:
            headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
        pyglet.options["headless"] = bool(headless)
        pyglet.options["shadow_window"] = False
        pyglet.options["vsync"] = False
        pyglet.options["debug_gl"] = False
    import pyglet
    import pyglet.gl  # noqa: F401
    import pyglet.window  # noqa: F401

    return pyglet


def is_headless() -> bool:
    """Whether pyglet was imported in headless mode (``False`` before any import)."""
    import sys

    pyglet = sys.modules.get("pyglet")
    return bool(pyglet is not None and pyglet.options["headless"])
