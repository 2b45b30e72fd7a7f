"""``fesmj identify`` as a library call, and what it writes: the fitted preset file, the figure of
data against fit, the report.

:func:`identify` reads the recordings (checked against the starting stimulator and knee), fits
``keys`` (:func:`fesmj.identify.fit.fit`) on the knee of ``preset`` with the ``--set`` settings,
each recording replayed on ``backend`` (:func:`fesmj.identify.replay.predict`). It refuses what
would make the fit confident for a wrong reason: a device, command latency or sensor setting
from ``--set`` or from the preset (file) alike (the recorded stimulation was delivered: a
replay through the device again doubled F0), the same file given twice (two copies count as
two recordings and narrow every interval by sqrt(2)). Without ``preset`` the fit starts from the
named preset the recordings' ``preset=`` header names (``fesmj record`` writes it); a preset
file named there is not opened (a recording does not choose which file fesmj reads: give
``--preset``), nor are recordings that name different presets fitted on a guess. A
``preset`` other than the one a recording names is warned of. :func:`preset_content`
is the preset file (:func:`fesmj.presets.load_preset_file` reads it back) of the fitted values,
each with its source: the recordings' names and digests and its 95 % interval.

May use: :mod:`fesmj.identify`, :mod:`fesmj.config`, :mod:`fesmj.presets`, numpy, matplotlib.
"""

from __future__ import annotations

import dataclasses
from typing import Mapping, Sequence

from fesmj.errors import InputError

__all__ = ["Identification", "identify", "preset_content", "figure_png", "check_settings"]


@dataclasses.dataclass(frozen=True)
class Identification:
  """One identification: the ``fit`` (:class:`fesmj.identify.fit.FitResult`), the
  ``recordings`` it used, and how it ran (``preset``, ``overrides``, ``backend``,
  ``timestep_s``)."""

  fit: object
  recordings: tuple
  preset: str | None
  overrides: tuple[tuple[str, str], ...]
  backend: str
  timestep_s: float | None

  def as_json(self) -> dict:
    out = self.fit.as_json()
    out["preset"] = self.preset
    out["keys"] = [e.key for e in self.fit.estimates]
    out["recordings"] = [dict(name=r.name, kind=r.kind, samples=len(r.time_s),
                              sha256=r.sha256) for r in self.recordings]
    out["backend"] = self.backend
    return out


def check_settings(overrides: Mapping[str, str], where: str = "") -> None:
  """Refuses the settings a replayed recording does not take (its stimulation was delivered:
  no device or latency acts again; no controller, sensor or scenario runs). ``where`` prefixes
  the key in the error (``"p.json settings."`` for a preset file's)."""
  for key, value in overrides.items():
    if key.startswith(("sensor.", "ctrl.", "scenario.", "model.")) or key in ("stim.device",
                                                                     "stim.command_latency_s"):
      raise InputError(f"{where}{key}", value, "a plant or stim.* muscle setting: fesmj "
                       "identify replays the delivered stimulation on the muscles and knee, "
                       "without a controller, sensor or device")


def preset_settings(preset: str | None) -> tuple[dict[str, str], str]:
  """(the settings ``--preset`` brings, how to name one of them in an error): a preset file's
  (``"FILE settings."``) or a named preset's."""
  from fesmj.presets import is_preset_file, load_preset_file, preset_overrides
  if is_preset_file(preset):
    loaded, _ = load_preset_file(preset)
    return loaded.overrides(), f"{preset} settings."
  return preset_overrides(preset or "paper"), f"preset {preset or 'paper'} setting "


def _header_presets(paths: Sequence[str]) -> dict[str, str]:
  """{path: the ``preset=`` its header names} of the recordings whose header names one (read
  from the header lines alone; a malformed file is left to :func:`read_recording`)."""
  out = {}
  for path in paths:
    try:
      with open(path, encoding="utf-8-sig") as f:
        for line in f:  # the header lines only: the rows may be many
          if not line.startswith("#"):
            break
          key, sep, value = line[1:].partition("=")
          if sep and key.strip() == "preset":
            out[path] = value.strip()
    except (OSError, UnicodeDecodeError):
      continue
  return out


def _starting_preset(paths: Sequence[str], preset: str | None) -> tuple[str | None, list[str]]:
  """(the preset to start from, warnings) for ``--preset`` ``preset`` (None: not given) and the
  recordings' headers (module docstring)."""
  from pathlib import Path

  from fesmj.presets import PRESETS, is_preset_file, load_preset_file
  named = _header_presets(paths)
  if preset is None:
    distinct = sorted(set(named.values()))
    if len(distinct) > 1:
      listed = ", ".join(f"{Path(p).name}: {v}" for p, v in named.items())
      raise InputError("--preset", "(not given)", f"the preset to start from: the recordings "
                       f"name different ones ({listed})")
    if not distinct:
      return None, []
    if distinct[0] not in PRESETS:
      raise InputError("--preset", "(not given)", f"the preset to start from: the recordings "
                       f"name {distinct[0]!r}, not one of {', '.join(PRESETS)} (fesmj does not "
                       "open a file a recording names: give --preset FILE)")
    return distinct[0], []
  base = load_preset_file(preset)[0].name if is_preset_file(preset) else preset
  warnings = []
  for path, value in named.items():
    same = (value == preset or value == base if value in PRESETS else
            is_preset_file(preset) and Path(value).resolve() == Path(preset).resolve())
    if not same:
      warnings.append(f"{Path(path).name}: recorded on preset {value}, fitted from {preset}: "
                      f"every setting not fitted is {preset}'s, not the recorded knee's")
  return preset, warnings


