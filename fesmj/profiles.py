"""Loop profiles: named bundles of settings for the device, the sensor and the muscle delay
(``--profile NAME``; ``fesmj list --profiles`` prints them with their sources).

A profile is a list of dotted ``--set`` settings applied before the user's own, so any of them
can still be changed (``--profile clinical --set stim.frequency_hz=20``).

* ``ideal``: the paper's loop, fesmj's default: the ideal stimulator at every physics step, the
  true angle and velocity, no delay.
* ``clinical``: a surface stimulator at its usual pulse rate (the RehaStim 2 at 30 Hz, one
  command per pulse, its 20 ms command latency, 2 mA steps), an electrogoniometer with a
  low-pass velocity estimate, and the electromechanical delay of FES-evoked quadriceps, on the
  physiological knee (``--preset physio``, :mod:`fesmj.presets`: fatigue, passive moment)
  unless ``--preset`` says otherwise. ``fesmj run`` under it uses ``implicit_smc`` (``nmpc``,
  the NMPC on the twin re-solved at every pulse, on the ``gait``) unless ``--controller`` says
  otherwise: the best feedback controllers fesmj has for that loop (docs/clinical_control.md);
  without a profile (or with ``ideal``) the default stays ``hosm``.

May use: :mod:`fesmj.errors`.
"""

from __future__ import annotations

import dataclasses

from fesmj.errors import InputError

__all__ = ["Profile", "PROFILES", "profile_overrides", "profile_preset", "profile_controller"]

#: Sinclair, Smith & Davis, "The effect of joint angle on the timing of muscle contractions
#: elicited by neuromuscular electrical stimulation" (seven SCI subjects, isometric knee
#: extension): torque rises 31 +- 3 ms after the stimulus at 90 deg knee flexion, 67 +- 24 ms
#: at 15 deg; it falls 58 +- 5 ms after the stimulation stops. (Journal and year not verified:
#: found through its abstract.)
_SINCLAIR = ("Sinclair, Smith & Davis, 'The effect of joint angle on the timing of muscle "
             "contractions elicited by neuromuscular electrical stimulation' (abstract: 31 +- 3 "
             "ms at 90 deg, 67 +- 24 ms at 15 deg knee flexion)")


@dataclasses.dataclass(frozen=True)
class Profile:
  """A named loop: ``settings`` are (dotted key, value, source) applied before ``--set``."""

  name: str
  description: str
  settings: tuple[tuple[str, str, str], ...] = ()
  note: str = ""
  preset: str | None = None  # the plant preset the profile runs unless --preset says otherwise
  controller: str | None = None  # the controller fesmj run uses unless --controller says otherwise
  scenario_controllers: tuple[tuple[str, str], ...] = ()  # (scenario, controller) exceptions

  def overrides(self) -> dict[str, str]:
    return {key: value for key, value, _ in self.settings}


PROFILES: dict[str, Profile] = {
    "ideal": Profile("ideal", "the paper's loop: any stimulation at every physics step, the "
                              "true angle and velocity, no delay (fesmj's default)"),
    "clinical": Profile(
        "clinical", "a surface stimulator at its usual pulse rate, a goniometer and the "
                    "electromechanical delay of FES-evoked quadriceps",
        settings=(
            ("stim.device", "rehastim2", "[device] Hasomed RehaStim 2, the surface stimulator of "
                                         "pyScienceMode (fesmj.stimulator.devices)"),
            ("stim.frequency_hz", "30", "[literature] 30 Hz, the 'medium' quadriceps frequency "
                                        "of Kesar & Binder-Macleod 2006, Exp Physiol 91:967"),
            ("sensor.kind", "goniometer", "[choice] an electrogoniometer across the knee "
                                          "(fesmj.sensors.SENSOR_PROFILES)"),
            ("sensor.estimator", "lowpass", "[choice] a 10 Hz low-pass of the finite "
                                            "difference: the raw difference of a quantised "
                                            "angle is too noisy to feed back"),
            ("quadriceps.electromechanical_delay_s", "0.031",
             f"[literature] 31 ms at 90 deg knee flexion, {_SINCLAIR}; one delay at every "
             "angle [choice]: the physio steps (about 32-112 deg, 40 deg about its rest) stay "
             "far above the 15 deg of the 67 ms figure; the gait's extension nears it, where "
             "the delay would be longer (an angle-dependent delay is not modelled)"),
            ("hamstrings.electromechanical_delay_s", "0.031",
             "[choice] the quadriceps' value: no FES-evoked hamstrings figure found"),
        ),
        preset="physio", controller="implicit_smc", scenario_controllers=(("gait", "nmpc"),),
        note="It runs the physiological knee (--preset physio: measured moment arm, fitted "
             "muscle timing, fatigue, passive moment) unless --preset says otherwise, and fesmj "
             "run uses the implicit_smc controller (nmpc on the gait: the best feedback laws for "
             "this loop, docs/clinical_control.md) unless --controller says otherwise."),
}


def profile_preset(name: str | None) -> str | None:
  """The plant preset profile ``name`` runs by default (None: none)."""
  if name is None:
    return None
  profile_overrides(name)  # an unknown name is an error
  return PROFILES[name].preset


def profile_controller(name: str | None, default: str, scenario: str | None = None) -> str:
  """The controller ``fesmj run`` uses for ``scenario`` under profile ``name`` when none is
  given: the profile's for that scenario (:attr:`Profile.scenario_controllers`), else the
  profile's (:attr:`Profile.controller`), else ``default``."""
  if name is None:
    return default
  profile_overrides(name)  # an unknown name is an error
  profile = PROFILES[name]
  return dict(profile.scenario_controllers).get(scenario) or profile.controller or default


def profile_overrides(name: str | None) -> dict[str, str]:
  """The dotted settings of profile ``name`` (None: none)."""
  if name is None:
    return {}
  if name not in PROFILES:
    raise InputError("--profile", name, f"one of {', '.join(PROFILES)} (fesmj list --profiles)")
  return PROFILES[name].overrides()
