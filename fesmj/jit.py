"""numba compilation of fesmj's pure functions, with an on-disk cache that cannot go stale.

numba's own ``cache=True`` keys a cached function on the file that defines it (its path,
modification time and size) and nothing else: a function that calls (and inlines) functions
from other files keeps its cached machine code when those callees change. fesmj's compiled
paths call the Python path's own functions across modules (the muscle law in
:mod:`fesmj.plant.muscle`, the controller in :mod:`controllers.hosm`, ...), so they are never cached
that way. Instead:

- :func:`compile_function` compiles a Python function with numba **without** numba's cache,
  rebinding the functions it calls by name to compiled ones (numba calls only compiled code): the
  same source, never a copy.
- :func:`cache_key` hashes everything a compiled entry point is built from: the bytecode,
  constants and names of the function and of every function it reaches through its globals,
  closures and defaults, recursively (callees included; also those reached as attributes of
  fesmj's or a user's module, ``mod.law``), the values of the module-level constants it reads
  (numbers, strings, enums and enum classes, NumPy arrays byte for byte), and the versions of
  fesmj, numba, llvmlite, NumPy, MuJoCo and Python.
  The key is computed from the code objects actually loaded in this process (not from the files
  on disk), so an edit made after import cannot give a key to code it was not built from.
- :func:`enable_disk_cache` turns numba's cache on for one entry point in a folder named by its
  key, under :func:`cache_root` (per user). A changed callee, constant or version gives a new
  folder; numba's own index check (the defining file's stamp) still applies inside it.

Cache root: ``$FESMJ_CACHE_DIR``, else ``$XDG_CACHE_HOME/fesmj``, else ``~/.cache/fesmj``. Old key
folders are never reused and may be deleted at any time. A cache folder that cannot be created
or written (a file in the way, a read-only or full disk) is not an error: fesmj says so once on
stderr and compiles without a disk cache (:func:`usable_folder`).

May use: :mod:`fesmj`, llvmlite, mujoco, numba, numpy.
"""

from __future__ import annotations

import contextlib
import enum
import hashlib
import os
import platform
import sys
import types as _pytypes
from pathlib import Path
from typing import Any, Callable, Iterator

__all__ = ["cache_root", "compile_function", "cache_key", "function_digest",
           "enable_disk_cache", "numba_cache_dir", "versions"]

#: numba options of every fesmj kernel: numpy's error model (1/0 gives inf, as in the Python
#: path with floats where it matters, and no exception machinery); no fast-math, so the same
#: IEEE operations in the same order as the Python path.
NJIT_OPTIONS = dict(error_model="numpy")


def cache_root() -> Path:
  """The per-user folder of fesmj's compiled code (module docstring)."""
  root = os.environ.get("FESMJ_CACHE_DIR")
  if root:
    return Path(root)
  xdg = os.environ.get("XDG_CACHE_HOME")
  return (Path(xdg) if xdg else Path.home() / ".cache") / "fesmj"


def versions() -> dict[str, str]:
  """Versions a compiled artefact depends on."""
  import llvmlite
  import mujoco
  import numba
  import numpy

  from fesmj.version import __version__
  return dict(fesmj=__version__, numba=numba.__version__, llvmlite=llvmlite.__version__,
              numpy=numpy.__version__, mujoco=mujoco.__version__,
              python=sys.version.split()[0], implementation=sys.implementation.name,
              machine=platform.machine())


def compile_function(function: Callable, *, inline: bool = False, **callees: Any):
  """``function`` compiled by ``numba.njit`` (no disk cache), with the names in ``callees``
  bound to the given compiled functions instead of the module's own (the same source).

  ``inline=True`` inlines it into its callers at numba's IR level (no call overhead per step).
  """
  import numba

  if callees:
    function = _pytypes.FunctionType(function.__code__, {**function.__globals__, **callees},
                                     function.__name__, function.__defaults__,
                                     function.__closure__)
  options = dict(NJIT_OPTIONS, inline="always") if inline else dict(NJIT_OPTIONS)
  return numba.njit(cache=False, **options)(function)


def _const_text(value: Any) -> str:
  if isinstance(value, frozenset):
    return "frozenset(" + ",".join(sorted(_const_text(v) for v in value)) + ")"
  if isinstance(value, tuple):
    return "(" + ",".join(_const_text(v) for v in value) + ")"
  return f"{type(value).__name__}:{value!r}"


def _update_code(code: _pytypes.CodeType, h, names: set[str]) -> None:
  """Feeds a code object (recursively, its nested code) into ``h``; collects the names it reads."""
  h.update(code.co_code)
  h.update(repr((code.co_qualname, code.co_names, code.co_varnames, code.co_freevars,
                 code.co_cellvars, code.co_argcount, code.co_posonlyargcount,
                 code.co_kwonlyargcount, code.co_flags)).encode())
  names.update(code.co_names)
  for const in code.co_consts:
    if isinstance(const, _pytypes.CodeType):
      _update_code(const, h, names)
    else:
      h.update(_const_text(const).encode())


