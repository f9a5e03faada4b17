"""Dependency-free C99 from a policy description: one header and one source file.

The source keeps every weight in ``static const float`` arrays and computes in ``float``
(IEEE single precision); it needs only ``<math.h>`` (link with ``-lm``). The interface::

    typedef struct { ...; unsigned int flags; } cartpole_policy_state;   /* the caller's */
    void  cartpole_policy_reset(cartpole_policy_state *st);              /* before each episode */
    int   cartpole_policy_action(cartpole_policy_state *st, const float obs[N]);  /* discrete */
    float cartpole_policy_force(cartpole_policy_state *st, const float obs[N]);   /* continuous */

with ``N`` the header's ``CARTPOLE_POLICY_N_OBS``: 4 for every law but a network trained on a
history observation (the state, then its history).

The controller's state (PID integrators, the swing-up's mode, the modulator's carried error)
lives in the caller's struct, so one program can run several controllers (reentrant). ``obs``
starts with ``[x, x_dot, theta, theta_dot]`` in SI units (see the header). An observation with a NaN or
an infinity gives zero force (``cartpole_policy_force`` returns 0; ``cartpole_policy_action``
returns ``CARTPOLE_POLICY_NO_ACTION``, -1: drive no force), sets
``CARTPOLE_POLICY_INVALID_INPUT`` in ``st->flags`` (sticky until the reset) and leaves the state
alone. The header defines the period the policy was designed or trained for
(``CARTPOLE_POLICY_DT``, ``CARTPOLE_POLICY_RATE_HZ``, ``CARTPOLE_POLICY_PERIOD_US``).
"""

from __future__ import annotations

import textwrap
from types import SimpleNamespace
from typing import Any

from cartpole_lab.export.cexpr import CExpr, c_float
from cartpole_lab.export.describe import parameter_summary
from cartpole_lab.model.dynamics import accelerations
from cartpole_lab.model.params import CartPoleParams

HEADER_NAME = "cartpole_policy.h"
SOURCE_NAME = "cartpole_policy.c"


def _array(name: str, values: Any) -> str:
    flat: list[float] = []

    def walk(v: Any) -> None:
        if isinstance(v, (list, tuple)):
            for item in v:
                walk(item)
        else:
            flat.append(float(v))

    walk(values)
    rows = [", ".join(c_float(v) for v in flat[i : i + 6]) for i in range(0, len(flat), 6)]
    body = ",\n    ".join(rows)
    return f"static const float {name}[{len(flat)}] = {{\n    {body}\n}};\n"


_HELPERS = """\
static inline float cp_clip(float v, float limit) { return v < -limit ? -limit : (v > limit ? limit : v); }
static inline float cp_sign(float v) { return v > 0.0f ? 1.0f : (v < 0.0f ? -1.0f : 0.0f); }
static inline float cp_wrap(float theta) {
    /* into [-pi, pi), as cartpole_lab.controllers.wrap_angle */
    float t = fmodf(theta + CP_PI, 2.0f * CP_PI);
    if (t < 0.0f) t += 2.0f * CP_PI;
    return t - CP_PI;
}
"""


def _lqr_source(law: dict[str, Any], prefix: str) -> str:
    return (
        _array(f"{prefix}K", law["K"])
        + f"""
static float {prefix}force(cartpole_policy_state *st, const float s[4]) {{
    float u = -({prefix}K[0] * s[0] + {prefix}K[1] * s[1] + {prefix}K[2] * cp_wrap(s[2])
                + {prefix}K[3] * s[3]);
    (void)st;
    return cp_clip(u, {c_float(law["force_mag"])});
}}
"""
    )


def _pid_source(law: dict[str, Any]) -> str:
    f = {k: c_float(law[k]) for k in law if isinstance(law[k], float)}
    return f"""
static float law_force(cartpole_policy_state *st, const float s[4]) {{
    float x_err = s[0] - {f["x_ref"]};
    float lean, theta_ref, err;
    st->pid_position_integral = cp_clip(st->pid_position_integral + x_err * {f["dt"]}, {f["integral_limit"]});
    lean = {f["kp_x"]} * x_err + {f["kd_x"]} * s[1] + {f["ki_x"]} * st->pid_position_integral;
    theta_ref = -cp_clip(lean, {f["max_lean"]});
    err = cp_wrap(s[2]) - theta_ref;
    st->pid_angle_integral = cp_clip(st->pid_angle_integral + err * {f["dt"]}, {f["integral_limit"]});
    return cp_clip({f["kp"]} * err + {f["ki"]} * st->pid_angle_integral + {f["kd"]} * s[3], {f["force_mag"]});
}}
"""


