"""From run records to the report's numbers: per-run metrics, method roles and groups of runs.

Every number here is computed from :class:`~cartpole_lab.report.records.StudyRecords`; the
statistics come from :mod:`cartpole_lab.report.stats`. A *group* is one method on one variant:
its seeds are the runs that the statistics resample. The tables built from them are in
:mod:`.tables`.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.report import measures, stats
from cartpole_lab.report.records import RunRecord, StudyRecords

EARLY_EPISODES = 50
"""Early learning: the mean original return over the first this many training episodes."""

DEFECT_FLAGS: dict[str, Any] = {
    "epsilon_decay_per_update": True,
    "truncation_as_terminal": True,
    "short_window_solved": True,
    "episodes_per_candidate": 1,
    "report_defects": True,
}
"""Method options that switch on one of the report's known defects (option: value when on)."""

TEACHER_OPTIONS = ("teacher", "prefill_teacher", "prefill_episodes", "guided_steps", "pretrain_steps")
"""Options that make an agent teacher-assisted (any truthy value)."""


@dataclass
class RunMetrics:
    """The scalar measurements of one run (NaN where not applicable or not recorded).

    The greedy measures (see :mod:`.measures`) judge a learner; the ``train_*`` ones come from
    the epsilon-greedy training returns and are secondary.
    """

    run: RunRecord
    task: measures.Task
    curve: measures.GreedyCurve
    final_return: float
    """Last checkpoint: mean return over the final evaluation episodes."""
    final_best_return: float
    """Best checkpoint (selected on the periodic evaluations), on the same final episodes."""
    greedy: measures.SampleEfficiency
    """Steps (teacher charged), own steps and episodes to the first greedy evaluation >= threshold."""
    stability: float
    best_last_gap: float
    first_eval_return: float
    """The first greedy evaluation (episode 0: after any prefill or pretraining, before own steps)."""
    share_at_max: float
    """Fraction of the final episodes (last checkpoint) at the maximum return."""
    steps_to_solve: dict[str, float]
    """Training-return criterion per name (see :data:`stats.SOLVE_THRESHOLDS`): env steps incl.
    teacher steps at the end of the first full 100-episode window; inf: never."""
    episodes_to_solve: dict[str, float]
    own_steps_to_solve: dict[str, float]
    """The same in the learner's own env steps (teacher steps not counted)."""
    early_return: float
    overall_accuracy: float
    mean_abs_force: float
    robustness: float
    conditions: dict[str, float]
    auc: float = np.nan
    """Normalised area under the greedy curve over the variant's common budget (set by :func:`analyse`)."""


def run_metrics(run: RunRecord, early_episodes: int = EARLY_EPISODES) -> RunMetrics:
    """Measure one complete run."""
    returns, steps = run.train_returns, run.train_steps
    trained = returns.size > 0
    task = measures.task_of(run.env_id or "CartPole-v1")
    curve = measures.greedy_curve(run)
    solve_steps: dict[str, float] = {}
    solve_episodes: dict[str, float] = {}
    solve_own: dict[str, float] = {}
    teacher_col = np.nan_to_num(run.episodes.get("teacher_steps", np.zeros(returns.size)), nan=0.0)
    for name, threshold in stats.SOLVE_THRESHOLDS.items():
        if trained:
            i = stats.solve_episode(returns, threshold)
            solve_steps[name] = np.inf if i is None else float(steps[i])
            solve_episodes[name] = np.inf if i is None else float(i + 1)
            solve_own[name] = np.inf if i is None else float(steps[i] - teacher_col[i])
        else:
            solve_steps[name] = solve_episodes[name] = solve_own[name] = np.nan
    conditions = run.conditions
    final, best = run.final_mean, run.final_best_mean
    horizon_500 = task.horizon == int(stats.MAX_RETURN)
    return RunMetrics(
        run=run,
        task=task,
        curve=curve,
        final_return=np.nan if final is None else final,
        final_best_return=np.nan if best is None else best,
        greedy=measures.sample_efficiency(curve, task.threshold),
        stability=measures.stability(curve, task.threshold),
        best_last_gap=measures.best_last_gap(curve),
        first_eval_return=float(curve.mean_return[0]) if curve.size else np.nan,
        share_at_max=measures.share_at_max(run, task.max_return),
        steps_to_solve=solve_steps,
        episodes_to_solve=solve_episodes,
        own_steps_to_solve=solve_own,
        early_return=float(returns[:early_episodes].mean()) if trained else np.nan,
        overall_accuracy=float((returns / stats.MAX_RETURN).mean()) if trained and horizon_500 else np.nan,
        mean_abs_force=measures.mean_abs_force(run),
        robustness=float(np.mean(list(conditions.values()))) if conditions else np.nan,
        conditions=conditions,
    )


