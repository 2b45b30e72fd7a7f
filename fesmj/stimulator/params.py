"""The stimulator's parameters and hard limits, the command and its checks, recruitment and
the chemical input (MODEL.md section 5); the device that delivers the commands is
:mod:`fesmj.stimulator.devices`.

* :class:`StimulationParams`: current limit, the one pulse-width setting, recruitment curve,
  chemical-input timing, pulse rate; hard upper bounds on current, pulse width, frequency, duty
  cycle and charge per phase, each with its source (``STIM_MAX_*``).
* :class:`StimulationCommand` (what a controller asks for) and :func:`check_command` (refuses a
  command the device could not deliver); :class:`MuscleInputs` sets the paper's U directly.
* :func:`recruitment` / :func:`recruited_fraction` (alpha from the charge I PW) and
  :func:`chemical_input` / :func:`chemical_rate` (u_ch), and :func:`muscle_inputs`, which maps
  one command to the paper's control vector U = [u_q, alpha_q, u_h, alpha_h] (section II-C).
  The ``*_fraction`` / ``*_rate`` forms take plain numbers and are compiled for the fast path.

Units: currents in mA, pulse widths in us, charge in uC, frequency in Hz, u in 1/s.

May use: :mod:`fesmj.errors`, :mod:`fesmj.records`, :mod:`fesmj.stimulator.devices`.
"""

from __future__ import annotations

import dataclasses
import enum
import math
import numbers
from typing import Any, Mapping

from fesmj.errors import InputError
from fesmj.records import (apply_overrides, documented, enum_quantity, quantity, validate_fields,
                           with_choice_defaults)
from fesmj.stimulator.devices import (StimulatorDevice, check_device_settings,
                                      device_defaults, device_profile)

__all__ = ["StimulationMode", "RecruitmentShape", "StimulationParams", "StimulationCommand",
           "MuscleInputs", "check_command", "check_command_finite", "muscle_inputs", "recruitment",
           "recruited_fraction",
           "chemical_input", "chemical_rate", "STIM_MAX_CURRENT_MA", "STIM_MAX_PULSE_WIDTH_US",
           "STIM_MAX_FREQUENCY_HZ", "STIM_MAX_DUTY_CYCLE", "STIM_MAX_CHARGE_PER_PHASE_UC",
           "duty_cycle", "charge_per_phase_uc", "beyond_limit", "STIM_MIN_PULSE_WIDTH_US"]


class StimulationMode(enum.Enum):
  """How the chemical input u_ch follows the stimulation (MODEL.md section 5)."""

  ENVELOPE = "envelope"      # u = +U_c while the current is above zero [paper section IV]
  PULSE_TRAIN = "pulse_train"  # u = +U_c for pulse_active_s after each pulse, -U_r between


class RecruitmentShape(enum.Enum):
  """Shape of the recruitment curve alpha(Q) between threshold and saturation charge."""

  LINEAR = "linear"          # alpha = x, x = (Q - Q_th) / (Q_sat - Q_th) clipped to [0, 1]
  SMOOTHSTEP = "smoothstep"  # alpha = 3x^2 - 2x^3: sigmoid-like, C1 at threshold and saturation


# Hard limits of the simulated stimulator. Stimulation outside them is refused, in the
# parameters (StimulationParams) and in every command a controller or command source produces
# at run time (fesmj.stimulator.check_command): the simulator never delivers what a device
# could not.
# The devices are Hasomed's RehaStim 2, RehaStim P24 and RehaMove 3 (read from their public
# interfaces: s2mLab's pyScienceMode and Hasomed's ScienceMode 4 C library) and, for the current,
# the highest-current surface FES stimulator fesmj cites.

