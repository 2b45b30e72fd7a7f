"""``fesmj identify`` as a library call, and what it writes: the fitted preset file, the figure of
data against fit, the report.

:func:`identify` reads the recordings (checked against the starting stimulator), fits ``keys``
(:func:`fesmj.identify.fit.fit`) on the knee of ``preset`` with the ``--set`` settings, each
recording replayed on ``backend`` (:func:`fesmj.identify.model.predict`). :func:`preset_content`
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
    out["keys"] = [e.key for e in self.fit.estimates]
    out["recordings"] = [dict(name=r.name, kind=r.kind, samples=len(r.time_s),
                              sha256=r.sha256) for r in self.recordings]
    out["backend"] = self.backend
    return out


def check_settings(overrides: Mapping[str, str]) -> None:
  """Refuses the settings a replayed recording does not take (its stimulation was delivered:
  no device or latency acts again; no controller, sensor or scenario runs)."""
  for key, value in overrides.items():
    if key.startswith(("sensor.", "ctrl.", "scenario.", "model.")) or key in ("stim.device",
                                                                     "stim.command_latency_s"):
      raise InputError(key, value, "a plant or stim.* muscle setting: fesmj identify replays the "
                       "delivered stimulation on the muscles and knee, without a controller, "
                       "sensor or device")


def identify(paths: Sequence[str], keys: Sequence[str], *, preset: str | None = None,
             overrides: Mapping[str, str] | None = None, backend: str = "mujoco",
             timestep_s: float | None = None, bounds: Mapping | None = None,
             progress=None) -> Identification:
  """Fits ``keys`` to the recordings in ``paths`` (module docstring)."""
  from fesmj.config import RunConfig, SolverOptions
  from fesmj.identify.fit import fit
  from fesmj.identify.model import BACKENDS, predict
  from fesmj.identify.recording import read_recording
  if backend not in BACKENDS:
    raise InputError("--backend", backend, f"one of {', '.join(BACKENDS)}")
  overrides = dict(overrides or {})
  check_settings(overrides)
  solver = SolverOptions(backend=backend, timestep_s=timestep_s)

  def make_config(values):
    return RunConfig.parse({**overrides, **{k: repr(float(v)) for k, v in values.items()}},
                           preset=preset, solver=solver)

  base = make_config({})
  if not paths:
    raise InputError("recording", "", "at least one RECORDING.csv")
  recordings = tuple(read_recording(p, base.stimulation) for p in paths)
  names = [r.name for r in recordings]
  if len(set(names)) != len(names):
    recordings = tuple(dataclasses.replace(r, name=f"{i + 1}:{r.name}")
                       for i, r in enumerate(recordings))
  result = fit(recordings, keys, make_config, lambda r, c: predict(r, c, backend=backend),
               bounds=bounds, timestep_s=timestep_s or 1e-4, progress=progress)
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
