"""MuJoCo's offscreen OpenGL, chosen when a video is rendered, never at import.

MuJoCo picks its OpenGL backend from ``MUJOCO_GL`` when ``mujoco`` is first imported
(GLFW when it is unset, which needs a display), and an EGL or OSMesa backend whose
library is missing fails inside PyOpenGL with an ``AttributeError`` that MuJoCo does
not catch: the import itself crashes. This module leaves ``MUJOCO_GL`` as it finds it:

- :func:`import_mujoco` imports ``mujoco`` (``jaxdmp_envs`` does so first). Where the
  user's ``MUJOCO_GL`` names a backend whose library does not load, it imports MuJoCo
  with its rendering off and then puts ``MUJOCO_GL`` back as it was, so that the
  import does not crash and only the video is skipped.
- :func:`context_class` picks, at render time, the context to render with: MuJoCo's
  for a backend the user set, else EGL (Mesa's EGL works without a GPU or a display),
  else OSMesa, each where its library loads. PyOpenGL reads ``PYOPENGL_PLATFORM`` when
  MuJoCo's EGL or OSMesa module is first imported; that variable, too, is put back as
  it was afterwards.

Without any backend, training runs and only the video is skipped
(:func:`jaxdmp_envs.common.try_render_video` says which packages to install).
"""

from __future__ import annotations

import contextlib
import ctypes
import importlib
import os

#: The shared libraries that each offscreen backend loads, by soname.
LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"),
             "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")}
#: Debian packages that give MuJoCo an offscreen context without a GPU (EGL, Mesa).
DEBIAN_PACKAGES = "libegl1 libegl-mesa0 libgl1-mesa-dri"
OFF = ("disable", "disabled", "off", "false", "0")

_unavailable: list[str] = []  # why the backend the user asked for could not be imported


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


def asked(environ=os.environ) -> str:
    """The backend the user set in ``MUJOCO_GL`` ("" for none)."""
    return environ.get("MUJOCO_GL", "").strip().lower()


@contextlib.contextmanager
def environment(**values: str):
    """Set these environment variables inside the block, and put each back as it was
    (set or unset) after it."""
    before = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in before.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def import_mujoco():
    """``import mujoco``, which cannot crash on a backend the user set whose library
    does not load (MuJoCo is then imported with rendering off; ``MUJOCO_GL`` is left as
    the user set it). Returns the module."""
    import sys

    if "mujoco" in sys.modules:
        return sys.modules["mujoco"]
    backend = asked()
    if backend and not backend_available(backend):
        _unavailable.append(f"MUJOCO_GL={backend} is set, but {LIBRARIES[backend][0]} "
                            "does not load")
        with environment(MUJOCO_GL="disable"):
            return importlib.import_module("mujoco")
    return importlib.import_module("mujoco")


def context_class() -> tuple[type | None, str | None]:
    """(the GL context class to render with, None) or (None, why there is none).

    With ``MUJOCO_GL`` set, MuJoCo's own choice (``mujoco.gl_context.GLContext``);
    without, the first of EGL and OSMesa whose library loads."""
    import_mujoco()
    from mujoco.rendering.classic import gl_context

    backend = asked()
    if _unavailable:
        return None, _unavailable[0]
    if backend in OFF:
        return None, f"MUJOCO_GL={backend}"
    if backend:
        return getattr(gl_context, "GLContext", None), None
    for name in LIBRARIES:
        if backend_available(name):
            with environment(PYOPENGL_PLATFORM=os.environ.get("PYOPENGL_PLATFORM", name)):
                module = importlib.import_module(f"mujoco.{name}")
            return module.GLContext, None
    return None, "neither libEGL nor libOSMesa loads"


def missing_message() -> str | None:
    """One line on why there is no offscreen OpenGL, or None when there is a backend."""
    cls, why = context_class()
    if cls is not None:
        return None
    return f"no offscreen OpenGL ({why}); on Debian or Ubuntu: apt-get install {DEBIAN_PACKAGES}"