def _update_value(value: Any, h, seen: set[int], names: frozenset[str] = frozenset()) -> None:
  """Feeds what a compiled function may take from a global, default or closure cell.

  ``names`` are the names the reading code uses (its ``co_names``): for one of fesmj's (or a
  user's) modules, the attributes the code may read through it (``mod.law(x)``) are digested
  too; a library module counts by its name and version.
  """
  py_func = getattr(value, "py_func", None)  # a numba dispatcher
  if py_func is not None:
    h.update(b"dispatcher:" + repr(sorted(getattr(value, "targetoptions", {}).items())).encode())
    _update_function(py_func, h, seen)
  elif isinstance(value, _pytypes.FunctionType):
    _update_function(value, h, seen)
  elif getattr(value, "_defn", None) is not None:  # a numba @intrinsic
    h.update(b"intrinsic:")
    _update_function(value._defn, h, seen)
  elif isinstance(value, _pytypes.ModuleType):
    h.update(f"module:{value.__name__}:{getattr(value, '__version__', '')}".encode())
    if value.__name__.split(".")[0] not in _VERSIONED:
      for name in sorted(names):
        if name in vars(value):
          h.update(f"attribute:{name}=".encode())
          _update_value(vars(value)[name], h, seen, names)
  elif isinstance(value, (tuple, list)):
    h.update(f"{type(value).__name__}[{len(value)}]".encode())
    for item in value:
      _update_value(item, h, seen, names)
  elif isinstance(value, (int, float, complex, str, bytes, bool, type(None), enum.Enum)):
    h.update(_const_text(value).encode())
  elif isinstance(value, type) and issubclass(value, enum.Enum):
    h.update(f"enum:{value.__qualname__}:".encode()
             + repr([(m.name, _const_text(m.value)) for m in value]).encode())
  elif type(value).__module__ == "numpy" and hasattr(value, "tobytes"):  # array or scalar
    h.update(f"ndarray:{value.dtype.str}:{getattr(value, 'shape', ())}:".encode()
             + value.tobytes())
  else:
    text = repr(value)
    if " at 0x" in text:  # an address would make the key differ per process
      text = f"{type(value).__module__}.{type(value).__qualname__}"
    h.update(f"object:{type(value).__qualname__}:{text}".encode())


#: Top-level packages whose code is covered by their version (:func:`versions`, or the Python
#: version for the standard library) rather than digested attribute by attribute.
_VERSIONED = frozenset({"numpy", "numba", "llvmlite", "mujoco", "math", "cmath", "builtins"})


def _update_function(function: _pytypes.FunctionType, h, seen: set[int]) -> None:
  if id(function) in seen:
    h.update(f"seen:{function.__module__}.{function.__qualname__}".encode())
    return
  seen.add(id(function))
  h.update(f"function:{function.__module__}.{function.__qualname__}".encode())
  names: set[str] = set()
  _update_code(function.__code__, h, names)
  frozen = frozenset(names)
  for name in sorted(names):
    if name in function.__globals__:
      h.update(f"global:{name}=".encode())
      _update_value(function.__globals__[name], h, seen, frozen)
  for value in function.__defaults__ or ():
    _update_value(value, h, seen, frozen)
  for cell in function.__closure__ or ():
    _update_value(cell.cell_contents, h, seen, frozen)


def function_digest(function: Callable) -> str:
  """sha256 of a function's code and of everything it reaches (module docstring)."""
  h = hashlib.sha256()
  _update_value(function, h, set())
  return h.hexdigest()


def cache_key(*functions: Callable, extra: str = "") -> str:
  """The key of a compiled artefact built from ``functions`` (and ``extra``, e.g. generated
  source), with :func:`versions`."""
  h = hashlib.sha256()
  h.update(repr(sorted(versions().items())).encode())
  h.update(extra.encode())
  for function in functions:
    h.update(function_digest(function).encode())
  return h.hexdigest()


@contextlib.contextmanager
def numba_cache_dir(folder: Path) -> Iterator[None]:
  """numba's cache folder set to ``folder`` for what is decorated or enabled inside the block
  (numba reads it when caching is enabled); restored after, even on errors."""
  from numba.core import config

  folder.mkdir(parents=True, exist_ok=True)
  previous = config.CACHE_DIR
  config.CACHE_DIR = str(folder)
  try:
    yield
  finally:
    config.CACHE_DIR = previous


def key_folder(key: str) -> Path:
  return cache_root() / f"numba-{key[:32]}"


_WARNED: set[str] = set()


def usable_folder(folder: Path) -> bool:
  """Whether ``folder`` can be created and written (a probe file); if not, says so once on
  stderr, naming the folder and the reason, and the caller compiles without a disk cache."""
  try:
    folder.mkdir(parents=True, exist_ok=True)
    probe = folder / f".probe-{os.getpid()}"
    probe.write_bytes(b"fesmj")
    probe.unlink()
    return True
  except OSError as err:
    root = str(cache_root())
    if root not in _WARNED:
      _WARNED.add(root)
      print(f"fesmj: compiled-code cache {root} is unusable ({err.strerror}); compiling without "
            "a disk cache (set FESMJ_CACHE_DIR to a writable folder)", file=sys.stderr)
    return False


def enable_disk_cache(dispatcher) -> Path | None:
  """Turns numba's disk cache on for ``dispatcher`` (not yet compiled) in the folder of its
  key; returns that folder (None: the cache folder is unusable, no disk cache)."""
  folder = key_folder(cache_key(dispatcher.py_func))
  if not usable_folder(folder):
    return None
  with numba_cache_dir(folder):
    dispatcher.enable_caching()
  return folder
