"""The array of tips: build a simulated one, approach, switch to di/dz, run, record."""

from __future__ import annotations

import numbers
import warnings
from typing import Iterable

import numpy as np

from . import _core
from ._core import InfeasiblePlanError
from . import scan as _scan
from .surfaces import Surface
from ._args import (
    _INT32_MAX,
    _modulation,
    _INT32_MIN,
    _UINT64_MAX,
    _flag,
    _int,
    _positive,
    _progress,
    _real,
)
from ._running import ArrayRunning
from .procedures import ArrayProcedures
from .records import ApproachReport, Record, SwitchOverReport
from .tips import TipView, _TipList

__all__ = ["Array", "ApproachReport", "Record", "SwitchOverReport", "TipView"]

class Array(ArrayProcedures, ArrayRunning):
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
        self._plan_no_longer_holds()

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
        dac_dither: bool = True,
        modulation_V: float | None = None,
        modulation_nm: float | None = None,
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
        quantization: the 20-bit DAC and ADC on +-10 V [paper]; ``dac_dither`` (default on)
        adds +-1 step of triangular dither to the z command before the DAC, so that its error
        is white noise rather than harmonics of each tip's modulation staircase, which alias
        onto channel mates' tones (50-60 dB below them, whatever the frequency plan).
        modulation_V / modulation_nm: the modulation amplitude on the z command (V) or at the
        tip (nm), one or neither. Default: the paper's 0.8 mV on a piezotube (0.05 nm at the
        tip at 2 kHz); on a MEMS actuator the same 0.05 nm at the tip (about 28 mV at full
        retraction: its nm per V is ~35x smaller there, and 0.8 mV would move it 1.4 pm, too
        little to read the barrier from). A tone keeps this modulation at the tip wherever it is
        planned (up to the DAC's 0.1 V), and an electrostatic tip keeps it along its range: the
        volts scale with where it is held (``tips[k].modulation_V`` gives them there, ~1 mV
        where a MEMS tip engages).
        At most 0.2 nm at the tip (4x the paper's): deeper, the current peaks at several times
        its mean and the junction's harmonics outrun the notches.
        channels: "dedicated" (one preamp per tip) or "shared" (tips_per_channel tips per preamp;
        the last channel takes the rest, so tips_per_channel >= n_tips gives one channel of all
        n_tips tips).
        preamp_gain_V_per_A: default 1 V/nA [paper]; when the largest channel actually built
        holds k > 8 tips the default is scaled down (4 V / (k x 1 nA)) so k tips at ~0.5 nA stay
        well inside the ADC (k is min(tips_per_channel, n_tips), not tips_per_channel itself).
        Integer parameters (n_tips, seed, tips_per_channel, lpf_order, ...) take ints or whole
        floats, flags (noise, quantization) True or False; anything else raises TypeError or
        ValueError naming the parameter.
        Chip geometry (see :func:`stmarray.scan.chip_geometry`): tips on a grid of ``grid_cols``
        columns ``pitch_nm`` apart, each scanner reaching ``field_nm``. The default grid_cols is
        ceil(sqrt(first_tip_id + n_tips)), so an array that is part of a larger chip (tips from
        ``first_tip_id`` on) should be given the chip's grid_cols to put its tips where the
        whole chip's are; ``calibration_errors``
        (True or a dict of spreads) seeds per-tip scale, rotation, offset, drift and creep from
        ``calibration_seed`` (default ``seed``), kept as ground truth in ``array.geometry``.
        threads: up to this many threads step the array, each owning whole channels, but only
        while each gets at least ``min_tips_per_thread`` tips (default 64: below that the
        hand-off costs more than the second core gives). With neighbour crosstalk, which
        steps every tip one sample at a time, or when recording every < 16 samples, the
        threshold is ``EngineConfig.min_tips_per_thread_sample_by_sample`` (512) instead;
        ``min_tips_per_thread_sample_by_sample=`` sets it. Never more than the machine's hardware
        threads (the threads meet every block: one waiting for a core there made 3 threads on 2
        cores 22x slower). Results do not depend on any of these.
        """
        n_tips = _int("n_tips", n_tips, lo=1, hi=_INT32_MAX)
        first_tip_id = _int("first_tip_id", first_tip_id, lo=0, hi=_INT32_MAX - n_tips)
        seed = _int("seed", seed, lo=0, hi=_UINT64_MAX)
        if calibration_seed is not None:
            calibration_seed = _int("calibration_seed", calibration_seed, lo=0, hi=_UINT64_MAX)
        if grid_cols is not None:
            grid_cols = _int("grid_cols", grid_cols, lo=1, hi=_INT32_MAX)
        if field_nm is not None:
            field_nm = _positive("field_nm", field_nm)
        pitch_nm = _real("pitch_nm", pitch_nm)
        noise = _flag("noise", noise)
        quantization = _flag("quantization", quantization)
        dac_dither = _flag("dac_dither", dac_dither)
        if isinstance(calibration_errors, np.bool_):
            calibration_errors = bool(calibration_errors)
        if not (calibration_errors is None or isinstance(calibration_errors, (bool, dict))):
            raise TypeError("calibration_errors must be True, False or a dict of CalibrationErrorSpread "
                            f"fields, got {type(calibration_errors).__name__} {calibration_errors!r}")
        cfg = _core.SimulatedTipBankConfig()
        cfg.n_tips = n_tips
        cfg.sample_rate_hz = _positive("sample_rate_hz", sample_rate_hz)
        cfg.seed = seed
        cfg.first_tip_id = first_tip_id
        if actuator == "piezotube":
            cfg.actuator = _core.ZActuatorParams.piezotube()
        elif actuator == "mems":
            cfg.actuator = _core.ZActuatorParams.mems()
        else:
            raise ValueError(f"actuator must be 'piezotube' or 'mems', got {actuator!r}")
        if channels == "dedicated":
            if tips_per_channel is not None and _int("tips_per_channel", tips_per_channel) != 1:
                raise ValueError("tips_per_channel applies to channels='shared' only")
            cfg.topology = _core.ChannelTopology.dedicated(n_tips)
        elif channels == "shared":
            k = _int("tips_per_channel", tips_per_channel, lo=1, hi=_INT32_MAX)
            cfg.topology = _core.ChannelTopology.shared(n_tips, k)
        else:
            raise ValueError(f"channels must be 'dedicated' or 'shared', got {channels!r}")
        # The default gain follows the largest channel actually built (shared(n, m): tips
        # [m c, m c + m) on channel c): tips_per_channel > n_tips gives one channel of n_tips tips.
        k_ch = min(k, n_tips) if channels == "shared" else 1
        pre = _core.PreampParams()
        if preamp_gain_V_per_A is not None:
            pre.gain_V_per_A = _positive("preamp_gain_V_per_A", preamp_gain_V_per_A)
        else:
            pre.gain_V_per_A = _core.default_preamp_gain_V_per_A(k_ch)
        cfg.preamp = pre
        cfg.bias_V = _real("bias_V", bias_V)
        cfg.initial_gap_nm = _positive("initial_gap_nm", initial_gap_nm)
        cfg.shot_noise = cfg.preamp_noise = cfg.thermal_noise = noise
        cfg.quantization = quantization
        cfg.dac_dither = dac_dither
        cfg.pitch_nm = pitch_nm
        geometry = _scan.chip_geometry(n_tips=n_tips, pitch_nm=pitch_nm, grid_cols=grid_cols, field_nm=field_nm,
                                       calibration_errors=calibration_errors, first_tip_id=first_tip_id,
                                       seed=seed if calibration_seed is None else calibration_seed)
        geometry.apply_to(cfg)
        xt = _core.CrosstalkParams()
        xt.mechanical_coupling = _real("mechanical_coupling", mechanical_coupling)
        xt.self_capacitance_F = _real("self_capacitance_F", self_capacitance_F)
        xt.neighbour_capacitance_F = _real("neighbour_capacitance_F", neighbour_capacitance_F)
        cfg.crosstalk = xt
        if surface is None:
            surface = Surface.corrugated()
        elif not isinstance(surface, _core.Surface):
            raise TypeError(f"surface must be a surface object (stmarray.Surface.corrugated() or .si100_h()) "
                            f"or None, got {type(surface).__name__} {surface!r}")
        bank = _core.SimulatedTipBank(cfg, surface)

        ec = _core.EngineConfig()
        li = _core.LockInParams()
        li.frequency_hz = _positive("frequency_hz", frequency_hz)
        li.lpf_cutoff_hz = _positive("lpf_cutoff_hz", lpf_cutoff_hz)
        li.lpf_order = _int("lpf_order", lpf_order, lo=_INT32_MIN, hi=_INT32_MAX)
        li.hpf_cutoff_hz = _real("hpf_cutoff_hz", hpf_cutoff_hz)
        ec.lock_in = li
        modulation_V, modulation_nm = _modulation(modulation_V, modulation_nm)
        if modulation_V is not None:
            ec.modulation_amplitude_V = modulation_V
        elif modulation_nm is not None:
            ec.modulation_amplitude_nm = modulation_nm
        elif actuator == "mems":
            ec.modulation_amplitude_nm = _core.PAPER_MODULATION_NM
        if cc_crossover_hz is not None:
            ec.cc_crossover_hz = _positive("cc_crossover_hz", cc_crossover_hz)
        if didz_crossover_hz is not None:
            ec.didz_crossover_hz = _positive("didz_crossover_hz", didz_crossover_hz)
        ec.threads = _int("threads", threads, lo=1, hi=256)
        if min_tips_per_thread is not None:
            ec.min_tips_per_thread = _int("min_tips_per_thread", min_tips_per_thread, lo=1, hi=_INT32_MAX)
        if min_tips_per_thread_sample_by_sample is not None:
            ec.min_tips_per_thread_sample_by_sample = _int(
                "min_tips_per_thread_sample_by_sample", min_tips_per_thread_sample_by_sample,
                lo=1, hi=_INT32_MAX)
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

    def _plan_no_longer_holds(self) -> None:
        """A retune by hand or a new modulation depth: the plan's bounds no longer describe the
        array (plan again for a figure)."""
        self.rejection_db = None
        self.rejection_floors = None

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

    def _tips(self, tips) -> list[int]:
        """``tips=``: None (every tip), a tip index, a :class:`TipView` of this array, or an
        iterable of those (e.g. ``array.tips[:4]``). Indices are 0..n_tips-1: negative indices are
        refused here (``array.tips[-1].index`` names the last tip), as are repeats."""
        n = self.n_tips
        if tips is None:
            return list(range(n))
        if isinstance(tips, np.ndarray) and tips.ndim == 0:
            tips = tips.item()  # a 0-d array is its one value
        if isinstance(tips, (numbers.Integral, TipView)):
            items = [tips]
        elif isinstance(tips, (str, bytes)) or not isinstance(tips, Iterable):
            raise TypeError(f"tips must be a tip index or an iterable of tip indices, got "
                            f"{type(tips).__name__} {tips!r}")
        else:
            items = list(tips)
            if not items:
                raise ValueError("tips is empty: give at least one tip (tips=None means every tip)")
        out: list[int] = []
        seen: set[int] = set()
        for t in items:
            if isinstance(t, TipView):
                if t._array is not self:
                    raise ValueError(f"tips: {t!r} is a tip of another array")
                k = t.index
            elif isinstance(t, (bool, np.bool_)) or not isinstance(t, numbers.Integral):
                raise TypeError(f"tips must hold integer tip indices (or TipViews), got "
                                f"{type(t).__name__} {t!r}")
            else:
                k = int(t)
            if k < 0:
                raise IndexError(f"tip {k} does not exist: tips= takes indices 0..{n - 1} (no negative "
                                 "indices; array.tips[-1].index is the last tip)")
            if k >= n:
                raise IndexError(f"tip {k} does not exist (array has {n} tips)")
            if k in seen:
                raise ValueError(f"tips lists tip {k} more than once")
            seen.add(k)
            out.append(k)
        return out

    # ------------------------------------------------------------------ multiplexer
    def plan_frequencies(
        self,
        *,
        band_hz: tuple[float, float] = (2e3, 9e3),
        lpf_cutoff_hz: float = 300.0,
        lpf_order: int = 8,
        lpf_kind: str = "butterworth",
        harmonics: int = 5,
        intermod_order: int = 3,
        min_rejection_db: float = 60.0,
        periodic_comb: bool = False,
        comb_base_hz: float | None = None,
        resonance_guard_hz: float | None = None,
        resonance_guard_2f: bool = True,
        disjoint_neighbour_channels: bool | None = None,
        apply: bool = True,
    ):
        """Assign every tip a modulation frequency: the tips of a channel get distinct tones.

        An actuator's motion reaches its grid neighbours' junctions (mechanical crosstalk), so its
        tone appears on their channels too. By default every channel uses the same tones, rotated
        so that grid neighbours on different channels get different ones; a neighbour's leak then
        still meets its tone at some other tip of that channel. ``disjoint_neighbour_channels``
        plans a tone set per colour of the channel adjacency (about twice the tones for channels
        along grid rows) so that adjacent channels share no tone and a leak is rejected like any
        other interferer. None (the default) chooses it where drives leak across channels other
        than through a junction (``engine.drive_leaks_across_channels()``: neighbour capacitance,
        ``neighbour_capacitance_F`` of :meth:`simulated`, between tips on different channels):
        the lock-in background each tip takes off follows its own drive only, so with rotated
        tones a neighbour's withdraw or new amplitude moved the tip whose tone its leak met by
        -7 pm at 5 fF; ``False`` accepts that. The guaranteed rejection is for interferers off a tip's tone; a
        neighbour on the tip's own channel still returns the tip's own tone through its junction,
        at zero offset, by about the coupling.

        No harmonic (up to ``harmonics``), no intermodulation product up to ``intermod_order``
        and no alias of any tone on a channel falls inside another tip's lock-in passband by
        less than ``min_rejection_db``. Every tone stays at least ``resonance_guard_hz`` from
        the actuator's resonance (at least ``lpf_cutoff_hz``, so the resonance lies outside every
        tone's lock-in passband; None: 500 Hz or ``lpf_cutoff_hz``, whichever is more) (a piezotube's too: a tone on it drives the tip, and any
        mechanical crosstalk, Q times harder), and so does every 2f (an electrostatic actuator
        pushes at 2f, and any actuator meets 2f through the junction's harmonics and the DAC);
        ``resonance_guard_2f=False`` lets 2f sit on the resonance. The resonance counts where
        sampling shows it: above Nyquist, at its alias (fs - f_res for fs/2 < f_res < fs).
        ``lpf_kind`` is "butterworth" or "rc_cascade". Raises
        :class:`InfeasiblePlanError` (a ValueError) with ``largest_feasible_count`` (tones per
        channel) when the request cannot fit, and ``suggested_changes``: {FrequencyPlanRequest
        field: value}, each of which the planner accepted applied alone (``band_lo_hz`` /
        ``band_hi_hz`` are the ends of ``band_hz``; ``disjoint_neighbour_channels: False`` where
        the disjoint tones chosen by default were refused and rotated ones fit); the message names
        them and the knobs that do not help. Where a channel needs more tones than it has tips (disjoint sets, or 2 tones for
        dedicated channels with neighbours) the message counts tips, and
        ``largest_feasible_tips_per_channel`` is the most tips per channel (``tips_per_channel``
        of :meth:`simulated`, each count with the tones its own channels need) the planner
        accepted. Returns the :class:`FrequencyPlan` (tones, guaranteed rejection in dB,
        the loop bandwidth and scan speed the LPF allows) and, with ``apply``, configures the
        oscillators, lock-ins, notches and loop gains accordingly; each tip's modulation voltage is rescaled
        so its modulation at the tip stays what it was, up to the 0.1 V the DAC leaves for it (a
        UserWarning names tips whose tones need more). ``array.frequency_plan`` is the
        plan last applied (None before any): ``apply=False`` only computes a plan and changes
        nothing on the array.

        What the plan guarantees, in dB:

        - ``plan.guaranteed_rejection_db``: every modelled interferer (harmonics,
          intermodulation products, aliases, the mixer image), each against its own tone's level
          at the junction, before the preamp.
        - ``plan.unmodelled_harmonic_db``: the junction's harmonics above ``harmonics``, which
          the plan does not keep clear, rated at this array's modulation where the plan's tones
          put them (their level plus the LPF's rejection). It caps the guarantee; a plan one of
          them would break is refused, naming the harmonics needed.
        - ``plan.removal_rejection_db``: everything one tone brings at once (its harmonics as the
          junction makes them, its DC, its products where crosstalk can make them). Components
          landing at the same offset add: 2 and 3 kHz measure 83.5 dB against a single-interferer
          83.7. It adds the harmonics up to ``harmonics``, but counts those above only as the
          closest single one (``unmodelled_harmonic_db``): where several of them alias onto
          the same offset (a low sample rate), they add, and a measurement can fall a few dB
          short of it.
        - ``plan.aggregate_rejection_db``: every interferer in phase (a loose bound: most
          products need crosstalk to exist).
        - ``array.rejection_db``: the bound on how much adding or removing any one mate's tone
          changes a tip's (mean) reading, relative to the tip's own: the removal bound at the
          ADC, where the preamp's roll-off favours lower tones (and, in this sampled simulation,
          a harmonic's alias as much as a tone at the alias), or, if lower, what no plan can
          place (``array.rejection_floors``, :meth:`ArrayEngine.rejection_floors`): an
          undithered DAC's staircase harmonics (``dac_dither=False``), an ADC that no noise
          dithers (``noise=False``), and the tip's own tone returned, at zero offset, by a
          mechanically coupled channel mate whose own modulation scales it. Withdrawing a
          coupled mate takes its whole return away: mechanical crosstalk, reported apart.

          It bounds the steady state, averaged: the mean reading over a window long against the
          LPF's settling, once a change has settled. A tone switched off or on fades over 5 ms
          (so its step does not ring the actuator), and the loops answer that within a few of
          their time constants: for tens of ms the mates move more than the bound (fm to pm), and
          for tenths of a second with a narrow LPF (30 Hz: a mate's 0.1-0.4 s mean still read
          -118.7 dB against a -123 dB bound, every later one met it).
          Where an undithered ADC sets the bound (``noise=False``), its error is a zero-mean
          fluctuation: 3 of 10 means over 0.25 s fell up to 7 dB short of it, every 2 s mean met it.
          With noise on (the default), removing a tone also changes the noise a mate reads, so a
          comparison of means needs a window long enough that the noise in the mean lies below the
          bound: one tone removed from a 4-tip channel (loops held, twin arrays) moved a mate's
          0.25 s mean by -77.1 and -78.7 dB in 2 of 10 seeds against a -78.8 dB bound, every 1 s
          mean met it; with noise off every such change lay below -160 dB.
        """
        band = None if isinstance(band_hz, (str, bytes)) or not isinstance(band_hz, Iterable) else list(band_hz)
        if band is None or len(band) != 2:
            raise ValueError(f"band_hz must be two frequencies (lo_hz, hi_hz), got {band_hz!r}")
        lo, hi = _positive("band_hz[0]", band[0]), _positive("band_hz[1]", band[1])
        nyquist = 0.5 * self.sample_rate_hz
        if not lo < hi:
            raise ValueError(f"band_hz = ({lo:g}, {hi:g}) Hz is invalid: the low edge band_hz[0] "
                             "must lie below the high edge band_hz[1]")
        if not hi < nyquist:
            raise ValueError(f"band_hz[1] = {hi:g} Hz is invalid: the band must lie below Nyquist, "
                             f"{nyquist:g} Hz at this sample rate")
        apply = _flag("apply", apply)
        auto = disjoint_neighbour_channels is None
        disjoint = (self.engine.drive_leaks_across_channels() if auto
                    else _flag("disjoint_neighbour_channels", disjoint_neighbour_channels))
        # The valid ranges are FrequencyPlanRequest.validate's (named here, with the Python names).
        lpf_cutoff_hz = _positive("lpf_cutoff_hz", lpf_cutoff_hz)
        if not isinstance(lpf_kind, str):
            raise TypeError(f"lpf_kind must be 'butterworth' or 'rc_cascade', got {lpf_kind!r}")
        fields = dict(
            band_lo_hz=lo, band_hi_hz=hi, lpf_cutoff_hz=lpf_cutoff_hz,
            lpf_order=_int("lpf_order", lpf_order, lo=1, hi=8), lpf_kind=lpf_kind,
            harmonics=_int("harmonics", harmonics, lo=1, hi=100),
            intermod_order=_int("intermod_order", intermod_order, lo=0, hi=10),
            min_rejection_db=_real("min_rejection_db", min_rejection_db),
            periodic_comb=_flag("periodic_comb", periodic_comb),
            resonance_guard_hz=(max(500.0, lpf_cutoff_hz) if resonance_guard_hz is None
                                else _real("resonance_guard_hz", resonance_guard_hz)),
            resonance_guard_2f=_flag("resonance_guard_2f", resonance_guard_2f))
        # 0 is the planner's choice, as None (and as a refusal's advice "set comb_base_hz to 0").
        if comb_base_hz is not None and _real("comb_base_hz", comb_base_hz) != 0:
            fields["comb_base_hz"] = _positive("comb_base_hz", comb_base_hz)

        def request(disjoint_tones: bool):
            r = self.engine.frequency_plan_request(disjoint_tones)
            for name, value in fields.items():
                setattr(r, name, value)
            return r

        req = request(disjoint)
        if auto and disjoint and req.tones_reason:
            req.tones_reason = ("with disjoint tones on adjacent channels, chosen because neighbour capacitance "
                                "leaks each drive into its neighbours' channels")
        try:
            plan = _core.plan_frequencies(req)
        except InfeasiblePlanError as e:
            if auto and disjoint:
                _say_whether_rotated_tones_plan(e, request(False))
            raise
        if apply:
            before = [self.engine.requested_modulation_nm(k) for k in range(self.n_tips)]
            self.engine.apply_frequency_plan(plan)
            self.frequency_plan = plan
            floors = self.engine.rejection_floors()
            self.rejection_floors = floors
            self.rejection_db = min(plan.removal_rejection_db - self.engine.tone_tilt_db(), floors.min_db)
            short = [k for k in range(self.n_tips)
                     if self.engine.tip_modulation_nm(k) < before[k] * (1 - 1e-6)]
            if short:
                worst = min(short, key=lambda k: self.engine.tip_modulation_nm(k) / before[k])
                warnings.warn(
                    f"{len(short)} tip(s) lost modulation amplitude with this plan (e.g. tip {worst}: "
                    f"{self.engine.tip_modulation_nm(worst) * 1e3:.3g} pm at the tip instead of "
                    f"{before[worst] * 1e3:.3g} pm, at {self.engine.modulation_frequency_hz(worst):.6g} Hz): "
                    "their tones need more than the 0.1 V the DAC leaves for the modulation, the actuator "
                    "responding less there. Their di/dz set-points follow the smaller modulation; a band "
                    "closer to the actuator's resonance (but clear of its guard) keeps it", stacklevel=2)
        return plan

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
        stitches them. Tips that are not tracking give NaN lines (``tile.valid`` is False); the
        stitcher gives those pixels no weight and stitches the rest of the tile.
        Raises ValueError for a job that does not fit (with the reason); Ctrl-C withdraws every
        tip and raises KeyboardInterrupt.

        Tracking check (core/scan/tracking_limit.hpp): before anything moves, the job predicts how
        far each tip's loop will lag the steepest feature on its path (on a simulated array, from
        the surface itself; e.g. a dangling bond on Si(100)-2x1:H) and raises ValueError naming
        the tracking limit in nm/s when a tip would clip its preamp or trip the crash detector.
        ``check_tracking=False`` runs it anyway; ``feature_ln_slope_per_nm`` gives the steepest
        rise of ln(signal) per nm by hand (for surfaces the check cannot sample).
        """
        # Types here; ranges are the job's own check (spec.validate, with the reason).
        tile_nm = _real("tile_nm", tile_nm, finite=False)
        speed_nm_per_s = _real("speed_nm_per_s", speed_nm_per_s, finite=False)
        overlap = _real("overlap", overlap, finite=False)
        line_settle_s, tile_settle_s, tile_move_speed_nm_per_s, feature_ln_slope_per_nm = (
            None if v is None else _real(name, v, finite=False)
            for name, v in (("line_settle_s", line_settle_s), ("tile_settle_s", tile_settle_s),
                            ("tile_move_speed_nm_per_s", tile_move_speed_nm_per_s),
                            ("feature_ln_slope_per_nm", feature_ln_slope_per_nm)))
        if not isinstance(job_id, str):
            raise TypeError(f"job_id must be a str, got {type(job_id).__name__} {job_id!r}")
        if on_line is not None and not callable(on_line):
            raise TypeError(f"on_line must be a callable taking each finished line's record, or None, got "
                            f"{type(on_line).__name__} {on_line!r}")
        pixels = _int("pixels", pixels, lo=_INT32_MIN, hi=_INT32_MAX)
        if lines is not None:
            lines = _int("lines", lines, lo=_INT32_MIN, hi=_INT32_MAX)
        if isinstance(tiles_per_tip, numbers.Real):
            tiles_per_tip = (_int("tiles_per_tip", tiles_per_tip, lo=_INT32_MIN, hi=_INT32_MAX), 1)
        else:
            tpt = None if isinstance(tiles_per_tip, (str, bytes)) or not isinstance(tiles_per_tip, Iterable) \
                else list(tiles_per_tip)
            if tpt is None or len(tpt) != 2:
                raise ValueError(f"tiles_per_tip must be an int or (x, y) tiles, got {tiles_per_tip!r}")
            tiles_per_tip = (_int("tiles_per_tip[0]", tpt[0], lo=_INT32_MIN, hi=_INT32_MAX),
                             _int("tiles_per_tip[1]", tpt[1], lo=_INT32_MIN, hi=_INT32_MAX))
        progress = _progress(progress)
        truth = _flag("truth", truth)
        check_tracking = _flag("check_tracking", check_tracking)
        if tips is not None:
            tips = self._tips(tips)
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


def _say_whether_rotated_tones_plan(error, rotated) -> None:
    # A refusal of the disjoint tones chosen by default says whether rotated ones would plan.
    said = str(error.args[0]).rstrip(".")
    try:
        _core.plan_frequencies(rotated)
    except InfeasiblePlanError:
        error.args = (f"{said}. Rotated tones (disjoint_neighbour_channels=False) do not fit either",)
        return
    error.args = (f"{said}. Rotated tones fit (disjoint_neighbour_channels=False), leaving each "
                  "neighbour's capacitive leak on a tone of its channel",)
    error.suggested_changes["disjoint_neighbour_channels"] = False
