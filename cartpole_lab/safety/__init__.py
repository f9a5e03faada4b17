"""Safety filters: keep the cart on its track and the pole recoverable, whatever the policy does.

- :class:`PredictiveSafetyFilter` (``"mpsf"``): the force nearest the proposal after which a
  backup controller provably (on the nonlinear model, over a horizon, into an invariant set)
  keeps the constraints; the backup's force, flagged, where none is certified.
- :class:`BarrierSafetyFilter` (``"cbf"``): a discrete-time control barrier function on the
  track and angle limits, its one-input QP solved in closed form.
- :func:`safe` wraps any policy; :class:`SafeAction` / :class:`SafeActionVector` any environment
  (``gymnasium.make(id, safety={...})``); :class:`SafetyStats` measures violations,
  interventions and the filter's time; :mod:`cartpole_lab.safety.envelope` guards the rig's loop.

See ``docs/safety.md``.
"""

from cartpole_lab.safety.backup import Backup, design_backup
from cartpole_lab.safety.barrier import BarrierSafetyFilter
from cartpole_lab.safety.base import FilterStep, SafetyFilter, start_corners
from cartpole_lab.safety.factory import filter_for_env, make_filter
from cartpole_lab.safety.limits import BACKUP_KINDS, FILTER_KINDS, SafetyConfig, SafetyLimits
from cartpole_lab.safety.measures import VIOLATION_KINDS, SafetyStats
from cartpole_lab.safety.monitor import PassThroughFilter
from cartpole_lab.safety.policy import SafePolicy, safe
from cartpole_lab.safety.predictive import PredictiveSafetyFilter
from cartpole_lab.safety.wrappers import (
    SafeAction,
    SafeActionVector,
    apply_safety,
    observed_states,
    safety_filter_name,
    with_safety,
)

__all__ = [
    "BACKUP_KINDS",
    "FILTER_KINDS",
    "VIOLATION_KINDS",
    "Backup",
    "BarrierSafetyFilter",
    "FilterStep",
    "PassThroughFilter",
    "PredictiveSafetyFilter",
    "SafeAction",
    "SafeActionVector",
    "SafePolicy",
    "SafetyConfig",
    "SafetyFilter",
    "SafetyLimits",
    "SafetyStats",
    "apply_safety",
    "design_backup",
    "filter_for_env",
    "make_filter",
    "observed_states",
    "safe",
    "safety_filter_name",
    "start_corners",
    "with_safety",
]
