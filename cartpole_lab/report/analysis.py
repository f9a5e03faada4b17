"""From run records to the report's numbers: per-run metrics, method roles and groups of runs.

Every number here is computed from :class:`~cartpole_lab.report.loader.StudyRecords`; the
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
from cartpole_lab.report.loader import RunRecord, StudyRecords
from cartpole_lab.study.spec import parse_report_section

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
    """Normalised area under the greedy curve over the study's AUC budget (set by :func:`analyse`);
    NaN with a reason in :attr:`auc_status` where the run has no area (its teacher costs more than
    the budget): never a zero."""
    auc_status: str = ""
    """Why :attr:`auc` is NaN (``"teacher cost 60,000 > budget 50,000"``); ``""`` when measured."""
    eval_env_steps: float = np.nan
    """Env steps the periodic (selection) greedy evaluations spent, all together (NaN: not recorded)."""
    train_env_steps: float = np.nan
    """Env steps the run trained (teacher steps included): the last training episode's ``env_steps``."""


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
        stability=measures.stability(curve, task.threshold, np.nan if final is None else final)
        if curve.size
        else np.nan,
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
        eval_env_steps=measures.evaluation_env_steps(run),
        train_env_steps=float(steps[-1]) if steps.size else np.nan,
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

    @property
    def auc_status(self) -> str:
        """Why the group's runs have no area under the greedy curve (``""``: every run has one).

        ``"teacher cost 60,000 > budget 50,000"`` when every run without an area says the same,
        ``"teacher cost 26,958 to 28,100 > budget 442"`` when each run's teacher costs more than the
        budget by its own amount, else ``"3/10 runs: teacher cost ..."`` (the first reason).
        """
        reasons = [m.auc_status for m in self.metrics if m.auc_status]
        if not reasons:
            return ""
        every = len(reasons) == len(self.metrics)
        if every and len(set(reasons)) == 1:
            return reasons[0]
        if every and all(r.startswith("teacher cost") for r in reasons):
            costs = [measures.teacher_cost(m.curve) for m in self.metrics]
            budget = reasons[0].rsplit("budget ", 1)[1]
            return f"teacher cost {min(costs):,.0f} to {max(costs):,.0f} > budget {budget}"
        return f"{len(reasons)}/{len(self.metrics)} runs: {reasons[0]}"

    def values(self, attr: str, key: str | None = None) -> np.ndarray:
        """One scalar per complete run: ``attr`` of :class:`RunMetrics` (``[key]`` for dicts)."""
        out = []
        for m in self.metrics:
            v = getattr(m, attr)
            out.append(v.get(key, np.nan) if key is not None else v)
        return np.asarray(out, dtype=float)


AUC_SOURCES = ("declared", "training budget", "median final env steps", "none")
"""Where an AUC budget comes from (:class:`AucBudget`)."""


@dataclass(frozen=True)
class AucBudget:
    """The study's AUC budget: the env steps (teacher charged) every area is taken over, and why.

    ``source``: ``declared`` (``[report] auc_budget_steps``), ``training budget`` (the smallest
    ``training.max_env_steps`` among the corrected learners' runs), ``median final env steps`` (no
    learner has a step budget: the median over the corrected learners' runs of their final env
    steps) or ``none`` (no learner).
    """

    steps: float
    source: str
    rule: str
    """The rule in words, for the report's text."""

    def row(self) -> dict[str, Any]:
        """``report.json``'s ``auc_budget``: ``{"steps", "source", "rule"}``."""
        return {"steps": self.steps, "source": self.source, "rule": self.rule}

    @property
    def text(self) -> str:
        """``50,000 env steps (declared: [report] auc_budget_steps)`` or ``... (default: RULE)``."""
        if not np.isfinite(self.steps):
            return f"n/a ({self.rule})"
        where = "declared" if self.source == "declared" else "default"
        return f"{self.steps:,.0f} env steps ({where}: {self.rule})"