def is_as_in_report(run: RunRecord) -> bool:
    """Whether a run's method switches on any of the report's defects."""
    opts = run.options
    return any(key in opts and opts[key] == value for key, value in DEFECT_FLAGS.items())


def uses_teacher(run: RunRecord) -> bool:
    """Whether a run's method is teacher-assisted (prefill, guided start, ...)."""
    opts = run.options
    return any(bool(opts.get(key)) for key in TEACHER_OPTIONS)


def role_of(run: RunRecord) -> str:
    """``hill-climbing``, ``ddqn``, ``dqn`` (``double = false``), ``hybrid`` (teacher-assisted DQN),
    ``controller`` or ``other``."""
    if run.kind == "controller":
        return "controller"
    trainer = run.trainer.lower()
    if "hill" in trainer:
        return "hill-climbing"
    if "dqn" in trainer:
        if uses_teacher(run):
            return "hybrid"
        return "dqn" if run.options.get("double") is False else "ddqn"
    return "other"


def _signature(run: RunRecord) -> tuple[str, str, str]:
    opts = {k: v for k, v in run.options.items() if k not in DEFECT_FLAGS}
    return run.trainer, run.variant, repr(sorted(opts.items(), key=lambda kv: kv[0]))


@dataclass
class Group:
    """The complete runs of one method on one variant."""

    method: str
    variant: str
    role: str
    as_in_report: bool
    metrics: list[RunMetrics]
    failed: list[RunRecord] = field(default_factory=list)

    @property
    def seeds(self) -> list[int]:
        """Seeds of the complete runs."""
        return [m.run.seed for m in self.metrics]

    @property
    def teacher(self) -> str:
        """The teacher policy's name of a teacher-assisted method (``""`` if none)."""
        opts = self.metrics[0].run.options if self.metrics else {}
        return str(opts.get("prefill_teacher") or opts.get("teacher") or "")

    @property
    def task(self) -> measures.Task | None:
        """The task of the group's environment (``None`` without complete runs)."""
        return self.metrics[0].task if self.metrics else None

    @property
    def trained(self) -> bool:
        """Whether the group's runs learned (agents with training episodes)."""
        return self.role != "controller" and any(m.run.train_returns.size for m in self.metrics)

    @property
    def shaping(self) -> str:
        """The name of the variant's reward shaping (``""``: none)."""
        if not self.metrics:
            return ""
        shaping = self.metrics[0].run.config.get("shaping") or {}
        name = shaping.get("name", "") if isinstance(shaping, Mapping) else ""
        return "" if name in ("", "none") else str(name)

    @property
    def on_report_setup(self) -> bool:
        """Whether the runs are on the project report's setup: CartPole-v1, nominal, no effects."""
        if not self.metrics:
            return False
        env = self.metrics[0].run.config.get("env")
        if not isinstance(env, Mapping):
            return True  # records without an env description: nothing says otherwise

        nominal = CartPoleParams().to_dict()
        params = env.get("params") or nominal
        return (
            env.get("id") in ("CartPole-v1", "cartpole_lab/Balance-v0")
            and dict(params) == nominal
            and not env.get("options")
            and not self.metrics[0].run.config.get("shaping")
        )

    def values(self, attr: str, key: str | None = None) -> np.ndarray:
        """One scalar per complete run: ``attr`` of :class:`RunMetrics` (``[key]`` for dicts)."""
        out = []
        for m in self.metrics:
            v = getattr(m, attr)
            out.append(v.get(key, np.nan) if key is not None else v)
        return np.asarray(out, dtype=float)


