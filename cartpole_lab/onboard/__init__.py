"""Policies on board: an exported policy and the cart-pole model both on a simulated ATmega328P.

::

    from cartpole_lab.onboard import evaluate_onboard
    result = evaluate_onboard("models/ddqn-seed0", quantize="int8", episodes=5, work_dir="out")
    result.board_lengths, result.python_lengths, result.median_cycles, result.flash

The policy is exported for the AVR (:func:`cartpole_lab.export.avr.export_sources`: weights in
flash, optionally as int8 or Q15 integers), compiled into ``firmware/onboard`` with the float model
(:mod:`cartpole_lab.onboard.board`), run in simavr at 16 MHz, and the same episodes run on the
Python model (:mod:`cartpole_lab.onboard.rollout`). See ``docs/onboard.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.agents.greedy import QNetworkPolicy
from cartpole_lab.envs.history import HistoryPolicy
from cartpole_lab.export import describe_policy, policy_source
from cartpole_lab.export.avr import BOARDS, export_sources
from cartpole_lab.export.errors import ExportError
from cartpole_lab.export.quantize import QuantizedPolicy
from cartpole_lab.onboard.board import (
    BAUD,
    Build,
    Episode,
    OnboardRun,
    Stream,
    avr_toolchain,
    build_harness,
    build_onboard,
    decode_stream,
    episodes_header,
    run_onboard,
    simavr_missing,
)
from cartpole_lab.onboard.rollout import MAX_STEPS, Plant, Rollout, initial_states, plant_for, rollout
from cartpole_lab.policies import known_policies, load_policy

PERIOD_S = 0.02
"""The loop's period at 50 Hz, s: the deadline of one policy call."""

__all__ = [
    "BAUD",
    "MAX_STEPS",
    "PERIOD_S",
    "Build",
    "Episode",
    "OnboardResult",
    "OnboardRun",
    "Plant",
    "Rollout",
    "Stream",
    "avr_toolchain",
    "build_harness",
    "build_onboard",
    "calibration_for",
    "calibration_inputs",
    "decode_stream",
    "episodes_header",
    "evaluate_onboard",
    "initial_states",
    "load_for_board",
    "plant_for",
    "python_policy",
    "rollout",
    "run_onboard",
    "simavr_missing",
]


def python_policy(policy: Any, desc: dict[str, Any], qlaw: dict[str, Any] | None = None) -> Any:
    """What acts in the Python rollout for an on-board ``policy``: the integer law ``qlaw``, the
    bare network of an ``mlp`` description (its full input, history included), else ``policy``."""
    if qlaw is not None:
        return QuantizedPolicy(qlaw, desc["name"])
    if desc["law"]["type"] == "mlp":
        arrays = []
        for layer in desc["law"]["layers"]:
            arrays += [np.asarray(layer["W"], dtype=np.float32), np.asarray(layer["b"], dtype=np.float32)]
        return QNetworkPolicy(arrays)
    return policy


def calibration_inputs(actor: Any, plant: Plant, episodes: int = 20, seed: int = 1000) -> np.ndarray:
    """The observations ``actor`` (a float policy, see :func:`python_policy`) sees on ``plant`` in
    ``episodes`` episodes: the states that set a quantised network's activation ranges."""
    if hasattr(actor, "reset"):
        actor.reset(episodes)
    return rollout(actor.act_batch, initial_states(episodes, seed), plant).observations


def load_for_board(policy: str | Path, **load_kwargs: Any) -> tuple[Any, dict[str, Any], Plant]:
    """``(loaded policy, description, plant)`` of a policy name or saved-model path (a named
    controller acts on the discrete balance task)."""
    source = policy_source(policy)
    if str(policy) in known_policies():
        load_kwargs.setdefault("action", "discrete")
    loaded = load_policy(policy, **load_kwargs)
    meta_path = Path(policy) / "metadata.json"
    plant = plant_for(json.loads(meta_path.read_text()) if meta_path.is_file() else None)
    if isinstance(loaded, HistoryPolicy):  # the board builds the history itself (onboard_main.c)
        if loaded.past or loaded.k != plant.history:
            raise ExportError(
                f"{policy}: on board: an action history only (history_actions), not past observations"
            )
        loaded = loaded.policy
    return loaded, describe_policy(loaded, source), plant


