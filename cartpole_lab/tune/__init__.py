"""Hyper-parameter tuning of DDQN with Optuna (``cartpole-lab tune``).

- :mod:`~cartpole_lab.tune.space`: the search-space TOML (``studies/tune/NAME.toml``);
- :mod:`~cartpole_lab.tune.objective`: one trial, its seeds trained together, judged by the
  aggregate normalised area under the greedy curve, pruned on intermediate values;
- :mod:`~cartpole_lab.tune.search`: the Optuna study (RDB storage, resume, parallel workers);
- :mod:`~cartpole_lab.tune.report`: ``report/tune/<study-name>/``;
- :mod:`~cartpole_lab.tune.presets`: ``--save-preset NAME`` into the presets file.

Optuna is imported only inside the functions that need it.
"""

from cartpole_lab.tune.presets import PRESETS_PATH, save_preset
from cartpole_lab.tune.report import best_trials, trial_config, write_report
from cartpole_lab.tune.search import default_storage, open_study, tune
from cartpole_lab.tune.space import SpaceError, TuneSpace, load_space, parse_space

__all__ = [
    "PRESETS_PATH",
    "SpaceError",
    "TuneSpace",
    "best_trials",
    "default_storage",
    "load_space",
    "open_study",
    "parse_space",
    "save_preset",
    "trial_config",
    "tune",
    "write_report",
]
