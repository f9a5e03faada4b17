"""ONNX graphs of the trained networks (``torch.onnx.export``), checked with onnxruntime.

Needs the ``export`` extra (``pip install "cartpole-lab[export]"``: onnx, onnxruntime, onnxscript).
The graph takes ``obs`` (float32, shape ``(N, 4)``) and returns ``scores`` (the Q-values of the
DDQN network, or ``obs @ W`` of the linear policy, float32 ``(N, n_actions)``) and ``action``
(int64 ``(N,)``, their argmax).
"""

from __future__ import annotations

import warnings
from pathlib import Path
from typing import Any

import numpy as np

from cartpole_lab.export.describe import ExportError

ONNX_NAME = "cartpole_policy.onnx"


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
    else:
        raise ExportError(
            f"{desc['name']}: --format onnx is for the networks (hill climbing's linear policy, DDQN's "
            f"MLP); a {law['type']} controller exports as c or json"
        )

    class Greedy(torch.nn.Module):
        def __init__(self) -> None:
            super().__init__()
            self.net = torch.nn.Sequential(*layers)

        def forward(self, obs: Any) -> tuple[Any, Any]:
            scores = self.net(obs)
            return scores, torch.argmax(scores, dim=1)

    return Greedy().eval()


def export_onnx(desc: dict[str, Any], out: str | Path) -> Path:
    """Write the network of description ``desc`` as ONNX into ``out`` (a directory); returns the file.

    The policy's name and hash go into the model's metadata properties. Where onnxruntime is
    installed, the written graph is run on 1,000 random states and must choose the description's
    actions (``ExportError`` otherwise).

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
            output_names=["scores", "action"],
            dynamic_axes={"obs": {0: "batch"}, "scores": {0: "batch"}, "action": {0: "batch"}},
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
    """An exported ONNX network run by onnxruntime: ``act`` / ``act_batch`` like the Python policy."""

    def __init__(self, path: str | Path) -> None:
        import onnxruntime

        options = onnxruntime.SessionOptions()
        options.intra_op_num_threads = 1
        self.session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Greedy actions ``(N,)``."""
        actions: np.ndarray = self.session.run(
            ["action"], {"obs": np.asarray(obs, dtype=np.float32).reshape(-1, 4)}
        )[0]
        return actions

    def act(self, obs: np.ndarray) -> int:
        """Greedy action for one observation."""
        return int(self.act_batch(obs)[0])
