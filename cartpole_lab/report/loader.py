"""Read a study's run records from disk: the ONLY module of the report that knows the layout.

The study runner (``cartpole_lab.study``, ``docs/studies.md``) writes one directory per run under
``runs/<study>/`` (quick studies: ``runs/_quick/<study>/``), next to the manifest ``study.json``:

``config.json``
    The resolved run config: ``method`` (name), ``kind`` (``agent`` / ``controller``),
    ``variant`` (name), ``seed``, ``env``, ``options`` (the method's hyper-parameters),
    ``trainer`` or ``policy``, ``training``, ``evaluation``.
``episodes.csv``
    One row per training episode: ``episode`` (from 1), ``env_steps`` (cumulative, teacher steps
    included), ``return`` (original reward), ``length``, ``terminated``, ``truncated``,
    ``epsilon``, ``loss``, ``wall_seconds``, then a trainer's extra columns.
``evaluations.csv``
    One row per periodic greedy evaluation: ``eval_index``, ``train_episode`` (0: before the first
    own step, after any prefill or pretraining), ``env_steps`` (teacher steps included),
    ``teacher_steps``, ``episodes``, ``seed`` (the selection episodes), ``mean_return``,
    ``mean_length`` and ``eval_env_steps`` (the env steps the evaluation itself spent; older
    records lack them), ...
``final.csv``
    One row per episode of the final evaluation, per ``condition`` (``variant`` is the run's own
    environment, the others are the study's evaluation conditions) and ``checkpoint`` (``last``, or
    ``best`` on the own environment): ``return``, ``length``, ... and any further per-episode arrays
    of the evaluation harness (control effort).
``summary.json``
    Written last, so its presence marks a finished run: ``final`` (statistics per condition),
    ``training``, ``timing``, and the checksums of every file and of itself. A run is
    ``complete`` only when :func:`cartpole_lab.study.store.verify_run` (the one function that
    decides, for ``study status`` and resume alike) trusts it, else ``broken``.
``error.json``
    Instead of ``summary.json`` when the run failed: ``error`` (``type``, ``message``, ``traceback``).
``study.json``
    The manifest: ``spec`` (the validated study), ``runs`` (the current run ids), ``git_commit``.

Everything else in the report works on the :class:`RunRecord` and :class:`StudyRecords`
structures returned here (plain numpy arrays and dicts), so a change of the layout touches this
file only.
"""

from __future__ import annotations

import csv
import datetime
import json
import logging
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from cartpole_lab.study import store

logger = logging.getLogger(__name__)

RunStatus = Literal["complete", "broken", "failed", "incomplete"]

CONFIG = "config.json"
EPISODES = "episodes.csv"
EVALUATIONS = "evaluations.csv"
FINAL = "final.csv"
SUMMARY = "summary.json"
ERROR = "error.json"
MANIFEST = "study.json"
ROA = "roa.npz"
QUICK_DIR = "_quick"

OWN_CONDITION = "variant"
"""``final.csv``'s condition of the run's own environment."""

EFFORT_COLUMNS = ("control_effort", "effort", "mean_abs_force", "abs_force")
"""Per-episode control-effort columns of ``final.csv`` (first one present wins)."""

_STRING_COLUMNS = {"condition", "phase", "checkpoint"}


