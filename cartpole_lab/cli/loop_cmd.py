"""``cartpole-lab loop POLICY --plant sim|serial:PORT``: run a policy in the fixed-rate loop."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from cartpole_lab.cli import non_negative_int, positive_int
from cartpole_lab.cli.safety_args import (
    add_safety_arguments,
    envelope_line,
    loop_envelope,
    safety_from_args,
)
from cartpole_lab.envs.options import EFFECT_FIELDS, PARAM_FIELDS
from cartpole_lab.errors import ConfigError
from cartpole_lab.interactive.scope import LiveScope
from cartpole_lab.model.params import CartPoleParams
from cartpole_lab.outputs import check_target, path_argument
from cartpole_lab.policies import known_policies, load_policy, policy_interface
from cartpole_lab.rig import SerialPlant, SimulatedPlant, check_training_rate, parse_excitation, run_loop
from cartpole_lab.rig.estimation import ESTIMATORS, EncoderPlant, make_estimator
from cartpole_lab.rig.loop import SPIN_S
from cartpole_lab.rig.native import CompiledEstimator, compiled_policy
from cartpole_lab.rig.plant import RIG_FIELDS, Plant, PlantError

MIN_RATE, MAX_RATE = 0.1, 10_000.0
"""Loop rates, Hz, a plant's step can have (``dt = 1 / rate``)."""

MAX_SECONDS = 86_400.0
"""Longest loop, s (one day; with ``--no-realtime`` a longer one would only run for hours)."""


