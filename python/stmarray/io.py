"""Gwyddion Simple Field (.gsf) files from and to NumPy (thin over ``core/io/gsf.hpp``).

A GSF file holds one float32 field, row by row, first row = first scan line (top), with a text
header: XRes/YRes (pixels), XReal/YReal (physical size of the whole field), XOffset/YOffset
(position of its left/top edge), XYUnits, ZUnits, Title and any further ``Key = Value`` lines.
Gwyddion wants unprefixed base units, so lateral sizes are written in metres; values are
written as given, in ``z_units`` (pass heights in nm as ``height_nm * 1e-9`` with
``z_units="m"``). Writes are atomic (temporary file + rename); float32 data read back
bit-identical.

>>> from stmarray import io
>>> io.write_gsf("h.gsf", height_nm * 1e-9, pixel_nm=0.06, title="topography")
>>> data, meta = io.read_gsf("h.gsf")
>>> meta["pixel_nm"], meta["z_units"]
(0.06, 'm')
"""

from __future__ import annotations

import math
import numbers
import os
import re
from typing import Mapping

import numpy as np

from . import _core

__all__ = ["read_gsf", "write_gsf"]

_NM = 1e-9
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def _as_image(array, what: str) -> np.ndarray:
    a = np.asarray(array)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{what} must hold real numbers, got dtype {a.dtype}")
    if a.ndim != 2:
        raise ValueError(f"{what} must be a 2-D array (rows = scan lines along y, columns = pixels "
                         f"along x); got a {a.ndim}-D array of shape {a.shape}")
    if a.shape[0] < 1 or a.shape[1] < 1:
        raise ValueError(f"{what} is empty (shape {a.shape}); need at least 1x1 pixels")
    if a.dtype.kind == "f" and a.dtype.itemsize > 4:
        finite = a[np.isfinite(a)]
        big = np.abs(finite).max() if finite.size else 0.0
        if big > np.finfo(np.float32).max:
            raise ValueError(f"{what} holds {big:g}, beyond the float32 a GSF file stores "
                             f"(|x| <= {np.finfo(np.float32).max:.4g}); it would be written as inf")
    return np.ascontiguousarray(a, dtype=np.float32)


def write_gsf(
    path: str | os.PathLike,
    array,
    *,
    pixel_nm: float,
    origin_nm: tuple[float, float] = (0.0, 0.0),
    title: str = "",
    z_units: str = "m",
    extra: Mapping[str, object] | None = None,
) -> str:
    """Write a 2-D array as a .gsf file; returns the path.

    Args:
        path: file to write (atomically; an existing file is replaced).
        array: 2-D, rows = scan lines (y), columns = pixels (x); stored as float32 in ``z_units``.
        pixel_nm: square pixel size in nm (XReal = columns * pixel_nm, written in metres).
        origin_nm: (x, y) position of the centre of pixel (0, 0) in nm; the header's XOffset/YOffset
            are the field's edges, half a pixel further out.
        title: the Title line.
        z_units: units of the values ("m" for heights in metres, "A", "" for unitless, ...).
        extra: further header keys (identifiers) and values (one line each, as ``str(value)``).

    Raises:
        ValueError: not a 2-D real array, a non-positive or non-finite pixel size, a key that is not
            an identifier or repeats a standard key, a value (title, units, extra) with a line
            break, or one that starts or ends with a space or tab (GSF readers, Gwyddion's too,
            strip those: ``"  v  "`` would read back as ``"v"``).
        OSError: the file cannot be written.
    """
    data = _as_image(array, "write_gsf: array")
    if isinstance(pixel_nm, (bool, np.bool_)) or not isinstance(pixel_nm, numbers.Real):
        raise ValueError(f"write_gsf: pixel_nm must be a number (nm), got {type(pixel_nm).__name__} {pixel_nm!r}")
    px = float(pixel_nm)
    if not (math.isfinite(px) and px > 0):
        raise ValueError(f"write_gsf: pixel_nm must be a positive, finite size in nm; got {pixel_nm!r}")
    ox, oy = _pair(origin_nm, "write_gsf: origin_nm")
    meta = _core.io.GsfMeta()
    meta.x_real_m = data.shape[1] * px * _NM
    meta.y_real_m = data.shape[0] * px * _NM
    meta.x_offset_m = (ox - 0.5 * px) * _NM
    meta.y_offset_m = (oy - 0.5 * px) * _NM
    meta.xy_units = "m"
    meta.z_units = str(z_units)
    meta.title = str(title)
    pairs = []
    for key, value in (extra or {}).items():
        if not isinstance(key, str) or not _KEY.match(key):
            raise ValueError(f"write_gsf: extra key {key!r} is not an identifier ([A-Za-z_][A-Za-z0-9_]*)")
        pairs.append((key, str(value)))  # str(float) is the shortest exact spelling
    meta.extra = pairs
    path = os.fspath(path)
    _core.io.write_gsf(path, data, meta)
    return path


def read_gsf(path: str | os.PathLike) -> tuple[np.ndarray, dict]:
    """Read a .gsf file: returns ``(array, meta)``.

    ``array`` is float32 of shape (YRes, XRes), in ``meta["z_units"]``. ``meta`` holds the header:
    ``x_real_m``, ``y_real_m``, ``x_offset_m``, ``y_offset_m``, ``xy_units``, ``z_units``,
    ``title``, ``extra`` (dict of the further keys, values as strings) and, when the lateral units
    are metres, ``pixel_nm`` (XReal / XRes) and ``origin_nm`` (centre of pixel (0, 0)).

    Raises:
        FileNotFoundError: no such file.
        ValueError: the file is not a valid GSF file (the message says what is wrong).
    """
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise FileNotFoundError(f"read_gsf: no such file: '{path}'")
    data, m = _core.io.read_gsf(path)
    meta = {
        "x_real_m": m.x_real_m,
        "y_real_m": m.y_real_m,
        "x_offset_m": m.x_offset_m,
        "y_offset_m": m.y_offset_m,
        "xy_units": m.xy_units,
        "z_units": m.z_units,
        "title": m.title,
        "extra": dict(m.extra),
    }
    if m.xy_units == "m":
        px = m.x_real_m / data.shape[1] / _NM
        meta["pixel_nm"] = px
        py = m.y_real_m / data.shape[0] / _NM
        meta["origin_nm"] = (m.x_offset_m / _NM + 0.5 * px, m.y_offset_m / _NM + 0.5 * py)
    return data, meta


def _pair(value, what: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a pair of numbers (x, y) in nm; got {value!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise ValueError(f"{what} must be finite; got ({x}, {y})")
    return x, y