def _energy_source(law: dict[str, Any]) -> str:
    params = CartPoleParams.from_dict(law["model"])
    m, l, g = params.pole_mass, params.pole_half_length, params.gravity  # noqa: E741
    ops = SimpleNamespace(
        sin=lambda e: CExpr("sn"), cos=lambda e: CExpr("ct"), sign=lambda e: CExpr(f"cp_sign({e.text})")
    )

    def acc(force: float) -> str:
        x_acc, _ = accelerations(CExpr("s[1]"), CExpr("s[2]"), CExpr("s[3]"), force, params, ops)
        return CExpr.wrap(x_acc).text

    f = {k: c_float(law[k]) for k in law if isinstance(law[k], float)}
    lqr = law["lqr"]
    return (
        _lqr_source(lqr, "lqr_")
        + _array("lqr_P", lqr["P"])
        + f"""
static float law_force(cartpole_policy_state *st, const float s[4]) {{
    const float sn = sinf(s[2]), ct = cosf(s[2]);
    float w[4], v = 0.0f, direction, energy, error, pump, acc, a0, b, swing, lqr;
    int i, j;
    /* mode: hysteresis on V(s) = s'Ps (angle wrapped) */
    w[0] = s[0]; w[1] = s[1]; w[2] = cp_wrap(s[2]); w[3] = s[3];
    for (i = 0; i < 4; ++i)
        for (j = 0; j < 4; ++j) v += w[i] * lqr_P[4 * i + j] * w[j];
    st->energy_catching = st->energy_catching ? (v <= {f["release_level"]}) : (v < {f["catch_level"]});
    lqr = lqr_force(st, s);
    /* swing-up: commanded cart acceleration from the normalised energy error */
    direction = cp_sign(s[3] * ct);
    if (direction == 0.0f) direction = 1.0f;
    energy = {c_float(2.0 / 3.0 * m * l * l)} * s[3] * s[3] + {c_float(m * g * l)} * (1.0f + ct);
    error = (energy - {c_float(2.0 * m * g * l)}) / {c_float(m * g * l)} - {f["energy_margin"]};
    pump = cp_clip({c_float(law["energy_gain"] * g)} * error * direction, {f["swing_acceleration"]});
    acc = cp_clip(pump - {f["position_gain"]} * s[0] - {f["velocity_gain"]} * s[1], {f["max_acceleration"]});
    /* exact inverse dynamics: x_ddot = a0 + b F (generated from the model's equations) */
    a0 = {acc(0.0)};
    b = {acc(1.0)} - a0;
    swing = (acc - a0) / b;
    return cp_clip(st->energy_catching ? lqr : swing, {f["force_mag"]});
}}
"""
    )


def _linear_source(law: dict[str, Any]) -> str:
    n_in, n_out = len(law["W"]), len(law["W"][0])
    return (
        _array("lin_W", law["W"])
        + f"""
static int law_action(cartpole_policy_state *st, const float obs[{n_in}]) {{
    int i, j, best = 0;
    float best_value = 0.0f;
    (void)st;
    for (j = 0; j < {n_out}; ++j) {{
        float v = 0.0f;
        for (i = 0; i < {n_in}; ++i) v += obs[i] * lin_W[{n_out} * i + j];
        if (j == 0 || v > best_value) {{ best = j; best_value = v; }}
    }}
    return best;
}}
"""
    )


def _mlp_source(law: dict[str, Any]) -> str:
    sizes = law["sizes"]
    parts = []
    for k, layer in enumerate(law["layers"]):
        parts.append(_array(f"mlp_W{k}", layer["W"]))
        parts.append(_array(f"mlp_b{k}", layer["b"]))
    width = max(sizes)
    body = [f"    float a[{width}], h[{width}];", "    int i, j, best = 0;"]
    body.append(f"    for (i = 0; i < {sizes[0]}; ++i) a[i] = obs[i];")
    last = len(sizes) - 2
    for k in range(len(sizes) - 1):
        n_in, n_out = sizes[k], sizes[k + 1]
        relu = "h[j] = v > 0.0f ? v : 0.0f;" if k < last else "h[j] = v;"
        body.append(
            f"    for (j = 0; j < {n_out}; ++j) {{\n"
            f"        float v = mlp_b{k}[j];\n"
            f"        for (i = 0; i < {n_in}; ++i) v += a[i] * mlp_W{k}[{n_out} * i + j];\n"
            f"        {relu}\n    }}"
        )
        body.append(f"    for (j = 0; j < {n_out}; ++j) a[j] = h[j];")
    body.append(f"    for (j = 1; j < {sizes[-1]}; ++j) if (a[j] > a[best]) best = j;")
    body.append("    return best;")
    body.insert(2, "    (void)st;")
    return (
        "".join(parts)
        + f"\nstatic int law_action(cartpole_policy_state *st, const float obs[{sizes[0]}]) {{\n"
        + "\n".join(body)
        + "\n}\n"
    )


