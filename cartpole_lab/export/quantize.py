"""Integer networks for boards without an FPU: int8 weights with per-layer scales, or Q15 fixed point.

A DDQN's ReLU MLP in ``float`` costs an 8-bit AVR some hundred cycles a multiply-add (soft-float);
its integer multiplier does an 8x8 product in 2 cycles. :func:`quantize_mlp` turns the float law
of :func:`~cartpole_lab.export.describe_policy` into one of two integer laws:

``int8``
    Symmetric per-layer scales: weights ``W = s_w * Wq`` with ``Wq`` in ``[-127, 127]``, activations
    ``a = s_a * aq`` with ``aq`` in ``[-127, 127]`` (``[0, 127]`` after a ReLU), products summed
    in ``int32`` with an ``int32`` bias. Each layer's output is brought to the next layer's scale
    by one float factor per neuron (``M = s_w s_a / s_next``). The input's scale is per input
    (``x`` and ``theta`` have different ranges), folded into the first layer's weights.

``q15``
    Fixed point with power-of-two scales only (Q-format): 16-bit weights with ``f_w`` fraction
    bits per layer, 16-bit activations with ``f_a`` fraction bits, ``int32`` accumulators with
    ``f_a + f_w``; the rescaling between layers is a rounding arithmetic shift. ``f_w`` is the
    largest that cannot overflow the accumulator (``32767 * max column L1 norm < 2**31``), so the
    law needs no saturation inside a sum. Each input has its own format (folded into the first
    layer as powers of two, exact).

The activation ranges come from ``calibration`` observations (states the float policy visits),
with a margin; values beyond saturate. :func:`quantized_q_values` is the same arithmetic in numpy
(the reference the C is tested against), :func:`quantized_law_source` its C (tables ``CP_ROM``:
flash on AVR, see :mod:`cartpole_lab.export.avr`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from cartpole_lab.export.errors import ExportError

SCHEMES = ("int8", "q15")
ACTIVATION_MARGIN = 1.25
"""Headroom over the largest calibrated activation (int8's scales; q15 rounds it up to a power of two)."""


def _layers(law: dict[str, Any]) -> list[tuple[np.ndarray, np.ndarray]]:
    return [
        (np.asarray(x["W"], dtype=np.float64), np.asarray(x["b"], dtype=np.float64)) for x in law["layers"]
    ]


def _float_activations(law: dict[str, Any], obs: np.ndarray) -> list[np.ndarray]:
    """Each layer's input for the float network: obs, then the hidden ReLU outputs."""
    acts = [obs]
    layers = _layers(law)
    h = obs
    for k, (w, b) in enumerate(layers[:-1]):
        h = np.maximum(h @ w + b, 0.0)
        acts.append(h)
        del k
    return acts


def quantize_mlp(law: dict[str, Any], scheme: str, calibration: np.ndarray) -> dict[str, Any]:
    """The integer law (JSON-friendly) of the float ReLU MLP ``law`` for ``scheme``.

    Parameters
    ----------
    law : dict
        An ``mlp`` law of :func:`~cartpole_lab.export.describe_policy`.
    scheme : {"int8", "q15"}
    calibration : ndarray of shape (N, inputs)
        Observations that set the activation ranges.

    Raises
    ------
    ExportError
        Not an MLP, an unknown scheme or calibration of the wrong shape.
    """
    if law.get("type") != "mlp":
        raise ExportError(f"--quantize: networks only (a DDQN model), not a {law.get('type')} law")
    if scheme not in SCHEMES:
        raise ExportError(f"--quantize: expected one of {', '.join(SCHEMES)}, got {scheme!r}")
    cal = np.asarray(calibration, dtype=np.float64)
    if cal.ndim != 2 or cal.shape[1] != law["sizes"][0] or len(cal) == 0:
        raise ExportError(
            f"calibration: expected observations of shape (N, {law['sizes'][0]}), got {cal.shape}"
        )
    acts = _float_activations(law, cal)
    ranges = [np.max(np.abs(a), axis=0) for a in acts]
    return _int8(law, ranges) if scheme == "int8" else _q15(law, ranges)


def _int8(law: dict[str, Any], ranges: list[np.ndarray]) -> dict[str, Any]:
    layers = _layers(law)
    in_range = np.maximum(ranges[0] * ACTIVATION_MARGIN, 1e-3)
    in_scale = in_range / 127.0
    act_scales = [1.0] + [max(float(np.max(r)) * ACTIVATION_MARGIN, 1e-3) / 127.0 for r in ranges[1:]]
    out: list[dict[str, Any]] = []
    for k, (w, b) in enumerate(layers):
        if k == 0:
            w = w * in_scale[:, None]  # the per-input scale folded in: inputs become q / 127 units
        s_w = max(float(np.max(np.abs(w))), 1e-12) / 127.0
        s_in = act_scales[k]
        wq = np.clip(np.rint(w / s_w), -127, 127).astype(np.int64)
        bq = np.rint(b / (s_w * s_in)).astype(np.int64)
        last = k == len(layers) - 1
        factor = s_w * s_in if last else s_w * s_in / act_scales[k + 1]
        out.append({"W": wq.tolist(), "b": bq.tolist(), "factor": float(np.float32(factor))})
    return {
        "scheme": "int8",
        "sizes": list(law["sizes"]),
        "input_inv_scale": [float(np.float32(1.0 / s)) for s in in_scale],
        "layers": out,
    }


def _q15(law: dict[str, Any], ranges: list[np.ndarray]) -> dict[str, Any]:
    layers = _layers(law)

    def frac_bits(limit: float) -> int:  # the most fraction bits with limit * 2**f <= 32767
        return int(min(28, max(-8, math.floor(math.log2(32767.0 / max(limit, 1e-9))))))

    in_bits = [frac_bits(float(r) * ACTIVATION_MARGIN) for r in ranges[0]]
    act_bits = [0] + [frac_bits(float(np.max(r)) * ACTIVATION_MARGIN) for r in ranges[1:]]
    out: list[dict[str, Any]] = []
    f_in = 0
    for k, (w, b) in enumerate(layers):
        if k == 0:
            w = w * np.exp2(-np.asarray(in_bits, dtype=np.float64))[:, None]  # exact
        else:
            f_in = act_bits[k]
        col_l1 = float(np.max(np.sum(np.abs(w), axis=0)))
        f_w = frac_bits(float(np.max(np.abs(w))))
        # no overflow in a sum: 32767 * sum |Wq| + |bq| < 2**31
        n_in = w.shape[0]
        while (
            32767.0 * (col_l1 * 2.0**f_w + 0.5 * n_in) + float(np.max(np.abs(b))) * 2.0 ** (f_w + f_in)
            >= 2**31 - 1
        ):
            f_w -= 1
        wq = np.clip(np.rint(w * 2.0**f_w), -32767, 32767).astype(np.int64)
        f_acc = f_w + f_in
        bq = np.rint(b * 2.0**f_acc).astype(np.int64)
        last = k == len(layers) - 1
        shift = 0 if last else f_acc - act_bits[k + 1]
        out.append({"W": wq.tolist(), "b": bq.tolist(), "frac_bits": f_acc, "shift": int(shift)})
    return {"scheme": "q15", "sizes": list(law["sizes"]), "input_frac_bits": in_bits, "layers": out}


def _round_half_away(v: np.ndarray) -> np.ndarray:
    """C's ``(long)(v + 0.5f)`` / ``(v - 0.5f)`` in float32: half away from zero."""
    v = v.astype(np.float32)
    half = np.float32(0.5)
    return np.where(v >= 0, np.trunc(v + half), np.trunc(v - half)).astype(np.int64)


def _shift_round(acc: np.ndarray, shift: int) -> np.ndarray:
    if shift > 0:
        return (acc + (1 << (shift - 1))) >> shift
    return acc << (-shift)


def _forward_int(qlaw: dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """The last layer's integer sums ``(N, n_actions)``: the C's arithmetic (float32 where the C
    uses float, exact integers elsewhere)."""
    x = np.atleast_2d(np.asarray(obs, dtype=np.float32))
    layers = qlaw["layers"]
    int8 = qlaw["scheme"] == "int8"
    if int8:
        a = np.clip(_round_half_away(x * np.asarray(qlaw["input_inv_scale"], dtype=np.float32)), -127, 127)
    else:
        scale = np.exp2(np.asarray(qlaw["input_frac_bits"], dtype=np.float32)).astype(np.float32)
        a = np.clip(_round_half_away(x * scale), -32767, 32767)
    for k, layer in enumerate(layers):
        acc = a @ np.asarray(layer["W"], dtype=np.int64) + np.asarray(layer["b"], dtype=np.int64)
        if k == len(layers) - 1:
            out: np.ndarray = acc
            return out
        if int8:
            a = np.clip(_round_half_away(acc.astype(np.float32) * np.float32(layer["factor"])), 0, 127)
        else:
            a = np.clip(_shift_round(acc, layer["shift"]), 0, 32767)
    raise AssertionError("unreachable")  # pragma: no cover


def output_factor(qlaw: dict[str, Any]) -> float:
    """The float32 factor from the last layer's integer sums to Q-values."""
    last = qlaw["layers"][-1]
    return float(np.float32(last["factor"] if qlaw["scheme"] == "int8" else 2.0 ** -last["frac_bits"]))


def quantized_q_values(qlaw: dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """Q-values ``(N, n_actions)`` of the integer law for observations ``(N, inputs)``, as the C
    computes them (``cartpole_policy_q_values``)."""
    acc = _forward_int(qlaw, obs)
    return (acc.astype(np.float32) * np.float32(output_factor(qlaw))).astype(np.float64)


def quantized_actions(qlaw: dict[str, Any], obs: np.ndarray) -> np.ndarray:
    """Greedy actions ``(N,)`` of the integer law (argmax of the integer sums, the first on a tie,
    as the C's ``cartpole_policy_action``)."""
    actions: np.ndarray = np.argmax(_forward_int(qlaw, obs), axis=1)
    return actions


class QuantizedPolicy:
    """A :class:`~cartpole_lab.agents.greedy.QNetworkPolicy`-like policy acting with the integer
    law ``qlaw`` (numpy): the Python side of an on-board int8 or q15 network."""

    def __init__(self, qlaw: dict[str, Any], name: str = "quantized") -> None:
        self.qlaw = qlaw
        self.name = f"{name}-{qlaw['scheme']}"

    def reset(self, n: int = 1) -> None:
        """Stateless: nothing to reset."""

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(N,)`` for observations ``(N, inputs)``."""
        return quantized_actions(self.qlaw, obs)

    def act(self, obs: np.ndarray) -> int:
        """The action for one observation."""
        return int(self.act_batch(np.asarray(obs)[None])[0])


def _int_array(ctype: str, name: str, values: Any) -> str:
    flat = np.asarray(values, dtype=np.int64).ravel().tolist()
    rows = [", ".join(str(v) for v in flat[i : i + 16]) for i in range(0, len(flat), 16)]
    body = ",\n    ".join(rows)
    return f"static const {ctype} {name}[{len(flat)}] CP_ROM = {{\n    {body}\n}};\n"


_INT_PRELUDE = """\
#include <stdint.h>
#ifdef __AVR__
#include <avr/pgmspace.h>
#define CP_ROM PROGMEM
#define CP_RD8(a) ((int8_t)pgm_read_byte(&(a)))
#define CP_RD16(a) ((int16_t)pgm_read_word(&(a)))
#define CP_RD32(a) ((int32_t)pgm_read_dword(&(a)))
/* the 8x8 hardware multiply (FMULS: 2 a b in 2 cycles; exact for operands in [-127, 127]) */
#define CP_MUL8(a, b) ((int16_t)(__builtin_avr_fmuls((a), (b)) >> 1))
/* 16x16 -> 32 signed multiply with MULS/MULSU/MUL inline (Atmel AVR201), not a __mulhisi3 call */
static inline __attribute__((always_inline)) int32_t cp_mul16(int16_t a, int16_t b) {
    int32_t r;
    uint8_t z;
    __asm__("clr %[z]\\n\\t"
            "muls %B[a], %B[b]\\n\\t"
            "movw %C[r], r0\\n\\t"
            "mul %A[a], %A[b]\\n\\t"
            "movw %A[r], r0\\n\\t"
            "mulsu %B[a], %A[b]\\n\\t"
            "sbc %D[r], %[z]\\n\\t"
            "add %B[r], r0\\n\\t"
            "adc %C[r], r1\\n\\t"
            "adc %D[r], %[z]\\n\\t"
            "mulsu %B[b], %A[a]\\n\\t"
            "sbc %D[r], %[z]\\n\\t"
            "add %B[r], r0\\n\\t"
            "adc %C[r], r1\\n\\t"
            "adc %D[r], %[z]\\n\\t"
            "clr r1"
            : [r] "=&r"(r), [z] "=&r"(z)
            : [a] "a"(a), [b] "a"(b));
    return r;
}
#define CP_MUL16(a, b) cp_mul16((a), (b))
#else
#define CP_ROM
#define CP_RD8(a) (a)
#define CP_RD16(a) (a)
#define CP_RD32(a) (a)
#define CP_MUL8(a, b) ((int16_t)((a) * (b)))
#define CP_MUL16(a, b) ((int32_t)(a) * (b))
#endif
"""


def quantized_law_source(qlaw: dict[str, Any]) -> str:
    """C99 of the integer law: ``law_action`` (argmax over the integer Q-values) and
    ``cartpole_policy_q_values`` (the float Q-values, for tests); tables in flash on AVR."""
    sizes = qlaw["sizes"]
    int8 = qlaw["scheme"] == "int8"
    wtype, atype, rd, amax = (
        ("int8_t", "int8_t", "CP_RD8", 127) if int8 else ("int16_t", "int16_t", "CP_RD16", 32767)
    )
    parts = [_INT_PRELUDE]
    for k, layer in enumerate(qlaw["layers"]):
        # output-major (row j: neuron j's weights), read in order through a pointer
        parts.append(_int_array(wtype, f"q_W{k}", np.asarray(layer["W"], dtype=np.int64).T))
        parts.append(_int_array("int32_t", f"q_b{k}", layer["b"]))
    width = max(sizes)
    n_out = sizes[-1]
    lines = [
        f"static void q_forward(const float obs[], int32_t out[{n_out}]) {{",
        f"    {atype} a[{width}], h[{width}];",
        "    int i, j;",
        f"    const {wtype} *w;",
    ]
    for i in range(sizes[0]):
        if int8:
            lines.append(
                f"    a[{i}] = (int8_t)cp_quant(obs[{i}] * {_f32(qlaw['input_inv_scale'][i])}, 127);"
            )
        else:
            scale = _f32(2.0 ** qlaw["input_frac_bits"][i])
            lines.append(f"    a[{i}] = (int16_t)cp_quant(obs[{i}] * {scale}, 32767);")
    last = len(sizes) - 2
    for k, layer in enumerate(qlaw["layers"]):
        n_in, n_o = sizes[k], sizes[k + 1]
        lines.append(f"    for (j = 0; j < {n_o}; ++j) {{")
        lines.append(f"        int32_t acc = CP_RD32(q_b{k}[j]);")
        lines.append(f"        w = &q_W{k}[{n_in} * j];")
        if int8:
            lines.append(f"        for (i = 0; i < {n_in}; ++i, ++w) acc += CP_MUL8(a[i], {rd}(*w));")
        else:
            lines.append(f"        for (i = 0; i < {n_in}; ++i, ++w) acc += CP_MUL16(a[i], {rd}(*w));")
        if k == last:
            lines.append("        out[j] = acc;")
        elif int8:
            factor = _f32(layer["factor"])
            lines.append(f"        h[j] = acc <= 0 ? 0 : (int8_t)cp_quant((float)acc * {factor}, {amax});")
        else:
            shift = int(layer["shift"])
            if shift > 0:
                scaled = f"acc = (acc + {1 << (shift - 1)}L) >> {shift};"
            else:  # more fraction bits out than in: saturate before the shift can overflow
                scaled = f"acc = acc > ({amax}L >> {-shift}) ? {amax}L : acc << {-shift};"
            lines.append("        if (acc <= 0) h[j] = 0;")
            lines.append(f"        else {{ {scaled} h[j] = (int16_t)(acc > {amax} ? {amax} : acc); }}")
        lines.append("    }")
        if k != last:
            lines.append(f"    for (j = 0; j < {n_o}; ++j) a[j] = h[j];")
    lines.append("}")
    out_factor = output_factor(qlaw)
    helper = """
/* round half away from zero and saturate to +-limit (float32, as the numpy reference) */
static long cp_quant(float v, long limit) {
    long q = (long)(v >= 0.0f ? v + 0.5f : v - 0.5f);
    return q > limit ? limit : (q < -limit ? -limit : q);
}
"""
    tail = f"""
static int law_action(cartpole_policy_state *st, const float obs[]) {{
    int32_t q[{n_out}];
    int j, best = 0;
    (void)st;
    q_forward(obs, q);
    for (j = 1; j < {n_out}; ++j) if (q[j] > q[best]) best = j;
    return best;
}}

/* The Q-values as floats (the integer sums times the last layer's scale), for tests. */
void cartpole_policy_q_values(const float obs[], float q[]);
void cartpole_policy_q_values(const float obs[], float q[]) {{
    int32_t acc[{n_out}];
    int j;
    q_forward(obs, acc);
    for (j = 0; j < {n_out}; ++j) q[j] = (float)acc[j] * {_f32(out_factor)};
}}
"""
    # the integer sums are >= 0 after a ReLU in the hidden layers, but h[] keeps the signed type
    return "".join(parts) + helper + "\n".join(lines) + "\n" + tail


def _f32(value: float) -> str:
    """A float32 constant as C: the shortest repr that reads back as the same float32."""
    v = np.float32(value)
    text = np.format_float_scientific(v, unique=True, trim="-")
    return f"{text}f" if ("." in text or "e" in text) else f"{text}.0f"
