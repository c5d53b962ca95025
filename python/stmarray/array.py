"""The array of tips: build a simulated one, approach, switch to di/dz, run, record."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Iterable, Sequence

import numpy as np

from . import _core
from .progress import ProgressBar
from . import scan as _scan
from .surfaces import Surface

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
    end of the block). ``gap_nm`` and ``height_nm`` are simulation truth (None on hardware).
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
        """Join two consecutive records along time."""
        kw = {}
        for name in _RECORD_FIELDS:
            a, b = getattr(self, name), getattr(other, name)
            kw[name] = None if a is None or b is None else np.concatenate([a, b], axis=1)
        return Record(time_s=np.concatenate([self.time_s, other.time_s]), decimation=self.decimation,
                      cancelled=self.cancelled or other.cancelled, **kw)

    def save_npz(self, path: str) -> None:
        arrays = {n: getattr(self, n) for n in _RECORD_FIELDS if getattr(self, n) is not None}
        np.savez_compressed(path, time_s=self.time_s, **arrays)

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
    """Outcome of :meth:`Array.approach` per tip."""

    tips: list[int]
    engaged: list[bool]
    mode: list[str]
    status: list[str]
    coarse_steps: list[int]
    detected_at_s: list[float]
    duration_s: float

    @property
    def ok(self) -> bool:
        return all(self.engaged)

    def __repr__(self) -> str:
        n_ok = sum(self.engaged)
        return (f"ApproachReport({n_ok}/{len(self.tips)} tips engaged, "
                f"coarse steps {self.coarse_steps}, {self.duration_s:.3f} s simulated)")


@dataclass
class SwitchOverReport:
    """Outcome of :meth:`Array.switch_to_didz`: the di/dz set-points taken (raw lock-in, A)."""

    tips: list[int]
    didz_setpoint_A: list[float]
    switched: list[bool]
    duration_s: float
    record: Record | None = field(default=None, repr=False)

    def __repr__(self) -> str:
        sp = ", ".join(f"{v * 1e9:.4f}" for v in self.didz_setpoint_A)
        return (f"SwitchOverReport({sum(self.switched)}/{len(self.tips)} switched, set-points "
                f"[{sp}] nA, {self.duration_s:.3f} s)")


class TipView:
    """Per-tip access: ``array.tips[k]``."""

    def __init__(self, array: "Array", index: int) -> None:
        self._array = array
        self._k = index

    @property
    def index(self) -> int:
        return self._k

    @property
    def mode(self) -> str:
        return self._array.engine.mode(self._k).name

    @property
    def status(self) -> str:
        return self._array.engine.status(self._k).name

    @property
    def last_event(self) -> str:
        return self._array.engine.last_event(self._k).name

    @property
    def setpoint_A(self) -> float:
        """Constant-current set-point (A)."""
        return self._array.engine.cc_setpoint_A(self._k)

    @setpoint_A.setter
    def setpoint_A(self, value: float) -> None:
        self._array.engine.set_cc_setpoint_A(self._k, float(value))

    @property
    def didz_setpoint_A(self) -> float:
        """di/dz set-point as raw lock-in amplitude (A)."""
        return self._array.engine.didz_setpoint_A(self._k)

    @didz_setpoint_A.setter
    def didz_setpoint_A(self, value: float) -> None:
        self._array.engine.set_didz_setpoint_A(self._k, float(value))

    @property
    def gains(self):
        return self._array.engine.gains(self._k)

    @gains.setter
    def gains(self, value) -> None:
        self._array.engine.set_gains(self._k, value)

    def set_gains(self, *, cc_ki_V_per_s: float | None = None, didz_ki_V_per_s: float | None = None,
                  omega_c_rad_s: float | None = None) -> None:
        g = self.gains
        if cc_ki_V_per_s is not None:
            g.cc_ki_V_per_s = float(cc_ki_V_per_s)
        if didz_ki_V_per_s is not None:
            g.didz_ki_V_per_s = float(didz_ki_V_per_s)
        if omega_c_rad_s is not None:
            g.omega_c_rad_s = float(omega_c_rad_s)
        self.gains = g

    @property
    def frequency_hz(self) -> float:
        return self._array.engine.modulation_frequency_hz(self._k)

    @frequency_hz.setter
    def frequency_hz(self, value: float) -> None:
        self._array.engine.set_modulation(self._k, float(value))

    @property
    def modulation_V(self) -> float:
        return self._array.engine.modulation_amplitude_V(self._k)

    @property
    def modulation_nm(self) -> float:
        """Modulation amplitude at the tip (nm), from the bank's calibration."""
        return self._array.engine.tip_modulation_nm(self._k)

    @property
    def channel(self) -> int:
        return self._array.bank.topology.channel_of_tip[self._k]

    def withdraw(self) -> None:
        self._array.engine.withdraw(self._k)

    def hold(self) -> None:
        self._array.engine.hold(self._k)

    def __repr__(self) -> str:
        return (f"Tip({self._k}: mode={self.mode}, status={self.status}, "
                f"f={self.frequency_hz:.1f} Hz, channel={self.channel})")


