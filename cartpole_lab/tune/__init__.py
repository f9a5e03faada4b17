"""Hyper-parameter tuning of DDQN with Optuna (``cartpole-lab tune``).

- :mod:`~cartpole_lab.tune.space`: the search-space TOML (``studies/tune/NAME.toml``);
- :mod:`~cartpole_lab.tune.objectives`: the objectives by name (``auc``, the default; the keeping
  ones ``last-half``, ``last``, ``reach-keep``, ``speed-keep``, over at least 5 seeds), each a
  per-seed score of the greedy curve;
- :mod:`~cartpole_lab.tune.objective`: one trial, its seeds trained together, judged by the
  aggregate over the seeds of the space's objective, pruned on intermediate values;
- :mod:`~cartpole_lab.tune.search`: the Optuna study (RDB storage, resume, parallel workers);
- :mod:`~cartpole_lab.tune.report`: ``report/tune/<study-name>/``;
- :mod:`~cartpole_lab.tune.presets`: ``--save-preset NAME`` into the presets file.

Optuna is imported only inside the functions that need it.
"""

from cartpole_lab.tune.objectives import OBJECTIVES, get_objective, known_objectives
from cartpole_lab.tune.presets import PRESETS_PATH, save_preset
from cartpole_lab.tune.report import best_trials, trial_config, write_report
from cartpole_lab.tune.search import default_storage, open_study, tune
from cartpole_lab.tune.space import SpaceError, TuneSpace, load_space, parse_space

__all__ = [
    "OBJECTIVES",
    "PRESETS_PATH",
    "SpaceError",
    "TuneSpace",
    "best_trials",
    "default_storage",
    "get_objective",
    "known_objectives",
    "load_space",
    "open_study",
    "parse_space",
    "save_preset",
    "trial_config",
    "tune",
    "write_report",
]
