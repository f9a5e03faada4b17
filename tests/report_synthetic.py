"""Synthetic run records with known values, written in the study runner's layout (for report tests).

Study ``synth``: methods ``hc`` (hill climbing), ``ddqn``, ``ddqn-hc`` (DDQN with a hill-climbing
prefill), ``ddqn-report`` (DDQN with the report's defects on) and ``lqr`` (a controller), one
variant ``nominal``, seeds 0..4 (``ddqn`` seed 4 failed). Known values:

- final greedy return of seed ``s``: ``FINAL[method] + 10 * s`` (every final episode equal);
- training returns: ``ddqn-hc`` gets 500 from episode 1 (solves both criteria at episode 100),
  ``ddqn`` 100 for 100 episodes then 500 (the window mean after episode 100 + k is 100 + 4k: it
  solves 195 at episode 124, env step 22,000, and 475 at episode 194, env step 57,000;
  ``ddqn-hc`` solves both at episode 100, env step 55,000 with the teacher's 5,000),
  ``ddqn-report`` and ``hc`` 50 throughout (never solve);
- env steps = cumulative lengths (length = return) plus ``TEACHER_STEPS`` for ``ddqn-hc``;
- greedy evaluations (one row each, as the runner writes them) at training episodes 0, 50, ...,
  300 (:data:`GREEDY`): ``ddqn-hc`` 500 from episode 0 (reached after the teacher's 5,000 steps,
  own steps 0), ``ddqn`` 10, 100, 100, 500, 500, 200, 500 (first at 475 at episode 150, env step
  35,000; stability 2/3 after it; best - last gap 0), ``hc`` and ``ddqn-report`` 50 (never); the
  common AUC budget is 15,000 steps (``hc``'s last evaluation), where the normalised areas are
  ``ddqn`` 0.14, ``ddqn-hc`` 2/3 and ``hc`` 0.1;
- best checkpoint (agents): final return + 20 on the same final episodes;
- robustness condition ``heavy`` = final return - 100; control effort 2 + method index;
- every complete run took 2 s, all between 00:00:00 and 00:01:40 (100 s elapsed).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from cartpole_lab.study import store

STUDY = "synth"
SEEDS = (0, 1, 2, 3, 4)
EPISODES = 300
TEACHER_STEPS = 5000
FINAL_EPISODES = 10
FINAL = {"hc": 150.0, "ddqn": 300.0, "ddqn-hc": 450.0, "ddqn-report": 100.0, "lqr": 460.0}
METHODS = {
    "hc": {"kind": "agent", "trainer": "hill-climbing", "options": {}},
    "ddqn": {"kind": "agent", "trainer": "ddqn", "options": {}},
    "ddqn-hc": {
        "kind": "agent",
        "trainer": "ddqn",
        "options": {"prefill_episodes": 50, "teacher": "hill-climbing"},
    },
    "ddqn-report": {
        "kind": "agent",
        "trainer": "ddqn",
        "options": {"epsilon_decay_per_update": True, "truncation_as_terminal": True},
    },
    "lqr": {"kind": "controller", "policy": "lqr", "options": {}},
}
FAILED = ("ddqn", 4)
ERROR_MESSAGE = "episode 17: loss is nan"


EVAL_EVERY = 50
GREEDY = {
    "ddqn-hc": [500.0] * 7,
    "ddqn": [10.0, 100.0, 100.0, 500.0, 500.0, 200.0, 500.0],
    "hc": [50.0] * 7,
    "ddqn-report": [50.0] * 7,
}
"""Mean greedy return at training episodes 0, 50, ..., 300."""
BEST_BONUS = 20.0


def train_returns(method: str) -> np.ndarray:
    """The training returns of every seed of ``method``."""
    if method == "ddqn-hc":
        return np.full(EPISODES, 500.0)
    if method == "ddqn":
        return np.r_[np.full(100, 100.0), np.full(EPISODES - 100, 500.0)]
    return np.full(EPISODES, 50.0)


# the headers of the run files the synthetic study writes
EPISODES_CSV_COLUMNS = (
    "episode env_steps return length terminated truncated epsilon loss wall_seconds teacher_steps"
).split()
EVALUATIONS_CSV_COLUMNS = (
    "eval_index train_episode env_steps episodes seed mean_return std_return min_return max_return "
    "teacher_steps"
).split()
FINAL_CSV_COLUMNS = (
    "condition checkpoint episode seed return length terminated truncated control_effort"
).split()


def _write_csv(path: Path, header: list[str], rows: list[list[object]]) -> None:
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def reseal(runs_dir: Path) -> None:
    """Re-seal every complete run under ``runs_dir`` after a test edited its files (the report
    loader trusts only records whose checksums verify, as the runner writes them)."""
    for summary in sorted(Path(runs_dir).rglob("summary.json")):
        store.seal_run(summary.parent)


def write_synthetic_study(runs_dir: Path, with_failure: bool = True, teacher: str = "hill-climbing") -> Path:
    """Write the ``synth`` study under ``runs_dir`` (``ddqn-hc``'s teacher: ``teacher``)."""
    root = Path(runs_dir) / STUDY
    root.mkdir(parents=True, exist_ok=True)
    run_ids = []
    for mi, (method, spec) in enumerate(METHODS.items()):
        for seed in SEEDS:
            run_id = f"{method}-nominal-s{seed}-0000{mi}{seed}ab"
            run_ids.append(run_id)
            d = root / run_id
            d.mkdir()
            config = {"schema": 1, "method": method, "variant": "nominal", "seed": seed, **spec}
            if method == "ddqn-hc":
                config["options"] = {**spec["options"], "teacher": teacher}
            (d / "config.json").write_text(json.dumps(config))
            if with_failure and (method, seed) == FAILED:
                (d / "error.json").write_text(
                    json.dumps(
                        {"status": "failed", "error": {"type": "TrainingDiverged", "message": ERROR_MESSAGE}}
                    )
                )
                continue
            ep_rows, ev_rows = [], []
            if spec["kind"] == "agent":
                r = train_returns(method)
                steps = np.cumsum(r) + (TEACHER_STEPS if method == "ddqn-hc" else 0)
                charged = TEACHER_STEPS if method == "ddqn-hc" else 0
                for i in range(EPISODES):
                    ep_rows.append(
                        [i + 1, int(steps[i]), r[i], int(r[i]), False, r[i] == 500, 0.1, 0.5, 0.01, charged]
                    )
                for k, value in enumerate(GREEDY[method]):
                    episode = k * EVAL_EVERY
                    at = charged if episode == 0 else int(steps[episode - 1])
                    ev_rows.append([k, episode, at, 10, 2_000_000, value, 0.0, value, value, charged])
            _write_csv(d / "episodes.csv", EPISODES_CSV_COLUMNS, ep_rows)
            _write_csv(d / "evaluations.csv", EVALUATIONS_CSV_COLUMNS, ev_rows)
            final = FINAL[method] + 10 * seed
            rows = []
            targets = [("variant", "last", final), ("heavy", "last", final - 100)]
            if spec["kind"] == "agent":
                targets.append(("variant", "best", final + BEST_BONUS))
            for cond, checkpoint, value in targets:
                for k in range(FINAL_EPISODES):
                    rows.append(
                        [cond, checkpoint, k, 2000 + k, value, int(value), False, value == 500, 2.0 + mi]
                    )
            _write_csv(d / "final.csv", FINAL_CSV_COLUMNS, rows)
            summary = {
                "final": {
                    "variant": {"mean_return": final, "episodes": FINAL_EPISODES},
                    "heavy": {"mean_return": final - 100, "episodes": FINAL_EPISODES},
                },
                "timing": {
                    "training_seconds": 1.5,
                    "evaluation_seconds": 0.5,
                    "wall_seconds": 2.0,
                    "pid": 12345,
                    "started_at": "2026-01-01T00:00:00+00:00",
                    "finished_at": "2026-01-01T00:01:40+00:00",
                },
            }
            if method == "ddqn-hc":
                summary["training"] = {"teacher_steps": TEACHER_STEPS}
            store.seal_run(d, summary)  # checksums, as the runner writes them: the loader verifies
    (root / "study.json").write_text(
        json.dumps(
            {
                "schema": 1,
                "study": STUDY,
                "runs": [{"run_id": run_id} for run_id in run_ids],  # the runner's manifest layout
                "spec": {"name": STUDY, "seeds": list(SEEDS)},
            }
        )
    )
    return root
