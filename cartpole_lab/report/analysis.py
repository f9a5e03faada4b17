"""From run records to the report's numbers: per-run metrics, method roles and aggregate tables.

Every number here is computed from :class:`~cartpole_lab.report.records.StudyRecords`; the
statistics come from :mod:`cartpole_lab.report.stats`. A *group* is one method on one variant:
its seeds are the runs that the statistics resample.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cartpole_lab.report import measures, stats
from cartpole_lab.report.records import RunRecord, StudyRecords
from cartpole_lab.model.params import CartPoleParams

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
    control_effort: float
    robustness: float
    conditions: dict[str, float]
    teacher_steps: float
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
    training = run.summary.get("training") or {}
    teacher = training.get("teacher_steps") if isinstance(training, Mapping) else None
    final, best = run.final_mean, run.final_best_mean
    effort = run.control_effort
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
        control_effort=np.nan if effort is None else effort,
        robustness=float(np.mean(list(conditions.values()))) if conditions else np.nan,
        conditions=conditions,
        teacher_steps=float(teacher) if isinstance(teacher, (int, float)) else np.nan,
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


# --- tables: lists of flat dicts, one per row -------------------------------------------------------


def _est_cols(prefix: str, est: stats.Estimate) -> dict[str, float]:
    return {prefix: est.value, f"{prefix}_ci_low": est.low, f"{prefix}_ci_high": est.high}


def runs_table(analysis: StudyAnalysis) -> list[dict[str, Any]]:
    """One row per run (failed and incomplete ones included)."""
    measured = {m.run.run_id: m for g in analysis.groups for m in g.metrics}
    rows = []
    for run in analysis.records.runs:
        m = measured.get(run.run_id)
        row: dict[str, Any] = {
            "run_id": run.run_id,
            "method": run.method,
            "variant": run.variant,
            "seed": run.seed,
            "status": run.status,
            "final_return_last": m.final_return if m else np.nan,
            "final_return_best": m.final_best_return if m else np.nan,
            "episodes": int(run.train_returns.size),
            "env_steps": float(run.train_steps[-1]) if run.train_steps.size else np.nan,
            "greedy_steps_to_threshold": m.greedy.steps if m else np.nan,
            "greedy_own_steps_to_threshold": m.greedy.own_steps if m else np.nan,
            "greedy_episodes_to_threshold": m.greedy.episodes if m else np.nan,
            "first_eval_return": m.first_eval_return if m else np.nan,
            "stability": m.stability if m else np.nan,
            "best_last_gap": m.best_last_gap if m else np.nan,
            "auc": m.auc if m else np.nan,
        }
        for name in stats.SOLVE_THRESHOLDS:
            row[f"train_steps_to_solve_{name}"] = m.steps_to_solve[name] if m else np.nan
        row.update(
            mean_abs_force=m.mean_abs_force if m else np.nan,
            robustness=m.robustness if m else np.nan,
            error=run.error,
        )
        rows.append(row)
    return rows


def final_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Final greedy return per group, last and best checkpoint: the statistic across seeds with 95% CIs."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        x = g.values("final_return")
        last = stats.aggregate(x, st, seed=seed)
        best = stats.aggregate(g.values("final_best_return"), st, seed=seed)
        task = g.task
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "runs": last.n,
                "failed": len(g.failed),
                **_est_cols(f"last_{st}", last),
                **_est_cols(f"best_{st}", best),
                "max_return": task.max_return if task else np.nan,
                "threshold": task.threshold if task else np.nan,
                "seeds_at_threshold_last": int(np.sum(x >= (task.threshold if task else np.inf))),
                "median_last": float(np.median(x)) if x.size else np.nan,
                "mean_last": float(np.mean(x)) if x.size else np.nan,
            }
        )
    return rows


def sample_efficiency_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Greedy sample efficiency per trained group: seeds solved, and steps (teacher charged / own) to solve.

    The statistic is over the seeds that solved; ``median_*_all_seeds`` counts a seed that never
    solved as infinite (so it is finite only when more than half solved).
    """
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        charged = np.asarray([m.greedy.steps for m in g.metrics], dtype=float)
        own = np.asarray([m.greedy.own_steps for m in g.metrics], dtype=float)
        episodes = np.asarray([m.greedy.episodes for m in g.metrics], dtype=float)
        solved = np.isfinite(charged)
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "threshold": g.task.threshold if g.task else np.nan,
                "seeds": int((~np.isnan(charged)).sum()),
                "solved": int(solved.sum()),
                **_est_cols(f"steps_{st}", stats.aggregate(charged[solved], st, seed=seed)),
                **_est_cols(f"own_steps_{st}", stats.aggregate(own[solved], st, seed=seed)),
                **_est_cols(f"episodes_{st}", stats.aggregate(episodes[solved], st, seed=seed)),
                "median_steps_all_seeds": _median_all(charged),
                "median_own_steps_all_seeds": _median_all(own),
                **_est_cols(f"auc_{st}", stats.aggregate(g.values("auc"), st, seed=seed)),
                "auc_budget_steps": analysis.auc_budget(g.variant),
                **_est_cols(
                    f"first_eval_{st}", stats.aggregate(g.values("first_eval_return"), st, seed=seed)
                ),
            }
        )
    return rows


