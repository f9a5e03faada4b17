"""Checks before anything runs: every method, trainer and environment of a study exists and
accepts its options (:func:`check_study` lists the problems, :func:`preflight` raises them)."""

from __future__ import annotations

import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import gymnasium as gym
from pydantic import BaseModel, ValidationError

from cartpole_lab.controllers.base import STATE_OBSERVATION, PolicyInterface
from cartpole_lab.entry_points import resolve
from cartpole_lab.policies import env_interface, known_policies, policy_interface
from cartpole_lab.study.environment import make_controller, make_env, shaping_kwargs
from cartpole_lab.study.expand import resolve_env
from cartpole_lab.study.spec import StudySpec, StudySpecError
from cartpole_lab.study.trainers import get_trainer
from cartpole_lab.validation import attach_field, validation_messages

SB3_PROBLEMS = "cartpole_lab.study.sb3_trainer:method_problems"
"""Entry point of the ``sb3`` methods' checks (packages, budget, hyper-parameters)."""


def check_study(spec: StudySpec) -> list[str]:
    """Problems that stop ``spec`` from running today (empty when it can run); see :func:`preflight`."""
    problems: list[str] = []
    envs: list[tuple[str, dict[str, Any]]] = [
        (f"variants[{i}]", resolve_env(v)) for i, v in enumerate(spec.variants)
    ]
    envs += [
        (f"evaluation.conditions[{i}]", resolve_env(c)) for i, c in enumerate(spec.evaluation.conditions)
    ]
    env_ok: dict[str, bool] = {}
    interfaces: dict[str, Any] = {}
    for path, env in envs:
        try:
            made = make_env(env)
            try:
                interfaces[path] = (env["id"], env_interface(made))
            finally:
                made.close()
            env_ok[path] = True
        except (gym.error.Error, ValueError, TypeError) as exc:  # an unknown id, a refused option
            env_ok[path] = False
            if type(exc).__name__ in ("NamespaceNotFound", "NameNotFound", "VersionNotFound"):
                problems.append(
                    f"{path}.env: unknown environment {env['id']!r} (not registered with Gymnasium)"
                )
            else:
                problems.append(f"{path}: cannot make env {env['id']!r} with its options: {_one_line(exc)}")
    for j, variant in enumerate(spec.variants):
        if not variant.shaping or not env_ok.get(f"variants[{j}]", False):
            continue
        try:
            extra = shaping_kwargs(variant.shaping)
            if extra:
                make_env(envs[j][1], **extra).close()
        except TypeError as exc:
            if "shaping" not in str(exc):
                raise
            problems.append(
                f"variants[{j}].shaping: env {envs[j][1]['id']!r} takes no shaping (use a cartpole_lab/... "
                "environment, e.g. cartpole_lab/Balance-v0 for CartPole-v1)"
            )
        except ValueError as exc:
            problems.append(f"variants[{j}].shaping: {_one_line(exc)}")
    for i, method in enumerate(spec.methods):
        path = f"methods[{i}]"
        if method.kind == "controller":
            known = known_policies()
            if method.policy not in known and not Path(method.policy).exists():
                problems.append(
                    f"{path}.policy: unknown controller {method.policy!r} "
                    f"(known: {', '.join(known)}; or the path of a saved model)"
                )
                continue
            index = next(
                (
                    j
                    for j, v in enumerate(spec.variants)
                    if method.variants is None or v.name in method.variants
                ),
                0,
            )
            if not env_ok.get(f"variants[{index}]", False):
                continue
            config = {
                "policy": method.policy,
                "action": method.action,
                "forces": method.forces,
                "options": method.options,
                "env": resolve_env(spec.variants[index]),
            }
            try:
                policy = make_controller(config)
            except (ValueError, TypeError) as exc:  # a refused or unknown option
                problems.append(_controller_problem(path, method.policy, method.options, exc))
                continue
            problems.extend(_fit_problems(path, method, policy, spec, interfaces))
        elif method.kind == "sb3":
            budget = method.training.max_env_steps or spec.training.max_env_steps
            method_problems = resolve(SB3_PROBLEMS)  # resolved here: listing studies imports no agent
            actions = {
                f"variants[{j}]": (interfaces[f"variants[{j}]"][0], interfaces[f"variants[{j}]"][1].action)
                for j, v in enumerate(spec.variants)
                if (method.variants is None or v.name in method.variants) and f"variants[{j}]" in interfaces
            }
            problems.extend(
                f"{path}.{p}" for p in method_problems(method.algo, method.options, budget, actions)
            )
            problems.extend(_fit_problems(path, method, None, spec, interfaces))
        else:
            try:
                entry = get_trainer(method.trainer, allow_import=spec.allow_import)
            except ValueError as exc:
                problems.append(f"{path}.trainer: {exc}")
                continue
            if not entry.shaping:
                for j, variant in enumerate(spec.variants):
                    used = method.variants is None or variant.name in method.variants
                    if used and variant.shaping:
                        problems.append(
                            f"variants[{j}].shaping: trainer {method.trainer!r} ({path}) does not apply "
                            "reward shaping"
                        )
            problems.extend(_fit_problems(path, method, None, spec, interfaces))
            if method.evaluation.stop_threshold is not None and method.trainer != "ddqn":
                problems.append(f"{path}.evaluation.stop_threshold: only a ddqn method stops on evaluations")
            if entry.validate is None:
                continue
            validate = entry.validate
            model = validate if isinstance(validate, type) and issubclass(validate, BaseModel) else None
            try:
                if model is not None:
                    model.model_validate(method.options)
                elif not isinstance(validate, type):
                    validate(method.options)
            except ValidationError as exc:
                problems.extend(validation_messages(exc, prefix=path, model=model))
            except (ValueError, TypeError) as exc:
                problems.append("{}: {}".format(*attach_field(path, _one_line(exc))))
    return problems


