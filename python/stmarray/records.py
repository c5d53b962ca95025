"""What the array's calls return: the time series of a run and the reports of its procedures."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from . import _core

_RECORD_FIELDS = (
    "topography_nm",
    "current_A",
    "didz_raw_A",
    "didz_A_per_m",
    "barrier_eV",
    "u_V",
    "error",
    "mode",
    "status",
    "gap_nm",
    "height_nm",
)


@dataclass
class Record:
    """Time series of one run: ``time_s`` has shape (samples,), every channel (n_tips, samples).

    Each sample is the mean over ``decimation`` engine samples (mode and status: the value at the
    end of the block); :meth:`Array.run` only runs whole blocks, so no sample is left out.
    ``gap_nm`` and ``height_nm`` are simulation truth (None on hardware).

    ``current_A`` is the tip's channel current (notch-filtered, A): on a shared channel every
    tip on it shows the same value, the sum of all their currents, since only the tones separate
    the tips (their di/dz is per tip).

    ``barrier_eV`` is the apparent barrier height from the ratio of the tip's first-harmonic
    (lock-in) current to its DC current. It is NaN for every tip on a shared channel (a channel
    carrying more than one tip): the DC current there is the sum of all its tips' currents, so no
    single tip's ratio can be formed. It is also NaN without a modulation amplitude or DC current,
    and for a block that ends with the tip's modulation off (withdrawn, constant current, held
    without modulation), when the lock-in reads only noise.
    """

    time_s: np.ndarray
    topography_nm: np.ndarray
    current_A: np.ndarray
    didz_raw_A: np.ndarray
    didz_A_per_m: np.ndarray
    barrier_eV: np.ndarray
    u_V: np.ndarray
    error: np.ndarray
    mode: np.ndarray
    status: np.ndarray
    gap_nm: np.ndarray | None = None
    height_nm: np.ndarray | None = None
    decimation: int = 1
    cancelled: bool = False

    @property
    def n_tips(self) -> int:
        return int(self.topography_nm.shape[0])

    @property
    def ln_didz(self) -> np.ndarray:
        """Natural log of the raw lock-in amplitude (the quantity the di/dz loop holds)."""
        with np.errstate(divide="ignore"):
            return np.log(self.didz_raw_A)

    def mode_names(self, tip: int = 0) -> list[str]:
        return [_core.ZMode(int(v)).name for v in self.mode[tip]]

    def concat(self, other: "Record") -> "Record":
        """Join two consecutive records of the same tips along time: ``other`` must start after
        this one ends and carry the same fields (a record with the simulation's truth, e.g.
        ``gap_nm``, joins only another with it). Records of different decimations join too
        (``time_s`` stays exact); ``decimation`` is then the first's."""
        if not isinstance(other, Record):
            raise TypeError(f"concat joins another Record, got {type(other).__name__} {other!r}")
        if other.n_tips != self.n_tips:
            raise ValueError(f"cannot join records of {self.n_tips} and {other.n_tips} tips")
        if len(self.time_s) and len(other.time_s) and not other.time_s[0] > self.time_s[-1]:
            raise ValueError(f"records join in time order: the other starts at {other.time_s[0]:.9g} s, "
                             f"not after this one's last block at {self.time_s[-1]:.9g} s")
        kw = {}
        for name in _RECORD_FIELDS:
            a, b = getattr(self, name), getattr(other, name)
            if (a is None) != (b is None):
                raise ValueError(f"cannot join a record with {name} and one without it")
            kw[name] = None if a is None else np.concatenate([a, b], axis=1)
        return Record(time_s=np.concatenate([self.time_s, other.time_s]), decimation=self.decimation,
                      cancelled=self.cancelled or other.cancelled, **kw)

    def save_npz(self, path: str | os.PathLike) -> str:
        """Write ``time_s``, ``decimation``, ``cancelled`` and every channel there is to a
        compressed .npz file; returns the path written (NumPy adds ".npz" to a name without it).

        Raises ValueError for a directory: NumPy would write ``<directory>.npz`` beside it.
        """
        path = os.fspath(path)
        if os.path.isdir(path) or not os.path.basename(path):
            raise ValueError(f"save_npz: {path!r} is a directory; give a file name "
                             f"(e.g. {os.path.join(path, 'record.npz')!r})")
        if not path.endswith(".npz"):
            path += ".npz"
        arrays = {n: getattr(self, n) for n in _RECORD_FIELDS if getattr(self, n) is not None}
        np.savez_compressed(path, time_s=self.time_s, decimation=np.int64(self.decimation),
                            cancelled=np.bool_(self.cancelled), **arrays)
        return path

    @classmethod
    def _from_core(cls, d: dict, decimation: int) -> "Record":
        kw = {}
        for name in _RECORD_FIELDS:
            v = d.get(name)
            kw[name] = None if v is None else np.asarray(v).T  # (blocks, tips) -> (tips, blocks)
        return cls(time_s=np.asarray(d["time_s"]), decimation=decimation,
                   cancelled=bool(d["cancelled"]), **kw)

    def __repr__(self) -> str:
        span = (self.time_s[0], self.time_s[-1]) if len(self.time_s) else (0.0, 0.0)
        return (f"Record(n_tips={self.n_tips}, samples={len(self.time_s)}, "
                f"t={span[0]:.4f}..{span[1]:.4f} s, decimation={self.decimation})")


@dataclass
class ApproachReport:
    """Outcome of :meth:`Array.approach` per tip. ``engaged``: in a loop (constant current or
    di/dz), tracking (not on a limit of its output), and within ln 2 of its set-point 50 ms
    after engaging."""

    tips: list[int]
    engaged: list[bool]
    mode: list[str]
    status: list[str]
    coarse_steps: list[int]
    detected_at_s: list[float]
    duration_s: float
    # Per tip: still approaching when timeout_s ran out (such tips are withdrawn).
    timed_out: list[bool] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(self.engaged)

    def __repr__(self) -> str:
        n_ok = sum(self.engaged)
        late = f", {sum(self.timed_out)} timed out (withdrawn)" if any(self.timed_out) else ""
        return (f"ApproachReport({n_ok}/{len(self.tips)} tips engaged{late}, "
                f"coarse steps {self.coarse_steps}, {self.duration_s:.3f} s simulated)")


@dataclass
class SwitchOverReport:
    """Outcome of :meth:`Array.switch_to_didz`: the di/dz set-points taken (raw lock-in, A).

    A tip that did not switch has ``switched`` False and a NaN set-point (no value was measured).
    """

    tips: list[int]
    didz_setpoint_A: list[float]
    switched: list[bool]
    duration_s: float
    record: Record | None = field(default=None, repr=False)
    # Per tip: still switching over when timeout_s ran out (such tips are back in constant
    # current, or withdrawn where constant current is not possible).
    timed_out: list[bool] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(self.switched)

    def __repr__(self) -> str:
        sp = ", ".join(f"{v * 1e9:.4f}" for v in self.didz_setpoint_A)
        return (f"SwitchOverReport({sum(self.switched)}/{len(self.tips)} switched, set-points "
                f"[{sp}] nA, {self.duration_s:.3f} s)")
