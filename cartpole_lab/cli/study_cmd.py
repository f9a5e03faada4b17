"""``cartpole-lab study run|status|list|check|export-best``: declarative studies, resumable."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from cartpole_lab.agents.presets import get_preset
from cartpole_lab.cli import _Parser, positive_int
from cartpole_lab.errors import UserError
from cartpole_lab.outputs import path_argument
from cartpole_lab.report import build_report
from cartpole_lab.study import StudySpecError, check_study, expand, load_study, run_study, store
from cartpole_lab.study.best import CHECKPOINTS, export_best
from cartpole_lab.study.preflight import preflight
from cartpole_lab.study.runner import plan

DEFAULT_STUDIES_DIR = "studies"
DEFAULT_RUNS_DIR = "runs"


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``study`` sub-command and its own sub-commands."""

    p = sub.add_parser("study", help="run a study (methods x variants x seeds) and see its state")
    actions = p.add_subparsers(dest="study_command", metavar="ACTION", parser_class=_Parser)

    r = actions.add_parser("run", help="run every run of a study that is not complete yet")
    r.add_argument("study", help="a study file (studies/NAME.toml) or a study name")
    r.add_argument("--jobs", type=positive_int, default=None, help="parallel workers (default: cores)")
    r.add_argument("--backend", choices=("local", "ray"), default="local", help="process pool or Ray")
    r.add_argument("--address", default=None, help="Ray cluster address (default: a local Ray instance)")
    _common(r)
    r.add_argument(
        "--no-redo",
        action="store_true",
        help="refuse to start when records do not verify (default: report and redo those runs)",
    )
    r.add_argument("--no-report", action="store_true", help="do not build the report at the end")
    r.add_argument("--no-progress", action="store_true", help="one line per finished run, no live display")
    r.set_defaults(func=run_cmd)

    s = actions.add_parser("status", help="which runs are done, which failed and why, which are missing")
    s.add_argument("study", help="a study file or name")
    _common(s)
    s.add_argument("--json", action="store_true", help="machine-readable output")
    s.set_defaults(func=status_cmd)

    c = actions.add_parser("check", help="validate a study and check that its methods exist (runs nothing)")
    c.add_argument("study", help="a study file or name")
    _common(c)
    c.set_defaults(func=check_cmd)

    ls = actions.add_parser("list", help="the studies in studies/ with their size and state")
    ls.add_argument("--studies-dir", default=DEFAULT_STUDIES_DIR, help="where study files are (studies)")
    ls.add_argument(
        "--runs-dir", default=DEFAULT_RUNS_DIR, type=path_argument, help="root of the run records (runs)"
    )
    ls.set_defaults(func=list_cmd)
    e = actions.add_parser(
        "export-best",
        help="copy the model of a study's best learner on a variant, chosen on its selection evaluations "
        "(e.g. into models/), and score it on held-out episodes",
    )
    e.add_argument("study", help="a study file or name")
    e.add_argument("--variant", required=True, help="the variant (plant) whose best learner is shipped")
    e.add_argument(
        "--to",
        required=True,
        type=path_argument,
        help="destination directory of the model (e.g. models/NAME)",
    )
    e.add_argument("--method", default=None, help="only this agent method's runs (default: every agent)")
    e.add_argument(
        "--checkpoint",
        choices=CHECKPOINTS,
        default="best",
        help="rank by this checkpoint's selection evaluation (best: the best periodic evaluation, last: the "
        "last one) and ship it (best, default: it becomes the model's default weights)",
    )
    e.add_argument("--force", action="store_true", help="replace an existing model directory")
    _common(e)
    e.set_defaults(func=export_best_cmd)
    p.set_defaults(func=lambda args: _help(p))


def _help(parser: argparse.ArgumentParser) -> int:
    parser.print_help()
    return 2


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quick", action="store_true", help="apply the study's [quick] section (smoke test, CI)")
    p.add_argument(
        "--runs-dir", default=DEFAULT_RUNS_DIR, type=path_argument, help="root of the run records (runs)"
    )
    p.add_argument("--studies-dir", default=DEFAULT_STUDIES_DIR, help="where study names are looked up")
    p.add_argument(
        "--allow-import",
        action="store_true",
        help="let the study's trainers be package.module:callable paths (imports and runs that code)",
    )


