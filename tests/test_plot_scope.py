"""``cartpole-lab plot LOG`` (a PNG of a loop log) and the live scope's traces and drawing (headless)."""

from __future__ import annotations

import os

import numpy as np
import pytest

from cartpole_lab import load_policy
from cartpole_lab.cli import main
from cartpole_lab.interactive.scope import ScopeTraces, draw_scope
from cartpole_lab.rig import PRBS, SimulatedPlant, run_loop
from cartpole_lab.rig.logplot import read_columns

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture
def loop_log(tmp_path):
    path = tmp_path / "run.csv"
    run_loop(
        load_policy("lqr", action="continuous"),
        SimulatedPlant(),
        50,
        2,
        log=path,
        realtime=False,
        excitation=PRBS(2.0),
    )
    return path


@pytest.mark.slow
def test_plot_writes_a_png_and_keeps_an_existing_one(loop_log, capsys):
    assert main(["plot", str(loop_log)]) == 0
    png = loop_log.with_suffix(".png")
    assert png.read_bytes()[:8] == PNG_MAGIC
    out = capsys.readouterr().out
    assert "100 steps" in out and "deadline misses" in out
    before = png.stat().st_mtime_ns
    assert main(["plot", str(loop_log)]) == 2  # exists: --force to overwrite
    assert "--force" in capsys.readouterr().err and png.stat().st_mtime_ns == before
    assert main(["plot", str(loop_log), "--force", "--title", "LQR"]) == 0


def test_plot_refuses_bad_logs_and_outputs_leaving_nothing(tmp_path, loop_log, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("t_s,x_m\n0,0\n0.02,0\n")
    assert main(["plot", str(bad)]) == 2
    assert "missing column" in capsys.readouterr().err
    assert not bad.with_suffix(".png").exists()
    assert main(["plot", str(loop_log), "--out", str(tmp_path / "fig.jpg")]) == 2
    assert main(["plot", str(loop_log), "--out", str(loop_log)]) == 2
    assert main(["plot", str(tmp_path / "absent.csv")]) == 2
    if os.path.exists("/dev/zero"):
        assert main(["plot", "/dev/zero", "--out", str(tmp_path / "z.png")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.csv", "run.csv"]


def test_read_columns_names_a_non_finite_sample(tmp_path, loop_log):
    lines = loop_log.read_text().splitlines()
    cells = lines[5].split(",")
    cells[4] = "nan"  # theta_rad
    lines[5] = ",".join(cells)
    loop_log.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match="line 6: theta_rad is not finite"):
        read_columns(loop_log)


def test_scope_traces_scroll_and_show_interventions_once_reported():
    traces = ScopeTraces(50, window_s=1.0)
    for k in range(120):
        traces.add(k, [0.01 * k, 0.0, 0.001 * k, 0.0], float(k))
    assert len(traces) == 50  # the last second
    t, x = traces.series("x")
    assert t[0] == pytest.approx(70 / 50) and x[-1] == pytest.approx(1.19)
    assert traces.series("theta")[1][-1] == pytest.approx(np.degrees(0.119))
    assert traces.shown() == ["x", "theta", "force"]
    traces.mark_intervention(-2.5)
    assert traces.shown()[-1] == "intervention" and traces.series("intervention")[1][-1] == -2.5
    with pytest.raises(ValueError, match="rate_hz"):
        ScopeTraces(0.0)


def test_draw_scope_on_a_surface_headless(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pygame = pytest.importorskip("pygame")
    surface = pygame.Surface((300, 200))
    traces = ScopeTraces(50, window_s=2.0)
    for k in range(60):
        traces.add(k, [np.sin(k / 5), 0.0, 0.1 * np.cos(k / 5), 0.0], 3.0 * np.sin(k / 3))
    draw_scope(surface, (0, 0, 300, 200), traces)
    pixels = pygame.surfarray.array3d(surface)
    # the x trace's colour is drawn somewhere in the first strip
    assert np.any(np.all(pixels[:, :66] == (90, 170, 255), axis=-1))


@pytest.mark.slow
def test_loop_live_runs_headless(monkeypatch, capsys):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    pytest.importorskip("pygame")
    assert main(["loop", "lqr", "--seconds", "1", "--no-realtime", "--live", "--json"]) == 0
    assert '"fault": null' in capsys.readouterr().out
