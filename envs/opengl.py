"""Choosing MuJoCo's offscreen OpenGL backend, so that nothing but a video needs one.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported,
and an EGL or OSMesa backend whose library is missing fails inside PyOpenGL with an
``AttributeError`` that MuJoCo does not catch: the import itself crashes. So
:func:`choose_backend` runs before ``mujoco`` is imported (``jaxdmp_envs`` calls it
first) and sets ``MUJOCO_GL`` only to a backend whose library loads: the one the user
asked for, else EGL (Mesa's EGL works without a GPU or a display), else OSMesa, else
``disable``. Without any, training runs and only the video is skipped
(:func:`jaxdmp_envs.common.try_render_video` says which packages to install).
"""

from __future__ import annotations

import ctypes
import os

#: The shared libraries that each offscreen backend loads, by soname.
LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"),
             "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")}
#: Debian packages that give MuJoCo an offscreen context without a GPU (EGL, Mesa).
DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"

_unavailable: str | None = None  # why the backend the user asked for was not used


def loads(library: str) -> bool:
    """Whether the dynamic loader can load ``library`` (a soname)."""
    try:
        ctypes.CDLL(library)
    except OSError:
        return False
    return True


def backend_available(backend: str) -> bool:
    """Whether an offscreen backend's library loads; other backends (glfw, glx,
    disable) are not checked and count as available."""
    if backend not in LIBRARIES:
        return True
    return any(loads(lib) for lib in LIBRARIES[backend])


def choose_backend(environ=os.environ) -> str:
    """Set ``MUJOCO_GL`` (in ``environ``) to a backend that can load, and return it.

    A backend the user set is kept when its library loads (or when it is not one of
    :data:`LIBRARIES`); otherwise the first of EGL and OSMesa that loads, else
    ``"disable"``. Must run before ``mujoco`` is imported to take effect.
    """
    global _unavailable
    asked = environ.get("MUJOCO_GL", "").strip().lower()
    if asked and backend_available(asked):
        return asked
    if asked:
        _unavailable = f"MUJOCO_GL={asked} was set, but {LIBRARIES[asked][0]} does not load"
    for backend in LIBRARIES:
        if backend_available(backend):
            environ["MUJOCO_GL"] = backend
            return backend
    environ["MUJOCO_GL"] = "disable"
    _unavailable = _unavailable or "neither libEGL nor libOSMesa loads"
    return "disable"


def missing_message() -> str | None:
    """One line on why there is no offscreen OpenGL, or None when a backend is set."""
    if os.environ.get("MUJOCO_GL", "").lower() not in ("disable", "disabled", "off", "false",
                                                        "0"):
        return None
    why = _unavailable or f"MUJOCO_GL={os.environ.get('MUJOCO_GL')}"
    return f"no offscreen OpenGL ({why}); on Debian or Ubuntu: apt-get install {DEBIAN_PACKAGES}"
