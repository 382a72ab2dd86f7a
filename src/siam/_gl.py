"""Choose MuJoCo's offscreen OpenGL backend before MuJoCo is imported."""

import ctypes
import os


def _loads(library: str) -> bool:
    try:
        ctypes.CDLL(library)
    except OSError:
        return False
    return True


def select_gl_backend() -> str:
    """Set ``MUJOCO_GL`` to ``egl`` when libEGL loads, else ``osmesa``; respect a user's choice.

    Returns:
        The backend name now in ``MUJOCO_GL``.
    """
    if "MUJOCO_GL" not in os.environ:
        if _loads("libEGL.so.1"):
            os.environ["MUJOCO_GL"] = "egl"
        elif _loads("libOSMesa.so.8") or _loads("libOSMesa.so"):
            os.environ["MUJOCO_GL"] = "osmesa"
        else:
            # Left as egl so the renderer's error names the missing library.
            os.environ["MUJOCO_GL"] = "egl"
    if os.environ["MUJOCO_GL"] == "osmesa":
        os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")
    return os.environ["MUJOCO_GL"]
