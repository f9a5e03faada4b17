"""The path to a lab's rig: plants, the fixed-rate loop, the serial frame, a fake rig and the firmware.

::

    from cartpole_lab import load_policy
    from cartpole_lab.rig import SimulatedPlant, run_loop
    result = run_loop(load_policy("lqr", action="continuous"), SimulatedPlant(), 50, 30,
                      log="run.csv", realtime=False)        # simulated time: deterministic
    result = run_loop(load_policy("lqr", action="continuous"), SimulatedPlant(realtime=True), 50, 30)

See ``docs/hardware.md``.
"""

from cartpole_lab.export.describe import training_dt
from cartpole_lab.rig.excitation import PRBS, Chirp, Excitation, parse_excitation
from cartpole_lab.rig.fake_rig import FakeRig, LinkFaults, open_pty
from cartpole_lab.rig.firmware import FirmwareError, build_host_rig, cached_host_rig, firmware_dir
from cartpole_lab.rig.frame import FrameDecoder, crc16_ccitt, decode_info, decode_status, encode
from cartpole_lab.rig.loop import LOG_COLUMNS, LoopResult, action_to_force, run_loop
from cartpole_lab.rig.plant import (
    RIG_FIELDS,
    Plant,
    PlantError,
    PlantTimeout,
    Reading,
    RigEffects,
    SimulatedPlant,
)
from cartpole_lab.rig.rate_check import RateMismatchError, check_training_rate
from cartpole_lab.rig.serial_plant import SerialPlant, link_defaults

__all__ = [
    "LOG_COLUMNS",
    "PRBS",
    "RIG_FIELDS",
    "Chirp",
    "Excitation",
    "FakeRig",
    "FirmwareError",
    "FrameDecoder",
    "LinkFaults",
    "LoopResult",
    "Plant",
    "PlantError",
    "PlantTimeout",
    "RateMismatchError",
    "Reading",
    "RigEffects",
    "SerialPlant",
    "SimulatedPlant",
    "action_to_force",
    "build_host_rig",
    "cached_host_rig",
    "check_training_rate",
    "crc16_ccitt",
    "decode_info",
    "decode_status",
    "encode",
    "firmware_dir",
    "link_defaults",
    "open_pty",
    "parse_excitation",
    "run_loop",
    "training_dt",
]
