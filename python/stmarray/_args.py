"""Argument checks and message formatting shared by the Python API (no coercion: a wrong type or
value is refused with the parameter's name)."""

from __future__ import annotations

import math
import numbers
import os
from collections.abc import Iterable

import numpy as np

# Integer parameters take ints (numpy integers too) or floats with no fractional part; bools,
# strings and fractional floats are refused. Real parameters take ints or floats (not bools or
# strings). Flags take True/False (numpy bools too). Every error names the parameter.

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_INT64_MAX = 2**63 - 1
_UINT64_MAX = 2**64 - 1


def _int(name: str, value, *, lo: int | None = None, hi: int | None = None) -> int:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be an integer, got the bool {value!r}")
    if isinstance(value, numbers.Integral):
        v = int(value)
    elif isinstance(value, numbers.Real):
        f = float(value)
        if not (math.isfinite(f) and f.is_integer()):
            raise ValueError(f"{name} must be a whole number, got {value!r}")
        v = int(f)
    else:
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if (lo is not None and v < lo) or (hi is not None and v > hi):
        if hi is None:
            raise ValueError(f"{name} must be >= {lo}, got {v}")
        if lo is None:
            raise ValueError(f"{name} must be <= {hi}, got {v}")
        raise ValueError(f"{name} must be in [{lo}, {hi}], got {v}")
    return v


def _real(name: str, value, *, finite: bool = True) -> float:
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be a number, got {type(value).__name__} {value!r}")
    v = float(value)
    if finite and not math.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def _number_or_pair(name: str, value) -> tuple[float, float]:
    """One number for both axes (a 0-d array too), or (x, y); no bools or strings, ranges to
    the caller."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value.item()
    if isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_)):
        v = _real(name, value, finite=False)
        return (v, v)
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise TypeError(f"{name} must be a number or (x, y), got {type(value).__name__} {value!r}")
    items = list(value)
    if len(items) != 2:
        raise ValueError(f"{name} must be a number or (x, y), got {len(items)} values")
    return (_real(name, items[0], finite=False), _real(name, items[1], finite=False))


def _positive(name: str, value) -> float:
    v = _real(name, value, finite=False)
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def _flag(name: str, value) -> bool:
    if not isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be True or False, got {type(value).__name__} {value!r}")
    return bool(value)


def _progress(value) -> bool | None:
    """``progress``: None (a bar when stderr is a terminal), True or False."""
    return None if value is None else _flag("progress", value)


def _point(name: str, value) -> tuple[float, float]:
    """Two finite numbers (x, y)."""
    if isinstance(value, (str, bytes)) or not isinstance(value, Iterable):
        raise TypeError(f"{name} must be two numbers (x_nm, y_nm), got {value!r}")
    v = list(value)
    if len(v) != 2:
        raise ValueError(f"{name} must be two numbers (x_nm, y_nm), got {len(v)}: {value!r}")
    return (_real(f"{name}[0]", v[0]), _real(f"{name}[1]", v[1]))


def _line_args(line_length_nm, line_speed_nm_per_s) -> tuple[float, float] | None:
    """A line scan's (length_nm >= 0, speed_nm_per_s > 0), both or neither; None for neither."""
    if line_length_nm is None and line_speed_nm_per_s is None:
        return None
    if line_length_nm is None or line_speed_nm_per_s is None:
        raise ValueError("give both line_length_nm and line_speed_nm_per_s for a line scan")
    length = _real("line_length_nm", line_length_nm)
    if length < 0:
        raise ValueError(f"line_length_nm must be >= 0, got {line_length_nm!r}")
    return (length, _positive("line_speed_nm_per_s", line_speed_nm_per_s))


def _fmt_s(seconds: float) -> str:
    return f"{seconds:.9g} s"


def _fmt_bytes(n: float) -> str:
    for unit in ("B", "kB", "MB", "GB", "TB", "PB"):
        if n < 1000 or unit == "PB":
            return f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} PB"  # pragma: no cover


def _physical_memory_bytes() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # not POSIX: assume a large workstation
        return 64 * 2**30


_PIECE_BYTES = 64 * 2**20  # record memory per piece of a procedure's run (Array._run)


def _divisor_at_most(n: int, d: int) -> int:
    """The largest divisor of n (>= 1) that is <= d (a gcd with d when d is very large)."""
    if n <= d:
        return n
    if d <= 1_000_000:
        for c in range(d, 0, -1):
            if n % c == 0:
                return c
    return math.gcd(n, d)


def _modulation(modulation_V, modulation_nm) -> tuple[float | None, float | None]:
    """``modulation_V`` / ``modulation_nm``: one or neither; the one given, validated."""
    if modulation_V is not None and modulation_nm is not None:
        raise ValueError("give modulation_V or modulation_nm, not both (one sets the other)")
    if modulation_V is not None:
        return _real("modulation_V", modulation_V), None
    if modulation_nm is not None:
        nm = _real("modulation_nm", modulation_nm)
        if not nm > 0:
            raise ValueError(f"modulation_nm must be > 0, got {modulation_nm!r} "
                             "(modulation_V=0 switches the modulation off)")
        return None, nm
    return None, None