@dataclass
class StudyAnalysis:
    """All groups of a study, in method then variant order."""

    records: StudyRecords
    groups: list[Group]
    statistic: str = "iqm"

    def group(self, method: str, variant: str) -> Group | None:
        """The group of ``method`` on ``variant``."""
        return next((g for g in self.groups if g.method == method and g.variant == variant), None)

    def by_role(self, role: str, variant: str, as_in_report: bool = False) -> list[Group]:
        """Groups of ``role`` on ``variant`` (corrected ones unless ``as_in_report``)."""
        return [
            g
            for g in self.groups
            if g.role == role and g.variant == variant and g.as_in_report == as_in_report
        ]

    @property
    def variants(self) -> list[str]:
        """Variant names in order."""
        return list(dict.fromkeys(g.variant for g in self.groups))

    @property
    def methods(self) -> list[str]:
        """Method names in order."""
        return list(dict.fromkeys(g.method for g in self.groups))

    def auc_budget(self, variant: str) -> float:
        """The common step budget of a variant's greedy curves: the shortest trained run's last evaluation.

        Every trained run has greedy evaluations over ``[0, budget]`` (teacher steps included).
        Methods "as in the report" stop early on purpose (its stopping rule): they set the budget
        only when the variant has no other learner (their area is then NaN where they stopped first).
        """
        trained = [g for g in self.groups if g.variant == variant and g.trained]
        corrected = [g for g in trained if not g.as_in_report] or trained
        ends = [float(m.curve.steps[-1]) for g in corrected for m in g.metrics if m.curve.size]
        return min(ends) if ends else np.nan

    def reference(self, variant: str) -> Group | None:
        """The method every learner is compared with on a variant: the first plain DDQN, else the
        first trained group."""
        trained = [g for g in self.groups if g.variant == variant and g.trained and not g.as_in_report]
        plain = [g for g in trained if g.role == "ddqn"]
        return (plain or trained or [None])[0]

    def defect_pairs(self) -> list[tuple[Group, Group]]:
        """(corrected, as-in-the-report) groups that differ only in defect flags."""
        fixed = {}
        for g in self.groups:
            if g.metrics and not g.as_in_report:
                fixed.setdefault(_signature(g.metrics[0].run), g)
        pairs = []
        for g in self.groups:
            if g.metrics and g.as_in_report:
                twin = fixed.get(_signature(g.metrics[0].run))
                if twin is None:  # fall back to the same role on the same variant
                    same = self.by_role(g.role, g.variant)
                    twin = same[0] if len(same) == 1 else None
                if twin is not None:
                    pairs.append((twin, g))
        return pairs


def analyse(
    records: StudyRecords, statistic: str = "iqm", early_episodes: int = EARLY_EPISODES
) -> StudyAnalysis:
    """Measure every complete run and group them by method and variant."""
    groups = []
    for method in records.methods:
        for variant in records.variants:
            runs = records.select(method, variant, status=None)
            if not runs:
                continue
            complete = [r for r in runs if r.status == "complete"]
            ref = runs[0]
            groups.append(
                Group(
                    method=method,
                    variant=variant,
                    role=role_of(ref),
                    as_in_report=is_as_in_report(ref),
                    metrics=[run_metrics(r, early_episodes) for r in complete],
                    failed=[r for r in runs if r.status == "failed"],
                )
            )
    analysis = StudyAnalysis(records=records, groups=groups, statistic=statistic)
    for variant in analysis.variants:
        budget = analysis.auc_budget(variant)
        for g in analysis.groups:
            if g.variant == variant and g.trained:
                for m in g.metrics:
                    m.auc = measures.normalised_auc(m.curve, budget, m.task.max_return)
    return analysis


def metric_values(g: Group, attr: str, key: str | None = None) -> np.ndarray:
    """One value per run: ``attr`` of :class:`RunMetrics`.

    A field of it for ``greedy``, ``[key]`` for dicts.
    """
    if attr == "greedy":
        return np.asarray([getattr(m.greedy, key or "steps") for m in g.metrics], dtype=float)
    if attr == "train_solve":  # the seed report's criterion (195) on the training returns
        field = {
            "episodes": "episodes_to_solve",
            "steps": "steps_to_solve",
            "own_steps": "own_steps_to_solve",
        }
        return g.values(field[key or "episodes"], "report")
    return g.values(attr, key)


def learning_curves(groups: Sequence[Group], smooth: int = 10) -> tuple[np.ndarray, list[np.ndarray]]:
    """Per-seed training-return curves of ``groups`` against training episodes (1, 2, ...).

    Each seed's returns are smoothed by a trailing mean over ``smooth`` episodes (1: raw).

    Returns
    -------
    xs, curves
        The shared axis and one (seeds x len(xs)) array per group, NaN where a seed has no data.
    """
    k = max(1, int(smooth))
    per_group = []
    for g in groups:
        seeds = []
        for m in g.metrics:
            r = m.run.train_returns
            if not r.size:
                continue
            csum = np.cumsum(np.r_[0.0, r])
            lo = np.maximum(np.arange(r.size) + 1 - k, 0)
            seeds.append((csum[1:] - csum[lo]) / (np.arange(r.size) + 1 - lo))
        per_group.append(seeds)
    n = max((s.size for seeds in per_group for s in seeds), default=0)
    curves = []
    for seeds in per_group:
        c = np.full((len(seeds), n), np.nan)
        for i, ret in enumerate(seeds):
            c[i, : ret.size] = ret
        curves.append(c)
    return np.arange(1, n + 1, dtype=float), curves
