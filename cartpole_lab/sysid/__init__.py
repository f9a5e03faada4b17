"""System identification: fit the model's parameters to logs of the fixed-rate loop."""

from cartpole_lab.sysid.identify import (
    ACTUATOR_FIELDS,
    CHI2_LIMIT,
    DEFAULT_FIT,
    FITTABLE,
    FORCE_SOURCES,
    IdentificationResult,
    ParameterEstimate,
    actuator_response,
    delay_scan,
    identify,
)
from cartpole_lab.sysid.log import (
    LOG_COLUMNS,
    MAX_LOG_BYTES,
    MAX_LOG_ROWS,
    PHYSICAL_LIMITS,
    STATE_COLUMNS,
    TrajectoryLog,
    check_physical,
    read_log,
    write_log,
)

__all__ = [
    "ACTUATOR_FIELDS",
    "CHI2_LIMIT",
    "DEFAULT_FIT",
    "FITTABLE",
    "FORCE_SOURCES",
    "LOG_COLUMNS",
    "MAX_LOG_BYTES",
    "MAX_LOG_ROWS",
    "PHYSICAL_LIMITS",
    "STATE_COLUMNS",
    "IdentificationResult",
    "ParameterEstimate",
    "TrajectoryLog",
    "actuator_response",
    "check_physical",
    "delay_scan",
    "identify",
    "read_log",
    "write_log",
]