@dataclass
class RunRecord:
    """One run of a study, as read from its directory.

    Attributes
    ----------
    run_id, path : str, Path
        The run's directory name and path.
    method, variant, seed, kind : str, str, int, str
        Where the run sits in the study (``kind``: ``"agent"`` or ``"controller"``).
    status : {"complete", "broken", "failed", "incomplete"}
        ``complete`` when ``summary.json`` exists and its records verify
        (:func:`cartpole_lab.study.store.verify_run`), ``broken`` when they do not (``error``
        says why), ``failed`` when ``error.json`` exists, ``incomplete`` otherwise (in flight or
        killed).
    config : dict
        The parsed ``config.json``.
    episodes : dict of str to ndarray
        Training-episode columns (empty for controllers).
    evaluations : dict of str to ndarray
        One entry per periodic greedy evaluation: ``train_episode``, ``env_steps``, ``mean_return``.
    final : dict of str to dict of str to ndarray
        Final-evaluation columns per condition (``"variant"``: the run's own environment) of the
        last checkpoint.
    final_best : dict of str to dict of str to ndarray
        The same for the best checkpoint (selected on the periodic evaluations; empty if none).
    summary : dict
        The parsed ``summary.json``.
    error : str
        The error of a failed run, or why a broken run's records do not verify (``""`` otherwise).
    """

    run_id: str
    path: Path
    method: str
    variant: str
    seed: int
    kind: str
    status: RunStatus
    config: dict[str, Any] = field(default_factory=dict)
    episodes: dict[str, np.ndarray] = field(default_factory=dict)
    evaluations: dict[str, np.ndarray] = field(default_factory=dict)
    final: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    final_best: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    summary: dict[str, Any] = field(default_factory=dict)
    error: str = ""

    @property
    def options(self) -> dict[str, Any]:
        """The method's hyper-parameters / controller options."""
        return dict(self.config.get("options") or {})

    @property
    def trainer(self) -> str:
        """The trainer (agents) or policy name (controllers)."""
        return str(self.config.get("trainer") or self.config.get("policy") or "")

    @property
    def train_returns(self) -> np.ndarray:
        """Original return of each training episode (empty if none)."""
        return self.episodes.get("return", np.zeros(0))

    @property
    def train_steps(self) -> np.ndarray:
        """Cumulative environment steps (teacher steps included) at the end of each episode."""
        return self.episodes.get("env_steps", np.zeros(0))

    @property
    def final_returns(self) -> np.ndarray | None:
        """Returns of the final greedy evaluation on the run's own environment."""
        own = self.final.get(OWN_CONDITION)
        return None if own is None or "return" not in own else own["return"]

    @property
    def final_mean(self) -> float | None:
        """Mean final greedy return on the run's own environment."""
        returns = self.final_returns
        if returns is not None and returns.size:
            return float(returns.mean())
        stats = (self.summary.get("final") or {}).get(OWN_CONDITION) or {}
        value = stats.get("mean_return") if isinstance(stats, Mapping) else None
        return float(value) if isinstance(value, (int, float)) else None

    @property
    def final_best_mean(self) -> float | None:
        """Mean final greedy return of the best checkpoint on the run's own environment."""
        own = self.final_best.get(OWN_CONDITION)
        if own is None or "return" not in own or not own["return"].size:
            return None
        return float(own["return"].mean())

    @property
    def env_id(self) -> str:
        """Gymnasium id of the run's environment (``""`` if not recorded)."""
        env = self.config.get("env")
        return str(env.get("id", "")) if isinstance(env, Mapping) else ""

    @property
    def dt(self) -> float:
        """The plant's time step in seconds (CartPole-v1's 0.02 unless the run's params say otherwise)."""
        env = self.config.get("env")
        params = env.get("params") if isinstance(env, Mapping) else None
        value = params.get("dt") if isinstance(params, Mapping) else None
        return float(value) if isinstance(value, (int, float)) and value > 0 else 0.02

    @property
    def control_effort(self) -> float | None:
        """Mean per-episode control effort of the final evaluation (``None`` if not recorded)."""
        own = self.final.get(OWN_CONDITION) or {}
        for name in EFFORT_COLUMNS:
            if name in own and own[name].size:
                return float(np.nanmean(own[name]))
        return None

    @property
    def conditions(self) -> dict[str, float]:
        """Mean final return under each evaluation condition other than the run's own."""
        out: dict[str, float] = {}
        for name, cols in self.final.items():
            if name != OWN_CONDITION and "return" in cols and cols["return"].size:
                out[name] = float(cols["return"].mean())
        for name, stats in (self.summary.get("final") or {}).items():
            if name != OWN_CONDITION and name not in out and isinstance(stats, Mapping):
                if isinstance(stats.get("mean_return"), (int, float)):
                    out[name] = float(stats["mean_return"])
        return out

    @property
    def wall_s(self) -> float | None:
        """Seconds the run took (``timing.wall_seconds``, else the sum of its ``*_seconds``), if recorded."""
        timing = self.summary.get("timing")
        if not isinstance(timing, Mapping):
            timing = {}
        if isinstance(timing.get("wall_seconds"), (int, float)):
            return float(timing["wall_seconds"])
        parts = [v for k, v in timing.items() if k.endswith("_seconds") and isinstance(v, (int, float))]
        if parts:
            return float(sum(parts))
        wall = self.episodes.get("wall_seconds")
        if wall is not None and wall.size and np.isfinite(wall).any():
            return float(np.nansum(wall))
        return None

    @property
    def interval(self) -> tuple[str, str] | None:
        """(started, finished) ISO timestamps of the run, if recorded."""
        timing = self.summary.get("timing")
        if isinstance(timing, Mapping) and timing.get("started_at") and timing.get("finished_at"):
            return str(timing["started_at"]), str(timing["finished_at"])
        return None