#: Largest current (mA) [device]: the ExoStim, a constant-current, charge-balanced biphasic
#: 8-channel surface stimulator for the paralysed lower limb, delivers 0-300 mA (Simcox et al.
#: 2004, J Rehabil Res Dev 41(1):41-52). The paper's I_max = 200 mA lies above the Hasomed
#: stimulators (RehaStim 2: 0-130 mA in pyScienceMode's check; P24 and RehaMove 3: 150 mA) and
#: needs a stimulator of this class. IEC 60601-2-10's 500 V peak output into its 500 ohm test
#: load would allow 1 A: the device, not the standard, sets this bound.
STIM_MAX_CURRENT_MA = 300.0
#: Longest phase (us) [device]: the RehaStim 2's 0-500 us (ScienceMode 2 protocol,
#: StartChannelListMode, as pyScienceMode's Channel checks it), also the top of the 200-500 us
#: used for quadriceps FES. (ScienceMode 4's free waveforms allow longer phases; fesmj's
#: recruitment curve is set for pulses of a few hundred us.)
STIM_MAX_PULSE_WIDTH_US = 500.0
#: Shortest phase (us) [device]: the RehaMove 3's 10 us (ScienceMode 4, '0; 10-65520 us'; the
#: RehaStim 2's is 20 us, fesmj.stimulator.devices). A shorter pulse width is no stimulation a
#: cited device delivers (1e-300 us was read as a setting before); the command's own 0 us, no
#: pulse, is a command, not this setting.
STIM_MIN_PULSE_WIDTH_US = 10.0
#: Highest pulse rate (Hz) [device]: 2000 Hz, the shortest channel period of 0.5 ms of the
#: RehaMove 3 (ScienceMode 4 C library, ``Smpt_ml_channel_config.period`` [0.5-16383] ms) and of
#: the RehaStim P24 (pyScienceMode's 0.5-2000 Hz check).
STIM_MAX_FREQUENCY_HZ = 2000.0
#: Largest duty cycle PW * f of one channel (-) [derived]: the stimulators above send biphasic,
#: charge-balanced pulses, two phases of PW each, and both must fit in the period 1/f
#: (2 PW f <= 1); ScienceMode 4 stops a channel whose pulse does not fit its period
#: (``Smpt_Ml_Channel_State_Timeout_Error``).
STIM_MAX_DUTY_CYCLE = 0.5
#: Largest charge per phase I * PW (uC) [device]: 65 uC, the most one phase of a RehaStim 2
#: carries (130 mA x 500 us, its two limits above). Charge per phase, more than current or pulse
#: width alone, is what bounds surface FES in practice (100 mA x 500 us = 50 uC is a usual
#: strong setting); the paper's I_max at the default pulse width, 200 mA x 300 us = 60 uC, fits.
#: So 300 mA is allowed with pulses up to 216 us only.
STIM_MAX_CHARGE_PER_PHASE_UC = 65.0


def duty_cycle(pulse_width_us: float, frequency_hz: float) -> float:
  """Fraction of time one phase of a pulse train is on, PW * f (-)."""
  return pulse_width_us * frequency_hz / 1e6  # us * Hz; exact at the bounds' round numbers


def charge_per_phase_uc(current_ma: float, pulse_width_us: float) -> float:
  """Charge of one phase of a rectangular pulse, I * PW (uC)."""
  return current_ma * pulse_width_us / 1e3  # mA * us = nC


def beyond_limit(value: float, limit: float) -> bool:
  """``value > limit``, allowing the rounding of a value computed at the limit (a current
  Q_max / PW, a pulse width D_max / f): 1e-12 relative, far below any physical difference."""
  return value > limit * (1.0 + 1e-12)


def _set_by_user(record: Any, names: tuple[str, ...]) -> str:
  """The first of ``names`` whose value differs from its field's default (else the first): the
  field a cross-field error names, since that is the one the user set."""
  defaults = {f.name: f.default for f in dataclasses.fields(record)}
  return next((n for n in names if getattr(record, n) != defaults[n]), names[0])