def study_path(name_or_path: str, studies_dir: str | Path = DEFAULT_STUDIES_DIR) -> Path:
    """A study file given by path or by name (``studies/NAME.toml``)."""
    path = Path(name_or_path)
    if path.is_file():
        return path
    candidate = Path(studies_dir) / f"{name_or_path}.toml"
    if candidate.is_file():
        return candidate
    raise FileNotFoundError(f"no study {name_or_path!r}: neither a file nor {candidate}")


# --- run ------------------------------------------------------------------------------------------


def run_cmd(args: argparse.Namespace) -> int:
    """Run the study, render progress, build the report if the report module exists."""

    path = study_path(args.study, args.studies_dir)
    spec = load_study(path, quick=args.quick, allow_import=args.allow_import)
    renderer = _LineRenderer() if args.no_progress or not sys.stdout.isatty() else _RichRenderer()
    with renderer:
        result = run_study(
            spec,
            runs_dir=args.runs_dir,
            jobs=args.jobs,
            backend=args.backend,
            address=args.address,
            on_event=renderer.handle,
            spec_path=path,
            redo_broken=not args.no_redo,
        )
    elsewhere = f", {len(result.elsewhere)} done by another runner" if result.elsewhere else ""
    redone = f", {len(result.broken)} redone (records did not verify)" if result.broken else ""
    print(
        f"study {spec.name}{' (quick)' if spec.is_quick else ''}: {len(result.completed)} run(s) done, "
        f"{len(result.skipped)} already complete{elsewhere}{redone}, {len(result.failed)} failed, "
        f"{result.wall_seconds:.1f} s; records in {result.records_dir}"
    )
    for run_id, error in result.failed.items():
        print(f"  failed {run_id}: {error}")
    if not args.no_report:
        _build_report(path, args)
    return 1 if result.failed else 0


def _build_report(path: Path, args: argparse.Namespace) -> None:
    """Build the study's report from its records (``--no-report`` skips it)."""

    out = build_report(path, quick=args.quick, runs_dir=args.runs_dir)
    print(f"report: {out}")


class _LineRenderer:
    """Plain output: one line per finished or failed run."""

    def __enter__(self) -> _LineRenderer:
        return self

    def __exit__(self, *exc: Any) -> None:
        return None

    def handle(self, event: dict[str, Any]) -> None:
        kind = event["type"]
        if kind == "study_started":
            print(
                f"study {event['study']}: {event['total']} runs, {event['skipped']} already complete, "
                f"{event['todo']} to run on {event['jobs']} {event['backend']} worker(s)",
                flush=True,
            )
        elif kind == "run_finished":
            print(f"done   {event['run_id']}: {_final_text(event.get('final'))}", flush=True)
        elif kind == "run_failed":
            print(f"FAILED {event['run_id']}: {event['error']}", flush=True)
        elif kind == "run_broken":
            print(f"broken {event['run_id']}: {event['problems'][0]} (redoing it)", flush=True)
        elif kind == "run_elsewhere":
            print(f"taken  {event['run_id']}: completed by another runner", flush=True)


def _final_text(final: dict[str, Any] | None) -> str:
    if not final:
        return ""
    return ", ".join(f"{name} mean return {stats['mean_return']:.1f}" for name, stats in final.items())