class _TipList(Sequence):
    def __init__(self, array: "Array") -> None:
        self._array = array

    def __len__(self) -> int:
        return self._array.n_tips

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [TipView(self._array, i) for i in range(*k.indices(len(self)))]
        k = int(k)
        if k < 0:
            k += len(self)
        if not 0 <= k < len(self):
            raise IndexError(f"tip index {k} out of range for an array of {len(self)} tips")
        return TipView(self._array, k)


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (v > 0 and math.isfinite(v)):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


class Array:
    """An array of tips driven by one sample-synchronous engine.

    Build one with :meth:`Array.simulated`. Every long call releases the GIL, shows a progress
    bar on a terminal, and on Ctrl-C withdraws every tip before raising KeyboardInterrupt.
    """

    def __init__(self, engine, bank, surface=None) -> None:
        self.engine = engine
        self.bank = bank
        self.surface = surface
        self.tips = _TipList(self)
        self.frequency_plan = None

    # ------------------------------------------------------------------ construction
    @classmethod
    def simulated(
        cls,
        n_tips: int = 1,
        *,
        actuator: str = "piezotube",
        channels: str = "dedicated",
        tips_per_channel: int = 1,
        seed: int = 0,
        surface=None,
        sample_rate_hz: float = 100e3,
        bias_V: float = -2.5,
        initial_gap_nm: float = 600.0,
        noise: bool = True,
        quantization: bool = True,
        modulation_V: float = 0.8e-3,
        frequency_hz: float = 2e3,
        lpf_cutoff_hz: float = 300.0,
        lpf_order: int = 8,
        hpf_cutoff_hz: float = 20.0,
        pitch_nm: float = 0.0,
        first_tip_id: int = 0,
        mechanical_coupling: float = 0.0,
        self_capacitance_F: float = 0.0,
        neighbour_capacitance_F: float = 0.0,
        preamp_gain_V_per_A: float | None = None,
        cc_crossover_hz: float | None = None,
        didz_crossover_hz: float | None = None,
        threads: int = 1,
        min_tips_per_thread: int | None = None,
        min_tips_per_thread_sample_by_sample: int | None = None,
        grid_cols: int | None = None,
        field_nm: float | None = None,
        calibration_errors: bool | dict = False,
        calibration_seed: int | None = None,
    ) -> "Array":
        """A simulated array with the paper's defaults (PHYSICS.md).

        actuator: "piezotube" (4 kHz, Q 15) or "mems" (25 kHz, Q 100, electrostatic).
        channels: "dedicated" (one preamp per tip) or "shared" (tips_per_channel tips per preamp).
        preamp_gain_V_per_A: default 1 V/nA [paper]; on a shared channel of more than 8 tips the
        default is scaled down (4 V / (k x 1 nA)) so k tips at ~0.5 nA stay well inside the ADC.
        Chip geometry (see :func:`stmarray.scan.chip_geometry`): tips on a grid of ``grid_cols``
        columns ``pitch_nm`` apart, each scanner reaching ``field_nm``; ``calibration_errors``
        (True or a dict of spreads) seeds per-tip scale, rotation, offset, drift and creep from
        ``calibration_seed`` (default ``seed``), kept as ground truth in ``array.geometry``.
        threads: up to this many threads step the array, each owning whole channels, but only
        while each gets at least ``min_tips_per_thread`` tips (default 64: below that the
        hand-off costs more than the second core gives). With neighbour crosstalk, which
        steps every tip one sample at a time, or when recording every < 16 samples, the
        threshold is ``EngineConfig.min_tips_per_thread_sample_by_sample`` (512) instead;
        ``min_tips_per_thread_sample_by_sample=`` sets it. Results do not depend on either.
        """
        n_tips = int(n_tips)
        if n_tips < 1:
            raise ValueError(f"n_tips must be >= 1, got {n_tips}")
        cfg = _core.SimulatedTipBankConfig()
        cfg.n_tips = n_tips
        cfg.sample_rate_hz = _positive("sample_rate_hz", sample_rate_hz)
        if int(seed) < 0:
            raise ValueError(f"seed must be >= 0, got {seed}")
        cfg.seed = int(seed)
        cfg.first_tip_id = int(first_tip_id)
        if actuator == "piezotube":
            cfg.actuator = _core.ZActuatorParams.piezotube()
        elif actuator == "mems":
            cfg.actuator = _core.ZActuatorParams.mems()
        else:
            raise ValueError(f"actuator must be 'piezotube' or 'mems', got {actuator!r}")
        if channels == "dedicated":
            if tips_per_channel not in (1, None):
                raise ValueError("tips_per_channel applies to channels='shared' only")
            cfg.topology = _core.ChannelTopology.dedicated(n_tips)
        elif channels == "shared":
            k = int(tips_per_channel)
            if k < 1:
                raise ValueError(f"tips_per_channel must be >= 1, got {tips_per_channel}")
            cfg.topology = _core.ChannelTopology.shared(n_tips, k)
        else:
            raise ValueError(f"channels must be 'dedicated' or 'shared', got {channels!r}")
        k_ch = int(tips_per_channel) if channels == "shared" else 1
        pre = _core.PreampParams()
        if preamp_gain_V_per_A is not None:
            pre.gain_V_per_A = _positive("preamp_gain_V_per_A", preamp_gain_V_per_A)
        elif k_ch > 8:
            pre.gain_V_per_A = 4.0 / (k_ch * 1e-9)
        cfg.preamp = pre
        cfg.bias_V = float(bias_V)
        cfg.initial_gap_nm = _positive("initial_gap_nm", initial_gap_nm)
        cfg.shot_noise = cfg.preamp_noise = cfg.thermal_noise = bool(noise)
        cfg.quantization = bool(quantization)
        cfg.pitch_nm = float(pitch_nm)
        geometry = _scan.chip_geometry(n_tips=n_tips, pitch_nm=pitch_nm, grid_cols=grid_cols, field_nm=field_nm,
                                       calibration_errors=calibration_errors, first_tip_id=first_tip_id,
                                       seed=seed if calibration_seed is None else calibration_seed)
        geometry.apply_to(cfg)
        xt = _core.CrosstalkParams()
        xt.mechanical_coupling = float(mechanical_coupling)
        xt.self_capacitance_F = float(self_capacitance_F)
        xt.neighbour_capacitance_F = float(neighbour_capacitance_F)
        cfg.crosstalk = xt
        if surface is None:
            surface = Surface.corrugated()
        bank = _core.SimulatedTipBank(cfg, surface)

        ec = _core.EngineConfig()
        li = _core.LockInParams()
        li.frequency_hz = _positive("frequency_hz", frequency_hz)
        li.lpf_cutoff_hz = _positive("lpf_cutoff_hz", lpf_cutoff_hz)
        li.lpf_order = int(lpf_order)
        li.hpf_cutoff_hz = float(hpf_cutoff_hz)
        ec.lock_in = li
        ec.modulation_amplitude_V = float(modulation_V)
        if cc_crossover_hz is not None:
            ec.cc_crossover_hz = _positive("cc_crossover_hz", cc_crossover_hz)
        if didz_crossover_hz is not None:
            ec.didz_crossover_hz = _positive("didz_crossover_hz", didz_crossover_hz)
        ec.threads = int(threads)
        if min_tips_per_thread is not None:
            if int(min_tips_per_thread) < 1:
                raise ValueError(f"min_tips_per_thread must be >= 1, got {min_tips_per_thread}")
            ec.min_tips_per_thread = int(min_tips_per_thread)
        if min_tips_per_thread_sample_by_sample is not None:
            if int(min_tips_per_thread_sample_by_sample) < 1:
                raise ValueError("min_tips_per_thread_sample_by_sample must be >= 1, got "
                                 f"{min_tips_per_thread_sample_by_sample}")
            ec.min_tips_per_thread_sample_by_sample = int(min_tips_per_thread_sample_by_sample)
        engine = _core.ArrayEngine(bank, ec)
        array = cls(engine, bank, surface)
        array.geometry = geometry
        return array

    @classmethod
    def connect(cls, *, domain_id: int, nodes=None, tag: str = "", timeout_s: float = 30.0,
                lease_s: float = 1.0):
        """Drive nodes in other processes or on other hosts over DDS (``python -m stmarray node``).

        Joins ``domain_id`` with discovery tag ``tag`` and waits for ``nodes`` (a count or a list
        of node ids). Returns a :class:`stmarray.connected.ConnectedArray` with the same job API
        (approach, switch_to_didz, scan, run, withdraw) plus node state, telemetry and re-runs of
        tiles a lost node never delivered.
        """
        from .connected import ConnectedArray

        return ConnectedArray.connect(domain_id=domain_id, nodes=nodes, tag=tag, timeout_s=timeout_s,
                                      lease_s=lease_s)

    @classmethod
    def simulated_nodes(cls, n_tips: int = 4, *, nodes: int = 1, **kwargs):
        """A simulated array split over ``nodes`` in-process nodes that talk over DDS (loopback).

        The same code path as :meth:`connect` with the nodes on threads of this process; keyword
        arguments as :meth:`stmarray.connected.ConnectedArray.in_process`.
        """
        from .connected import ConnectedArray

        return ConnectedArray.in_process(n_tips, nodes=nodes, **kwargs)

    # ------------------------------------------------------------------ basics
    @property
    def n_tips(self) -> int:
        return self.engine.n_tips

    @property
    def time_s(self) -> float:
        return self.engine.time_s

    @property
    def sample_rate_hz(self) -> float:
        return self.engine.sample_rate_hz

    def _tips(self, tips: Iterable[int] | int | None) -> list[int]:
        if tips is None:
            return list(range(self.n_tips))
        if isinstance(tips, (int, np.integer)):
            tips = [int(tips)]
        out = [int(t) for t in tips]
        for t in out:
            if not 0 <= t < self.n_tips:
                raise IndexError(f"tip {t} does not exist (array has {self.n_tips} tips)")
        return out

    def _run(self, seconds: float, *, decimation: int, progress, label: str, until_idle: bool = False,
             truth: bool = True, line_scan=None) -> Record:
        seconds = float(seconds)
        if not (seconds >= 0 and math.isfinite(seconds)):
            raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
        samples = int(round(seconds * self.sample_rate_hz))
        bar = ProgressBar(label, enabled=progress)
        try:
            d = self.engine.run(samples, decimation=int(decimation), progress=bar, truth=truth,
                                until_idle=until_idle, line_scan=line_scan)
        except KeyboardInterrupt:
            self.withdraw()
            self.engine.run(int(0.005 * self.sample_rate_hz), decimation=int(decimation))
            raise
        finally:
            bar.close()
        return Record._from_core(d, int(decimation))

    def _decimation(self, record_rate_hz: float | None, decimation: int | None) -> int:
        if decimation is not None:
            d = int(decimation)
        elif record_rate_hz is not None:
            d = int(round(self.sample_rate_hz / _positive("record_rate_hz", record_rate_hz)))
        else:
            d = 100
        if d < 1:
            raise ValueError(f"decimation must be >= 1, got {d}")
        return d

    # ------------------------------------------------------------------ multiplexer
    def plan_frequencies(
        self,
        *,
        band_hz: tuple[float, float] = (2e3, 9e3),
        lpf_cutoff_hz: float = 300.0,
        lpf_order: int = 8,
        harmonics: int = 5,
        intermod_order: int = 3,
        min_rejection_db: float = 60.0,
        periodic_comb: bool = False,
        comb_base_hz: float | None = None,
        resonance_guard_hz: float = 500.0,
        apply: bool = True,
    ):
        """Assign every tip a modulation frequency (slot j of each channel gets tone j).

        No harmonic (up to ``harmonics``), no intermodulation product up to ``intermod_order``
        and no alias of any tone on a channel falls inside another tip's lock-in passband by
        less than ``min_rejection_db``. An electrostatic (MEMS) actuator also keeps every tone and
        every 2f at least ``resonance_guard_hz`` from its resonance. Raises
        :class:`InfeasiblePlanError` (a ValueError) with ``largest_feasible_count`` when the
        request cannot fit. Returns the :class:`FrequencyPlan` (tones, guaranteed rejection in dB,
        the loop bandwidth and scan speed the LPF allows) and, with ``apply``, configures the
        oscillators, lock-ins, notches and loop gains accordingly.
        """
        lo, hi = (float(band_hz[0]), float(band_hz[1]))
        req = self.engine.frequency_plan_request()
        req.band_lo_hz, req.band_hi_hz = lo, hi
        req.lpf_cutoff_hz = _positive("lpf_cutoff_hz", lpf_cutoff_hz)
        req.lpf_order = int(lpf_order)
        req.harmonics = int(harmonics)
        req.intermod_order = int(intermod_order)
        req.min_rejection_db = float(min_rejection_db)
        req.periodic_comb = bool(periodic_comb)
        if comb_base_hz is not None:
            req.comb_base_hz = _positive("comb_base_hz", comb_base_hz)
        req.resonance_guard_hz = float(resonance_guard_hz)
        plan = _core.plan_frequencies(req)
        if apply:
            self.engine.apply_frequency_plan(plan)
        self.frequency_plan = plan
        return plan

    # ------------------------------------------------------------------ procedures
    def approach(
        self,
        setpoint_A: float = 0.5e-9,
        bias_V: float = -2.5,
        *,
        tips=None,
        speed_nm_per_s: float | None = None,
        detect_fraction: float = 0.25,
        coarse_step_nm: float | None = None,
        max_coarse_steps: int = 40,
        timeout_s: float = 120.0,
        progress: bool | None = None,
        strict: bool = True,
    ) -> ApproachReport:
        """Approach tips until tunnelling, then hold ``setpoint_A`` (constant current).

        Coarse steps and fine extension alternate as in the paper. On a shared channel each tip
        detects tunnelling from its own tone and engages di/dz feedback at the amplitude predicted
        for ``setpoint_A``. Raises RuntimeError (strict) if any tip did not engage.
        """
        setpoint_A = _positive("setpoint_A", setpoint_A)
        idx = self._tips(tips)
        t0 = self.time_s
        for k in idx:
            p = _core.ApproachParams()
            if speed_nm_per_s is not None:
                p.speed_V_per_s = _positive("speed_nm_per_s", speed_nm_per_s) / self.engine.z_gain_nm_per_V(k)
            p.detect_fraction = float(detect_fraction)
            if coarse_step_nm is not None:
                p.coarse_step_nm = _positive("coarse_step_nm", coarse_step_nm)
            p.max_coarse_steps = int(max_coarse_steps)
            self.engine.begin_approach(k, setpoint_A, float(bias_V), p)
        self._run(_positive("timeout_s", timeout_s), decimation=1000, progress=progress,
                  label="approach", until_idle=True, truth=False)
        # Let the engaged loops settle onto the set-point.
        self._run(0.05, decimation=1000, progress=False, label="settle", truth=False)
        engaged = [self.engine.mode(k) in (_core.ZMode.constant_current, _core.ZMode.constant_didz)
                   for k in idx]
        report = ApproachReport(
            tips=idx,
            engaged=engaged,
            mode=[self.engine.mode(k).name for k in idx],
            status=[self.engine.status(k).name for k in idx],
            coarse_steps=[self.engine.coarse_steps_taken(k) for k in idx],
            detected_at_s=[self.engine.event_time_s(k) if e else math.nan for k, e in zip(idx, engaged)],
            duration_s=self.time_s - t0,
        )
        if strict and not report.ok:
            bad = [f"tip {k}: {m}/{s}" for k, m, s, e in
                   zip(idx, report.mode, report.status, engaged) if not e]
            raise RuntimeError("approach did not engage every tip: " + "; ".join(bad))
        return report

    def switch_to_didz(
        self,
        *,
        tips=None,
        settle_s: float = 0.4,
        average_s: float = 0.2,
        timeout_s: float = 10.0,
        progress: bool | None = None,
        record_rate_hz: float | None = 1000.0,
        line_length_nm: float | None = None,
        line_speed_nm_per_s: float | None = None,
    ) -> SwitchOverReport:
        """Switch tips from constant current to constant di/dz (the paper's procedure).

        Modulation on, wait ``settle_s`` for the lock-in, average ln(A) over ``average_s``, take it
        as the di/dz set-point and swap controllers without a bump. Tips already in di/dz mode
        are left alone.
        """
        idx = self._tips(tips)
        todo = [k for k in idx if self.engine.mode(k) == _core.ZMode.constant_current]
        for k in idx:
            m = self.engine.mode(k)
            if m not in (_core.ZMode.constant_current, _core.ZMode.constant_didz):
                raise RuntimeError(f"tip {k} is {m.name}: switch-over needs constant current "
                                   "(approach first)")
        p = _core.SwitchOverParams()
        p.settle_s = float(settle_s)
        p.average_s = _positive("average_s", average_s)
        for k in todo:
            self.engine.begin_switch_over(k, p)
        t0 = self.time_s
        line = None
        if line_length_nm is not None:
            line = (float(line_length_nm), _positive("line_speed_nm_per_s", line_speed_nm_per_s))
        rec = self._run(_positive("timeout_s", timeout_s), decimation=self._decimation(record_rate_hz, None),
                        progress=progress, label="switch-over", until_idle=True, line_scan=line)
        switched = [self.engine.mode(k) == _core.ZMode.constant_didz for k in idx]
        return SwitchOverReport(
            tips=idx,
            didz_setpoint_A=[self.engine.didz_setpoint_A(k) for k in idx],
            switched=switched,
            duration_s=self.time_s - t0,
            record=rec,
        )

    def run(
        self,
        seconds: float,
        *,
        record_rate_hz: float | None = None,
        decimation: int | None = None,
        progress: bool | None = None,
        line_length_nm: float | None = None,
        line_speed_nm_per_s: float | None = None,
        line_origin_nm: tuple[float, float] = (0.0, 0.0),
    ) -> Record:
        """Advance every tip by ``seconds``; returns a :class:`Record` of block means.

        With ``line_length_nm`` and ``line_speed_nm_per_s`` every tip scans that line back and
        forth along x (trace and retrace) from ``line_origin_nm`` while the loops run.
        """
        d = self._decimation(record_rate_hz, decimation)
        line = None
        if line_length_nm is not None or line_speed_nm_per_s is not None:
            if line_length_nm is None or line_speed_nm_per_s is None:
                raise ValueError("give both line_length_nm and line_speed_nm_per_s for a line scan")
            line = (float(line_length_nm), _positive("line_speed_nm_per_s", line_speed_nm_per_s),
                    float(line_origin_nm[0]), float(line_origin_nm[1]))
        return self._run(seconds, decimation=d, progress=progress, label="run", line_scan=line)

    # ------------------------------------------------------------------ scanning (core/scan)
    def scan(
        self,
        *,
        tile_nm: float = 24.0,
        pixels: int = 256,
        lines: int | None = None,
        speed_nm_per_s: float = 100.0,
        overlap: float = 0.1,
        tiles_per_tip: tuple[int, int] | int = (1, 1),
        progress: bool | None = None,
        tips=None,
        on_line=None,
        truth: bool = True,
        job_id: str = "scan",
        line_settle_s: float | None = None,
        tile_settle_s: float | None = None,
        tile_move_speed_nm_per_s: float | None = None,
        check_tracking: bool = True,
        feature_ln_slope_per_nm: float | None = None,
    ) -> "_scan.ScanResult":
        """Scan every tip (or ``tips``) over a grid of ``tiles_per_tip`` = (x, y) tiles in its
        field, all tips at once, trace and retrace, in whatever loop each tip is in.

        A tile is ``pixels`` x ``lines`` (default: square) pixels of ``tile_nm / pixels`` nm;
        neighbouring tiles share ``overlap`` of a tile. ``on_line(record)`` receives every
        finished tip-line (``_core.scan.ScanLineRecord``) as it completes. Returns a
        :class:`stmarray.scan.ScanResult` whose ``.tiles`` carry NumPy channels forward and
        backward, nominal and (simulated) true positions; ``stmarray.stitch(result.tiles)``
        stitches them. Tips that are not tracking give NaN lines (``tile.valid`` is False).
        Raises ValueError for a job that does not fit (with the reason); Ctrl-C withdraws every
        tip and raises KeyboardInterrupt.

        Tracking check (core/scan/tracking_limit.hpp): before anything moves, the job predicts how
        far each tip's loop will lag the steepest feature on its path (on a simulated array, from
        the surface itself; e.g. a dangling bond on Si(100)-2x1:H) and raises ValueError naming
        the tracking limit in nm/s when a tip would clip its preamp or trip the crash detector.
        ``check_tracking=False`` runs it anyway; ``feature_ln_slope_per_nm`` gives the steepest
        rise of ln(signal) per nm by hand (for surfaces the check cannot sample).
        """
        return _scan.run_scan(self, tile_nm=tile_nm, pixels=pixels, lines=lines, speed_nm_per_s=speed_nm_per_s,
                              overlap=overlap, tiles_per_tip=tiles_per_tip, progress=progress, tips=tips,
                              on_line=on_line, truth=truth, job_id=job_id, line_settle_s=line_settle_s,
                              tile_settle_s=tile_settle_s, tile_move_speed_nm_per_s=tile_move_speed_nm_per_s,
                              check_tracking=check_tracking, feature_ln_slope_per_nm=feature_ln_slope_per_nm)

    def withdraw(self, tips=None) -> None:
        """Withdraw tips (default: all) to full retraction."""
        for k in self._tips(tips):
            self.engine.withdraw(k)

    def __repr__(self) -> str:
        return f"Array({self.n_tips} tips, {self.bank!r}, t={self.time_s:.4f} s)"
