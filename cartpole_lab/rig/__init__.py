"""The path to a lab's rig: plants, the fixed-rate loop, the serial frame and a fake rig.

::

    from cartpole_lab import load_policy
    from cartpole_lab.rig import SimulatedPlant, run_loop
    result = run_loop(load_policy("lqr", action="continuous"), SimulatedPlant(), 50, 30,
                      log="run.csv", realtime=False)

See ``docs/hardware.md``.
"""

from cartpole_lab.rig.excitation import PRBS, Chirp, Excitation, parse_excitation
from cartpole_lab.rig.fake_rig import FakeRig, LinkFaults, open_pty
from cartpole_lab.rig.frame import FrameDecoder, crc16_ccitt, encode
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
from cartpole_lab.rig.serial_plant import SerialPlant

__all__ = [
    "LOG_COLUMNS",
    "PRBS",
    "RIG_FIELDS",
    "Chirp",
    "Excitation",
    "FakeRig",
    "FrameDecoder",
    "LinkFaults",
    "LoopResult",
    "Plant",
    "PlantError",
    "PlantTimeout",
    "Reading",
    "RigEffects",
    "SerialPlant",
    "SimulatedPlant",
    "action_to_force",
    "crc16_ccitt",
    "encode",
    "open_pty",
    "parse_excitation",
    "run_loop",
]
