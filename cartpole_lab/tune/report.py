"""``cartpole-lab tune ... --report``: a small report of a tuning study, from its storage alone.

``report/tune/<study-name>/`` gets ``index.md`` (the space, the counts of complete, pruned and
failed trials, the best trials with their parameters and objective, the command), ``trials.csv``
(one row per trial), ``best.json`` (the best trial and its full configuration) and two figures
drawn by Optuna's own matplotlib visualisation: the optimisation history and the parameter
importances (PED-ANOVA; left out with fewer than two complete trials), saved as palette PNGs
like the study reports' figures.
"""

from __future__ import annotations

import csv
import json
import logging
import warnings
from pathlib import Path
from typing import Any

from cartpole_lab.agents.config import DDQNConfig
from cartpole_lab.outputs import staged_dir
from cartpole_lab.report.figures import save_png
from cartpole_lab.tune.objectives import get_objective
from cartpole_lab.tune.space import TuneSpace, choice_value

log = logging.getLogger(__name__)

REPORT_DIR = Path("report") / "tune"
"""Root of the tuning reports."""

BEST_ROWS = 10
"""Rows of the best-trials table."""


def objective_record(space: TuneSpace) -> dict[str, Any]:
    """What a study records of its objective: name, statistic, definition, seeds and budget."""
    kind = get_objective(space.objective.name)
    return {
        "name": kind.name,
        "statistic": space.objective.statistic,
        "definition": kind.summary,
        "seeds": list(space.seeds),
        "budget": space.budget,
    }


def trial_params(space: TuneSpace, trial: Any) -> dict[str, Any]:
    """The trial's parameter values as ``DDQNConfig`` values (categorical lists decoded)."""
    out = {}
    for name, value in trial.params.items():
        p = space.params.get(name)
        out[name] = choice_value(p, value) if p is not None and p.type == "categorical" else value
    return out


def trial_config(space: TuneSpace, trial: Any) -> dict[str, Any]:
    """The configuration a preset keeps: the base (and its preset) with the trial's parameters.

    Every field the base or the trial set, and every field the base's preset changed from the
    defaults; the budget and evaluation fields the tuning forced on each trial
    (``FORCED_FIELDS``) are left out unless the base's preset set them, except
    ``stop_on_solved = False``: every trial trained its whole budget, so the preset does too (the
    seed report's stopping rule would cut short the run the tuning measured).
    """
    params = trial_params(space, trial)
    full = space.config(params, forced=False).to_dict()
    defaults = DDQNConfig().to_dict()
    chosen = (set(space.base) - {"preset"}) | set(params)
    out = {k: v for k, v in full.items() if k in chosen or v != defaults[k]}
    out["stop_on_solved"] = False
    return out


def _states(study: Any) -> dict[str, int]:
    from optuna.trial import TrialState

    trials = study.get_trials(deepcopy=False)
    return {s.name.lower(): sum(t.state == s for t in trials) for s in TrialState}


def best_trials(study: Any, n: int = BEST_ROWS) -> list[Any]:
    """The complete trials with the highest objective, best first (ties: the earlier trial)."""
    from optuna.trial import TrialState

    done = [t for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)) if t.value is not None]
    return sorted(done, key=lambda t: (-t.value, t.number))[:n]


def _fmt(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)


def _space_rows(space: TuneSpace) -> list[str]:
    rows = ["| parameter | type | range or choices | scale |", "|---|---|---|---|"]
    for name, p in space.params.items():
        if p.type == "categorical":
            what, scale = ", ".join(_fmt(c) for c in p.choices or []), ""
        else:
            what = f"{_fmt(p.low)} to {_fmt(p.high)}" + (f" step {_fmt(p.step)}" if p.step else "")
            scale = "log" if p.log else "linear"
        rows.append(f"| `{name}` | {p.type} | {what} | {scale} |")
    return rows


def _write_trials_csv(path: Path, space: TuneSpace, study: Any) -> None:
    names = list(space.params)
    with path.open("w", newline="", encoding="utf-8") as f:
        w = csv.writer(f)
        w.writerow(
            [
                "number",
                "state",
                "value",
                *names,
                "last_step",
                "objective",
                "scores",
                "auc",
                "last_return",
                "steps_to_threshold",
                "seconds",
            ]
        )
        for t in study.get_trials(deepcopy=False):
            params = trial_params(space, t)
            seconds = t.duration.total_seconds() if t.duration is not None else ""
            w.writerow(
                [
                    t.number,
                    t.state.name.lower(),
                    "" if t.value is None else repr(t.value),
                    *[
                        json.dumps(params[n]) if isinstance(params.get(n), list) else params.get(n, "")
                        for n in names
                    ],
                    t.last_step if t.last_step is not None else "",
                    t.user_attrs.get("objective", ""),
                    json.dumps(t.user_attrs.get("scores", "")),
                    json.dumps(t.user_attrs.get("auc", "")),
                    json.dumps(t.user_attrs.get("last_return", "")),
                    json.dumps(t.user_attrs.get("steps_to_threshold", "")),
                    f"{seconds:.1f}" if seconds != "" else "",
                ]
            )


