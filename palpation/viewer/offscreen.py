"""Frames without a display: pyglet headless (EGL, e.g. Mesa llvmpipe) rendering to numpy.

Used by the tests and by ``palpate view --screenshot``.  The window is an invisible EGL
pbuffer; :func:`read_pixels` copies its colour buffer into an (H, W, 3) uint8 array with row
0 at the top (image order).
"""

from __future__ import annotations

import ctypes
from pathlib import Path

import numpy as np

from palpation.viewer import ViewerUnavailable, import_pyglet

__all__ = ["offscreen_window", "read_pixels", "save_png"]


def offscreen_window(width_px: int, height_px: int):
    """An invisible pyglet window with a current GL context (headless where there is no display)."""
    if width_px < 16 or height_px < 16 or width_px > 8192 or height_px > 8192:
        raise ValueError(f"frame size must be 16..8192 pixels a side, got {width_px}x{height_px}")
    pyglet = import_pyglet(headless=True)
    try:
        config = pyglet.gl.Config(double_buffer=False, depth_size=24, major_version=3, minor_version=3)
        window = pyglet.window.Window(width_px, height_px, visible=False, config=config)
    except Exception as exc:  # NoSuchConfigException, NoSuchDisplayException, EGL errors
        raise ViewerUnavailable(f"cannot create an offscreen OpenGL context ({type(exc).__name__}: {exc}); "
                                "the viewer needs OpenGL 3.3 through EGL or a display") from exc
    window.switch_to()
    return window


def read_pixels(width_px: int, height_px: int) -> np.ndarray:
    """The current framebuffer as (H, W, 3) uint8, row 0 at the top."""
    pyglet = import_pyglet()
    gl = pyglet.gl
    gl.glFinish()
    buf = np.empty((height_px, width_px, 4), dtype=np.uint8)
    gl.glPixelStorei(gl.GL_PACK_ALIGNMENT, 1)
    gl.glReadPixels(0, 0, width_px, height_px, gl.GL_RGBA, gl.GL_UNSIGNED_BYTE,
                    buf.ctypes.data_as(ctypes.POINTER(ctypes.c_ubyte)))
    return np.ascontiguousarray(buf[::-1, :, :3])


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an (H, W, 3) uint8 image as PNG, atomically."""
    import cv2

    from depth.fileio import atomic_save_bytes

    ok, data = cv2.imencode(".png", np.ascontiguousarray(image[..., ::-1]))
    if not ok:
        raise OSError(f"could not encode PNG for {path}")
    path = Path(path)
    atomic_save_bytes(path, data.tobytes())
    return path