def _fit_problems(
    path: str, method: Any, policy: Any, spec: StudySpec, interfaces: Mapping[str, tuple[str, Any]]
) -> list[str]:
    """Environments of the study that ``method`` cannot act on (see :func:`cartpole_lab.policies.fit_policy`).

    A controller with ``action = "auto"`` adapts to each env's actions (it only needs the
    ``[x, x_dot, theta, theta_dot]`` observation); one with a declared action or a saved model
    must fit every variant it runs on and every evaluation condition. An agent acts like the env
    of its variant, so every evaluation condition must offer the same observation and actions.
    """
    used = [
        f"variants[{j}]"
        for j, v in enumerate(spec.variants)
        if method.variants is None or v.name in method.variants
    ]
    conditions = [
        f"evaluation.conditions[{k}]"
        for k, c in enumerate(spec.evaluation.conditions)
        if c.methods is None or method.name in c.methods
    ]
    problems = []
    if policy is not None:
        declared = policy_interface(policy)
        if declared is None:
            return []
        if method.action == "auto" and hasattr(policy, "controller"):
            declared = PolicyInterface(STATE_OBSERVATION, "any")
        for where in [*used, *conditions]:
            if where not in interfaces:
                continue
            env_id, target = interfaces[where]
            why = (
                declared.mismatch(target)
                if declared.action != "any"
                # a controller reads the state, the first entries (a history may follow: fit_policy)
                else ("observation" if tuple(target.observation)[:4] != STATE_OBSERVATION else None)
            )
            if why is not None:
                what = (
                    f"a controller of observation [{', '.join(STATE_OBSERVATION)}]"
                    if declared.action == "any"
                    else declared.describe()
                )
                problems.append(
                    f"{path}: {method.policy!r} acts with {what} (action = {method.action!r}); "
                    f"{where} env {env_id!r} has {target.describe()}"
                )
        return problems
    for where in used:
        if where not in interfaces:
            continue
        env_id, trained = interfaces[where]
        for cond in conditions:
            if cond not in interfaces:
                continue
            cond_id, target = interfaces[cond]
            if trained.mismatch(target) is not None:
                problems.append(
                    f"{cond}: env {cond_id!r} has {target.describe()}, but {path} ({method.name!r}) "
                    f"trains on {where} env {env_id!r} with {trained.describe()}"
                )
    return problems


def _controller_problem(path: str, policy: str, options: Mapping[str, Any], exc: BaseException) -> str:
    """A controller's complaint about its options, with the option's path where it can be told."""
    text = _one_line(exc)
    unexpected = re.search(r"unexpected keyword argument '(\w+)'", str(exc))
    if isinstance(exc, TypeError) and unexpected:
        return f"{path}.{unexpected.group(1)}: unknown option of controller {policy!r}"
    field, message = attach_field(path, text)
    if field != path and field.rsplit(".", 1)[1] in options:  # LQR's "r: expected a positive number"
        return f"{field}: {message}"
    return f"{path}: controller {policy!r} rejects its options: {text}"


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text}" if not isinstance(exc, ValueError) else text


def preflight(spec: StudySpec, source: str | None = None) -> None:
    """Check that every method and environment of ``spec`` exists and accepts its options.

    Controllers must be known to ``load_policy`` and build with their options; trainers must be
    registered (their ``validate`` checks the hyper-parameters); every environment must build
    with its options. All problems are reported together.

    Raises
    ------
    StudySpecError
        One line per problem, each naming the path of the key, e.g. ``methods[1].policy``.
    """
    problems = check_study(spec)
    if problems:
        raise StudySpecError(source or spec.name, problems)
