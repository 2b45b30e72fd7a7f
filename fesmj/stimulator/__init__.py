"""The stimulator: its parameters and hard limits (:mod:`fesmj.stimulator.params`) and the
devices between a controller and the muscle (:mod:`fesmj.stimulator.devices`: the ``ideal``
stimulator of the paper and the RehaStim 2 and RehaMove 3 profiles, with their grids, ranges,
pulse clock and command latency), and a command as the channel records a device update takes
(:mod:`fesmj.stimulator.channels`).

May use: :mod:`fesmj.stimulator.params`, :mod:`fesmj.stimulator.devices`,
:mod:`fesmj.stimulator.channels`.
"""

from fesmj.stimulator.channels import Channel, ChannelMode, channels_of, command_of
from fesmj.stimulator.devices import (DEVICES, DeviceProfile, StimulatorDevice, device_defaults,
                                      device_profile)
from fesmj.stimulator.params import (STIM_MAX_CHARGE_PER_PHASE_UC, STIM_MAX_CURRENT_MA,
                                     STIM_MAX_DUTY_CYCLE, STIM_MAX_FREQUENCY_HZ,
                                     STIM_MAX_PULSE_WIDTH_US, MuscleInputs, RecruitmentShape,
                                     StimulationCommand, StimulationMode, StimulationParams,
                                     beyond_limit, charge_per_phase_uc, check_command,
                                     check_command_finite,
                                     chemical_input, chemical_rate, duty_cycle, muscle_inputs,
                                     recruited_fraction, recruitment)

__all__ = ["StimulationMode", "RecruitmentShape", "StimulationParams", "StimulationCommand",
           "MuscleInputs", "check_command", "check_command_finite", "muscle_inputs", "recruitment",
           "recruited_fraction",
           "chemical_input", "chemical_rate", "STIM_MAX_CURRENT_MA", "STIM_MAX_PULSE_WIDTH_US",
           "STIM_MAX_FREQUENCY_HZ", "STIM_MAX_DUTY_CYCLE", "STIM_MAX_CHARGE_PER_PHASE_UC",
           "duty_cycle", "charge_per_phase_uc", "beyond_limit", "StimulatorDevice",
           "DeviceProfile", "DEVICES", "device_profile", "Channel", "ChannelMode", "channels_of",
           "command_of", "device_defaults"]
