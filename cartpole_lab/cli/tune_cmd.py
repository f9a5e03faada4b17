"""``cartpole-lab tune SPACE --trials N``: tune DDQN's hyper-parameters with Optuna."""

from __future__ import annotations

import argparse
import shlex
from typing import TYPE_CHECKING

from cartpole_lab.agents.presets import claims_keeping
from cartpole_lab.cli import non_negative_int, positive_int
from cartpole_lab.errors import ConfigError
from cartpole_lab.outputs import check_target, child_path, safe_name
from cartpole_lab.tune import presets
from cartpole_lab.tune.objectives import KEEPING_MIN_SEEDS, OBJECTIVES, get_objective
from cartpole_lab.tune.report import REPORT_DIR, best_trials, trial_config, write_report
from cartpole_lab.tune.search import default_storage, open_study, tune
from cartpole_lab.tune.space import TuneSpace, load_space, resolve_space_path

if TYPE_CHECKING:
    import optuna


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``tune`` sub-command."""
    p = sub.add_parser(
        "tune",
        help="tune DDQN's hyper-parameters with Optuna on a search-space TOML",
        description=(
            "Run an Optuna study of a search space (studies/tune/NAME.toml or a path) until it holds "
            "--trials finished trials: each trial trains the space's seeds together and is judged by "
            "the space's statistic (IQM by default) over the seeds of its objective, each seed's score "
            "in [0, 1] from its greedy curve (B: the budget in env steps): "
            + "; ".join(f"{o.name}: {o.summary}" for o in OBJECTIVES.values())
            + ". The keeping objectives (last-half, last, reach-keep, speed-keep) need at least "
            f"{KEEPING_MIN_SEEDS} seeds. Trials are pruned on intermediate values (the objective as if "
            "the budget ended there). The study is stored (SQLite at runs/tune/STUDY.db by default), "
            "so the same command resumes a killed run. --report writes report/tune/STUDY/; "
            "--save-preset writes the best trial into the presets file."
        ),
    )
    p.add_argument("space", help="search space: studies/tune/NAME.toml, a path, or NAME")
    p.add_argument(
        "--trials",
        type=non_negative_int,
        required=True,
        help="finished (complete or pruned) trials the study should hold; 0: run none (e.g. with --report)",
    )
    p.add_argument(
        "--objective",
        metavar="NAME",
        type=objective_name,
        help=f"judge the trials by this objective instead of the space's ({', '.join(OBJECTIVES)}); "
        "the default study name is then SPACE-NAME",
    )
    p.add_argument("--storage", help="Optuna RDB storage URL (default sqlite:///runs/tune/STUDY.db)")
    p.add_argument(
        "--study-name",
        help="the study's name (default: the space's name, SPACE-OBJECTIVE with --objective); "
        "letters, digits and _ . + - only",
    )
    p.add_argument("--jobs", type=positive_int, default=1, help="trials in parallel, one process each (1)")
    p.add_argument(
        "--report",
        action="store_true",
        help="write report/tune/STUDY/ (index.md, trials.csv, best.json, PNGs); "
        "a non-empty folder that is not such a report needs --force",
    )
    p.add_argument("--force", action="store_true", help="let --report write into a foreign non-empty folder")
    p.add_argument("--report-dir", default=str(REPORT_DIR), help=argparse.SUPPRESS)
    p.add_argument(
        "--save-preset",
        metavar="NAME",
        help="write the best trial into the presets file as preset NAME (a name that claims keeping, "
        "e.g. stable or keeps, needs a keeping objective)",
    )
    p.add_argument("--presets-file", default=str(presets.PRESETS_PATH), help=argparse.SUPPRESS)
    p.set_defaults(func=run)


def objective_name(text: str) -> str:
    """argparse type: a known objective's name (else the known ones are listed)."""
    if text not in OBJECTIVES:
        raise argparse.ArgumentTypeError(f"unknown objective {text!r} (known: {', '.join(OBJECTIVES)})")
    return text


