"""How a number reads in a report, the index, the README and ``benchmarks/RESULTS.md``: one module.

Every number the generated text shows goes through one of these (NaN as ``n/a``; an infinite step
count, a never-solved seed's, as ``never`` or ``not reached``):

- :func:`format_value`: a plain value (``1,234.5``);
- :func:`format_number`: a target's bound or measure (3 significant digits below 100);
- :func:`format_interval`: ``value [low, high]``, a statistic with its 95% CI;
- :func:`format_ci`: the same from a row's ``KEY``, ``KEY_ci_low`` and ``KEY_ci_high``;
- :func:`format_probability`: a probability of improvement with its CI from a digest row;
- :func:`format_steps`: a step (or seconds) statistic with its CI, infinity as ``not reached``;
- :func:`format_p_value`: a p-value (``< 0.001`` below it);
- :func:`format_amount`: a cost sentence's steps (``12,345``) or seconds (``12.3 s``);
- :func:`format_worst_seed`: the value by which every seed solved (``not every seed``).
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

_NAN = float("nan")


def _is_number(x: Any) -> bool:
    """A Python or numpy real number, ``bool`` excluded."""
    return isinstance(x, numbers.Real) and not isinstance(x, bool)


def _number_or_nan(x: Any) -> float:
    return float(x) if _is_number(x) else _NAN


def format_value(x: Any, digits: int = 1) -> str:
    """``x`` with thousands separators and ``digits`` decimals (a float), ``str(x)`` otherwise;
    ``""`` for ``None``, ``n/a`` for NaN, ``never`` for +inf and ``-inf`` for -inf."""
    if x is None:
        return ""
    if isinstance(x, float):
        if math.isnan(x):
            return "n/a"
        if math.isinf(x):
            return "never" if x > 0 else "-inf"
        return f"{x:,.{digits}f}"
    return str(x)


def format_number(x: float | None) -> str:
    """A target's bound or measured value: ``n/a`` (none or NaN), ``never`` (+inf), ``none`` (-inf),
    an integer of 100 or more with thousands separators, else 3 significant digits below 100 and one
    decimal above."""
    if x is None or math.isnan(x):
        return "n/a"
    if math.isinf(x):
        return "never" if x > 0 else "none"
    if float(x).is_integer() and abs(x) >= 100:
        return f"{x:,.0f}"
    return f"{x:,.3g}" if abs(x) < 100 else f"{x:,.1f}"


def format_interval(
    value: float, low: float, high: float, digits: int = 1, scale: float = 1.0, thousands: bool = True
) -> str:
    """``value [low, high]`` times ``scale`` with ``digits`` decimals (thousands separators unless
    ``thousands`` is false); ``value`` alone when the interval is undefined, ``n/a`` when the value is."""
    if not math.isfinite(value):
        return "n/a"
    separator = "," if thousands else ""
    text = f"{value * scale:{separator}.{digits}f}"
    if not (math.isfinite(low) and math.isfinite(high)):
        return text
    return f"{text} [{low * scale:{separator}.{digits}f}, {high * scale:{separator}.{digits}f}]"


def format_ci(row: Mapping[str, Any], key: str, digits: int = 1, scale: float = 1.0) -> str:
    """:func:`format_interval` of ``row[key]`` and its ``_ci_low`` / ``_ci_high`` columns (a digest
    of an older report may lack one: NaN)."""
    value: float = row.get(key, _NAN)
    low: float = row.get(f"{key}_ci_low", _NAN)
    high: float = row.get(f"{key}_ci_high", _NAN)
    return format_interval(float(value), float(low), float(high), digits, scale)


def format_probability(row: Mapping[str, Any], key: str = "p_improvement") -> str:
    """A probability of improvement ``row[key]`` with its 95% CI, two decimals: ``0.81 [0.62, 0.95]``;
    ``n/a`` when the row has no number there (a digest's value may be absent)."""
    if not _is_number(row.get(key)):
        return "n/a"
    value, low, high = (_number_or_nan(row.get(k)) for k in (key, f"{key}_ci_low", f"{key}_ci_high"))
    return format_interval(value, low, high, 2)


def format_steps(row: Mapping[str, Any], key: str, digits: int = 0) -> str:
    """A steps (or seconds) statistic ``row[key]`` with its CI, ``inf`` (a never-solved seed in the
    middle half) as "not reached"."""
    value, low, high = row.get(key, _NAN), row.get(f"{key}_ci_low", _NAN), row.get(f"{key}_ci_high", _NAN)

    def one(x: float) -> str:
        return "not reached" if x == math.inf else f"{x:,.{digits}f}"

    if not isinstance(value, (int, float)) or math.isnan(value):
        return "n/a"
    if value == low == high == math.inf:
        return "not reached"
    numbers_both = isinstance(low, (int, float)) and isinstance(high, (int, float))
    if not numbers_both or math.isnan(low) or math.isnan(high):
        return one(value)
    return f"{one(value)} [{one(low)}, {one(high)}]"


def format_p_value(x: float) -> str:
    """A p-value with 3 significant digits, ``< 0.001`` below it, ``—`` for NaN (not tested)."""
    if math.isnan(x):
        return "—"
    return "< 0.001" if x < 0.001 else f"{x:.3g}"


def format_amount(x: float, unit: str = "") -> str:
    """Steps (no ``unit``: ``12,345``) or seconds (``unit=" s"``: ``12.3 s``); ``not reached`` for
    +inf, ``n/a`` for NaN or -inf."""
    if not math.isfinite(x):
        return "not reached" if x == math.inf else "n/a"
    return f"{x:,.0f}{unit}" if unit == "" else f"{x:,.1f}{unit}"


def format_worst_seed(x: float, digits: int) -> str:
    """The value by which every seed solved: ``not every seed`` when one never did (infinite)."""
    if math.isinf(x):
        return "not every seed"
    return "n/a" if math.isnan(x) else f"{x:,.{digits}f}"