def declared_auc_budget(spec: Mapping[str, Any], source: str = "<study>", quick: bool = False) -> int | None:
    """``[report] auc_budget_steps`` of a parsed study spec (``None``: not declared).

    A quick report ignores it (its runs train a fraction of the study's budget): the default rule
    then applies to the quick records.

    Raises
    ------
    cartpole_lab.study.spec.StudySpecError
        A bad ``[report]`` key (e.g. ``report.auc_budget_steps: expected a positive integer``).
    """
    if not spec or quick:
        return None
    return parse_report_section(spec, source).auc_budget_steps


def default_auc_budget(groups: Sequence[Group]) -> AucBudget:
    """The AUC budget of a study that declares none, from its runs (the same for every method).

    The smallest ``training.max_env_steps`` among the corrected (not "as in the report") learners'
    runs: the step budget every one of them trained for; learners with an episode budget only
    (hill climbing) keep their final policy beyond their last step. Without any step budget: the
    median over the corrected learners' runs of their final env steps (teacher included), rounded.
    """
    trained = [g for g in groups if g.trained]
    corrected = [g for g in trained if not g.as_in_report] or trained
    runs = [m for g in corrected for m in g.metrics]
    if not runs:
        return AucBudget(np.nan, "none", "no learner")
    budgets = []
    for m in runs:
        training = m.run.config.get("training")
        value = training.get("max_env_steps") if isinstance(training, Mapping) else None
        if isinstance(value, (int, float)) and not isinstance(value, bool) and value > 0:
            budgets.append(float(value))
    if budgets:
        return AucBudget(
            min(budgets),
            "training budget",
            "the smallest training.max_env_steps of the learners' runs",
        )
    ends = np.asarray([m.train_env_steps for m in runs], dtype=float)
    ends = ends[np.isfinite(ends)]
    if not ends.size:
        return AucBudget(np.nan, "none", "no learner recorded its env steps")
    return AucBudget(
        float(np.round(np.median(ends))),
        "median final env steps",
        "the median of the learners' runs' final env steps, as no learner has a step budget",
    )


@dataclass
class StudyAnalysis:
    """All groups of a study, in method then variant order."""

    records: StudyRecords
    groups: list[Group]
    statistic: str = "iqm"
    budget: AucBudget = field(default_factory=lambda: AucBudget(np.nan, "none", "not set"))
    """The AUC budget, the same for every method and variant (:func:`analyse` sets it)."""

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

    def reference(self, variant: str) -> Group | None:
        """The method every learner is compared with on a variant: the first plain DDQN, else the
        first trained group."""
        trained = [g for g in self.groups if g.variant == variant and g.trained and not g.as_in_report]
        plain = [g for g in trained if g.role == "ddqn"]
        candidates = plain or trained
        return candidates[0] if candidates else None

    def defect_pairs(self) -> list[tuple[Group, Group]]:
        """(corrected, as-in-the-report) groups that differ only in defect flags."""
        fixed: dict[Any, Group] = {}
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
    records: StudyRecords,
    statistic: str = "iqm",
    early_episodes: int = EARLY_EPISODES,
    auc_budget_steps: int | None = None,
) -> StudyAnalysis:
    """Measure every complete run and group them by method and variant.

    ``auc_budget_steps``: the study's declared AUC budget (``[report] auc_budget_steps``); without
    one, :func:`default_auc_budget`. Every trained run's area is taken over it.
    """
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
    if auc_budget_steps is not None:
        budget = AucBudget(float(auc_budget_steps), "declared", "[report] auc_budget_steps")
    else:
        budget = default_auc_budget(groups)
    analysis = StudyAnalysis(records=records, groups=groups, statistic=statistic, budget=budget)
    for g in analysis.groups:
        if g.trained:
            for m in g.metrics:
                m.auc_status = measures.auc_status(m.curve, budget.steps)
                if m.auc_status:  # no area of its own within the budget: NaN with the reason, never 0
                    m.auc = np.nan
                else:
                    m.auc = measures.normalised_auc(m.curve, budget.steps, m.task.max_return)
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