def register(sub: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Add the ``loop`` sub-command."""

    p = sub.add_parser(
        "loop",
        help="run a policy at a fixed rate on a simulated or serial plant",
        description="Run a policy at a fixed rate on a plant (the model with rig effects, or a rig on a "
        "serial line), with deadline misses, jitter and a per-step CSV log. On a fault (the plant stops "
        "answering, repeated overruns, the cart beyond the track) it sends zero force, keeps the log "
        "and exits with code 1.",
    )
    p.add_argument("policy", help="a policy name (see 'cartpole-lab policies') or a saved model path")
    p.add_argument("--plant", default="sim", metavar="sim|serial:PORT", help="the plant (sim)")
    p.add_argument(
        "--rate",
        type=float,
        default=50.0,
        metavar="HZ",
        help=f"loop rate, Hz (50; {MIN_RATE:g} to {MAX_RATE:,g})",
    )
    p.add_argument(
        "--seconds",
        type=float,
        default=30.0,
        help=f"duration, s (30; at most {MAX_SECONDS:,.0f} and {MAX_STEPS:,} steps in all)",
    )
    p.add_argument(
        "--log",
        metavar="CSV",
        type=path_argument,
        help="per-step log (CSV with a header naming units); an existing file needs --force",
    )
    p.add_argument("--force", action="store_true", help="overwrite an existing --log file")
    p.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="the simulated plant's parameters: a physical parameter (pole_mass=0.2), an effect "
        "(sensor_noise, force_noise, actuator_latency, observation_delay, force_limit) or a rig effect "
        "(x_resolution, theta_resolution, motor_time_constant, dead_band, force_limit) (repeatable); "
        "the policy stays designed on the nominal model",
    )
    p.add_argument("--json", action="store_true", help="print the run's statistics as JSON")
    p.add_argument(
        "--no-realtime",
        action="store_true",
        help="run the schedule on a simulated clock (no sleeping; as fast as the plant answers)",
    )
    p.add_argument(
        "--excite", metavar="prbs:A|chirp:A", help="seeded PRBS or chirp force, N, added to the policy's"
    )
    p.add_argument(
        "--seed", type=non_negative_int, default=0, help="seed of the plant and the excitation (0)"
    )
    p.add_argument(
        "--action",
        choices=("continuous", "discrete"),
        help="controllers: the force itself (default) or the balance task's +-F (a saved model acts "
        "as it was trained)",
    )
    p.add_argument(
        "--initial-state", metavar="X,XDOT,THETA,THETADOT", help="start state (sim: default random +-0.05)"
    )
    p.add_argument(
        "--track-limit", type=float, default=2.4, metavar="M", help="|x| beyond this is a fault (2.4)"
    )
    p.add_argument(
        "--max-overruns", type=positive_int, default=5, help="deadline misses in a row that fault (5)"
    )
    p.add_argument(
        "--timeout",
        type=float,
        metavar="S",
        help="serial: wait per answer, s (default: a tenth of the period, 1 to 20 ms)",
    )
    p.add_argument(
        "--baud",
        type=positive_int,
        default=250000,
        help="serial: line speed (250000, the reference firmware's; ignored by pseudo-terminals)",
    )
    p.add_argument(
        "--retries",
        type=non_negative_int,
        help="serial: resends before a fault (default: as many as fit in the period; 9 at 50 Hz)",
    )
    p.add_argument(
        "--allow-rate-mismatch",
        action="store_true",
        help="run a saved model at a rate other than the one it was trained at (1 / its dt)",
    )
    p.add_argument(
        "--limits",
        metavar="TOML",
        help="the rig's limits (end stops, stop margin, deceleration, pole-fallen angle, force, slew): "
        "the safety envelope guards every command (docs/safety.md)",
    )
    add_safety_arguments(p)
    p.add_argument(
        "--encoder",
        metavar="COUNTS_PER_M,COUNTS_PER_RAD",
        help="report x and theta in whole encoder counts and no velocities (1 mm, 0.1 deg: "
        "1000,572.9578); the estimator derives the velocities",
    )
    p.add_argument(
        "--estimator",
        choices=("none", *ESTIMATORS),
        default=None,
        help="velocities from the positions: a Kalman filter on the linear model, or a low-passed "
        "finite difference (default: diff with --encoder, which balanced better at 1 mm / 0.1 deg; "
        "docs/loop.md)",
    )
    p.add_argument(
        "--estimator-cutoff", type=float, default=10.0, metavar="HZ", help="diff: low-pass cutoff, Hz (10)"
    )
    p.add_argument(
        "--native",
        action="store_true",
        help="run the policy (and the estimator) as exported C, compiled at run time with the system "
        "compiler into ~/.cache/cartpole-lab (the fast inner loop)",
    )
    p.add_argument(
        "--spin",
        type=float,
        default=SPIN_S * 1e3,
        metavar="MS",
        help=f"real time: busy-wait this long before each step instead of sleeping ({SPIN_S * 1e3:g})",
    )
    p.add_argument(
        "--live", action="store_true", help="a scrolling scope of x, theta and F in a window (pygame)"
    )
    p.set_defaults(func=run)


MAX_STEPS = 10_000_000
"""The most steps one run may have (seconds times rate; about 2.8 hours at 1 kHz)."""


def _floats(option: str, text: str, n: int) -> list[float]:
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        raise ConfigError(f"{option} {text!r}: expected {n} numbers separated by commas") from None
    if len(values) != n:
        raise ConfigError(f"{option} {text!r}: expected {n} numbers separated by commas")
    return values


def sim_plant_options(
    items: list[str], nominal: CartPoleParams
) -> tuple[CartPoleParams, dict[str, Any], dict[str, Any]]:
    """``(params, effects, rig)`` of a simulated plant from ``--param NAME=VALUE`` items."""

    params: dict[str, Any] = {}
    effects: dict[str, Any] = {}
    rig: dict[str, Any] = {}
    for item in items:
        name, sep, raw = item.partition("=")
        if not sep:
            raise ConfigError(f"--param {item!r}: expected NAME=VALUE")
        if name == "dt":
            raise ConfigError("--param dt: the plant's dt is 1 / --rate; set --rate instead")
        if name == "integrator":
            params[name] = raw
            continue
        try:
            number = float(raw)
        except ValueError:
            raise ConfigError(f"--param {name}: expected a number, got {raw!r}") from None
        value: float | int = number
        if name in ("observation_delay", "actuator_latency"):
            if not number.is_integer():  # inf and nan are not either
                raise ConfigError(f"--param {name}: expected a whole number of steps, got {raw!r}")
            value = int(number)
        if name in RIG_FIELDS and name != "force_limit":
            rig[name] = value
        elif name == "force_limit":
            effects[name] = value
        elif name in PARAM_FIELDS:
            params[name] = value
        elif name in EFFECT_FIELDS and name not in ("randomize", "pushes", "random_pushes"):
            effects[name] = value
        else:
            known = sorted(
                set(PARAM_FIELDS) - {"dt"}
                | set(RIG_FIELDS)
                | {"sensor_noise", "force_noise", "actuator_latency", "observation_delay"}
            )
            raise ConfigError(f"--param {name}: unknown; known names are {', '.join(known)}")
    return nominal.replace(**params), effects, rig


def run(args: argparse.Namespace) -> int:
    """Run the loop and print its statistics; exit 1 on a fault."""
    import math

    import numpy as np

    for option, value in (("--rate", args.rate), ("--seconds", args.seconds), ("--timeout", args.timeout)):
        if value is not None and not (math.isfinite(value) and value > 0):
            raise ConfigError(f"{option}: expected a positive number, got {value!r}")
    if args.log is not None:
        check_target(args.log, force=args.force, flag="--log")
    if args.track_limit is not None and not (math.isfinite(args.track_limit) and args.track_limit > 0):
        raise ConfigError(f"--track-limit: expected a positive number, got {args.track_limit!r}")
    if not MIN_RATE <= args.rate <= MAX_RATE:
        raise ConfigError(f"--rate: expected {MIN_RATE:g} to {MAX_RATE:g} Hz, got {args.rate:g}")
    if args.seconds > MAX_SECONDS:
        raise ConfigError(f"--seconds: expected at most {MAX_SECONDS:,.0f} (one day), got {args.seconds:g}")
    if args.seconds * args.rate > MAX_STEPS:
        raise ConfigError(
            f"--seconds {args.seconds:g} at {args.rate:g} Hz: {args.seconds * args.rate:.3g} steps, "
            f"more than the {MAX_STEPS} a run may have"
        )
    if not (math.isfinite(args.spin) and 0 <= args.spin <= 1e3 / args.rate):
        raise ConfigError(f"--spin: expected 0 to one period ({1e3 / args.rate:g} ms), got {args.spin!r}")
    nominal = CartPoleParams(dt=1.0 / args.rate)
    if args.policy in known_policies():
        policy = load_policy(args.policy, params=nominal, action=args.action or "continuous")
    else:
        policy = load_policy(args.policy, params=nominal)
        interface = policy_interface(policy)
        kind = interface.action if interface is not None else "discrete"
        if args.action is not None and args.action != kind:
            raise ConfigError(
                f"{args.policy}: a saved model acts as it was trained, with {kind} actions "
                f"(drop --action {args.action})"
            )
        check_training_rate(args.policy, args.rate, args.allow_rate_mismatch)
    initial = np.array(_floats("--initial-state", args.initial_state, 4)) if args.initial_state else None
    if initial is not None:
        limit = args.track_limit if args.track_limit is not None else 2.4
        if not np.all(np.isfinite(initial)):
            raise ConfigError(f"--initial-state {args.initial_state!r}: expected finite numbers")
        if abs(initial[0]) > limit:
            raise ConfigError(
                f"--initial-state {args.initial_state!r}: x = {initial[0]:g} m starts beyond the track "
                f"(|x| <= {limit:g} m, --track-limit)"
            )
    excitation = parse_excitation(args.excite, args.rate, args.seconds, args.seed) if args.excite else None
    envelope = loop_envelope(
        args.limits, safety_from_args(args), nominal, policy, args.rate, args.track_limit
    )
    plant: Plant
    if args.plant == "sim":
        params, effects, rig = sim_plant_options(args.param, nominal)
        plant = SimulatedPlant(params, effects, rig, seed=args.seed, realtime=not args.no_realtime)
    elif args.plant.startswith("serial:") and len(args.plant) > len("serial:"):
        if args.param:
            raise ConfigError("--param sets the simulated plant; a serial rig has its own parameters")
        try:
            plant = SerialPlant(
                args.plant[len("serial:") :],
                baudrate=args.baud,
                timeout=args.timeout,
                retries=args.retries,
                rate_hz=args.rate,
            )
        except PlantError as exc:
            raise ConfigError(str(exc)) from None
    else:
        raise ConfigError(f"--plant {args.plant!r}: expected sim or serial:PORT")
    estimator: Any = None
    kind = args.estimator or ("diff" if args.encoder else "none")
    x_res = float(plant.rig.x_resolution) if hasattr(plant, "rig") else 0.0
    t_res = float(plant.rig.theta_resolution) if hasattr(plant, "rig") else 0.0
    if args.encoder:
        counts = _floats("--encoder", args.encoder, 2)
        plant = EncoderPlant(plant, counts[0], counts[1])
        x_res, t_res = max(x_res, 1.0 / counts[0]), max(t_res, 1.0 / counts[1])
    if kind != "none":
        noise = 0.0
        inner = getattr(plant, "plant", plant)
        if isinstance(inner, SimulatedPlant):
            sensed = inner.effects.sensor_noise
            noise = max(float(sensed.x), float(sensed.theta))
        if kind == "kalman" and x_res == 0 and t_res == 0 and noise == 0:
            raise ConfigError("--estimator kalman: give --encoder (or x_resolution/theta_resolution)")
        estimator = make_estimator(
            kind, nominal, x_res, t_res, cutoff_hz=args.estimator_cutoff, sensor_noise=noise
        )
    if args.native:
        acting: Any = compiled_policy(policy)
        if estimator is not None:
            estimator = CompiledEstimator(estimator)
    else:
        acting = policy
    scope: Any = None
    if args.live:
        scope = LiveScope(args.rate, title=f"{args.policy} on {args.plant}")
    try:
        result = run_loop(
            acting,
            plant,
            args.rate,
            args.seconds,
            log=args.log,  # a live log, written in place: a crash or a kill keeps its rows
            realtime=not args.no_realtime,
            excitation=excitation,
            forces=(-nominal.force_mag, nominal.force_mag),
            initial_state=initial,
            track_limit=args.track_limit,
            max_overruns=args.max_overruns,
            guard=None if envelope is None else envelope.guard,
            estimator=estimator,
            spin=args.spin / 1e3,
            on_step=None if scope is None else scope.on_step,
        )
    finally:
        plant.close()
        if scope is not None:
            scope.close()
    summary = {"policy": args.policy, "plant": args.plant, **result.summary()}
    summary["estimator"] = kind
    summary["native"] = bool(args.native)
    if hasattr(plant, "stats"):
        summary["link"] = plant.stats()
    if envelope is not None:
        summary["envelope"] = envelope.summary()
    if args.json:
        print(json.dumps(summary, indent=2))
    else:
        print(
            f"{args.policy} on {args.plant} at {args.rate:g} Hz: {result.steps} steps, "
            f"{result.deadline_misses} deadline misses, jitter p50 {result.jitter_p50_ms:.3f} ms / "
            f"p99 {result.jitter_p99_ms:.3f} ms, compute p99 {result.compute_p99_ms:.3f} ms, "
            f"return {result.episode_return:g}" + (f"; log {args.log}" if args.log else "")
        )
        if envelope is not None:
            print(envelope_line(envelope.summary(), args.rate))
    if result.fault is not None:
        kept = f"; log kept in {args.log}" if args.log else ""
        print(f"cartpole-lab: loop fault: {result.fault}; zero force sent{kept}", file=sys.stderr)
        return 1
    return 0
