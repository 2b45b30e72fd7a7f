"""Parameter records: fields with unit, bounds and provenance, validation, dotted overrides.

Every fesmj record (the plant's in :mod:`fesmj.plant.params`, the stimulator's in
:mod:`fesmj.stimulator`, the controllers' in :mod:`controllers`) is a frozen dataclass whose
numeric fields are made by :func:`quantity` (unit, bounds, source in the field's metadata),
validated on construction by :func:`validate_fields`, documented for ``help()`` by
:func:`documented`, listed by :func:`parameter_rows` and varied by :func:`apply_overrides`
(``body.mass_kg=3.2``), whose text values :func:`parse_decimal` reads: the one reader of a
number a user wrote (``--set``, the command line's options, preset files, CSV files), which
refuses what Python's float() would read otherwise than written ("0_5" as 5.0). Sources:
**[paper]** stated in the founding paper, **[derived]** follows from its definitions
(MODEL.md), **[choice]** chosen by fesmj for the reason written next to it, **[device]** a
stimulator's datasheet or protocol.

May use: :mod:`fesmj.errors` only.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import re
from typing import Any, Mapping

from fesmj.errors import InputError

__all__ = ["quantity", "enum_quantity", "documented", "validate_fields", "apply_overrides",
           "with_choice_defaults",
           "parameter_rows", "plain", "from_plain", "parse_decimal", "parse_whole",
           "PLAIN_DECIMAL"]

#: What a number written by a user may look like: ASCII digits with an optional sign, decimal
#: point and exponent. Python's float() and int() also read "0_5" (as 5.0), "1_000", other
#: scripts' digits ("١٢"), "nan" and "infinity": each is refused rather than read otherwise than
#: the user meant it.
PLAIN_DECIMAL = re.compile(r"[+-]?(?:[0-9]+(?:\.[0-9]*)?|\.[0-9]+)(?:[eE][+-]?[0-9]+)?")
_PLAIN_WHOLE = re.compile(r"[+-]?[0-9]+")
_DECIMAL_TEXT = ("a number written as a plain decimal (digits 0-9, an optional sign, point and "
                 "exponent: 0.5, -2, 1e-3)")


def parse_decimal(text: Any, field: str, unit: str = "") -> float:
  """The finite number that ``text`` (a str) writes as a plain decimal (:data:`PLAIN_DECIMAL`;
  spaces around it are ignored). Raises InputError naming ``field`` with the text as written;
  ``unit`` ends the message. The one parser of a number a user wrote (``--set``, options,
  preset files, CSV cells): use it for any text that becomes a number."""
  suffix = f" ({unit})" if unit else ""
  stripped = text.strip() if isinstance(text, str) else None
  if stripped is not None and stripped.lstrip("+-").lower() in ("nan", "inf", "infinity"):
    raise InputError(field, text, f"a finite number{suffix}")
  if stripped is None or not PLAIN_DECIMAL.fullmatch(stripped):
    raise InputError(field, text, _DECIMAL_TEXT + suffix)
  value = float(stripped)
  if not math.isfinite(value):  # 1e999: a plain decimal, but beyond a double
    raise InputError(field, text, f"a finite number{suffix}")
  return value


def parse_whole(text: Any, field: str, what: str = "a whole number") -> int:
  """The integer that ``text`` (a str) writes in ASCII digits with an optional sign; else an
  InputError naming ``field``, ending with ``what`` (what the number counts)."""
  stripped = text.strip() if isinstance(text, str) else None
  if stripped is None or not _PLAIN_WHOLE.fullmatch(stripped):
    raise InputError(field, text, f"{what}, in digits 0-9")
  return int(stripped)


def _q(default: Any, unit: str, *, lo: float | None = None, hi: float | None = None,
       lo_open: bool = False, hi_open: bool = False, source: str = "", limit: str = "",
       whole: bool = False) -> Any:
  """A dataclass field carrying its unit, bounds and provenance in its metadata; ``limit`` says
  in a few words what sets the bounds (it ends the error message of a value outside them);
  ``whole``: only whole numbers (a count: 1.5 is refused, not truncated where it is used)."""
  return dataclasses.field(default=default, metadata=dict(
      unit=unit, lo=lo, hi=hi, lo_open=lo_open, hi_open=hi_open, source=source, limit=limit,
      whole=whole))


def _enum_field(default: enum.Enum, source: str) -> Any:
  """A dataclass field holding an enum member, with the metadata of :func:`_q` (unit "-")."""
  return dataclasses.field(default=default, metadata=dict(
      unit="-", lo=None, hi=None, lo_open=False, hi_open=False, source=source))


def _whole(f: dataclasses.Field) -> bool:
  """Whether field ``f`` takes whole numbers only: marked ``whole`` or annotated ``int``."""
  return bool(f.metadata.get("whole")) or f.type in (int, "int")


def _allowed_text(meta: Mapping[str, Any], whole: bool = False) -> str:
  lo, hi, unit = meta["lo"], meta["hi"], meta["unit"]
  parts = []
  if lo is not None:
    parts.append(f"{'>' if meta['lo_open'] else '>='} {lo:g}")
  if hi is not None:
    parts.append(f"{'<' if meta['hi_open'] else '<='} {hi:g}")
  bounds = " and ".join(parts) if parts else "any"
  limit = meta.get("limit")
  kind = "a whole number" if whole else "a finite number"
  return f"{kind} {bounds} ({unit})" + (f", {limit}" if limit else "")


def _validate_fields(record: Any) -> None:
  """Checks every numeric field of ``record`` against the bounds in its metadata."""
  name = type(record).__name__
  for f in dataclasses.fields(record):
    meta = f.metadata
    if "unit" not in meta:
      continue
    value = getattr(record, f.name)
    if isinstance(value, enum.Enum):
      continue
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if ok and meta["lo"] is not None:
      ok = value > meta["lo"] if meta["lo_open"] else value >= meta["lo"]
    if ok and meta["hi"] is not None:
      ok = value < meta["hi"] if meta["hi_open"] else value <= meta["hi"]
    if ok and _whole(f):
      ok = float(value).is_integer()
    if not ok:
      raise InputError(f"{name}.{f.name}", value, _allowed_text(meta, _whole(f)))


def _documented(cls):
  """Appends each field's unit, default and source to the class docstring (for ``help()``)."""
  lines = ["", "  Fields (unit; default; source):"]
  for f in dataclasses.fields(cls):
    meta = f.metadata
    if "unit" in meta:
      default = f.default.value if isinstance(f.default, enum.Enum) else f.default
      lines.append(f"    {f.name} ({meta['unit']}; {default!r}): {meta['source']}")
  cls.__doc__ = (cls.__doc__ or "").rstrip() + "\n" + "\n".join(lines) + "\n"
  return cls