def _space(args: argparse.Namespace) -> tuple[TuneSpace, str]:
    """The space (its objective replaced by ``--objective``) and the study's name."""
    space = load_space(args.space)
    if args.objective is None or args.objective == space.objective.name:
        return space, args.study_name or space.name
    return space.with_objective(args.objective), args.study_name or f"{space.name}-{args.objective}"


def _print_trial(study: optuna.Study, trial: optuna.trial.FrozenTrial) -> None:
    value = "" if trial.value is None else f" objective {trial.value:.4f}"
    step = f" at {trial.last_step:,} steps" if trial.state.name == "PRUNED" and trial.last_step else ""
    print(f"trial {trial.number}: {trial.state.name.lower()}{step}{value}", flush=True)


def _command(args: argparse.Namespace) -> str:
    """The command line that makes this report (the options that change it)."""
    words = ["cartpole-lab", "tune", args.space, "--trials", str(args.trials)]
    if args.storage:
        words += ["--storage", args.storage]
    if args.objective:
        words += ["--objective", args.objective]
    if args.study_name:
        words += ["--study-name", args.study_name]
    if args.jobs != 1:
        words += ["--jobs", str(args.jobs)]
    words.append("--report")
    return " ".join(shlex.quote(w) for w in words)


def run(args: argparse.Namespace) -> int:
    """Tune, then report and save the preset as asked."""
    if args.study_name is not None:
        safe_name(args.study_name, "--study-name")
    try:
        import optuna  # optuna: only tuning needs it
    except ImportError:
        raise ConfigError("tune: needs Optuna: pip install -e '.[tune]'") from None
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    space, name = _space(args)
    name = safe_name(name, "--study-name")
    if (
        args.save_preset
        and claims_keeping(args.save_preset)
        and not get_objective(space.objective.name).keeping
    ):
        raise ConfigError(  # before any trial runs
            f"--save-preset {args.save_preset}: a name that claims keeping needs a keeping objective "
            "(last-half, last, reach-keep, speed-keep; --objective NAME), "
            f"this study's is {space.objective.name}"
        )
    if args.report:  # a tuning report may rewrite its own folder (best.json); nothing else unasked
        check_target(
            child_path(args.report_dir, name, what="--study-name"),
            force=args.force,
            flag="--report",
            kind="dir",
            owned_by="best.json",
        )
    storage = args.storage or default_storage(name)
    if args.trials:
        study = tune(space, args.trials, storage, name, jobs=args.jobs, callback=_print_trial)
    else:
        study = open_study(space, storage, name)
    best = best_trials(study, 1)
    counts = {s: 0 for s in ("COMPLETE", "PRUNED", "FAIL")}
    for t in study.get_trials(deepcopy=False):
        if t.state.name in counts:
            counts[t.state.name] += 1
    print(
        f"study {name} ({storage}), objective {space.objective.name} ({space.objective.statistic} over "
        f"{len(space.seeds)} seeds): {counts['COMPLETE']} complete, {counts['PRUNED']} pruned, "
        f"{counts['FAIL']} failed"
        + (f"; best trial {best[0].number}, objective {best[0].value:.4f}" if best else "")
    )
    if args.report:
        out = write_report(space, study, args.report_dir, command=_command(args))
        print(f"report: {out / 'index.md'}")
    if args.save_preset:
        if not best:
            raise ConfigError(f"--save-preset: study {name!r} has no complete trial yet")
        b = best[0]
        space_path = resolve_space_path(args.space).as_posix()
        path = presets.save_preset(
            args.save_preset,
            trial_config(space, b),
            description=space.description or f"tuned on {space.name}",
            source=(
                f"tuning study {name} (space {space_path}), "
                f"trial {b.number} of {len(study.trials)}, objective {space.objective.name} {b.value:.4f}"
            ),
            path=args.presets_file,
        )
        print(f"preset {args.save_preset}: trial {b.number} written to {path}")
    return 0
