"""Offline DSP: the same lock-in and notch arithmetic the engine runs, over NumPy blocks."""

from __future__ import annotations

from typing import NamedTuple, Sequence

import numpy as np

from . import _core
from ._args import _INT32_MAX, _int


class LockInResult(NamedTuple):
    """Outputs of :meth:`LockIn.process`, one value per input sample."""

    x: np.ndarray
    y: np.ndarray
    amplitude: np.ndarray
    phase_rad: np.ndarray


class LockIn:
    """Digital lock-in: AC-coupling high-pass, I/Q mixing, low-pass cascade (order 1-8).

    For an input ``a*sin(2*pi*f*t + theta)`` it settles to ``amplitude = a`` and
    ``phase_rad = theta``.
    """

    def __init__(
        self,
        sample_rate_hz: float = 100e3,
        frequency_hz: float = 2e3,
        lpf_cutoff_hz: float = 300.0,
        lpf_order: int = 8,
        hpf_cutoff_hz: float = 20.0,
        *,
        lpf_kind: str = "butterworth",
    ) -> None:
        self._impl = _core.LockIn(
            sample_rate_hz=float(sample_rate_hz),
            frequency_hz=float(frequency_hz),
            lpf_cutoff_hz=float(lpf_cutoff_hz),
            lpf_order=_int("lpf_order", lpf_order, lo=0, hi=_INT32_MAX),
            hpf_cutoff_hz=float(hpf_cutoff_hz),
            lpf_kind=lpf_kind,
        )

    def process(self, x) -> LockInResult:
        """Run a block of samples (state carries over between calls)."""
        arr = np.ascontiguousarray(x, dtype=np.float64)
        if arr.ndim != 1:
            raise ValueError(f"LockIn.process expects a 1-D array, got shape {arr.shape}")
        return LockInResult(*self._impl.process(arr))

    def reset(self) -> None:
        self._impl.reset()

    sample_rate_hz = property(lambda self: self._impl.sample_rate_hz)
    frequency_hz = property(lambda self: self._impl.frequency_hz)
    lpf_cutoff_hz = property(lambda self: self._impl.lpf_cutoff_hz)
    lpf_order = property(lambda self: self._impl.lpf_order)

    def __repr__(self) -> str:
        return (
            f"LockIn(sample_rate_hz={self.sample_rate_hz:g}, frequency_hz={self.frequency_hz:g}, "
            f"lpf_cutoff_hz={self.lpf_cutoff_hz:g}, lpf_order={self.lpf_order})"
        )


class NotchBank:
    """Notches at every given tone and its harmonics (default 5), on one current channel."""

    def __init__(
        self,
        sample_rate_hz: float = 100e3,
        frequencies_hz: Sequence[float] | float = (2e3,),
        harmonics: int = 5,
        bandwidth_hz: float = 100.0,
        depth_db: float = 60.0,
    ) -> None:
        if np.ndim(frequencies_hz) == 0:  # a number, or a 0-d array
            frequencies_hz = [float(frequencies_hz)]
        self._impl = _core.NotchBank(
            float(sample_rate_hz), [float(f) for f in frequencies_hz],
            _int("harmonics", harmonics, lo=0, hi=_INT32_MAX),
            float(bandwidth_hz), float(depth_db)
        )

    def process(self, x) -> np.ndarray:
        arr = np.ascontiguousarray(x, dtype=np.float64)
        if arr.ndim != 1:
            raise ValueError(f"NotchBank.process expects a 1-D array, got shape {arr.shape}")
        return self._impl.process(arr)

    def response(self, frequency_hz: float) -> complex:
        """Complex gain at ``frequency_hz``."""
        return self._impl.response(float(frequency_hz))

    def reset(self) -> None:
        self._impl.reset()

    frequencies_hz = property(lambda self: list(self._impl.frequencies_hz))

    def __repr__(self) -> str:
        return (
            f"NotchBank(frequencies_hz={self.frequencies_hz}, harmonics={self._impl.harmonics}, "
            f"bandwidth_hz={self._impl.bandwidth_hz:g}, depth_db={self._impl.depth_db:g})"
        )