class _RichRenderer:
    """Live display: runs done / running / left with ETA, and each running run's episode and return."""

    def __init__(self) -> None:
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("{task.fields[note]}"),
            TimeRemainingColumn(),
        )
        self.overall: Any = None
        self.running: dict[str, Any] = {}
        self.done = 0
        self.failed = 0
        self.todo = 0
        self.started = time.monotonic()

    def __enter__(self) -> _RichRenderer:
        self.progress.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.progress.stop()

    def _note(self) -> str:
        left = self.todo - self.done - self.failed - len(self.running)
        return f"running {len(self.running)} · left {left} · failed {self.failed}"

    def handle(self, event: dict[str, Any]) -> None:
        kind = event["type"]
        p = self.progress
        if kind == "study_started":
            self.todo = event["todo"]
            self.overall = p.add_task(f"[bold]{event['study']}[/] runs", total=event["todo"], note="")
            if event["skipped"]:
                p.console.print(f"{event['skipped']} of {event['total']} runs already complete")
        elif kind == "run_started":
            self.running[event["run_id"]] = p.add_task(
                f"  {event['run_id']}", total=event.get("episodes"), note=""
            )
        elif kind == "episode" and event["run_id"] in self.running:
            p.update(
                self.running[event["run_id"]],
                completed=event["episode"],
                note=f"episode {event['episode']}, return {event['return']:.0f}",
            )
        elif kind == "final_evaluation" and event.get("run_id") in self.running:
            p.update(self.running[event["run_id"]], note=f"final evaluation ({event['condition']})")
        elif kind == "run_broken":
            p.console.print(f"[yellow]broken[/] {event['run_id']}: {event['problems'][0]} (redoing it)")
        elif kind == "run_elsewhere":
            self.todo -= 1
            if self.overall is not None:
                p.update(self.overall, total=self.todo)
        elif kind in ("run_finished", "run_failed"):
            task = self.running.pop(event["run_id"], None)
            if task is not None:
                p.remove_task(task)
            if kind == "run_finished":
                self.done += 1
                p.console.print(f"done   {event['run_id']}: {_final_text(event.get('final'))}")
            else:
                self.failed += 1
                p.console.print(f"[red]FAILED[/] {event['run_id']}: {event['error']}")
            if self.overall is not None:
                p.advance(self.overall)
        if self.overall is not None:
            p.update(self.overall, note=self._note())


# --- status, check, list --------------------------------------------------------------------------


def status_rows(spec: Any, runs_dir: str | Path) -> list[dict[str, Any]]:
    """One dict per run of ``spec``: id, method, variant, seed, status, and result or error."""

    directory = store.study_dir(runs_dir, spec.name, spec.is_quick)
    runs, status = plan(spec, runs_dir)
    rows = []
    for run in runs:
        row: dict[str, Any] = {
            "run_id": run.run_id,
            "method": run.method,
            "variant": run.variant,
            "seed": run.seed,
            "status": str(status[run.run_id]),
        }
        run_dir = directory / run.run_id
        if status[run.run_id] is store.RunStatus.COMPLETE:
            final = store.read_json(run_dir / store.SUMMARY).get("final", {})
            row["detail"] = _final_text(final) if isinstance(final, dict) else ""
            row["legacy"] = store.is_legacy_record(run_dir)
        elif status[run.run_id] is store.RunStatus.BROKEN:
            problems = store.verify_run(run_dir, run.config)
            row["problems"] = problems
            more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
            row["detail"] = f"{problems[0]}{more} (will be redone)"
        elif status[run.run_id] is store.RunStatus.FAILED:
            try:
                err = store.read_json(run_dir / store.ERROR).get("error", {})
                row["detail"] = f"{err.get('type')}: {err.get('message')}"
            except (OSError, ValueError, AttributeError):
                row["detail"] = f"{run_dir / store.ERROR}: unreadable (will be rerun)"
        elif status[run.run_id] is store.RunStatus.INCOMPLETE:
            row["detail"] = "started but not finished (will be rerun)"
        else:
            row["detail"] = ""
        rows.append(row)
    return rows


def status_cmd(args: argparse.Namespace) -> int:
    """Print the state of every run of a study."""

    spec = load_study(
        study_path(args.study, args.studies_dir), quick=args.quick, allow_import=args.allow_import
    )
    rows = status_rows(spec, args.runs_dir)
    directory = store.study_dir(args.runs_dir, spec.name, spec.is_quick)
    stale = store.stale_run_dirs(directory, [r["run_id"] for r in rows])
    states = ("complete", "broken", "failed", "incomplete", "missing")
    counts = {s: sum(r["status"] == s for r in rows) for s in states}
    if args.json:
        summary = {"study": spec.name, "quick": spec.is_quick, "counts": counts, "runs": rows, "stale": stale}
        summary["legacy"] = [r["run_id"] for r in rows if r.get("legacy")]
        print(json.dumps(summary, indent=2))
        return 0
    print(
        f"study {spec.name}{' (quick)' if spec.is_quick else ''} in {directory}: {len(rows)} runs: "
        f"{counts['complete']} done, {counts['failed']} failed, {counts['incomplete']} incomplete, "
        f"{counts['missing']} missing" + (f", {counts['broken']} broken" if counts["broken"] else "")
    )
    legacy = sum(bool(r.get("legacy")) for r in rows)
    if legacy:
        print(
            f"  note: {legacy} done run(s) have legacy records (summary.json without record_checksum): "
            "verified by their file checksums and final.csv only; rerun them to checksum the summary too"
        )
    label = {
        "complete": "done",
        "broken": "BROKEN",
        "failed": "FAILED",
        "incomplete": "incomplete",
        "missing": "missing",
    }
    for r in rows:
        print(f"  {label[r['status']]:<10} {r['run_id']}  {r['detail']}".rstrip())
    if stale:
        print(
            f"  ({len(stale)} directories of runs whose config has changed since: {', '.join(stale[:5])}"
            f"{', ...' if len(stale) > 5 else ''})"
        )
    return 0


