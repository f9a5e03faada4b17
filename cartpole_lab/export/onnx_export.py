"""ONNX graphs of the trained networks (``torch.onnx.export``), checked with onnxruntime.

Needs the ``export`` extra (``pip install "cartpole-lab[export]"``: onnx, onnxruntime, onnxscript).
The graph takes ``obs`` (float32, shape ``(N, 4)``). A discrete network's returns ``scores``
(the Q-values of the DDQN network, or ``obs @ W`` of the linear policy, float32
``(N, n_actions)``) and ``action`` (int64 ``(N,)``, their argmax). A continuous actor's (SB3 SAC,
TD3, PPO: :mod:`cartpole_lab.export.actor`) returns ``force`` (float32 ``(N, 1)``, N, within the
action bounds) and ``invalid_input`` (bool ``(N,)``): a row with a NaN or an infinity gets 0 N
and ``True``, as the C export's flag.
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.export.actor import actor_forces
from cartpole_lab.export.errors import ExportError

ONNX_NAME = "cartpole_policy.onnx"

FORCE_TOLERANCE = 1e-4
"""N: how far an exported actor's force (float32) may be from the float64 law's at export."""


def _module(desc: dict[str, Any]) -> Any:
    import torch

    law = desc["law"]
    if law["type"] == "linear":
        w = np.asarray(law["W"], dtype=np.float32)
        layer = torch.nn.Linear(w.shape[0], w.shape[1], bias=False)
        with torch.no_grad():
            layer.weight.copy_(torch.from_numpy(w.T.copy()))
        layers: list[Any] = [layer]
    elif law["type"] == "mlp":
        layers = []
        for k, item in enumerate(law["layers"]):
            w = np.asarray(item["W"], dtype=np.float32)
            lin = torch.nn.Linear(w.shape[0], w.shape[1])
            with torch.no_grad():
                lin.weight.copy_(torch.from_numpy(w.T.copy()))
                lin.bias.copy_(torch.from_numpy(np.asarray(item["b"], dtype=np.float32)))
            layers.append(lin)
            if k < len(law["layers"]) - 1:
                layers.append(torch.nn.ReLU())
    elif law["type"] == "actor":
        return _actor_module(law)
    else:
        raise ExportError(
            f"{desc['name']}: --format onnx is for the networks (hill climbing's linear policy, DDQN's "
            f"MLP, SB3 SAC/TD3/PPO actors); a {law['type']} controller exports as c or json"
        )

    class Greedy(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = torch.nn.Sequential(*layers)

        def forward(self, obs: Any) -> tuple[Any, Any]:
            scores = self.net(obs)
            return scores, torch.argmax(scores, dim=1)

    return Greedy().eval()


def _linear(item: dict[str, Any]) -> Any:
    import torch

    w = np.asarray(item["W"], dtype=np.float32)
    lin = torch.nn.Linear(w.shape[0], w.shape[1])
    with torch.no_grad():
        lin.weight.copy_(torch.from_numpy(w.T.copy()))
        lin.bias.copy_(torch.from_numpy(np.asarray(item["b"], dtype=np.float32)))
    return lin


def _actor_module(law: dict[str, Any]) -> Any:
    import torch

    layers: list[Any] = []
    for k, item in enumerate(law["layers"]):
        layers.append(_linear(item))
        if k < len(law["activations"]):
            layers.append(torch.nn.ReLU() if law["activations"][k] == "relu" else torch.nn.Tanh())
    low, high = float(law["low"]), float(law["high"])
    clip_mean = law["clip_mean"]
    tanh = law["squash"] == "tanh"

    class Actor(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = torch.nn.Sequential(*layers)

        def forward(self, obs: Any) -> tuple[Any, Any]:
            finite = torch.isfinite(obs).all(dim=1, keepdim=True)
            mean = self.net(torch.where(finite, obs, torch.zeros_like(obs)))
            if tanh:
                if clip_mean is not None:
                    mean = torch.clamp(mean, -clip_mean, clip_mean)
                mean = low + (torch.tanh(mean) + 1.0) * (0.5 * (high - low))
            force = torch.clamp(mean, low, high)
            return torch.where(finite, force, torch.zeros_like(force)), ~finite[:, 0]

    return Actor().eval()


def _output_names(desc: dict[str, Any]) -> list[str]:
    return ["force", "invalid_input"] if desc["law"]["type"] == "actor" else ["scores", "action"]


def export_onnx(desc: dict[str, Any], out: str | Path) -> Path:
    """Write the network of description ``desc`` as ONNX into ``out`` (a directory); returns the file.

    The policy's name and hash go into the model's metadata properties. Where onnxruntime is
    installed, the written graph is run on 1,000 random states and must choose the description's
    actions (a continuous actor: give its forces within 1e-4 N; ``ExportError`` otherwise).

    Raises
    ------
    ExportError
        ``desc`` is not a network, or onnx is not installed.
    """
    try:
        import onnx
        import torch
    except ModuleNotFoundError as exc:
        raise ExportError(f"--format onnx needs the 'export' extra ({exc.name} is not installed)") from None
    module = _module(desc)
    path = Path(out) / ONNX_NAME
    example = torch.zeros(1, 4, dtype=torch.float32)
    with warnings.catch_warnings():
        # The TorchScript exporter (one self-contained file, no console output) is deprecated
        # in favour of torch.export, which writes external data files and logs to stderr.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            module,
            (example,),
            str(path),
            input_names=["obs"],
            output_names=_output_names(desc),
            dynamic_axes={name: {0: "batch"} for name in ["obs", *_output_names(desc)]},
            dynamo=False,
        )
    model = onnx.load(str(path))
    for key, value in (("cartpole_policy_name", desc["name"]), ("cartpole_policy_hash", desc["hash"])):
        prop = model.metadata_props.add()
        prop.key, prop.value = key, value
    onnx.checker.check_model(model)
    onnx.save(model, str(path))
    _verify(desc, path)
    return path


def _verify(desc: dict[str, Any], path: Path, n: int = 1000) -> None:
    """Where onnxruntime is installed: the graph's actions equal the description's on random states."""
    try:
        import onnxruntime  # noqa: F401
    except ModuleNotFoundError:
        return
    rng = np.random.default_rng(0)
    obs = rng.uniform([-2.4, -3.0, -0.5, -3.0], [2.4, 3.0, 0.5, 3.0], size=(n, 4)).astype(np.float32)
    scores = obs.astype(np.float64)
    law = desc["law"]
    if law["type"] == "actor":
        gap = float(np.max(np.abs(OnnxPolicy(path).act_batch(obs) - actor_forces(law, obs))))
        if not gap <= FORCE_TOLERANCE:
            raise ExportError(f"{path}: onnxruntime's forces differ from the actor's by up to {gap:.3g} N")
        return
    layers = [(law["W"], None)] if law["type"] == "linear" else [(x["W"], x["b"]) for x in law["layers"]]
    for i, (w, b) in enumerate(layers):
        scores = scores @ np.asarray(w) + (0.0 if b is None else np.asarray(b))
        if i < len(layers) - 1:
            scores = np.maximum(scores, 0.0)
    got = OnnxPolicy(path).act_batch(obs)
    agree = float(np.mean(got == np.argmax(scores, axis=1)))
    if agree < 0.999:
        raise ExportError(f"{path}: onnxruntime's actions match the policy's on only {agree:.1%} of states")


class OnnxPolicy:
    """An exported ONNX network run by onnxruntime: ``act`` / ``act_batch`` like the Python policy.

    A discrete network gives action indices; a continuous actor (``continuous`` true) gives the
    force, N.
    """

    def __init__(self, path: str | Path) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
        self.continuous = "force" in {o.name for o in self.session.get_outputs()}

    def run(self, obs: np.ndarray) -> dict[str, np.ndarray]:
        """Every output of the graph for observations ``(N, 4)``, by name."""
        names = [o.name for o in self.session.get_outputs()]
        values = self.session.run(names, {"obs": np.asarray(obs, dtype=np.float32).reshape(-1, 4)})
        return dict(zip(names, values, strict=True))

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions ``(N,)`` (int64), or a continuous actor's forces ``(N,)`` (float32)."""
        out = self.run(obs)
        actions: np.ndarray = out["force"][:, 0] if self.continuous else out["action"]
        return actions

    def act(self, obs: np.ndarray) -> int | float:
        """Greedy action (or force, N) for one observation."""
        value = self.act_batch(obs)[0]
        return float(value) if self.continuous else int(value)
