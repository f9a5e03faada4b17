"""Headless recordings: frames, GIF / MP4 files, the notebook API and the compare CLI."""

import importlib.util

import imageio.v3 as iio
import numpy as np
import pytest

import cartpole_lab
from cartpole_lab.cli import main
from cartpole_lab.interactive import CompareSession, record

POLE = (202, 152, 101)


def panels_with_a_pole(frame, count, width, height):
    pole = (frame[:height] == POLE).all(axis=2)
    return [bool(pole[:, i * width : (i + 1) * width].any()) for i in range(count)]


def test_compare_returns_frames_one_panel_per_policy():
    frames = cartpole_lab.compare(["lqr", "lqr"], pushes="0.2:+40", duration=0.6, panel_size=(320, 240))
    assert len(frames) == 15  # 0.6 s at 25 fps
    assert all(f.shape == (240 + 32, 2 * 320, 3) and f.dtype == np.uint8 for f in frames)
    assert panels_with_a_pole(frames[0], 2, 320, 240) == [True, True]
    assert not np.array_equal(frames[0], frames[-1])
    red = [((f[..., 0] > 180) & (f[..., 1] < 90) & (f[..., 2] < 90)).sum() for f in frames]
    assert red[0] == 0 and red[6] > 100  # the push marker from 0.2 s on


def test_record_frame_count_follows_duration_and_fps():
    session = CompareSession(["lqr"])
    assert len(record(session, duration=0.5, fps=50, panel_size=(200, 150))) == 25
    assert session.step_count == 24
    assert len(record(session, duration=1.0, fps=10, panel_size=(200, 150))) == 10
    with pytest.raises(ValueError, match="duration"):
        record(session, duration=0)
    with pytest.raises(ValueError, match="fps"):
        record(session, fps=-1)
    with pytest.raises(ValueError, match="panel_size"):
        record(session, panel_size=(10, 10))


def test_animation_for_notebooks():
    from matplotlib.animation import FuncAnimation

    anim = cartpole_lab.compare(["lqr"], duration=0.2, panel_size=(200, 150), as_animation=True)
    assert isinstance(anim, FuncAnimation)
    assert len(list(anim.new_frame_seq())) == 5


def run_cli(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.slow
def test_cli_saves_a_gif_with_the_expected_frames_and_panels(tmp_path, capsys):
    path = tmp_path / "out.gif"
    argv = "compare lqr lqr lqr --push 0.2:+30 --duration 0.8 --panel-size 240x180 --save".split()
    code, out, err = run_cli(capsys, *argv, str(path))
    assert code == 0, err
    assert "saved 20 frames (720x212, 25 fps)" in out and out.count("lqr: running") == 3
    frames = iio.imread(path, index=None)
    assert frames.shape[:3] == (20, 212, 3 * 240)
    assert panels_with_a_pole(frames[5][..., :3], 3, 240, 180) == [True, True, True]


@pytest.mark.skipif(importlib.util.find_spec("imageio_ffmpeg") is None, reason="imageio-ffmpeg not installed")
def test_cli_saves_an_mp4(tmp_path, capsys):
    path = tmp_path / "out.mp4"
    code, _, err = run_cli(capsys, "compare", "lqr", "--duration", "0.4", "--save", str(path))
    assert code == 0, err
    assert iio.imread(path, plugin="FFMPEG").shape == (10, 352, 480, 3)


@pytest.mark.parametrize(
    "argv, message",
    [
        (["lqr", "nosuch"], "unknown policy 'nosuch'"),
        (["lqr", "--push", "2.0+20"], "--push item '2.0+20'"),
        (["lqr", "--save", "out.avi"], "--save 'out.avi'"),
        (["lqr", "--noise", "0.1,0.2"], "--noise"),
        (["lqr", "--panel-size", "big"], "--panel-size"),
        (["lqr", "--duration", "-1", "--save", "x.gif"], "--duration"),
        (["lqr", "--env", "CartPole-v1"], "not a cartpole_lab environment"),
    ],
)
def test_cli_errors_are_one_line_with_exit_code_2(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(capsys, "compare", *argv)
    assert code == 2 and message in err and err.count("\n") == 1


def test_cli_live_window_runs_for_the_given_duration(capsys):
    code, out, err = run_cli(capsys, "compare", "lqr", "--duration", "0.1", "--speed", "8")
    assert code == 0, err
    assert "lqr: running after 8 steps" in out


def test_cli_without_a_display_says_so_in_one_line(capsys, monkeypatch):
    import pygame

    from cartpole_lab.interactive import window

    def no_display(self, *args, **kwargs):
        raise pygame.error("No available video device")

    monkeypatch.setattr(window.CompareWindow, "__init__", no_display)
    code, _, err = run_cli(capsys, "compare", "lqr")
    assert code == 2 and "cannot open a window (No available video device)" in err and err.count("\n") == 1