@documented
@dataclasses.dataclass(frozen=True)
class StimulationParams:
  """Stimulator limits, recruitment curve and chemical input (MODEL.md section 5).

  ``pulse_width_us`` is the one pulse-width setting of a run: every command the controllers and
  the open-loop scenarios make carries it. Current, pulse width and frequency have hard upper
  bounds, and so have the duty cycle PW * f and the charge per phase I_max * PW (the
  ``STIM_MAX_*`` constants of this module, each with its source).
  """

  max_current_ma: float = quantity(
      200.0, "mA", lo=0.0, lo_open=True, hi=STIM_MAX_CURRENT_MA,
      limit="the most a cited surface FES stimulator (the ExoStim) delivers",
      source=f"[paper] I_max, above the RehaStim 2's 130 mA and the RehaMove 3's 150 mA. Bound "
             f"<= {STIM_MAX_CURRENT_MA:g} mA: the ExoStim's 0-300 mA (Simcox et al. 2004, J "
             "Rehabil Res Dev 41(1):41-52), the highest-current surface FES stimulator cited; "
             f"with pulse_width_us, I_max * PW <= {STIM_MAX_CHARGE_PER_PHASE_UC:g} uC per phase "
             "(STIM_MAX_CHARGE_PER_PHASE_UC: the RehaStim 2's 130 mA x 500 us)")
  pulse_width_us: float = quantity(
      300.0, "us", lo=STIM_MIN_PULSE_WIDTH_US, hi=STIM_MAX_PULSE_WIDTH_US,
      limit="the RehaMove 3's shortest phase to the RehaStim 2's longest",
      source="[choice] pulse width of every pulse of the run: 300 us lies in the 200-500 us used "
             "for surface and implanted quadriceps FES. Bound >= "
             f"{STIM_MIN_PULSE_WIDTH_US:g} us: the RehaMove 3's shortest phase (ScienceMode 4). "
             f"Bound <= {STIM_MAX_PULSE_WIDTH_US:g} us: "
             "the RehaStim 2's 0-500 us (ScienceMode 2 protocol via pyScienceMode); with "
             f"frequency_hz, PW * f <= {STIM_MAX_DUTY_CYCLE:g} (STIM_MAX_DUTY_CYCLE), with "
             f"max_current_ma, I_max * PW <= {STIM_MAX_CHARGE_PER_PHASE_UC:g} uC")
  threshold_charge_uc: float = quantity(
      6.0, "uC", lo=0.0,
      source="[choice] Q_th: recruitment starts at 20 mA with 300 us (MODEL.md section 8)")
  saturation_charge_uc: float = quantity(
      45.0, "uC", lo=0.0, lo_open=True,
      source="[choice] Q_sat: full recruitment at 150 mA with 300 us (MODEL.md section 8)")
  recruitment: RecruitmentShape = enum_quantity(
      RecruitmentShape.LINEAR, "[choice] linear in charge I*PW, as MODEL.md section 5 suggests")
  contraction_rate_per_s: float = quantity(
      30.0, "1/s", lo=0.0, lo_open=True,
      source="[choice] U_c. With D about 2.2 the isometric force time constant is D/U_c ~ 75 ms "
             "(MODEL.md section 8 used 30/s)")
  relaxation_rate_per_s: float = quantity(
      15.0, "1/s", lo=0.0, lo_open=True,
      source="[choice] U_r. Relaxation time constant 1/U_r ~ 67 ms late in the decay, slower "
             "early while k_c is high: half-relaxation 57-65 ms from 50-100% force, 90-10% in "
             "0.17 s; MODEL.md section 8 used 15/s. A slower U_r (10/s) would lengthen "
             "relaxation toward 0.1 s at the cost of control bandwidth")
  mode: StimulationMode = enum_quantity(
      StimulationMode.ENVELOPE, "[paper] envelope; pulse_train is a fesmj extension")
  frequency_hz: float = quantity(
      30.0, "Hz", lo=0.0, lo_open=True, hi=STIM_MAX_FREQUENCY_HZ,
      limit="a period of 0.5 ms, the shortest of the RehaMove 3 and the P24",
      source="[choice] 30 Hz, a usual tetanic FES frequency; pulse_train mode and the charge "
             f"metric. Bound <= {STIM_MAX_FREQUENCY_HZ:g} Hz: the 0.5 ms shortest channel period "
             "of the RehaMove 3 (ScienceMode 4 C library) and the RehaStim P24 (pyScienceMode); "
             f"with pulse_width_us, PW * f <= {STIM_MAX_DUTY_CYCLE:g} (STIM_MAX_DUTY_CYCLE)")
  pulse_active_s: float = quantity(
      0.012, "s", lo=0.0, lo_open=True,
      source="[choice] tau_c: u = +U_c for 12 ms after each pulse (a calcium transient of the "
             "order of ten milliseconds); pulse_train mode")
  device: StimulatorDevice = enum_quantity(
      StimulatorDevice.IDEAL, "[paper] ideal: any value at every control instant; rehastim2 and "
      "rehamove3 deliver one pulse per period on their grid (fesmj.stimulator.devices)")
  command_latency_s: float = quantity(
      0.0, "s", lo=0.0, hi=1.0, limit="at most 1 s",
      source="[paper] 0 for the ideal stimulator; a device's own figure when one is chosen "
             "(fesmj.stimulator.devices.DEVICES): time from sending a command to the device "
             "holding it, rounded to whole physics steps")

  def __post_init__(self):
    validate_fields(self)
    check_device_settings(self)
    if self.saturation_charge_uc <= self.threshold_charge_uc:
      raise InputError("StimulationParams.saturation_charge_uc", self.saturation_charge_uc,
                       f"> threshold_charge_uc = {self.threshold_charge_uc:g} uC")
    pw, f, i_max = self.pulse_width_us, self.frequency_hz, self.max_current_ma
    if beyond_limit(duty_cycle(pw, f), STIM_MAX_DUTY_CYCLE):
      name = _set_by_user(self, ("pulse_width_us", "frequency_hz"))
      bound = (f"pulse_width_us <= {STIM_MAX_DUTY_CYCLE * 1e6 / f:.6g} us at frequency_hz = "
               f"{f:g} Hz" if name == "pulse_width_us" else
               f"frequency_hz <= {STIM_MAX_DUTY_CYCLE * 1e6 / pw:.6g} Hz at pulse_width_us = "
               f"{pw:g} us")
      raise InputError(f"StimulationParams.{name}", getattr(self, name),
                       f"{bound}: a duty cycle PW * f <= {STIM_MAX_DUTY_CYCLE:g} (both phases "
                       f"of a biphasic pulse within its period), here {duty_cycle(pw, f):.6g}")
    if beyond_limit(charge_per_phase_uc(i_max, pw), STIM_MAX_CHARGE_PER_PHASE_UC):
      name = _set_by_user(self, ("pulse_width_us", "max_current_ma"))
      q = STIM_MAX_CHARGE_PER_PHASE_UC
      bound = (f"pulse_width_us <= {q * 1e3 / i_max:.6g} us at max_current_ma = {i_max:g} mA"
               if name == "pulse_width_us" else
               f"max_current_ma <= {q * 1e3 / pw:.6g} mA at pulse_width_us = {pw:g} us")
      raise InputError(f"StimulationParams.{name}", getattr(self, name),
                       f"{bound}: a charge per phase I_max * PW <= {q:g} uC (the RehaStim 2's "
                       f"130 mA x 500 us), here {charge_per_phase_uc(i_max, pw):.6g} uC")


  def with_overrides(self, overrides: Mapping[str, Any]) -> "StimulationParams":
    """A copy with overrides of this record's fields (keys without the ``stim.`` prefix).

    Choosing a device (``device``) first sets its defaults (:func:`device_defaults`: pulse-train
    chemical input, the device's command latency and largest current) for the fields the
    overrides do not set themselves.
    """
    overrides = with_choice_defaults(overrides, "device", StimulatorDevice, device_defaults,
                                     "stim.")
    return apply_overrides(self, overrides, prefix="stim.")

  @property
  def profile(self):
    """The device's :class:`~fesmj.stimulator.devices.DeviceProfile` (None: ideal)."""
    return device_profile(self.device)


