"""fesmj's version: the one place it is written (``pyproject.toml`` reads it from here through
hatchling's ``[tool.hatch.version]``; records and compiled-code keys name it), and whether a
record another version wrote can be read by this one.

May use: :mod:`fesmj.errors`.
"""

from __future__ import annotations

import re
from typing import Any, Mapping

from fesmj.errors import InputError

__version__ = "0.1.0"

__all__ = ["__version__", "check_written_by"]


def _number(text: str) -> tuple[int, ...] | None:
  """The release numbers of a version string ("0.1.0", "1.2rc1" -> (1, 2)), or None."""
  match = re.fullmatch(r"([0-9]+(?:\.[0-9]+)*)(?:[.+-]?[A-Za-z].*)?", text)
  return tuple(int(p) for p in match.group(1).split(".")) if match else None


def check_written_by(versions: Any, field: str, what: str) -> None:
  """Refuses a record (``what``, e.g. a config.json) whose ``versions`` names no fesmj version,
  or a newer one than this: a newer fesmj may record what this one would not rerun as it ran."""
  written = versions.get("fesmj") if isinstance(versions, Mapping) else None
  parsed = _number(written) if isinstance(written, str) else None
  if parsed is None:
    raise InputError(field, written, f"the version of fesmj that wrote it, such as {__version__} "
                     "(fesmj run --out records it)")
  ours = _number(__version__)
  width = max(len(parsed), len(ours))
  if parsed + (0,) * (width - len(parsed)) > ours + (0,) * (width - len(ours)):
    raise InputError(field, written, f"a {what} of fesmj {__version__} or earlier, this fesmj's "
                     f"(a newer one may record what this one would not rerun as it ran: rerun "
                     f"it with fesmj {written})")
