"""Finite numbers in documented ranges: command options and numeric fields of files.

``number(v, "--gap-mm", ge=0, le=370)`` returns ``float(v)`` or raises one BadInput line such as
``--gap-mm must be a number >= 0 and <= 370, got nan; pass e.g. --gap-mm 2``.
"""

from __future__ import annotations

import math
from typing import Any

from traypack.errors import BadInput


def _range_text(gt: float | None, ge: float | None, lt: float | None, le: float | None) -> str:
    parts = []
    if gt is not None:
        parts.append(f"> {gt:g}")
    if ge is not None:
        parts.append(f">= {ge:g}")
    if lt is not None:
        parts.append(f"< {lt:g}")
    if le is not None:
        parts.append(f"<= {le:g}")
    return " and ".join(parts)


def to_float(value: Any) -> float | None:
    """``value`` as a float, or None when it is not a number (bools, strings, None, lists are not numbers)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        return None
    try:
        return float(value)
    except OverflowError:  # an int too large for a float
        return math.inf if value > 0 else -math.inf


def in_range(v: float, gt: float | None = None, ge: float | None = None, lt: float | None = None,
             le: float | None = None) -> bool:
    """True when ``v`` is finite and within every bound given."""
    return (math.isfinite(v) and (gt is None or v > gt) and (ge is None or v >= ge) and (lt is None or v < lt)
            and (le is None or v <= le))


def number(value: Any, name: str, *, gt: float | None = None, ge: float | None = None, lt: float | None = None,
           le: float | None = None, fix: str | None = None, allow_inf: bool = False) -> float:
    """``value`` as a finite float within the bounds (``allow_inf``: +inf passes the upper bound too).

    ``name`` is what the user wrote (``--gap-mm``, ``plan.json: tray.length_mm``); ``fix`` the way out (default:
    "pass a number <range>")."""
    v = to_float(value)
    ok = v is not None and (in_range(v, gt, ge, lt, le) or (allow_inf and v == math.inf))
    if not ok:
        rng = _range_text(gt, ge, lt, le)
        want = "a finite number" + (f" {rng}" if rng else "") if not allow_inf else "a number" + (f" {rng}" if rng else "") + " or inf"
        raise BadInput(f"{name} must be {want}, got {value!r}", fix or f"pass {name} as {want}")
    return float(v)  # type: ignore[arg-type]


def integer(value: Any, name: str, *, ge: int | None = None, le: int | None = None, fix: str | None = None) -> int:
    """``value`` as an int within the bounds (bools and floats with a fraction are refused)."""
    ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok and isinstance(value, float) and value.is_integer():
        value, ok = int(value), True
    if not ok or (ge is not None and value < ge) or (le is not None and value > le):
        rng = _range_text(None, ge, None, le)
        raise BadInput(f"{name} must be a whole number{' ' + rng if rng else ''}, got {value!r}",
                       fix or f"pass {name} as a whole number{' ' + rng if rng else ''}")
    return int(value)


def all_finite(doc: Any, what: str, path: str = "") -> None:
    """Refuse a parsed JSON/YAML document holding a non-finite float (NaN, inf) anywhere; names the first one."""
    stack: list[tuple[str, Any]] = [(path, doc)]
    while stack:
        where, v = stack.pop()
        if isinstance(v, float) and not math.isfinite(v):
            raise BadInput(f"{what}: {where or 'the document'} is {v!r}, not a finite number",
                           "write finite numbers only")
        if isinstance(v, dict):
            stack.extend((f"{where}.{k}" if where else str(k), x) for k, x in v.items())
        elif isinstance(v, list):
            stack.extend((f"{where}[{i}]", x) for i, x in enumerate(v))