def recruitment(current_ma: float, pulse_width_us: float, stim: StimulationParams) -> float:
  """Recruited fibre fraction alpha = R(I, PW) in [0, 1] (MODEL.md section 5) [choice].

  Monotone in the charge Q = I PW (uC): zero up to the threshold Q_th, one from the saturation
  Q_sat, ``stim.recruitment`` in between (:func:`recruited_fraction`).
  """
  return recruited_fraction(current_ma, pulse_width_us, stim.threshold_charge_uc,
                            stim.saturation_charge_uc,
                            stim.recruitment is RecruitmentShape.SMOOTHSTEP)


def recruited_fraction(current_ma: float, pulse_width_us: float, threshold_uc: float,
                       saturation_uc: float, smoothstep: bool) -> float:
  """:func:`recruitment` on plain numbers (also compiled by :mod:`fesmj.loop.fast`)."""
  charge_uc = current_ma * pulse_width_us * 1e-3  # mA * us = nC
  span_uc = saturation_uc - threshold_uc
  x = (charge_uc - threshold_uc) / span_uc
  if x <= 0.0:
    return 0.0
  if x >= 1.0:
    return 1.0
  if smoothstep:
    return x * x * (3.0 - 2.0 * x)
  return x


def chemical_input(current_ma: float, time_s: float, stim: StimulationParams) -> float:
  """Chemical control input u_ch (1/s) of one muscle (MODEL.md section 5).

  Envelope mode [paper section IV: "activated when the current is above zero"]: +U_c while
  I > 0, -U_r otherwise. Pulse-train mode: pulses at t = k/f on the stimulator's clock; u = +U_c
  during ``pulse_active_s`` after each pulse while I > 0, -U_r between pulses and when off.
  """
  return chemical_rate(current_ma, time_s, stim.contraction_rate_per_s,
                       stim.relaxation_rate_per_s, stim.mode is StimulationMode.PULSE_TRAIN,
                       stim.frequency_hz, stim.pulse_active_s)


