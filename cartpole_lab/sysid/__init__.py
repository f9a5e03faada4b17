"""System identification: fit the model's parameters to logs of the fixed-rate loop."""

from cartpole_lab.sysid.identify import (
    ACTUATOR_FIELDS,
    DEFAULT_FIT,
    FITTABLE,
    IdentificationResult,
    ParameterEstimate,
    actuator_response,
    identify,
)
from cartpole_lab.sysid.log import LOG_COLUMNS, STATE_COLUMNS, TrajectoryLog, read_log, write_log

__all__ = [
    "ACTUATOR_FIELDS",
    "DEFAULT_FIT",
    "FITTABLE",
    "LOG_COLUMNS",
    "STATE_COLUMNS",
    "IdentificationResult",
    "ParameterEstimate",
    "TrajectoryLog",
    "actuator_response",
    "identify",
    "read_log",
    "write_log",
]