def _median_all(x: np.ndarray) -> float:
    x = x[~np.isnan(x)]
    return float(np.median(x)) if x.size else np.nan


def stability_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Stability after the first greedy solve and the best-vs-last gap, per trained group."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        stab = g.values("stability")
        measured = stab[~np.isnan(stab)]
        rows.append(
            {
                "method": g.method,
                "variant": g.variant,
                "seeds": len(g.metrics),
                "seeds_measured": int(measured.size),
                **_est_cols(f"stability_{st}", stats.aggregate(stab, st, seed=seed)),
                "seeds_stability_ge_0.9": int((measured >= 0.9).sum()),
                **_est_cols(f"best_last_gap_{st}", stats.aggregate(g.values("best_last_gap"), st, seed=seed)),
            }
        )
    return rows


def training_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Secondary measures on the epsilon-greedy training returns: the 100-episode-window criteria
    (the report's 195 and CartPole-v1's 475), the early return and the overall accuracy."""
    st = analysis.statistic
    rows = []
    for g in analysis.groups:
        if not g.trained:
            continue
        row: dict[str, Any] = {"method": g.method, "variant": g.variant, "seeds": len(g.metrics)}
        for name, threshold in stats.SOLVE_THRESHOLDS.items():
            x = g.values("steps_to_solve", name)
            x = x[~np.isnan(x)]
            ep = g.values("episodes_to_solve", name)
            ep = ep[np.isfinite(ep)]
            row[f"solved_{threshold:g}"] = int(np.isfinite(x).sum())
            row.update(
                _est_cols(f"steps_{threshold:g}_{st}", stats.aggregate(x[np.isfinite(x)], st, seed=seed))
            )
            row.update(_est_cols(f"episodes_{threshold:g}_{st}", stats.aggregate(ep, st, seed=seed)))
        row.update(_est_cols(f"early_return_{st}", stats.aggregate(g.values("early_return"), st, seed=seed)))
        row.update(_est_cols(f"overall_accuracy_{st}", stats.aggregate(g.values("overall_accuracy"), st,
                                                                         seed=seed)))  # fmt: skip
        rows.append(row)
    return rows


def effort_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Mean |F| per step of the final evaluation, only where it discriminates (not on bang-bang tasks)."""
    rows = []
    for g in analysis.groups:
        if g.task is None or g.task.bang_bang:
            continue
        est = stats.aggregate(g.values("mean_abs_force"), analysis.statistic, seed=seed)
        if est.n:
            rows.append(
                {"method": g.method, "variant": g.variant, "runs": est.n, **_est_cols("mean_abs_force", est)}
            )
    return rows


def robustness_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Mean final return per group and evaluation condition: the statistic across seeds with its CI."""
    rows = []
    for g in analysis.groups:
        names = list(dict.fromkeys(c for m in g.metrics for c in m.conditions))
        for cond in names:
            x = np.asarray([m.conditions.get(cond, np.nan) for m in g.metrics], dtype=float)
            est = stats.aggregate(x, analysis.statistic, seed=seed)
            rows.append(
                {
                    "method": g.method,
                    "variant": g.variant,
                    "condition": cond,
                    "runs": est.n,
                    **_est_cols(f"return_{analysis.statistic}", est),
                }
            )
    return rows


def improvement_table(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Probability of improvement of each trained method over the variant's reference learner."""
    rows = []
    for variant in analysis.variants:
        ref = analysis.reference(variant)
        if ref is None:
            continue
        for x in analysis.groups:
            if x.variant == variant and x.trained and x is not ref and not x.as_in_report:
                rows.extend(_poi_rows(x, ref, seed))
    return rows


POI_MEASURES: tuple[tuple[str, str | None, bool, str], ...] = (
    ("greedy", "steps", False, "greedy env steps to threshold (teacher charged)"),
    ("greedy", "own_steps", False, "greedy own env steps to threshold"),
    ("auc", None, True, "area under the greedy curve"),
    ("stability", None, True, "stability after the first solve"),
    ("final_return", None, True, "final greedy return, last checkpoint"),
    ("final_best_return", None, True, "final greedy return, best checkpoint"),
)
"""(metric, key, higher is better, label) compared by the probability of improvement."""


def metric_values(g: Group, attr: str, key: str | None = None) -> np.ndarray:
    """One value per run: ``attr`` of :class:`RunMetrics` (a field of it for ``greedy``, ``[key]`` for dicts)."""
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