def chemical_rate(current_ma: float, time_s: float, contraction_rate: float,
                  relaxation_rate: float, pulse_train: bool, frequency_hz: float,
                  pulse_active_s: float) -> float:
  """:func:`chemical_input` on plain numbers (also compiled by :mod:`fesmj.loop.fast`)."""
  if current_ma <= 0.0:
    return -relaxation_rate
  if pulse_train:
    period = 1.0 / frequency_hz
    phase = time_s - math.floor(time_s * frequency_hz) * period
    if phase >= pulse_active_s:
      return -relaxation_rate
  return contraction_rate


@dataclasses.dataclass(frozen=True)
class StimulationCommand:
  """What a stimulator is told: current per muscle (mA) and a pulse width (us).

  The controllers and the open-loop scenarios put ``stim.pulse_width_us`` in every command; a
  command made by hand defaults to the default of :attr:`StimulationParams.pulse_width_us`.
  """

  current_q_ma: float = 0.0
  current_h_ma: float = 0.0
  pulse_width_us: float = StimulationParams.pulse_width_us  # the record's default, one source


@dataclasses.dataclass(frozen=True)
class MuscleInputs:
  """The paper's control vector U given directly, bypassing stimulator and recruitment.

  For studies of the muscle model itself. ``u_*`` chemical inputs (1/s, finite), ``alpha_*``
  recruited fractions in [0, 1].
  """

  u_q: float
  alpha_q: float
  u_h: float
  alpha_h: float

  def __post_init__(self):
    for name in ("u_q", "u_h"):
      value = getattr(self, name)
      if not math.isfinite(value):
        raise InputError(f"MuscleInputs.{name}", value, "a finite chemical input (1/s)")
    for name in ("alpha_q", "alpha_h"):
      value = getattr(self, name)
      if not (math.isfinite(value) and 0.0 <= value <= 1.0):
        raise InputError(f"MuscleInputs.{name}", value, "a recruited fraction 0 <= alpha <= 1")

  def as_tuple(self) -> tuple[float, float, float, float]:
    return (self.u_q, self.alpha_q, self.u_h, self.alpha_h)