def parameter_rows(record: Any, prefix: str = "") -> list[tuple[str, Any, str, str]]:
  """(dotted key, value, unit, source) of every overridable field of a record, recursively."""
  rows = []
  for f in dataclasses.fields(record):
    value = getattr(record, f.name)
    if dataclasses.is_dataclass(value):
      rows += parameter_rows(value, f"{prefix}{f.name}.")
    elif "unit" in f.metadata:
      shown = value.value if isinstance(value, enum.Enum) else value
      rows.append((f"{prefix}{f.name}", shown, f.metadata["unit"], f.metadata["source"]))
  return rows


def _convert(record: Any, f: dataclasses.Field, raw: Any, key: str) -> Any:
  """Converts an override value to the type of field ``f``."""
  current = getattr(record, f.name)
  if isinstance(current, enum.Enum):
    enum_type = type(current)
    if isinstance(raw, enum_type):
      return raw
    try:
      return enum_type(str(raw).strip())
    except ValueError:
      allowed = ", ".join(m.value for m in enum_type)
      raise InputError(key, raw, f"one of {allowed}") from None
  if isinstance(raw, str):
    return parse_decimal(raw, key, f.metadata.get("unit", ""))
  return raw


def _apply_overrides(record: Any, overrides: Mapping[str, Any], prefix: str) -> Any:
  """Returns ``record`` with dotted overrides applied; nested records are recursed into."""
  grouped: dict[str, dict[str, Any]] = {}
  direct: dict[str, Any] = {}
  names = {f.name: f for f in dataclasses.fields(record)}
  for key, raw in overrides.items():
    head, _, rest = key.partition(".")
    if head not in names:
      allowed = ", ".join(sorted(names))
      raise InputError(f"{prefix}{key}", raw, f"a key under {prefix or 'the top level'}: "
                       f"{allowed}")
    if dataclasses.is_dataclass(getattr(record, head)):
      if not rest:
        raise InputError(f"{prefix}{key}", raw, f"a field of {prefix}{head}, e.g. "
                         f"{prefix}{head}.{dataclasses.fields(getattr(record, head))[0].name}")
      grouped.setdefault(head, {})[rest] = raw
    elif rest:
      raise InputError(f"{prefix}{key}", raw, f"{prefix}{head} has no sub-fields")
    else:
      direct[head] = _convert(record, names[head], raw, f"{prefix}{key}")
  changes = dict(direct)
  for head, sub in grouped.items():
    changes[head] = _apply_overrides(getattr(record, head), sub, prefix=f"{prefix}{head}.")
  try:
    return dataclasses.replace(record, **changes)
  except InputError as err:
    # Name the field the way the user wrote it (prefix.field), not by its class; and where a
    # check between fields names one the user did not set, name the one they set (with the
    # other's value in what is allowed).
    field_name = err.field.split(".", 1)[-1]
    if field_name in direct or not direct:
      raise InputError(f"{prefix}{field_name}", err.value, err.allowed) from None
    set_name = next(iter(direct))
    raise InputError(f"{prefix}{set_name}", direct[set_name],
                     f"a value with which {prefix}{field_name}={err.value!r} is allowed "
                     f"({err.allowed})") from None


