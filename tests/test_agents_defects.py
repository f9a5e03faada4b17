"""The report's DDQN defects, fenced in ``agents/defects.py``: the preset and the loop's questions."""

import numpy as np
import pytest

from cartpole_lab.agents import DDQNConfig, train_ddqn
from cartpole_lab.agents.defects import REPORT_DEFECT_FLAGS, SeedReportDefects, with_report_defects


def test_preset_turns_on_the_three_ddqn_defects_and_nothing_else():
    base = DDQNConfig(episodes=7, lr=5e-4)
    before, after = base.to_dict(), with_report_defects(base).to_dict()
    assert {k for k in before if before[k] != after[k]} == set(REPORT_DEFECT_FLAGS)
    assert all(after[k] is True for k in REPORT_DEFECT_FLAGS)
    assert with_report_defects() == with_report_defects(DDQNConfig())


def test_the_answers_the_loop_gets_with_and_without_the_defects():
    terminated, truncated = np.array([False, True, False, True]), np.array([True, False, False, True])
    plain, report = SeedReportDefects.of(DDQNConfig()), SeedReportDefects.of(with_report_defects())
    # defect 2: the time limit becomes terminal only with the flag
    assert plain.terminal_flag(terminated, truncated).tolist() == [0, 1, 0, 1]
    assert report.terminal_flag(terminated, truncated).tolist() == [1, 1, 0, 1]
    assert report.terminal_flag(terminated, truncated).dtype == np.float32
    # defect 1: epsilon decays per gradient step, and the prefill learns
    assert [plain.epsilon_decays_on(s) for s in ("episode", "step")] == ["episode", "step"]
    assert [report.epsilon_decays_on(s) for s in ("episode", "step")] == ["update", "update"]
    assert report.prefill_learns and not plain.prefill_learns
    # defect 3: solved judged before the window is full
    assert not plain.can_judge_solved(99, 100) and plain.can_judge_solved(100, 100)
    assert report.can_judge_solved(1, 100)


def test_short_window_solved_stops_ddqn_after_one_episode():
    cfg = DDQNConfig(episodes=4, solved_threshold=5.0, evaluation={"every": 0, "final": False})
    assert train_ddqn(cfg, seed=0).solved_at_episode is None  # 4 episodes < the window of 100
    short = train_ddqn(cfg.replace(short_window_solved=True), seed=0)
    assert short.solved_at_episode == 1 and len(short.episodes) == 1


def test_report_prefill_has_no_demo_buffer():
    with pytest.raises(ValueError, match="epsilon_decay_per_update"):  # the config refuses it
        with_report_defects(DDQNConfig(prefill_episodes=1, demo_buffer=True))