def _actor_source(law: dict[str, Any]) -> str:
    """The SB3 actor (cartpole_lab.export.actor): the MLP, its mean, the squash to the bounds."""
    sizes, acts = law["sizes"], law["activations"]
    parts = []
    for k, layer in enumerate(law["layers"]):
        # transposed, (n_out, n_in): each output's weights are contiguous
        parts.append(_array(f"actor_W{k}", [list(col) for col in zip(*layer["W"], strict=True)]))
        parts.append(_array(f"actor_b{k}", layer["b"]))
    width = max(sizes)
    body = [f"    float a[{width}], h[{width}], mean, force;", "    int i, j;"]
    body.append(f"    for (i = 0; i < {sizes[0]}; ++i) a[i] = obs[i];")
    for k in range(len(sizes) - 1):
        n_in, n_out = sizes[k], sizes[k + 1]
        if k < len(acts):
            out = "h[j] = v > 0.0f ? v : 0.0f;" if acts[k] == "relu" else "h[j] = tanhf(v);"
        else:
            out = "h[j] = v;"
        body.append(
            f"    for (j = 0; j < {n_out}; ++j) {{\n"
            f"        float v = actor_b{k}[j];\n"
            f"        for (i = 0; i < {n_in}; ++i) v += actor_W{k}[{n_in} * j + i] * a[i];\n"
            f"        {out}\n    }}"
        )
        body.append(f"    for (j = 0; j < {n_out}; ++j) a[j] = h[j];")
    low, high = c_float(law["low"]), c_float(law["high"])
    body.append("    mean = a[0];")
    if law["squash"] == "tanh":
        if law["clip_mean"] is not None:
            body.append(f"    mean = cp_clip(mean, {c_float(law['clip_mean'])});")
        half = c_float(0.5 * (law["high"] - law["low"]))
        body.append(f"    force = {low} + (tanhf(mean) + 1.0f) * {half};  /* [-1, 1] to the bounds */")
    else:
        body.append("    force = mean;  /* the Gaussian's mode */")
    body.append(f"    force = force < {low} ? {low} : (force > {high} ? {high} : force);")
    body.append(
        "    if (!isfinite(force)) {  /* a finite obs so large that the network overflowed */\n"
        "        st->flags |= CARTPOLE_POLICY_INVALID_INPUT;\n"
        "        return 0.0f;\n    }"
    )
    body.append("    return force;")
    return (
        "".join(parts)
        + f"\nstatic float law_force(cartpole_policy_state *st, const float obs[{sizes[0]}]) {{\n"
        + "\n".join(body)
        + "\n}\n"
    )


def _adapter_source(adapter: dict[str, Any]) -> str:
    forces = adapter["forces"]
    lines = [_array("adapter_forces", forces)]
    sigma = adapter["kind"] == "sigma-delta"
    target = "u + st->adapter_error" if sigma else "u"
    carry = "    st->adapter_error = target - adapter_forces[best];\n" if sigma else "    (void)st;\n"
    lines.append(f"""
static int adapter_action(cartpole_policy_state *st, float u) {{
    /* index of the allowed force nearest to the target; a tie goes to the lower index */
    float target = {target}, best_gap = fabsf(target - adapter_forces[0]);
    int i, best = 0;
    for (i = 1; i < {len(forces)}; ++i) {{
        float gap = fabsf(target - adapter_forces[i]);
        if (gap < best_gap) {{ best = i; best_gap = gap; }}
    }}
{carry}    return best;
}}
""")
    return "".join(lines)


def _comment_lines(lines: list[str]) -> str:
    out = []
    for line in lines:
        for piece in textwrap.wrap(line, 96) or [""]:
            out.append(f" * {piece}".rstrip())
    return "\n".join(out)