def plain(value: Any) -> Any:
  """JSON-ready copy of a record: dataclasses to dicts, enums to their values."""
  if dataclasses.is_dataclass(value):
    return {f.name: plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
  if isinstance(value, (list, tuple)):
    return [plain(v) for v in value]
  if isinstance(value, dict):
    return {k: plain(v) for k, v in value.items()}
  if isinstance(value, enum.Enum):
    return value.value
  return value


def from_plain(template: Any, data: Mapping[str, Any], *, complete: bool = False,
               where: str | None = None) -> Any:
  """The record of ``template``'s type that :func:`plain` wrote as ``data`` (nested records
  and enums rebuilt, every field validated); an unknown field is an InputError, and so is a
  missing one with ``complete`` (a record read back must say every value: a default filled in
  may not be the one it had), named as ``where`` (default: the type's name) and its path."""
  names = {f.name for f in dataclasses.fields(template)}
  where = where or type(template).__name__
  if not isinstance(data, Mapping):
    raise InputError(where, data, f"an object with the fields of {type(template).__name__}")
  unknown = sorted(set(data) - names)
  if unknown:
    raise InputError(f"{type(template).__name__}.{unknown[0]}", data[unknown[0]],
                     f"a field of {type(template).__name__}: {', '.join(sorted(names))}")
  missing = [f.name for f in dataclasses.fields(template) if f.name not in data]
  if complete and missing:
    raise InputError(where, f"without {missing[0]}", f"every field of {type(template).__name__}"
                     " as fesmj wrote it (a missing one is not filled with a default, which may "
                     "not be the value the record had)")
  changes = {}
  for name, raw in data.items():
    current = getattr(template, name)
    if dataclasses.is_dataclass(current):
      changes[name] = from_plain(current, raw, complete=complete, where=f"{where}.{name}")
    elif isinstance(current, enum.Enum):
      try:
        changes[name] = type(current)(raw)
      except ValueError:
        allowed = ", ".join(m.value for m in type(current))
        raise InputError(f"{type(template).__name__}.{name}", raw, f"one of {allowed}") from None
    else:
      changes[name] = raw
  return dataclasses.replace(template, **changes)


# Public names of the record helpers.
quantity = _q
enum_quantity = _enum_field
documented = _documented
validate_fields = _validate_fields


def with_choice_defaults(overrides: Mapping[str, Any], key: str, enum_type: type,
                         defaults: Any, prefix: str) -> dict[str, Any]:
  """``overrides`` where ``key`` chooses a member of ``enum_type`` (a device, a sensor kind)
  that brings settings of its own: ``defaults(member)`` (a mapping) fills the keys the
  overrides do not set. An unknown choice is an InputError naming ``prefix + key``."""
  overrides = dict(overrides)
  if key not in overrides:
    return overrides
  choice = overrides.pop(key)
  if not isinstance(choice, enum_type):
    try:
      choice = enum_type(str(choice).strip())
    except ValueError:
      raise InputError(f"{prefix}{key}", choice,
                       f"one of {', '.join(m.value for m in enum_type)}") from None
  brought = {k: v for k, v in defaults(choice).items() if k not in overrides}
  return {key: choice, **brought, **overrides}


def apply_overrides(record: Any, overrides: Mapping[str, Any], prefix: str = "") -> Any:
  """``record`` with dotted overrides of its fields; errors name keys as ``prefix + key``."""
  return _apply_overrides(record, overrides, prefix)