@dataclass
class StudyRecords:
    """All runs of one study found in ``path``, and its manifest."""

    name: str
    path: Path
    runs: list[RunRecord]
    manifest: dict[str, Any] = field(default_factory=dict)

    @property
    def methods(self) -> list[str]:
        """Method names in the order first seen (sort with :meth:`ordered`)."""
        return _unique(r.method for r in self.runs)

    @property
    def variants(self) -> list[str]:
        """Variant names in the order first seen."""
        return _unique(r.variant for r in self.runs)

    @property
    def complete(self) -> list[RunRecord]:
        """Runs whose summary was written."""
        return [r for r in self.runs if r.status == "complete"]

    @property
    def broken(self) -> list[RunRecord]:
        """Runs whose records do not verify (never in the statistics; see :func:`load_run`)."""
        return [r for r in self.runs if r.status == "broken"]

    @property
    def failed(self) -> list[RunRecord]:
        """Runs that recorded an error."""
        return [r for r in self.runs if r.status == "failed"]

    @property
    def incomplete(self) -> list[RunRecord]:
        """Runs neither complete nor failed (in flight or killed)."""
        return [r for r in self.runs if r.status == "incomplete"]

    def select(
        self, method: str | None = None, variant: str | None = None, status: str | None = "complete"
    ) -> list[RunRecord]:
        """Runs of ``method`` on ``variant`` (``None``: any) with ``status``, sorted by seed."""
        out = [
            r
            for r in self.runs
            if (method is None or r.method == method)
            and (variant is None or r.variant == variant)
            and (status is None or r.status == status)
        ]
        return sorted(out, key=lambda r: r.seed)

    def compute_s(self) -> float:
        """Sum of the recorded run times (seconds of compute, not elapsed time)."""
        return float(sum(r.wall_s or 0.0 for r in self.runs))

    def elapsed_s(self) -> float | None:
        """Seconds from the first run's start to the last run's end (``None`` if not recorded)."""
        spans = [r.interval for r in self.runs if r.interval]
        if not spans:
            return None
        try:
            start = min(datetime.datetime.fromisoformat(began) for began, _ in spans)
            end = max(datetime.datetime.fromisoformat(ended) for _, ended in spans)
        except ValueError:
            return None
        return (end - start).total_seconds()

    def ordered(self, methods: Sequence[str] | None = None, variants: Sequence[str] | None = None) -> None:
        """Sort the runs by the given method and variant order (e.g. the spec's), then seed."""
        morder = {m: i for i, m in enumerate(methods or self.methods)}
        vorder = {v: i for i, v in enumerate(variants or self.variants)}
        self.runs.sort(key=lambda r: (morder.get(r.method, 1 << 30), vorder.get(r.variant, 1 << 30), r.seed))


def _unique(items: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(items))


def _read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        logger.warning("cannot read %s: %s", path, exc)
        return {}
    return data if isinstance(data, dict) else {"value": data}


def _to_float(text: str) -> float:
    text = text.strip()
    low = text.lower()
    if low in ("", "none", "null", "nan"):
        return math.nan
    if low in ("true", "false"):
        return 1.0 if low == "true" else 0.0
    try:
        return float(text)
    except ValueError:
        return math.nan


def read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV file: floats (booleans as 0/1, empty as NaN), text for ``condition``/``phase``.

    A missing or empty file gives ``{}``.
    """
    if not path.exists():
        return {}
    with path.open(newline="", encoding="utf-8") as fh:
        reader = csv.reader(fh)
        header = next(reader, None)
        rows = [row for row in reader if row]
    if not header:
        return {}
    out: dict[str, np.ndarray] = {}
    for i, name in enumerate(h.strip() for h in header):
        cells = [row[i] if i < len(row) else "" for row in rows]
        if name in _STRING_COLUMNS:
            out[name] = np.array(cells, dtype=str)
        else:
            out[name] = np.array([_to_float(c) for c in cells], dtype=float)
    return out


EVALUATION_KEYS = (
    "train_episode",
    "env_steps",
    "teacher_steps",
    "min_return",
    "max_return",
    "std_return",
    "wall_seconds",
    "episodes",
    "mean_length",
    "eval_env_steps",
)
"""Per-evaluation columns kept from ``evaluations.csv`` besides ``mean_return``."""


def _evaluations(cols: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One entry per periodic greedy evaluation, in the order made.

    The runner writes one row per evaluation (``mean_return``); records with one row per
    evaluation *episode* (a ``return`` column) are averaged per ``eval_index``.
    """
    if "mean_return" in cols and cols["mean_return"].size:
        out = {"mean_return": cols["mean_return"]}
        out.update({k: cols[k] for k in EVALUATION_KEYS if k in cols})
    elif "return" in cols and cols["return"].size:
        key = cols.get("eval_index", cols.get("train_episode"))
        if key is None:
            return {}
        _, first, index = np.unique(key, return_index=True, return_inverse=True)
        out = {"mean_return": np.bincount(index, weights=cols["return"]) / np.bincount(index)}
        out.update({k: cols[k][first] for k in ("train_episode", "env_steps", "teacher_steps") if k in cols})
    else:
        return {}
    order = np.argsort(out["env_steps"], kind="stable") if "env_steps" in out else None
    return {k: v[order] for k, v in out.items()} if order is not None else out