def calibration_for(policy: str | Path, **load_kwargs: Any) -> np.ndarray:
    """:func:`calibration_inputs` of a network's own float policy on its own plant.

    Raises
    ------
    ExportError
        The policy is not a network (only a network's weights can be quantised).
    """
    loaded, desc, plant = load_for_board(policy, **load_kwargs)
    if desc["law"]["type"] != "mlp":
        raise ExportError(f"--quantize: networks only (a DDQN model), not {policy} ({desc['law']['type']})")
    return calibration_inputs(python_policy(loaded, desc), plant)


@dataclass(frozen=True)
class OnboardResult:
    """One policy on board and in Python: returns per episode, cycles per call, memory (``flash``
    and static ``ram`` of the firmware, its peak ``stack``, the policy object's flash), bytes."""

    name: str
    variant: str
    sizes: tuple[int, ...] | None
    board_lengths: np.ndarray
    python_lengths: np.ndarray
    median_cycles: float
    max_cycles: int
    flash: int
    ram: int
    stack: int
    policy_flash: int
    f_cpu: int

    @property
    def median_ms(self) -> float:
        """Median time per call, ms."""
        return self.median_cycles * 1e3 / self.f_cpu

    @property
    def max_ms(self) -> float:
        """Worst-case time per call, ms."""
        return self.max_cycles * 1e3 / self.f_cpu

    @property
    def meets_period(self) -> bool:
        """The worst call fits the 20 ms period of 50 Hz."""
        return self.max_ms * 1e-3 < PERIOD_S


def evaluate_onboard(
    policy: str | Path,
    *,
    work_dir: str | Path,
    quantize: str | None = None,
    episodes: int = 5,
    seed: int = 0,
    board: str = "uno",
    harness: str | Path | None = None,
    max_seconds: float = 3600.0,
    **load_kwargs: Any,
) -> OnboardResult:
    """Export ``policy`` (a name or saved model) for the AVR, run it on the simulated board and on
    the Python model from the same ``episodes`` start states (``seed``); the comparison. ``load_kwargs`` go to
    :func:`cartpole_lab.load_policy` (``checkpoint="best"``).

    Raises
    ------
    FirmwareError
        No AVR toolchain or simavr, or the build or the run failed.
    PolicyTooLargeError
        The firmware does not fit ``board``.
    """
    loaded, desc, plant = load_for_board(policy, **load_kwargs)
    calibration = None
    if quantize is not None:
        calibration = calibration_inputs(python_policy(loaded, desc), plant)
    sources, qlaw = export_sources(desc, target="avr", quantize=quantize, calibration=calibration)
    initial = initial_states(episodes, seed)
    work = Path(work_dir)
    build = build_onboard(sources, work, initial, plant, board=board)
    run = run_onboard(build.elf, harness or build_harness(), work, max_seconds=max_seconds)
    actor = python_policy(loaded, desc, qlaw)
    if hasattr(actor, "reset"):
        actor.reset(episodes)
    reference = rollout(actor.act_batch, initial, plant)
    law = desc["law"]
    return OnboardResult(
        name=str(desc["name"]),
        variant=quantize or "float",
        sizes=tuple(law["sizes"]) if law["type"] == "mlp" else None,
        board_lengths=run.lengths,
        python_lengths=reference.lengths,
        median_cycles=run.median_cycles,
        max_cycles=run.max_cycles,
        flash=build.flash,
        ram=build.ram,
        stack=run.stack,
        policy_flash=build.policy_flash,
        f_cpu=BOARDS[board].f_cpu,
    )
