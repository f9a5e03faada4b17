"""The live window under SDL_VIDEODRIVER=dummy: frames, keys, pause, speed, resets."""

import numpy as np
import pygame
import pytest

from cartpole_lab.interactive import CompareSession
from cartpole_lab.interactive.window import CompareWindow


class Constant:
    name = "right"

    def act(self, obs):
        return 1

    def act_batch(self, obs):
        return np.ones(len(obs), dtype=int)


@pytest.fixture
def window():
    session = CompareSession(["lqr", "lqr", Constant()], seed=2)
    win = CompareWindow(session, realtime=False, panel_size=(320, 240))
    yield win
    win.close()
    session.close()


def key(k):
    pygame.event.post(pygame.event.Event(pygame.KEYDOWN, key=k, mod=0, unicode="", scancode=0))


@pytest.mark.slow
def test_window_opens_and_runs_a_few_hundred_frames(window):
    assert pygame.display.get_surface().get_size() == window.layout.size == (3 * 320, 240 + 32)
    assert window.run(max_frames=300) == 300
    assert window.session.step_count == 300
    assert [p.status for p in window.session.panels] == ["running", "running", "fallen"]
    pixels = np.transpose(pygame.surfarray.array3d(pygame.display.get_surface()), (1, 0, 2))
    pole = (pixels == (202, 152, 101)).all(axis=2)
    assert all(pole[:240, 320 * i : 320 * (i + 1)].any() for i in range(3))


def test_arrow_key_pushes_every_cart_the_same_way_at_that_step(window):
    twin = CompareSession(["lqr", "lqr", Constant()], seed=2)
    window.run(max_frames=3)
    twin.run(3)
    key(pygame.K_RIGHT)
    window.tick()
    twin.step()
    delta = window.session.states() - twin.states()
    assert np.abs(delta[:, 1]).min() > 0.2
    np.testing.assert_allclose(delta[:, 1], delta[0, 1], rtol=0.02)
    for panel in window.session.panels:
        assert panel.push_age == 0 and panel.last_push["cart"] == pytest.approx(20.0 * 0.02)
    key(pygame.K_LEFT)
    window.tick()
    assert all(p.last_push["cart"] == pytest.approx(-0.4) for p in window.session.panels if p.running)


@pytest.mark.slow
def test_pause_stops_the_clock_and_space_resumes(window):
    window.run(max_frames=10)
    states = window.session.states().copy()
    key(pygame.K_SPACE)
    window.run(max_frames=30)
    assert window.paused and window.session.step_count == 10 and window.frames == 30
    np.testing.assert_array_equal(states, window.session.states())
    key(pygame.K_SPACE)
    window.run(max_frames=35)
    assert not window.paused and window.session.step_count == 15


def test_speed_keys(window):
    key(pygame.K_PLUS)
    window.tick()
    assert window.speed == 2.0 and window.session.step_count == 2
    for _ in range(3):
        key(pygame.K_MINUS)
    window.run(max_frames=1 + 4)
    assert window.speed == 0.25 and window.session.step_count == 2 + 1


@pytest.mark.slow
def test_reset_keys_noise_key_click_and_quit(window):
    s = window.session
    window.run(max_frames=50)
    assert s.panels[2].status == "fallen"
    key(pygame.K_3)
    window.tick()
    assert s.panels[2].status == "running" and s.panels[2].step == 1 and s.panels[0].step == 51
    window.run(max_frames=80)
    pygame.event.post(pygame.event.Event(pygame.MOUSEBUTTONDOWN, button=1, pos=(2 * 320 + 10, 50)))
    window.tick()
    assert s.panels[2].step == 1
    key(pygame.K_n)
    window.tick()
    assert s.noise_on
    key(pygame.K_r)
    window.tick()
    assert s.episode == 1 and s.step_count == 1 and all(p.step == 1 for p in s.panels)
    key(pygame.K_q)
    assert window.tick() is False and window.run() == window.frames