def _poi_rows(x: Group, y: Group, seed: int) -> list[dict[str, Any]]:
    rows = []
    for attr, key, higher, label in POI_MEASURES:
        a, b = metric_values(x, attr, key), metric_values(y, attr, key)
        if np.isnan(a).all() or np.isnan(b).all():
            continue
        est = stats.probability_of_improvement(a, b, seed=seed, higher_is_better=higher)
        rows.append(
            {
                "x": x.method,
                "y": y.method,
                "variant": x.variant,
                "measure": label,
                "runs_x": int((~np.isnan(a)).sum()),
                "runs_y": int((~np.isnan(b)).sum()),
                **_est_cols("p_improvement", est),
                "verdict": stats.verdict(est),
            }
        )
    return rows


def headline_rows(analysis: StudyAnalysis, seed: int = 0) -> list[dict[str, Any]]:
    """Per method (variants as strata): greedy sample efficiency with solved counts, stability,
    best and last final return, effort (where it discriminates) and robustness."""
    st = analysis.statistic
    rows = []
    for method in analysis.methods:
        groups = [g for g in analysis.groups if g.method == method and g.metrics]
        if not groups:
            continue

        def strat(attr: str, key: str | None = None, solved_only: bool = False, gs=groups) -> stats.Estimate:
            xs = [metric_values(g, attr, key) for g in gs]
            if solved_only:
                xs = [x[np.isfinite(x)] for x in xs]
            return stats.stratified_aggregate(xs, st, seed=seed)

        trained = any(g.trained for g in groups)
        charged = np.concatenate([metric_values(g, "greedy", "steps") for g in groups])
        charged = charged[~np.isnan(charged)]
        continuous = [g for g in groups if g.task is not None and not g.task.bang_bang]
        rows.append(
            {
                "method": method,
                "role": groups[0].role,
                "trained": trained,
                "runs": sum(len(g.metrics) for g in groups),
                "failed": sum(len(g.failed) for g in groups),
                **_est_cols("final_last", strat("final_return")),
                **_est_cols("final_best", strat("final_best_return")),
                "solved": int(np.isfinite(charged).sum()),
                "seeds": int(charged.size),
                **_est_cols("greedy_steps", strat("greedy", "steps", True)),
                **_est_cols("greedy_own_steps", strat("greedy", "own_steps", True)),
                **_est_cols("stability", strat("stability")),
                **_est_cols("best_last_gap", strat("best_last_gap")),
                **_est_cols("auc", strat("auc")),
                **_est_cols("mean_abs_force", strat("mean_abs_force", gs=continuous)
                            if continuous else stats.Estimate(np.nan, np.nan, np.nan, 0)),
                **_est_cols("robustness", strat("robustness")),
            }
        )  # fmt: skip
    return rows


def learning_curves(
    groups: Sequence[Group], x: str = "episode", smooth: int = 10, points: int = 200
) -> tuple[np.ndarray, list[np.ndarray]]:
    """Per-seed training-return curves of ``groups`` on a shared x axis.

    Parameters
    ----------
    x : {"episode", "env_steps"}
        Against training episodes (1, 2, ...) or cumulative environment steps incl. teacher steps
        (each seed's curve interpolated onto ``points`` shared step values, NaN outside its range).
    smooth : int
        Trailing mean over this many episodes (1: raw).

    Returns
    -------
    xs, curves
        The shared axis and one (seeds x len(xs)) array per group, NaN where a seed has no data.
    """
    per_group = []
    for g in groups:
        seeds = []
        for m in g.metrics:
            r = m.run.train_returns
            if not r.size:
                continue
            k = max(1, int(smooth))
            csum = np.cumsum(np.r_[0.0, r])
            lo = np.maximum(np.arange(r.size) + 1 - k, 0)
            smoothed = (csum[1:] - csum[lo]) / (np.arange(r.size) + 1 - lo)
            seeds.append((m.run.train_steps, smoothed))
        per_group.append(seeds)
    if x == "episode":
        n = max((len(s[1]) for seeds in per_group for s in seeds), default=0)
        xs = np.arange(1, n + 1, dtype=float)
        curves = []
        for seeds in per_group:
            c = np.full((len(seeds), n), np.nan)
            for i, (_, ret) in enumerate(seeds):
                c[i, : ret.size] = ret
            curves.append(c)
        return xs, curves
    if x != "env_steps":
        raise ValueError(f"x: expected 'episode' or 'env_steps', got {x!r}")
    top = max((float(s[0][-1]) for seeds in per_group for s in seeds if s[0].size), default=0.0)
    xs = np.linspace(0.0, top, points)
    curves = []
    for seeds in per_group:
        c = np.full((len(seeds), points), np.nan)
        for i, (steps, ret) in enumerate(seeds):
            inside = (xs >= steps[0]) & (xs <= steps[-1])
            c[i, inside] = np.interp(xs[inside], steps, ret)
        curves.append(c)
    return xs, curves