def _finite(x) -> bool:
  """A finite real number (numpy scalars included), not a bool or None."""
  return isinstance(x, numbers.Real) and not isinstance(x, bool) and math.isfinite(x)


def check_command(command: StimulationCommand, stim: StimulationParams, time_s: float) -> None:
  """Raises :class:`InputError` unless the stimulator can deliver ``command``.

  The limits are those of :class:`StimulationParams` and its hard bounds (``fesmj.stimulator``
  ``STIM_MAX_*``): 0 <= I <= ``stim.max_current_ma`` for both muscles, 0 < PW <= 500 us, a duty
  cycle PW * ``stim.frequency_hz`` <= 0.5 and a charge per phase I * PW <= 65 uC. Every command
  a controller or a command source makes at run time passes here before it reaches a muscle.
  """
  at = f"(at t={time_s:g} s)"
  for name in ("current_q_ma", "current_h_ma"):
    value = getattr(command, name)
    if not (_finite(value) and 0.0 <= value <= stim.max_current_ma):
      raise InputError(f"command.{name}", value,
                       f"0 <= I <= max_current_ma = {stim.max_current_ma:g} mA {at}")
  pw = command.pulse_width_us
  if not (_finite(pw) and 0.0 < pw <= STIM_MAX_PULSE_WIDTH_US):
    raise InputError("command.pulse_width_us", pw,
                     f"a finite pulse width > 0 and <= {STIM_MAX_PULSE_WIDTH_US:g} us, the "
                     f"RehaStim 2's longest phase {at}")
  if beyond_limit(duty_cycle(pw, stim.frequency_hz), STIM_MAX_DUTY_CYCLE):
    raise InputError("command.pulse_width_us", pw,
                     f"<= {STIM_MAX_DUTY_CYCLE * 1e6 / stim.frequency_hz:.6g} us at frequency_hz = "
                     f"{stim.frequency_hz:g} Hz: a duty cycle PW * f <= {STIM_MAX_DUTY_CYCLE:g} "
                     f"{at}")
  for name in ("current_q_ma", "current_h_ma"):
    value = getattr(command, name)
    if beyond_limit(charge_per_phase_uc(value, pw), STIM_MAX_CHARGE_PER_PHASE_UC):
      raise InputError(f"command.{name}", value,
                       f"<= {STIM_MAX_CHARGE_PER_PHASE_UC * 1e3 / pw:.6g} mA at pulse_width_us = "
                       f"{pw:g} us: a charge per phase I * PW <= "
                       f"{STIM_MAX_CHARGE_PER_PHASE_UC:g} uC {at}")


def check_command_finite(command: StimulationCommand, time_s: float) -> None:
  """Raises :class:`InputError` unless every value of ``command`` is a finite number: what a
  device needs (it clips the rest into its range, :mod:`fesmj.stimulator.devices`)."""
  for name in ("current_q_ma", "current_h_ma", "pulse_width_us"):
    value = getattr(command, name)
    if not _finite(value):
      raise InputError(f"command.{name}", value, f"a finite number (at t={time_s:g} s); the "
                       "device clips a finite value into its range")


def muscle_inputs(command: StimulationCommand, time_s: float,
                  stim: StimulationParams) -> tuple[float, float, float, float]:
  """The paper's control vector U = (u_q, alpha_q, u_h, alpha_h) for one command.

  Units: u in 1/s, alpha dimensionless. The command must have passed :func:`check_command`.
  """
  pw = command.pulse_width_us
  return (chemical_input(command.current_q_ma, time_s, stim),
          recruitment(command.current_q_ma, pw, stim),
          chemical_input(command.current_h_ma, time_s, stim),
          recruitment(command.current_h_ma, pw, stim))