def _figures(out: Path, study: Any, complete: int) -> list[tuple[str, str]]:
    """Draw and save the figures; returns ``(file, title)`` of those drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from optuna.visualization import matplotlib as ovm

    figs: list[tuple[str, str]] = []
    (out / "figures").mkdir(parents=True, exist_ok=True)
    plots: list[tuple[str, str, Any]] = [
        ("optimization_history", "Optimisation history", lambda: ovm.plot_optimization_history(study))
    ]
    if complete >= 2:
        from optuna.importance import PedAnovaImportanceEvaluator

        plots.append(
            (
                "param_importances",
                "Parameter importances (PED-ANOVA)",
                lambda: ovm.plot_param_importances(study, evaluator=PedAnovaImportanceEvaluator()),
            )
        )
    for name, title, draw in plots:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            try:
                ax = draw()
            except (ValueError, RuntimeError, ZeroDivisionError) as exc:  # e.g. no variation to rank
                log.warning("tune report: %s not drawn: %s", name, exc)
                plt.close("all")
                continue
        fig = ax.figure if hasattr(ax, "figure") else ax.flat[0].figure
        save_png(fig, out / "figures" / f"{name}.png")
        plt.close(fig)
        figs.append((f"figures/{name}.png", title))
    return figs


def write_report(
    space: TuneSpace, study: Any, out_dir: str | Path = REPORT_DIR, command: str | None = None
) -> Path:
    """Write ``out_dir/<study-name>/`` (index.md, trials.csv, best.json, figures); returns the folder.

    The folder is built beside its place and put there whole at the end: a failure in the middle
    leaves the previous report as it was.
    """
    final: Path = Path(out_dir) / str(study.study_name)
    with staged_dir(final, replace=True) as out:
        _write_into(out, space, study, command)
    return final


def _write_into(out: Path, space: TuneSpace, study: Any, command: str | None) -> None:
    """The files of :func:`write_report`, into ``out``."""
    counts = _states(study)
    best = best_trials(study)
    _write_trials_csv(out / "trials.csv", space, study)
    objective = study.user_attrs.get("objective") or objective_record(space)
    best_data: dict[str, Any] = {
        "study": study.study_name,
        "space": space.name,
        "objective": objective,
        "best": None,
    }
    if best:
        b = best[0]
        best_data["best"] = {
            "number": b.number,
            "value": b.value,
            "params": trial_params(space, b),
            "config": trial_config(space, b),
            "scores": b.user_attrs.get("scores"),
            "auc": b.user_attrs.get("auc"),
            "last_return": b.user_attrs.get("last_return"),
            "steps_to_threshold": b.user_attrs.get("steps_to_threshold"),
            "seconds": b.duration.total_seconds() if b.duration is not None else None,
        }
    (out / "best.json").write_text(json.dumps(best_data, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    figures = _figures(out, study, counts.get("complete", 0))

    lines = [f"# Tuning study `{study.study_name}`", ""]
    if space.description:
        lines += [space.description, ""]
    teacher = f", teacher `{space.teacher}`" if space.teacher else ", no teacher"
    ev = space.evaluation
    every = f"{ev.every_steps:,} environment steps" if ev.every_steps else f"{ev.every} episodes"
    lines += [
        f"DDQN on `{space.env}`{teacher}; seeds {space.seeds}; budget {space.budget:,} environment steps "
        f"per seed (the teacher's counted); greedy evaluation every {every} over "
        f"{space.evaluation.episodes} episodes (seeds from {space.evaluation.seed}).",
        "",
        f"Objective `{objective['name']}`: the {objective['statistic'].upper()} over the "
        f"{len(objective['seeds'])} seeds of each seed's {objective['definition']} (B: the budget; 1: "
        "the maximum return); higher is better.",
        "",
        f"Trials: {counts.get('complete', 0)} complete, {counts.get('pruned', 0)} pruned, "
        f"{counts.get('fail', 0)} failed, {counts.get('running', 0)} running, "
        f"{counts.get('waiting', 0)} waiting.",
        "",
    ]
    if command:
        lines += ["Command:", "", "```", command, "```", ""]
    lines += ["## Search space", "", *_space_rows(space), ""]
    if space.base:
        base = ", ".join(f"`{k} = {_fmt(v)}`" for k, v in space.base.items())
        lines += [f"Base configuration: {base}.", ""]
    lines += ["## Best trials", ""]
    if best:
        names = list(space.params)
        lines += [
            "| trial | objective | "
            + " | ".join(f"`{n}`" for n in names)
            + " | steps to threshold | last evaluation's return |",
            "|---|---|" + "---|" * len(names) + "---|---|",
        ]
        for t in best:
            params = trial_params(space, t)
            solves = t.user_attrs.get("steps_to_threshold")
            solve_text = ", ".join("never" if s is None else f"{s:,}" for s in solves) if solves else ""
            lasts = t.user_attrs.get("last_return")
            last_text = ", ".join("-" if x is None else f"{x:.1f}" for x in lasts) if lasts else ""
            lines.append(
                f"| {t.number} | {t.value:.4f} | "
                + " | ".join(_fmt(params.get(n, "")) for n in names)
                + f" | {solve_text} | {last_text} |"
            )
        lines += [
            "",
            f"Best: trial {best[0].number} (objective {best[0].value:.4f}); `best.json` has its config.",
            "",
        ]
    else:
        lines += ["No complete trial yet.", ""]
    if figures:
        lines += ["## Figures", ""]
        for path, title in figures:
            lines += [f"![{title}]({path})", ""]
    (out / "index.md").write_text("\n".join(lines).rstrip("\n") + "\n", encoding="utf-8")
