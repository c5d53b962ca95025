"""The array's procedures, approach until tunnelling and the switch-over from constant current
to constant di/dz: a part of :class:`stmarray.Array` (it uses the array's tip selection,
durations and runs; the engine's loops do the work, core/loop)."""

from __future__ import annotations

import math

from . import _core
from ._args import _INT32_MAX, _flag, _fmt_s, _int, _line_args, _positive, _progress, _real
from .records import ApproachReport, SwitchOverReport

__all__ = ["ArrayProcedures"]

# The approach's fine ramp at most: the current-detection speed the engine designs for.
_MAX_APPROACH_SPEED_NM_PER_S = 400.0


class ArrayProcedures:
    """approach and switch_to_didz of :class:`stmarray.Array`."""

    def approach(
        self,
        setpoint_A: float = 0.5e-9,
        bias_V: float | None = None,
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

        ``bias_V``: the sample bias to approach at (|bias_V| >= 1 mV); None (default) keeps the
        tips' present bias (``Array.simulated(bias_V=...)``, the paper's -2.5 V by default).

        Coarse steps and fine extension alternate as in the paper. A tip engages only with room
        left at both ends of its fine range: one that finds tunnelling in the last tenth of its
        extension steps closer, and one that finds it within 2 nm of full retraction (it started
        that close, or inside its set-point gap, where it reads far above the set-point: no crash
        there, since withdrawing could not move it) steps back by about half its range, waits for
        its signal to forget the surface, and approaches again (``last_event``
        ``engage_window_undershot``). Mechanical coupling widens both margins. On a shared channel each tip
        detects tunnelling from its own tone and engages di/dz feedback at the amplitude predicted
        for ``setpoint_A``. A tone is read only once the lock-in settles, so there the fine ramp
        slows to ~20 nm/s (300 Hz LPF; slower for narrower ones) once the channel carries any
        tunnelling current, and runs at ``speed_nm_per_s`` (default and at most 400 nm/s) before
        that. A tip approaching beside mates already tunnelling on its channel ramps at the
        slow pace all the way: start it close (microns take minutes) or approach the channel's
        tips together. Before its sweep, a tone-detecting tip sits at full retraction for a few
        lock-in settling times (~40 ms at 300 Hz) and measures what its lock-in reads with no
        surface in reach, mostly capacitive feedthrough of its drive (18 pA at 8 fF on a MEMS tip,
        above the detection threshold); that background is taken off its lock-in from then on,
        scaled with the drive (``engine.feedthrough_null_A(k)``), and measured again after a step
        back. A new tone or lock-in clears it; a mechanically coupled tip held where it is then
        measures it 3 nm behind (out of tunnelling reach) before it sweeps on.

        Every argument and every tip is checked before any tip moves: a tip that is engaged or
        busy (only withdrawn or held tips can approach) raises RuntimeError and no tip starts.
        ``timeout_s`` (rounded up to whole blocks of 1000 samples) bounds the approach; tips still
        approaching when it runs out are withdrawn (retracted at once, or, where actuators are
        mechanically coupled, along a ramp their neighbours can follow), so nothing keeps
        approaching unattended. With ``strict`` (default) a tip that did not engage (timed out, or failed,
        e.g. after ``max_coarse_steps``) raises RuntimeError naming it and its state, with the
        :class:`ApproachReport` as the exception's ``report``; with ``strict=False`` the report is
        returned (``report.timed_out`` marks the tips withdrawn on the timeout).
        """
        setpoint_A = _positive("setpoint_A", setpoint_A)
        if not setpoint_A < 1e-6:
            raise ValueError(f"setpoint_A must be below 1 uA, got {setpoint_A!r}")
        idx = self._tips(tips)
        if bias_V is None:
            present = sorted({self.bank.bias_V(k) for k in idx})
            if len(present) > 1:
                raise ValueError(f"the tips have different biases ({', '.join(f'{b:g}' for b in present)} V): "
                                 "give bias_V, or approach them in groups")
            bias_V = present[0]
        bias_V = _real("bias_V", bias_V)
        progress = _progress(progress)
        strict = _flag("strict", strict)
        speed = None if speed_nm_per_s is None else _positive("speed_nm_per_s", speed_nm_per_s)
        if speed is not None and speed > _MAX_APPROACH_SPEED_NM_PER_S:
            raise ValueError(f"speed_nm_per_s must be at most {_MAX_APPROACH_SPEED_NM_PER_S:g} nm/s, got "
                             f"{speed_nm_per_s!r}: faster, the tip is past the detection threshold before "
                             "the current reaches the loop (a tip at 1e4 nm/s crashed)")
        detect_fraction = _real("detect_fraction", detect_fraction)
        if not 0 < detect_fraction <= 1:
            raise ValueError(f"detect_fraction must be in (0, 1], got {detect_fraction!r}")
        coarse = None if coarse_step_nm is None else _positive("coarse_step_nm", coarse_step_nm)
        max_coarse_steps = _int("max_coarse_steps", max_coarse_steps, lo=0, hi=_INT32_MAX)
        _positive("timeout_s", timeout_s)
        dec = 1000
        samples = self._samples(timeout_s, dec, name="timeout_s", whole_blocks=False, truth=False,
                                check_memory=False)
        params = []
        for k in idx:
            p = _core.ApproachParams()
            if speed is not None:
                p.speed_V_per_s = speed / self.engine.z_gain_nm_per_V(k)
            p.detect_fraction = detect_fraction
            if coarse is not None:
                p.coarse_step_nm = coarse
            p.max_coarse_steps = max_coarse_steps
            params.append(p)
        # All or nothing: the engine checks every tip (and the bias) before it starts any.
        self.engine.begin_approach(idx, setpoint_A, bias_V, params)
        t0 = self.time_s
        self._run(samples, decimation=dec, progress=progress, label="approach", until_idle=True, truth=False,
                  keep=False)
        timed_out = [self.engine.mode(k) == _core.ZMode.approaching for k in idx]
        for k, late in zip(idx, timed_out):
            if late:  # do not leave it extending (and coarse stepping) through later runs
                self.engine.withdraw(k)
        # Let the engaged loops settle onto the set-point (and withdrawn tips retract).
        settle = self._run(self._samples(0.05, dec, name="settle_s", whole_blocks=False, truth=False,
                                         check_memory=False),
                           decimation=dec, progress=False, label="settle", truth=False)
        # Engaged means a loop holds the tip at its set-point within its limits: one whose output
        # sits on a limit (saturated: e.g. a mechanically coupled neighbour pulled it out of
        # reach) holds nothing, nor one still far from its set-point once settled (its error, in
        # ln units, above ln 2 over the last settle block).
        engaged = [self.engine.mode(k) in (_core.ZMode.constant_current, _core.ZMode.constant_didz)
                   and self.engine.status(k) == _core.TipStatus.tracking
                   and bool(abs(settle.error[k, -1]) < math.log(2.0)) for k in idx]
        report = ApproachReport(
            tips=idx,
            engaged=engaged,
            mode=[self.engine.mode(k).name for k in idx],
            status=[self.engine.status(k).name for k in idx],
            coarse_steps=[self.engine.coarse_steps_taken(k) for k in idx],
            detected_at_s=[self.engine.event_time_s(k) if e else math.nan for k, e in zip(idx, engaged)],
            duration_s=self.time_s - t0,
            timed_out=timed_out,
        )
        if strict and not report.ok:
            bad = []
            for k, m, st, e, late in zip(idx, report.mode, report.status, engaged, timed_out):
                if e:
                    continue
                in_loop = m in ("constant_current", "constant_didz")
                if late:
                    bad.append(f"tip {k}: still approaching when timeout_s={timeout_s!r} ran out, withdrawn")
                elif in_loop and st == "tracking":
                    e_ln = float(settle.error[k, -1])
                    bad.append(f"tip {k}: {m}/{st} but still far from its set-point 50 ms after engaging "
                               f"(|ln error| {abs(e_ln):.3g} >= ln 2 = 0.693: a slow loop, or a set-point "
                               f"it cannot reach); left in {m}")
                elif in_loop and st == "saturated":
                    bad.append(f"tip {k}: {m}/{st}: its loop output sits on a limit of the actuator's "
                               f"range (out of reach, e.g. pulled by a coupled neighbour); left in {m}")
                else:
                    event = self.engine.last_event(k).name
                    why = {
                        "approach_failed": f": max_coarse_steps={max_coarse_steps} used up with no surface "
                                           "found within reach",
                        "approach_failed_too_close": f": max_coarse_steps={max_coarse_steps} used up stepping "
                                                     "back, still finding tunnelling within 2 nm of full "
                                                     "retraction (it started too close); left where it is",
                    }.get(event, "")
                    bad.append(f"tip {k}: {m}/{st} (last event {event}){why}")
            msg = "approach did not engage every tip: " + "; ".join(bad)
            if any(timed_out):
                msg += (". Timed-out tips are withdrawn (mode withdrawn); approach them again with a "
                        "longer timeout_s once they are fully retracted")
            err = RuntimeError(msg)
            err.report = report
            raise err
        return report

    def _back_to_constant_current(self, k: int) -> str:
        """Leave an unfinished switch-over: constant current at the tip's set-point (what it was
        in before), or withdrawn where constant current is refused (a shared channel)."""
        try:
            self.engine.engage_constant_current(k, self.engine.cc_setpoint_A(k))
            return "returned to constant current"
        except (RuntimeError, ValueError):
            self.engine.withdraw(k)
            return "withdrawn (constant current is refused on its shared channel)"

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
        strict: bool = True,
    ) -> SwitchOverReport:
        """Switch tips from constant current to constant di/dz (the paper's procedure).

        Modulation on, wait ``settle_s`` for the lock-in, average ln(A) over ``average_s``, take it
        as the di/dz set-point and swap controllers without a bump. Tips already in di/dz mode
        are left alone.

        Everything is checked before any tip starts: a tip in neither constant current nor di/dz
        raises RuntimeError, and a ``timeout_s`` shorter than ``settle_s + average_s`` (the
        switch-over itself) raises ValueError. ``timeout_s`` is rounded up to whole recorded
        blocks. A tip still switching over when it runs out goes back to constant current at its
        set-point (its state before the call; withdrawn where a shared channel refuses constant
        current); a tip withdrawn during the switch-over (e.g. a crash) stays withdrawn. With
        ``strict`` (default) any tip that did not switch raises RuntimeError naming it, with the
        :class:`SwitchOverReport` as the exception's ``report``; with ``strict=False`` the report
        is returned, with NaN set-points for the tips that did not switch.
        """
        idx = self._tips(tips)
        progress = _progress(progress)
        strict = _flag("strict", strict)
        settle_s = _real("settle_s", settle_s)
        if settle_s < 0:
            raise ValueError(f"settle_s must be >= 0, got {settle_s!r}")
        average_s = _positive("average_s", average_s)
        _positive("timeout_s", timeout_s)
        dec = self._decimation(record_rate_hz, None)
        line = _line_args(line_length_nm, line_speed_nm_per_s)
        for k in idx:
            m = self.engine.mode(k)
            if m not in (_core.ZMode.constant_current, _core.ZMode.constant_didz):
                raise RuntimeError(f"tip {k} is {m.name}: switch-over needs constant current "
                                   "(approach first)")
        todo = [k for k in idx if self.engine.mode(k) == _core.ZMode.constant_current]
        for k in todo:
            if not self.engine.tip_modulation_nm(k) > 0:
                raise ValueError(f"tip {k} has no modulation amplitude: switch-over needs modulation_V > 0")
        fs = self.sample_rate_hz
        need = max(1, round(settle_s * fs)) + max(1, round(average_s * fs))
        if todo and float(timeout_s) * fs < need - 1e-6:
            raise ValueError(f"timeout_s={timeout_s!r} is shorter than the switch-over itself (settle_s + "
                             f"average_s = {_fmt_s(need / fs)}): pass timeout_s >= {need / fs:.9g}")
        # Without a line scan the run goes in pieces and stops once idle: only a line scan's run
        # (one piece) must fit its whole timeout's record in memory.
        samples = self._samples(timeout_s, dec, name="timeout_s", whole_blocks=False,
                                check_memory=line is not None)
        p = _core.SwitchOverParams()
        p.settle_s = settle_s
        p.average_s = average_s
        started: list[int] = []
        try:
            for k in todo:
                self.engine.begin_switch_over(k, p)
                started.append(k)
        except BaseException:
            for k in started:  # all or nothing
                self._back_to_constant_current(k)
            raise
        t0 = self.time_s
        rec = self._run(samples, decimation=dec, progress=progress, label="switch-over", until_idle=True,
                        line_scan=line)
        timed_out, fate = [], {}
        for k in idx:
            late = self.engine.mode(k) == _core.ZMode.switching_over
            if late:
                fate[k] = self._back_to_constant_current(k)
            timed_out.append(late)
        switched = [self.engine.mode(k) == _core.ZMode.constant_didz for k in idx]
        report = SwitchOverReport(
            tips=idx,
            didz_setpoint_A=[self.engine.didz_setpoint_A(k) if sw else math.nan for k, sw in zip(idx, switched)],
            switched=switched,
            duration_s=self.time_s - t0,
            record=rec,
            timed_out=timed_out,
        )
        if strict and not report.ok:
            bad = []
            for k, sw, late in zip(idx, switched, timed_out):
                if sw:
                    continue
                if late:
                    bad.append(f"tip {k}: still switching over when timeout_s={timeout_s!r} ran out, {fate[k]}")
                else:
                    bad.append(f"tip {k}: {self.engine.mode(k).name}/{self.engine.status(k).name} during the "
                               f"switch-over (last event {self.engine.last_event(k).name})")
            err = RuntimeError("switch-over did not complete for every tip: " + "; ".join(bad))
            err.report = report
            raise err
        return report
