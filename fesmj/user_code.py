"""Code a user names on the command line: a ``package.module:Class`` spec (``fesmj run
--controller mylaw:MyLaw``) located, imported and fingerprinted.

A spec is looked up as ``python -m`` would: the current folder first, then ``sys.path`` (so a
file ``mylaw.py`` beside the user works without installing it, and an installed package works
from anywhere). Its source file's sha256 goes into the run's ``config.json``, so a rerun knows
whether it still runs the same law.

May use: the standard library.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import os
import re
import sys
from typing import Any

from fesmj.errors import InputError

__all__ = ["SPEC", "is_spec", "load_class", "source_of", "search_also", "check_unchanged"]

#: ``package.module:Class``: dotted Python names, one colon.
SPEC = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*")


def is_spec(text: Any) -> bool:
  """Whether ``text`` is written as ``module:Class`` (it may still fail to import)."""
  return isinstance(text, str) and ":" in text


def _check(field: str, spec: str) -> tuple[str, str]:
  if not SPEC.fullmatch(spec):
    raise InputError(field, spec, "a class as package.module:Class (Python names, one colon)")
  module, _, name = spec.partition(":")
  return module, name


def _with_current_folder():
  """sys.path with the current folder first (as ``python -m`` has it), for one lookup."""
  here = os.getcwd()
  if here in sys.path or "" in sys.path:
    return None
  sys.path.insert(0, here)
  return here


def search_also(folder: str) -> None:
  """Looks in ``folder`` too (after the current folder and sys.path): where a rerun's
  ``config.json`` recorded the class's file. Spawned worker processes inherit sys.path."""
  if folder and os.path.isdir(folder) and folder not in sys.path:
    sys.path.append(folder)


def _find(field: str, spec: str):
  module, _ = _check(field, spec)
  added = _with_current_folder()
  try:
    found = importlib.util.find_spec(module)
  except (ImportError, ValueError):
    found = None
  finally:
    if added is not None and found is None:
      sys.path.remove(added)
  if found is None:
    raise InputError(field, spec, f"a class of an importable module: no module {module!r} in "
                     "the current folder or on sys.path")
  return found


def load_class(field: str, spec: str) -> type:
  """The class a spec names (its module imported once; the current folder searched first)."""
  module, name = _check(field, spec)
  _find(field, spec)
  try:
    loaded = importlib.import_module(module)
  except Exception as err:  # the user's module failed while importing: say so, in one line
    raise InputError(field, spec, f"a module that imports: {type(err).__name__}: {err}") from None
  cls = getattr(loaded, name, None)
  if not isinstance(cls, type):
    raise InputError(field, spec, f"a class defined in {module} (it has no class {name!r})")
  return cls


def source_of(field: str, spec: str) -> tuple[str, str]:
  """(the absolute path of the spec's module file, that file's sha256)."""
  found = _find(field, spec)
  if not found.origin or not os.path.isfile(found.origin):
    raise InputError(field, spec, "a class defined in a Python source file")
  with open(found.origin, "rb") as f:
    digest = hashlib.sha256(f.read()).hexdigest()
  return os.path.abspath(found.origin), digest


def check_unchanged(field: str, spec: Any, path: Any, sha256: Any) -> None:
  """A rerun's class must be the one recorded: ``spec`` found (in the recorded file's folder
  too, so a rerun works from any folder) in the file ``path`` whose sha256 is ``sha256``."""
  if not is_spec(spec):
    raise InputError(f"{field}.name", spec, "package.module:Class (a source file is recorded "
                     "only for a user's class)")
  if isinstance(path, str):
    search_also(os.path.dirname(path))
  file, digest = source_of(f"{field}.name", spec)
  if file != path or digest != sha256:
    raise InputError(field, spec, f"the class the run was configured with ({path}, sha256 "
                     f"{str(sha256)[:12]}...): it is now {file}, sha256 {digest[:12]}...")