def _state_fields(kind: str, adapter: dict[str, Any] | None) -> list[str]:
    fields = []
    if kind == "pid":
        fields += [
            "float pid_angle_integral;    /* rad s */",
            "float pid_position_integral; /* m s */",
        ]
    if kind == "energy-lqr":
        fields.append("int energy_catching;         /* 1 while the LQR is in charge */")
    if adapter is not None and adapter["kind"] == "sigma-delta":
        fields.append("float adapter_error;         /* the modulator's carried rounding error, N */")
    fields.append("unsigned int flags;          /* CARTPOLE_POLICY_INVALID_INPUT: a non-finite obs seen */")
    return fields


def c_sources(
    desc: dict[str, Any], *, law_source: str | None = None, notes: tuple[str, ...] = ()
) -> dict[str, str]:
    """``{file name: text}`` of the header and the source for description ``desc``.

    ``law_source`` replaces the C of the law (``law_action`` / ``law_force``, e.g. an integer
    network of :mod:`cartpole_lab.export.quantize`); ``notes`` are added to the header's comment.
    """
    law, adapter = desc["law"], desc["adapter"]
    kind = law["type"]
    discrete = desc["output"] == "action"
    stateful = bool(desc["stateful"])
    dt = float(desc["dt"])
    source = desc.get("source") or {}
    ident = [
        f"Policy: {desc['name']} ({kind}), exported by cartpole-lab",
        f"Hash: {desc['hash']} (SHA-256 of the canonical JSON description, as in --format json)",
    ]
    for key in ("path", "method", "weights_sha256", "package_version"):
        if key in source:
            ident.append(f"Source {key}: {source[key]}")
    ident += parameter_summary(desc)
    ident += [
        f"Period: designed or trained for dt = {dt:g} s ({1.0 / dt:g} Hz); call it once per period.",
        "",
        "State order: obs[4] = [x, x_dot, theta, theta_dot]: cart position m, cart velocity m/s,",
        "pole angle rad (0 upright, positive leans towards +x; any angle, wrapped where the law needs it),",
        "pole angular velocity rad/s. Forces in N, positive towards +x.",
    ]
    if discrete:
        ident.append(f"Discrete: cartpole_policy_action returns an index in [0, {desc['n_actions']}).")
        if adapter is not None:
            ident.append(f"Action i applies the force adapter forces[i] = {adapter['forces']} N.")
        else:
            ident.append("For the balance task action 0 pushes left (-F), action 1 right (+F).")
        ident.append(
            "A NaN or infinite obs: CARTPOLE_POLICY_NO_ACTION (-1): drive zero force; flag set, state kept."
        )
    else:
        ident.append("Continuous: cartpole_policy_force returns the force on the cart, N (saturated).")
        ident.append(
            "A NaN or infinite obs: 0 N, CARTPOLE_POLICY_INVALID_INPUT set in st->flags, state kept."
        )
    ident.append(
        "The controller's state is the caller's cartpole_policy_state (reentrant: one per controller); "
        "call cartpole_policy_reset(&st) before the first call and at the start of every episode."
    )
    ident += notes
    ident.append("Computes in IEEE single precision (float); link with -lm. Weights are const.")
    n_obs = observation_size(law)
    if n_obs != 4:
        ident.append(
            f"This policy reads obs[{n_obs}] (CARTPOLE_POLICY_N_OBS): the state above, then the history "
            "of the observation it was trained with; every entry is checked for NaN/inf."
        )
    guard = "CARTPOLE_POLICY_H"
    fields = "\n".join(f"    {f}" for f in _state_fields(kind, adapter))
    protos = [
        "/* The controller's state, owned by the caller. */\n"
        f"typedef struct cartpole_policy_state {{\n{fields}\n}} cartpole_policy_state;",
        "/* Start an episode: zero the state and the flags. */\n"
        "void cartpole_policy_reset(cartpole_policy_state *st);",
        "/* sizeof(cartpole_policy_state), for callers through a foreign-function interface. */\n"
        "unsigned int cartpole_policy_state_size(void);",
    ]
    if discrete:
        protos.append(
            "/* Action index for one observation (CARTPOLE_POLICY_NO_ACTION on a non-finite obs). */\n"
            "int cartpole_policy_action(cartpole_policy_state *st, const float obs[CARTPOLE_POLICY_N_OBS]);"
        )
    else:
        protos.append(
            "/* Force, N, for one observation (0 on a non-finite obs). */\n"
            "float cartpole_policy_force(cartpole_policy_state *st, const float obs[CARTPOLE_POLICY_N_OBS]);"
        )
    period_us = round(dt * 1e6)
    header = (
        f"/*\n{_comment_lines(ident)}\n */\n#ifndef {guard}\n#define {guard}\n\n"
        f'#define CARTPOLE_POLICY_HASH "{desc["hash"]}"\n'
        f"#define CARTPOLE_POLICY_DISCRETE {int(discrete)}\n"
        f"#define CARTPOLE_POLICY_STATEFUL {int(stateful)}\n"
        + f"#define CARTPOLE_POLICY_N_OBS {n_obs}          /* floats in obs: the state, then any history */\n"
        + (f"#define CARTPOLE_POLICY_N_ACTIONS {desc['n_actions']}\n" if discrete else "")
        + f"#define CARTPOLE_POLICY_DT {c_float(dt)}          /* s: the period it was designed for */\n"
        + f"#define CARTPOLE_POLICY_RATE_HZ {c_float(1.0 / dt)}\n"
        + f"#define CARTPOLE_POLICY_PERIOD_US {period_us}UL\n"
        + "#define CARTPOLE_POLICY_INVALID_INPUT 1u /* st->flags: a NaN or infinite obs was given */\n"
        + "#define CARTPOLE_POLICY_NO_ACTION (-1)   /* action on a non-finite obs: drive zero force */\n"
        + '\n#ifdef __cplusplus\nextern "C" {\n#endif\n\n'
        + "\n\n".join(protos)
        + "\n\n#ifdef __cplusplus\n}\n#endif\n\n#endif /* "
        + guard
        + " */\n"
    )
    body = [
        f"/* {desc['name']}: generated by cartpole-lab from the policy's parameters; see {HEADER_NAME}. */\n",
        f'#include "{HEADER_NAME}"\n#include <math.h>\n#include <string.h>\n\n'
        "#define CP_PI 3.14159265358979323846f\n\n",
        _HELPERS,
        "static int cp_finite_obs(const float obs[CARTPOLE_POLICY_N_OBS]) {\n"
        "    int i;\n"
        "    for (i = 0; i < CARTPOLE_POLICY_N_OBS; ++i)\n"
        "        if (!isfinite(obs[i])) return 0;\n"
        "    return 1;\n}\n",
    ]
    if law_source is not None:
        body.append(law_source)
    elif kind == "lqr":
        body.append(_lqr_source(law, "law_"))
    elif kind == "pid":
        body.append(_pid_source(law))
    elif kind == "energy-lqr":
        body.append(_energy_source(law))
    elif kind == "linear":
        body.append(_linear_source(law))
    elif kind == "mlp":
        body.append(_mlp_source(law))
    elif kind == "actor":
        body.append(_actor_source(law))
    else:  # pragma: no cover - describe_policy only makes the kinds above
        raise ValueError(f"no C writer for law {kind!r}")
    if adapter is not None:
        body.append(_adapter_source(adapter))
    guard_input = (
        "    if (!cp_finite_obs(obs)) {\n"
        "        st->flags |= CARTPOLE_POLICY_INVALID_INPUT;\n"
        "        return {invalid};\n"
        "    }\n"
    )
    if discrete:
        call = "adapter_action(st, law_force(st, obs))" if adapter is not None else "law_action(st, obs)"
        body.append(
            "\nint cartpole_policy_action(cartpole_policy_state *st,\n"
            "                           const float obs[CARTPOLE_POLICY_N_OBS]) {\n"
            + guard_input.replace("{invalid}", "CARTPOLE_POLICY_NO_ACTION")
            + f"    return {call};\n}}\n"
        )
    else:
        body.append(
            "\nfloat cartpole_policy_force(cartpole_policy_state *st,\n"
            "                            const float obs[CARTPOLE_POLICY_N_OBS]) {\n"
            + guard_input.replace("{invalid}", "0.0f")
            + "    return law_force(st, obs);\n}\n"
        )
    body.append(
        "\nvoid cartpole_policy_reset(cartpole_policy_state *st) { memset(st, 0, sizeof *st); }\n"
        "\nunsigned int cartpole_policy_state_size(void) {\n"
        "    return (unsigned int)sizeof(cartpole_policy_state);\n}\n"
    )
    return {HEADER_NAME: header, SOURCE_NAME: "".join(body)}


def observation_size(law: dict[str, Any]) -> int:
    """Floats the law reads: the network's input width (state, then history), else the 4-state."""
    if law["type"] in ("mlp", "actor"):
        return int(law["sizes"][0])
    if law["type"] == "linear":
        return len(law["W"])
    return 4