def _final(cols: dict[str, np.ndarray], checkpoint: str = "last") -> dict[str, dict[str, np.ndarray]]:
    """Final-evaluation columns per condition, for one checkpoint (rows without one are ``last``)."""
    if not cols or "condition" not in cols:
        return {}
    if "checkpoint" in cols:
        keep = cols["checkpoint"] == checkpoint
        if checkpoint == "last":
            keep |= cols["checkpoint"] == ""
        cols = {k: v[keep] for k, v in cols.items() if k != "checkpoint"}
    elif checkpoint != "last":
        return {}
    out: dict[str, dict[str, np.ndarray]] = {}
    for name in _unique(cols["condition"].tolist()):
        mask = cols["condition"] == name
        out[name] = {k: v[mask] for k, v in cols.items() if k != "condition"}
    return out


def _error_text(record: Mapping[str, Any]) -> str:
    """``TYPE: message`` of the runner's ``error.json`` (``{"error": {"type", "message", "traceback"}}``)."""
    err = record.get("error")
    if not isinstance(err, Mapping):
        return "unknown error"
    message = err.get("message") or None
    kind = err.get("type")
    if message is None:
        return str(kind or "unknown error")
    message = " ".join(str(message).split())
    return f"{kind}: {message}" if kind and str(kind) not in message else message


def load_run(path: str | Path) -> RunRecord:
    """Read one run directory into a :class:`RunRecord`."""
    path = Path(path)
    config = _read_json(path / CONFIG) if (path / CONFIG).exists() else {}
    seed = config.get("seed")
    record = RunRecord(
        run_id=path.name,
        path=path,
        method=str(config.get("method", "?")),
        variant=str(config.get("variant", "default")),
        seed=int(seed) if isinstance(seed, int) else -1,
        kind=str(config.get("kind", "")),
        status="incomplete",
        config=config,
    )
    if (path / SUMMARY).exists():
        problems = store.verify_run(path)
        record.status = "broken" if problems else "complete"
        record.error = "; ".join(problems)
        record.summary = _read_json(path / SUMMARY)
    elif (path / ERROR).exists():
        record.status = "failed"
        record.error = _error_text(_read_json(path / ERROR))
    episodes = read_csv(path / EPISODES)
    if "return" in episodes and episodes["return"].size:
        if "env_steps" not in episodes and "length" in episodes:
            episodes["env_steps"] = np.cumsum(episodes["length"])
        record.episodes = episodes
    record.evaluations = _evaluations(read_csv(path / EVALUATIONS))
    final = read_csv(path / FINAL)
    record.final = _final(final)
    record.final_best = _final(final, "best")
    return record


def study_path(name: str, runs_dir: str | Path = "runs", quick: bool = False) -> Path:
    """Where a study's runs live: ``runs/<study>`` or, for quick runs, ``runs/_quick/<study>``."""
    root = Path(runs_dir)
    return root / QUICK_DIR / name if quick else root / name


def load_study_records(name: str, runs_dir: str | Path = "runs", quick: bool = False) -> StudyRecords:
    """Read every run directory of study ``name``.

    A directory is a run when it holds ``config.json``; directories of older configs that the
    manifest no longer lists are skipped when a manifest with ``runs`` exists.

    Raises
    ------
    FileNotFoundError
        The study has no records directory.
    """
    root = study_path(name, runs_dir, quick)
    if not root.is_dir():
        raise FileNotFoundError(f"no run records for study {name!r}: {root} does not exist")
    manifest = _read_json(root / MANIFEST) if (root / MANIFEST).exists() else {}
    listed = _manifest_run_ids(manifest)
    runs = []
    for child in sorted(root.iterdir()):
        if not child.is_dir() or child.name.startswith((".", "_")):
            continue
        if listed is not None and child.name not in listed:
            continue
        if (child / CONFIG).exists() or (child / SUMMARY).exists() or (child / ERROR).exists():
            runs.append(load_run(child))
    return StudyRecords(name=name, path=root, runs=runs, manifest=manifest)


def _manifest_run_ids(manifest: Mapping[str, Any]) -> set[str] | None:
    runs = manifest.get("runs")
    if isinstance(runs, list) and runs:
        ids = {r["run_id"] for r in runs if isinstance(r, dict) and isinstance(r.get("run_id"), str)}
        return ids or None
    return None


def load_roa(run: RunRecord) -> dict[str, np.ndarray] | None:
    """A region-of-attraction grid of a run (``roa.npz``: ``theta``, ``theta_dot``, ``success``)."""
    path = run.path / ROA
    if not path.exists():
        return None
    with np.load(path) as data:
        if not {"theta", "theta_dot", "success"} <= set(data.files):
            return None
        return {k: np.asarray(data[k]) for k in ("theta", "theta_dot", "success")}
