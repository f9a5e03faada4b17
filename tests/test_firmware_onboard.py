"""Policies on board: the exported policy and the float model on a simulated ATmega328P (simavr), the
state streamed over the UART, cycles per policy call read at GPIOR0 markers."""

from __future__ import annotations

import numpy as np
import pytest

from cartpole_lab.cli import main
from cartpole_lab.export import PolicyTooLargeError, export_sources
from cartpole_lab.export.avr import BOARDS
from cartpole_lab.export.quantize import quantized_actions
from cartpole_lab.model import CartPoleParams, step
from cartpole_lab.onboard import (
    PERIOD_S,
    Plant,
    avr_toolchain,
    build_harness,
    build_onboard,
    calibration_inputs,
    decode_stream,
    evaluate_onboard,
    initial_states,
    load_for_board,
    python_policy,
    rollout,
    run_onboard,
    simavr_missing,
)
from cartpole_lab.rig.firmware import FirmwareError

_why = "avr-gcc / avr-size not installed" if avr_toolchain() is None else simavr_missing()
pytestmark = pytest.mark.skipif(_why is not None, reason=f"on-board tests need avr-gcc and simavr: {_why}")

PERIOD_CYCLES = PERIOD_S * BOARDS["uno"].f_cpu  # 320,000 at 16 MHz


@pytest.fixture(scope="module")
def harness(tmp_path_factory):
    return build_harness(tmp_path_factory.mktemp("harness"))


@pytest.mark.slow
def test_onboard_lqr_balances_and_fits_the_period(harness, tmp_path):
    result = evaluate_onboard("lqr", work_dir=tmp_path, episodes=3, harness=harness)
    assert list(result.board_lengths) == [500, 500, 500]
    assert list(result.python_lengths) == [500, 500, 500]
    assert 200 < result.median_cycles <= result.max_cycles < PERIOD_CYCLES / 10
    assert result.meets_period
    assert 0 < result.policy_flash < result.flash < BOARDS["uno"].program_flash
    assert result.ram < 512 and 20 < result.stack < 512  # static data; the stack's high-water mark


@pytest.mark.slow
def test_onboard_stream_follows_the_python_model(harness, tmp_path):
    """The board's float model steps as the float64 model, and its policy acts as the Python one."""
    policy, desc, plant = load_for_board("lqr")
    sources, _ = export_sources(desc, target="avr")
    initial = initial_states(1, seed=3)
    build = build_onboard(sources, tmp_path, initial, plant)
    run = run_onboard(build.elf, harness, tmp_path)
    (episode,) = run.episodes
    assert episode.length == 500 and len(run.cycles) == 500
    before = np.concatenate([initial, episode.states[:-1]])
    # one step of the float64 model from each streamed state gives the next (float32 rounding apart)
    expected = step(before, np.asarray(plant.forces)[episode.actions], CartPoleParams())
    np.testing.assert_allclose(episode.states, expected, rtol=0, atol=1e-5)
    # and the Python policy chooses the board's action from the board's state (a bang-bang law may
    # flip where its force crosses zero: float32 against float64)
    policy.reset(len(before))
    assert np.mean(policy.act_batch(before) == episode.actions) > 0.98


@pytest.mark.slow
def test_actuator_latency_and_history_on_board(harness, tmp_path):
    """A plant with latency: the board's returns equal Python's for the same policy (PID)."""
    policy, desc, _ = load_for_board("pid")
    plant = Plant(latency=2)
    sources, _ = export_sources(desc, target="avr")
    initial = initial_states(2, seed=5)
    build = build_onboard(sources, tmp_path, initial, plant)
    run = run_onboard(build.elf, harness, tmp_path)
    policy.reset(2)
    assert list(run.lengths) == list(rollout(policy.act_batch, initial, plant).lengths)


def test_decode_rejects_a_corrupted_or_cut_stream():
    good = bytes([0xA5, 0, 1, 0, 1]) + np.zeros(4, dtype="<f4").tobytes()
    good += bytes([sum(good[1:]) & 0xFF])
    end = bytes([0x5A, 0, 1, 0, 1, 0x55, 0xAA, 0x2C, 0x01])
    stream = decode_stream(good + end)
    (episode,) = stream.episodes
    assert episode.length == 1 and episode.actions[0] == 1 and stream.stack == 300
    bad = bytearray(good)
    bad[6] ^= 0x40
    with pytest.raises(FirmwareError, match="bad step frame"):
        decode_stream(bytes(bad) + end)
    with pytest.raises(FirmwareError, match="without the end marker"):
        decode_stream(good)


@pytest.mark.slow
def test_a_firmware_that_overflows_flash_is_refused(tmp_path):
    """The build's own check (avr-size): 40 KB of tables do not fit the Uno's 32,256 B."""
    _, desc, plant = load_for_board("lqr")
    sources, _ = export_sources(desc, target="avr")
    for name in ("cp_ballast0", "cp_ballast1"):  # an AVR object is at most 32 KB
        sources["cartpole_policy.c"] += f"\nconst float {name}[5000] CP_ROM = {{1.0f}};\n"
    with pytest.raises(
        PolicyTooLargeError,
        match=r"does not fit the uno's 32,256 B of flash \(the policy alone takes 40,\d{3} B",
    ):
        build_onboard(sources, tmp_path, initial_states(1), plant)


@pytest.mark.slow
def test_cli_onboard_prints_returns_cycles_and_memory(capsys):
    assert main(["onboard", "pid", "--episodes", "1"]) == 0
    out = capsys.readouterr().out
    assert "return on board: 500.0 [500]; Python model, same starts: 500.0 [500]" in out
    assert "of 320,000 in the 20 ms period: fits" in out and "B stack" in out


def test_cli_onboard_refuses_too_many_episodes(capsys):
    assert main(["onboard", "lqr", "--episodes", "256"]) == 2
    assert "at most 255" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("scheme", ["int8", "q15"])
def test_integer_network_on_board_acts_as_its_numpy_reference(harness, tmp_path, scheme):
    """The AVR's integer arithmetic (FMULS, the inline 16x16 multiply) gives exactly the reference's
    actions on the states the board streamed."""
    policy, desc, plant = load_for_board("models/ddqn-hc-seed0")
    plant = Plant(max_steps=60)
    cal = calibration_inputs(python_policy(policy, desc), plant)
    sources, qlaw = export_sources(desc, target="avr", quantize=scheme, calibration=cal)
    initial = initial_states(2, seed=11)
    build = build_onboard(sources, tmp_path, initial, plant)
    run = run_onboard(build.elf, harness, tmp_path)
    for start, episode in zip(initial, run.episodes, strict=True):
        seen = np.concatenate([start[None], episode.states[:-1]]).astype(np.float32)
        assert np.array_equal(episode.actions, quantized_actions(qlaw, seen))
    assert run.max_cycles < PERIOD_CYCLES  # a 4-64-64-2 network in 20 ms
