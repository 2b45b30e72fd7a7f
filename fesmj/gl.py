"""Choosing MuJoCo's OpenGL backend before MuJoCo is imported.

MuJoCo's Python package reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and picks
its GL context class then (``mujoco/rendering/classic/gl_context.py``); it cannot change later
in the same process. ``fesmj/__init__.py`` therefore calls :func:`choose` before anything
imports ``mujoco``:

- ``MUJOCO_GL`` set by the user: left exactly as it is. A value MuJoCo would reject (it raises
  on import), or ``egl``/``osmesa`` without its library (PyOpenGL then fails inside MuJoCo's
  import), is hidden from that import only (as ``disable``, so simulation still works) and
  restored in the environment at once; rendering then stops with a clear error naming it.
- ``MUJOCO_GL`` unset, on Linux: fesmj imports mujoco with ``egl`` (headless; Mesa on a CPU,
  the driver on a GPU), or ``osmesa`` when there is no libEGL, or ``disable`` when there is
  neither, and then puts the environment back as it was (``MUJOCO_GL`` and the
  ``PYOPENGL_PLATFORM`` MuJoCo's GL module sets: both have been read by then), so importing
  fesmj changes no environment variable of the process or of the programs it starts. If an
  EGL context cannot be made at render time, ``fesmj render`` reruns itself with ``osmesa``.
- ``mujoco`` already imported before fesmj: its choice stands (recorded as ``preimported``).

May use: mujoco.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import sys

#: The values of MUJOCO_GL that MuJoCo 4.0 accepts on Linux (gl_context.py), plus disabling.
VALID_LINUX = ("egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true", "1", "")
DISABLED = ("disable", "disabled", "off", "false", "0")


@dataclasses.dataclass(frozen=True)
class GLChoice:
  """What happened to MUJOCO_GL at import.

  Attributes:
    backend: the value MuJoCo was imported with ('' when unset).
    origin: ``user`` (set before fesmj), ``fesmj`` (set by fesmj), ``preimported`` (mujoco was
      imported before fesmj) or ``default`` (unset, not Linux: MuJoCo's own default).
    rejected: a user value MuJoCo would have rejected, else None.
    missing: why the chosen backend cannot work (its library is absent), else None.
  """

  backend: str
  origin: str
  rejected: str | None = None
  missing: str | None = None


CHOICE: GLChoice | None = None

#: Shared libraries PyOpenGL needs for each headless backend (Linux sonames).
LIBRARIES = {"egl": ("libEGL.so.1", "libEGL.so"),
             "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so")}


def library_found(backend: str) -> bool:
  """Whether the shared library of ``egl`` or ``osmesa`` can be loaded (other backends: True)."""
  for name in LIBRARIES.get(backend, ()):
    try:
      ctypes.CDLL(name)
      return True
    except OSError:
      continue
  return backend not in LIBRARIES


def _import_mujoco_disabled(user_value: str | None) -> None:
  """Imports mujoco with GL disabled, then puts the user's MUJOCO_GL back."""
  os.environ["MUJOCO_GL"] = "disable"
  try:
    import mujoco  # noqa: F401  (imported once, with GL disabled)
  finally:
    if user_value is None:
      del os.environ["MUJOCO_GL"]
    else:
      os.environ["MUJOCO_GL"] = user_value


def _import_mujoco_with(backend: str) -> None:
  """Imports mujoco with MUJOCO_GL=``backend``, then leaves the environment as it found it."""
  before = {name: os.environ.get(name) for name in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
  os.environ["MUJOCO_GL"] = backend
  try:
    import mujoco  # noqa: F401  (reads MUJOCO_GL once, and picks its GL context class)
  finally:
    for name, value in before.items():
      if value is None:
        os.environ.pop(name, None)
      else:
        os.environ[name] = value


def choose() -> GLChoice:
  """Sets MUJOCO_GL as the module docstring says; call before importing mujoco."""
  global CHOICE
  if CHOICE is not None:
    return CHOICE
  value = os.environ.get("MUJOCO_GL")
  if "mujoco" in sys.modules:
    CHOICE = GLChoice(backend=(value or "").lower().strip(), origin="preimported")
  elif value is not None:
    normalised = value.lower().strip()
    valid = VALID_LINUX if sys.platform.startswith("linux") else ("glfw", "cgl", "wgl", "")
    if normalised not in valid and normalised not in DISABLED:
      _import_mujoco_disabled(value)
      CHOICE = GLChoice(backend="disable", origin="user", rejected=value)
    elif not library_found(normalised):
      _import_mujoco_disabled(value)
      CHOICE = GLChoice(backend=normalised, origin="user",
                        missing=f"{LIBRARIES[normalised][0]} was not found")
    else:
      CHOICE = GLChoice(backend=normalised, origin="user")
  elif sys.platform.startswith("linux"):
    for backend in ("egl", "osmesa"):
      if library_found(backend):
        _import_mujoco_with(backend)
        CHOICE = GLChoice(backend=backend, origin="fesmj")
        break
    else:
      _import_mujoco_disabled(None)
      CHOICE = GLChoice(backend="disable", origin="fesmj",
                        missing="neither libEGL nor libOSMesa was found")
  else:
    CHOICE = GLChoice(backend="", origin="default")
  return CHOICE