def check_cmd(args: argparse.Namespace) -> int:
    """Validate a study and run the preflight checks; print what would run."""

    path = study_path(args.study, args.studies_dir)
    spec = load_study(path, quick=args.quick, allow_import=args.allow_import)
    preflight(spec, str(path))
    runs = expand(spec)
    print(
        f"{path}: ok: {len(spec.methods)} method(s) x {len(spec.variants)} variant(s) x "
        f"{len(spec.seeds)} seed(s) = {len(runs)} runs"
    )
    for key, value in spec.import_paths():
        print(f"  {key} = {value!r}: imports and runs that module's code (allowed by --allow-import)")
    for line in _preset_lines(spec, runs):
        print(line)
    return 0


def _preset_lines(spec: Any, runs: list[Any]) -> list[str]:
    """One line per method with a ``preset``: its name, source and the values that will run."""
    lines = []
    for method in spec.methods:
        name = method.options.get("preset")
        run = next((r for r in runs if r.method == method.name), None)
        if not isinstance(name, str) or run is None:
            continue
        preset = get_preset(name)
        own = {k: v for k, v in method.options.items() if k != "preset"}
        values = ", ".join(f"{k}={v!r}" for k, v in run.config["options"].items() if k != "preset")
        lines.append(
            f"  {method.name}: preset {name!r} ({preset.source}); "
            f"{len(own)} key(s) of the method override it; runs with {values}"
        )
    return lines


def list_cmd(args: argparse.Namespace) -> int:
    """List the study files with their size, whether they can run today, and how many runs are done."""

    files = sorted(Path(args.studies_dir).glob("*.toml"))
    if not files:
        print(f"no studies in {args.studies_dir}/")
        return 0
    for path in files:
        try:
            spec = load_study(path)
            runs, status = plan(spec, args.runs_dir)
            quick = len(plan(spec.resolved(True), args.runs_dir)[0])
        except StudySpecError as exc:
            print(f"{path.stem:<20} INVALID: {exc.problems[0]}")
            continue
        except UserError as exc:  # e.g. more runs than a study may have
            print(f"{path.stem:<20} INVALID: {exc}")
            continue
        done = sum(s is store.RunStatus.COMPLETE for s in status.values())
        problems = check_study(spec)
        more = f" (+{len(problems) - 1} more)" if len(problems) > 1 else ""
        state = "runnable" if not problems else f"not runnable yet: {problems[0]}{more}"
        print(f"{path.stem:<20} {len(runs):>4} runs ({quick} quick), {done} done; {state}")
        if spec.description:
            print(f"{'':<20} {spec.description}")
    return 0


def export_best_cmd(args: argparse.Namespace) -> int:
    """Copy the best learner's model on a variant (chosen on its selection evaluations) to ``--to``
    and print its held-out evaluation."""

    spec = load_study(
        study_path(args.study, args.studies_dir), quick=args.quick, allow_import=args.allow_import
    )
    best = export_best(spec, args.variant, args.to, args.runs_dir, args.method, args.checkpoint, args.force)
    held = best.held_out or {}
    print(
        f"{args.to}: {best.run_id} ({best.method}, seed {best.seed}), {best.checkpoint} checkpoint, "
        f"chosen from {best.candidates} complete run(s) on {best.variant} by its selection evaluations "
        f"(selection score {best.score:.1f}; final episodes not used)"
    )
    if held:
        print(
            f"held-out evaluation: mean return {held['mean_return']:.1f} (std {held['std_return']:.1f}, "
            f"min {held['min_return']:.0f}, max {held['max_return']:.0f}) over {held['episodes']} "
            f"episodes from seed {held['seed']:,}, disjoint from the study's selection and final episodes"
        )
    return 0
