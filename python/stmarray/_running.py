"""Running an array: durations in whole recorded blocks, the run loop (in pieces, with progress
and Ctrl-C), line scans along the way."""

from __future__ import annotations

import math
import warnings

import numpy as np

from ._args import (
    _INT64_MAX,
    _PIECE_BYTES,
    _divisor_at_most,
    _fmt_bytes,
    _fmt_s,
    _int,
    _line_args,
    _physical_memory_bytes,
    _point,
    _positive,
    _progress,
    _real,
)
from .progress import ProgressBar
from .records import Record

# A scan's lateral speed at most (core/scan ScanJobSpec).
_MAX_SCAN_SPEED_NM_PER_S = 1e5


class ArrayRunning:
    """run() of :class:`stmarray.Array`, and the run machinery its procedures and scans share."""

    def run(
        self,
        seconds: float,
        *,
        record_rate_hz: float | None = None,
        decimation: int | None = None,
        progress: bool | None = None,
        line_length_nm: float | None = None,
        line_speed_nm_per_s: float | None = None,
        line_origin_nm: tuple[float, float] | None = None,
    ) -> Record:
        """Advance every tip by ``seconds``; returns a :class:`Record` of block means.

        Each record sample is the mean of a block of ``decimation`` engine samples (default 100:
        1 kHz at 100 kHz), or of ``sample_rate_hz / record_rate_hz`` rounded to a whole number
        (give one of the two, not both). ``seconds`` must be a whole number of blocks, so every
        simulated sample is in the record and consecutive records join without gaps; any other
        duration raises ValueError (before anything runs) naming the nearest durations and the
        decimation that would work. So does a run whose record would not fit in memory.

        With ``line_length_nm`` and ``line_speed_nm_per_s`` every tip scans that line back and
        forth along x (trace and retrace) from ``line_origin_nm`` (x, y in nm; default (0, 0))
        while the loops run.
        """
        d = self._decimation(record_rate_hz, decimation)
        progress = _progress(progress)
        line = _line_args(line_length_nm, line_speed_nm_per_s)
        if line is not None:
            x0, y0 = _point("line_origin_nm", (0.0, 0.0) if line_origin_nm is None else line_origin_nm)
            self._check_line(line[0], line[1], x0, y0)
            line = line + (x0, y0)
        elif line_origin_nm is not None:
            raise ValueError("line_origin_nm applies to a line scan: give line_length_nm and "
                             "line_speed_nm_per_s too")
        samples = self._samples(seconds, d)
        return self._run(samples, decimation=d, progress=progress, label="run", line_scan=line)

    def _record_bytes_per_block(self, truth: bool) -> int:
        # TraceRecorder: time_s, 7 float64 channels and 2 uint8 per tip, 2 more float64 with truth.
        return 8 + self.n_tips * (7 * 8 + 2 + (2 * 8 if truth else 0))

    def _samples(self, seconds, decimation: int, *, name: str = "seconds", whole_blocks: bool = True,
                 truth: bool = True, check_memory: bool = True) -> int:
        """Engine samples for a run of ``seconds`` that records every ``decimation`` samples.

        The engine records whole blocks only. ``whole_blocks`` (a run): refuse a duration that is
        not a whole number of blocks, naming the durations and decimation that would work.
        Otherwise (a procedure's timeout, an upper bound) round it up to whole blocks.
        ``check_memory``: refuse a run whose record would not fit in memory. Nothing runs here.
        """
        s = _real(name, seconds, finite=False)
        if not (s >= 0 and math.isfinite(s)):
            raise ValueError(f"{name} must be finite and >= 0, got {seconds!r}")
        fs = self.sample_rate_hz
        exact = s * fs
        if exact > _INT64_MAX:
            raise ValueError(f"{name}={seconds!r} is {exact:.3g} samples at {fs:g} Hz, more than a run "
                             "can count (2**63 - 1): run in shorter pieces")
        # A float32 (or other narrow) duration counts as the whole number of samples it rounds to
        # at its own precision: np.float32(0.01) is 0.0099999998 s.
        eps = float(np.finfo(seconds.dtype).eps) if isinstance(seconds, np.floating) else 2.2e-16
        tol = 1e-6 + max(1e-12, 4 * eps) * exact
        d = int(decimation)
        if whole_blocks:
            n = round(exact)
            integral = abs(exact - n) <= tol
            if not integral or n % d:
                raise ValueError(self._partial_block_message(name, seconds, exact, n if integral else None, d))
        else:
            n = max(0, math.ceil(exact - tol))
            n = -(-n // d) * d
            if n > _INT64_MAX:
                raise ValueError(f"{name}={seconds!r} rounded up to whole recorded blocks of {d} samples is "
                                 "more samples than a run can count (2**63 - 1)")
        blocks = n // d
        need, have = blocks * self._record_bytes_per_block(truth), _physical_memory_bytes()
        if check_memory and need > have:
            raise ValueError(
                f"{name}={seconds!r} would record {blocks} blocks x {self.n_tips} tips: the record needs "
                f"about {_fmt_bytes(need)}, more than this machine's {_fmt_bytes(have)} of memory. Run in "
                "shorter pieces (Record.concat joins them) or record less often (a larger decimation "
                "or a lower record_rate_hz)")
        return n

    def _partial_block_message(self, name: str, seconds, exact: float, n: int | None, d: int) -> str:
        fs = self.sample_rate_hz
        lo = math.floor(exact / d + 1e-9)
        options = []
        for b in (lo, lo + 1):
            if b > 0:
                options.append(f"{_fmt_s(b * d / fs)} ({b} block{'s' if b != 1 else ''})")
        block = f"{d} sample{'s' if d != 1 else ''} ({_fmt_s(d / fs)}, decimation={d})"
        if n is None:
            msg = (f"{name}={seconds!r} is {exact:.6g} samples at {fs:g} Hz: a run is a whole number of "
                   f"samples, and of recorded blocks of {block}. Run for {' or '.join(options)}")
        else:
            msg = (f"{name}={seconds!r} is {n} samples at {fs:g} Hz, not a whole number of recorded blocks "
                   f"of {block}: the partial block would be dropped from the record. Run for "
                   f"{' or '.join(options)}")
        if n is not None and n > 0:
            c = _divisor_at_most(n, d)
            msg += (f", or record every {c} samples (decimation={c}, {fs / c:.6g} Hz) to run "
                    f"{_fmt_s(n / fs)} exactly")
        return msg + "."

    def _run(self, samples: int, *, decimation: int, progress, label: str, until_idle: bool = False,
             truth: bool = True, line_scan=None, keep: bool = True) -> Record | None:
        """Run ``samples`` (from :meth:`_samples`: whole blocks of ``decimation``).

        A procedure (``until_idle``, no line scan) runs in pieces of whole blocks whose records
        hold at most ~64 MB, and stops after the first piece that ends with no tip busy (the
        engine checks at every block, so the result is the same as one run); its records are
        joined (``keep``) or dropped (returns None), so a long timeout needs no record memory.
        """
        bar = ProgressBar(label, enabled=progress)
        piece = samples
        if until_idle and line_scan is None:
            piece = max(1, _PIECE_BYTES // self._record_bytes_per_block(truth)) * decimation
        rec = None
        done = 0
        try:
            while True:
                n = min(piece, samples - done)
                if n == samples:
                    cb = bar
                else:
                    def cb(f, base=done, n=n):
                        bar((base + f * n) / samples)
                d = self.engine.run(n, decimation=decimation, progress=cb, truth=truth,
                                    until_idle=until_idle, line_scan=line_scan)
                done += int(d["samples"])
                if keep:
                    part = Record._from_core(d, decimation)
                    if truth and part.gap_nm is None and part.time_s.size == 0 and self.surface is not None:
                        # No block recorded, so no truth came back: empty, like the other channels,
                        # so that concat keeps the truth of what follows.
                        part.gap_nm = np.zeros((self.n_tips, 0))
                        part.height_nm = np.zeros((self.n_tips, 0))
                    rec = part if rec is None else rec.concat(part)
                if n == 0 or done >= samples or d["idle"] or d["cancelled"]:
                    break
        except KeyboardInterrupt:
            self.withdraw()
            n = max(1, int(0.005 * self.sample_rate_hz))
            self.engine.run(n, decimation=n)  # let the tips retract; nothing here is kept
            raise
        finally:
            bar.close()
        return rec

    def _check_line(self, length_nm: float, speed_nm_per_s: float, x0: float, y0: float) -> None:
        """A line scan for run(): within every tip's scanner field, as scan() keeps its tiles
        (x and y from 0 to field_nm), and no faster than a scan may go."""
        if speed_nm_per_s > _MAX_SCAN_SPEED_NM_PER_S:
            raise ValueError(f"line_speed_nm_per_s must be at most {_MAX_SCAN_SPEED_NM_PER_S:g} nm/s (as for "
                             f"scan), got {speed_nm_per_s!r}")
        geometry = getattr(self, "geometry", None)
        field = getattr(geometry, "field_nm", None)
        if field is None:
            return
        tol = 1e-12 * field
        if not (-tol <= x0 and x0 + length_nm <= field + tol and -tol <= y0 <= field + tol):
            raise ValueError(f"the line from ({x0:g}, {y0:g}) nm, {length_nm:g} nm along x, leaves the "
                             f"scanner field: each tip reaches x and y in [0, {field:g}] nm")

    def _decimation(self, record_rate_hz: float | None, decimation: int | None) -> int:
        if decimation is not None and record_rate_hz is not None:
            raise ValueError(f"give record_rate_hz or decimation, not both (got record_rate_hz={record_rate_hz!r}, "
                             f"decimation={decimation!r}; decimation = sample_rate_hz / record_rate_hz)")
        if decimation is not None:
            return _int("decimation", decimation, lo=1, hi=_INT64_MAX)
        if record_rate_hz is not None:
            r = _positive("record_rate_hz", record_rate_hz)
            fs = self.sample_rate_hz
            if r > fs:
                raise ValueError(f"record_rate_hz={record_rate_hz!r} is above the sample rate ({fs:g} Hz): "
                                 "a record sample is the mean of at least one engine sample")
            d = round(fs / r)
            if d > _INT64_MAX:
                raise ValueError(f"record_rate_hz={record_rate_hz!r} is too low (decimation {d} > 2**63 - 1)")
            d = max(1, d)
            if abs(fs / d - r) > 0.01 * r:
                warnings.warn(f"record_rate_hz={record_rate_hz!r} records at {fs / d:g} Hz (every {d} samples at "
                              f"{fs:g} Hz): a record sample is the mean of a whole number of samples",
                              stacklevel=3)
            return d
        return 100
