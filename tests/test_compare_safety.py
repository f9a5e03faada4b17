"""compare with --safety: each policy beside itself behind the filter, the interventions marked."""

from __future__ import annotations

import pytest

from cartpole_lab.cli import main
from cartpole_lab.interactive import CompareSession


@pytest.mark.slow
def test_a_filtered_learner_beside_the_unfiltered_one() -> None:
    session = CompareSession(["models/ddqn-seed0"], "balance", seed=0, safety="cbf")
    try:
        session.run(300)
        plain, filtered = session.summary()
        assert plain["name"] == "ddqn-seed0" and "interventions" not in plain
        assert filtered["name"] == "ddqn-seed0 + cbf"
        assert filtered["status"] == "running" and filtered["interventions"] > 0
        assert plain["status"] == "off the track"  # the shipped model leaves the 2.4 m track here
        titles = [scene.title for scene in session.scenes()]
        assert titles[0] == "ddqn-seed0"
        assert titles[1].startswith(f"ddqn-seed0 + cbf ({filtered['interventions']} changed)")
    finally:
        session.close()


@pytest.mark.slow
def test_compare_safety_records_both_panels(tmp_path, capsys) -> None:
    out = tmp_path / "c.gif"
    argv = ["compare", "lqr", "--save", str(out), "--duration", "0.2", "--fps", "5", "--safety", "mpsf"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "lqr + mpsf: running" in printed and "actions changed" in printed