def identify(paths: Sequence[str], keys: Sequence[str], *, preset: str | None = None,
             overrides: Mapping[str, str] | None = None, backend: str = "mujoco",
             timestep_s: float | None = None, bounds: Mapping | None = None,
             progress=None) -> Identification:
  """Fits ``keys`` to the recordings in ``paths`` (module docstring)."""
  from fesmj.config import RunConfig, SolverOptions
  from fesmj.identify.fit import fit
  from fesmj.identify.replay import BACKENDS, check_recording, predict
  from fesmj.identify.recording import read_recording
  if backend not in BACKENDS:
    raise InputError("--backend", backend, f"one of {', '.join(BACKENDS)}")
  overrides = dict(overrides or {})
  check_settings(overrides)
  if not paths:
    raise InputError("recording", "", "at least one RECORDING.csv")
  preset, preset_warnings = _starting_preset(paths, preset)
  check_settings(*preset_settings(preset))  # a preset file's device acts as a --set's would
  solver = SolverOptions(backend=backend, timestep_s=timestep_s)

  def make_config(values):
    return RunConfig.parse({**overrides, **{k: repr(float(v)) for k, v in values.items()}},
                           preset=preset, solver=solver)

  base = make_config({})
  recordings = tuple(read_recording(p, base.stimulation) for p in paths)
  first = {}
  for path, r in zip(paths, recordings):
    if r.sha256 in first:  # two copies of one experiment would halve every variance
      raise InputError("recording", str(path), f"each recording once: it is the same file "
                       f"(sha256 {r.sha256[:16]}...) as {first[r.sha256]}, which would count "
                       "twice and narrow every interval by sqrt(2)")
    first[r.sha256] = str(path)
  for r in recordings:
    check_recording(r, base)
  names = [r.name for r in recordings]
  if len(set(names)) != len(names):
    recordings = tuple(dataclasses.replace(r, name=f"{i + 1}:{r.name}")
                       for i, r in enumerate(recordings))
  result = fit(recordings, keys, make_config, lambda r, c: predict(r, c, backend=backend),
               bounds=bounds, timestep_s=timestep_s or 1e-4, progress=progress)
  if preset_warnings:
    result = dataclasses.replace(result, warnings=(*preset_warnings, *result.warnings))
  return Identification(result, recordings, preset, tuple(overrides.items()), backend,
                        timestep_s)


def preset_content(ident: Identification, command: list[str]) -> dict:
  """The preset file of the fitted values (``--preset FILE`` loads it): based on the starting
  preset (or its file's base), with the starting ``--set`` settings and the fitted values."""
  from fesmj.presets import is_preset_file, load_preset_file
  base, settings = ident.preset or "paper", {}
  if is_preset_file(base):
    loaded, _ = load_preset_file(base)
    base = loaded.name
    named = {k for k, _, _ in _named_settings(base)}
    settings.update({k: dict(value=v, source=s) for k, v, s in loaded.settings
                     if k not in named})
  for key, value in ident.overrides:
    settings[key] = dict(value=value, source="[set] a --set of the fit's command line")
  sources = ", ".join(f"{r.name} (sha256 {r.sha256})" if r.sha256 else r.name
                      for r in ident.recordings)
  for e in ident.fit.estimates:
    ci = ("95 % interval [{:.6g}, {:.6g}]".format(*e.ci95) if e.ci95 is not None
          else "no finite interval")
    flags = ("" if e.identifiable else "; NOT identifiable from these recordings") + (
        "; at its bound" if e.at_bound else "")
    settings[e.key] = dict(value=repr(e.value), source=f"[fitted] fesmj identify of {sources}; "
                           f"{ci} {e.unit}{flags}")
  return dict(command=command, base=base,
              description=f"{base} with {', '.join(e.key for e in ident.fit.estimates)} fitted "
                          "by fesmj identify", settings=settings)


def _named_settings(name: str):
  from fesmj.presets import PRESETS
  return PRESETS[name].settings


def figure_png(ident: Identification) -> bytes:
  """A PNG of every recording's measured channel against the fit, one panel each."""
  import io

  from matplotlib.figure import Figure
  recs = ident.recordings
  fig = Figure(figsize=(8, 2.6 * len(recs) + 0.4), layout="constrained")
  axes = fig.subplots(len(recs), 1, squeeze=False)[:, 0]
  for ax, r in zip(axes, recs):
    for c in r.channels:
      ax.plot(r.time_s, r.measured[c], ".", ms=2, color="0.5", label=f"{c} measured")
      ax.plot(r.time_s, ident.fit.predictions[r.name][c], "-", lw=1, label=f"{c} fit")
      rms = ident.fit.residual_rms[r.name][c]
      ax.set_title(f"{r.name} ({r.kind}): residual RMS {rms:.3g}", fontsize=8)
      ax.set_ylabel(c)
    ax.legend(fontsize=7)
  axes[-1].set_xlabel("time (s)")
  buffer = io.BytesIO()
  fig.savefig(buffer, format="png", dpi=100)
  return buffer.getvalue()
