"""C expressions built by running the model's own equations on symbolic stand-ins.

:func:`cart_acceleration_c` evaluates :func:`cartpole_lab.model.dynamics.accelerations` with
:class:`CExpr` operands instead of numbers, so the C code of the inverse dynamics (used by the
energy swing-up law) is produced by the same lines that step the simulation: the physics is not
written a second time.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

from cartpole_lab.model.dynamics import accelerations
from cartpole_lab.model.params import CartPoleParams


def c_float(value: float) -> str:
    """A C ``float`` literal for ``value`` (the shortest exact double text, rounded by the compiler)."""
    text = repr(float(value))
    if text in ("inf", "-inf", "nan"):
        raise ValueError(f"cannot write {text} as a C literal")
    return f"({text}f)" if text.startswith("-") else f"{text}f"


class CExpr:
    """A C expression (text) with the arithmetic operators of a float."""

    __slots__ = ("text",)

    def __init__(self, text: str) -> None:
        self.text = text

    @staticmethod
    def wrap(value: Any) -> CExpr:
        """``value`` as an expression (numbers become literals)."""
        return value if isinstance(value, CExpr) else CExpr(c_float(value))

    def _bin(self, op: str, other: Any, reverse: bool = False) -> CExpr:
        a, b = (CExpr.wrap(other), self) if reverse else (self, CExpr.wrap(other))
        return CExpr(f"({a.text} {op} {b.text})")

    def __add__(self, other: Any) -> CExpr:
        return self._bin("+", other)

    def __radd__(self, other: Any) -> CExpr:
        return self._bin("+", other, reverse=True)

    def __sub__(self, other: Any) -> CExpr:
        return self._bin("-", other)

    def __rsub__(self, other: Any) -> CExpr:
        return self._bin("-", other, reverse=True)

    def __mul__(self, other: Any) -> CExpr:
        return self._bin("*", other)

    def __rmul__(self, other: Any) -> CExpr:
        return self._bin("*", other, reverse=True)

    def __truediv__(self, other: Any) -> CExpr:
        return self._bin("/", other)

    def __rtruediv__(self, other: Any) -> CExpr:
        return self._bin("/", other, reverse=True)

    def __neg__(self) -> CExpr:
        return CExpr(f"(-{self.text})")


C_OPS = SimpleNamespace(
    sin=lambda e: CExpr(f"sinf({CExpr.wrap(e).text})"),
    cos=lambda e: CExpr(f"cosf({CExpr.wrap(e).text})"),
    sign=lambda e: CExpr(f"cp_sign({CExpr.wrap(e).text})"),
)
"""The ``ops`` namespace of :mod:`cartpole_lab.model.dynamics` for C expressions."""


def cart_acceleration_c(params: CartPoleParams, x_dot: str, theta: str, theta_dot: str, force: str) -> str:
    """C expression of the cart's acceleration for the given C operand names and force."""

    x_acc, _ = accelerations(CExpr(x_dot), CExpr(theta), CExpr(theta_dot), CExpr(force), params, C_OPS)
    return CExpr.wrap(x_acc).text
