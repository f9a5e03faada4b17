"""The DDQN loop stays readable, and its per-episode bookkeeping goes through the hooks.

``agents/ddqn.py`` is the fast form of ``agents/reference.py`` and is meant to be read top to bottom
(issue 23): under 400 lines, under 15 branches on the configuration. What plain DDQN does not know
sits behind objects the loop asks at fixed points; a seed's per-episode measures are
:class:`~cartpole_lab.agents.hooks.EpisodeHook` objects (the safety counts are one).
"""

from __future__ import annotations

import ast
from pathlib import Path

import gymnasium as gym

import cartpole_lab
from cartpole_lab.agents.hooks import episode_hooks
from cartpole_lab.agents.safety_counts import SafetyCounts

DDQN = Path(cartpole_lab.__file__).parent / "agents" / "ddqn.py"
CONFIG_NAMES = {"cfg", "target", "evaluation", "guidance", "decay_at", "evaluate_now"}
"""Names that hold the configuration or an answer derived from it alone, in ``ddqn.py``."""


def _config_branches(source: str) -> list[str]:
    """The conditions (``if``, ``elif``, ``while``, ``x if c else y``, comprehension filters) that
    read the configuration."""

    def reads_config(node: ast.AST) -> bool:
        return any(
            (isinstance(n, ast.Name) and n.id in CONFIG_NAMES)
            or (isinstance(n, ast.Attribute) and n.attr in CONFIG_NAMES)
            for n in ast.walk(node)
        )

    tests: list[ast.expr] = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.If | ast.IfExp | ast.While):
            tests.append(node.test)
        elif isinstance(node, ast.comprehension):
            tests += node.ifs
    return [ast.unparse(t) for t in tests if reads_config(t)]


def test_the_ddqn_module_stays_short_with_few_config_branches():
    source = DDQN.read_text(encoding="utf-8")
    assert source.count("\n") < 400
    branches = _config_branches(source)
    assert len(branches) < 15, branches


def test_the_branch_counter_sees_config_conditions():
    source = "\n".join(
        [
            "if cfg.n_step == 1:",
            "    y = 0",
            "x = [r for r in rows if r and self.cfg.freeze]",
            "z = a if b else 0",
        ]
    )
    assert _config_branches(source) == ["cfg.n_step == 1", "r and self.cfg.freeze"]


def test_a_plain_env_has_no_hooks_and_a_safety_wrapper_gets_the_counts():
    assert episode_hooks(gym.make("cartpole_lab/Balance-v0")) == []
    [hook] = episode_hooks(gym.make("cartpole_lab/Balance-v0", safety={"filter": "cbf"}))
    assert isinstance(hook, SafetyCounts) and hook.filter_name == "cbf"
    [measured] = episode_hooks(gym.make("cartpole_lab/Balance-v0", safety={"filter": "none"}))
    assert isinstance(measured, SafetyCounts) and measured.filter_name == "none"


def test_safety_counts_add_up_one_episode_and_start_again():
    counts = SafetyCounts("cbf")
    counts.start_episode()
    for info in [
        {"safety_intervened": True},
        {"safety_intervened": True, "safety_track_violation": True},
        {"safety_angle_violation": True, "safety_force_violation": False},
        {},
    ]:
        counts.step(info)
    assert counts.episode_fields() == {
        "interventions": 2,
        "track_violations": 1,
        "angle_violations": 1,
        "force_violations": 0,
    }
    counts.start_episode()
    counts.step({"safety_intervened": True})
    assert counts.episode_fields()["interventions"] == 1 and counts.interventions == 3


def test_a_filter_that_only_measures_records_no_interventions():
    counts = SafetyCounts("none")
    counts.start_episode()
    counts.step({"safety_intervened": True, "safety_track_violation": True})
    assert counts.episode_fields() == {"track_violations": 1, "angle_violations": 0, "force_violations": 0}
