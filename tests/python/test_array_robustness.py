"""Robustness of the Array API: refused calls say what was wrong and leave the array as it was;
no argument is silently coerced; procedures that do not finish leave their tips in a safe state.

Small arrays, short runs, seeded: the whole file runs in a few seconds."""

import math

import numpy as np
import pytest

import stmarray as sa


def _engaged_pair():
    array = sa.Array.simulated(n_tips=2, seed=1)
    array.approach(progress=False)
    assert [t.mode for t in array.tips] == ["constant_current"] * 2
    return array


# 1 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "seconds, kwargs, expect",
    [
        (0.0005, {}, ["50 samples", "blocks of 100 samples", "0.001 s (1 block)", "decimation=50"]),
        (0.00155, {}, ["155 samples", "0.001 s (1 block) or 0.002 s (2 blocks)", "decimation=31"]),
        (0.001, dict(decimation=2**62), ["100 samples", "decimation=100"]),
        (0.000015, dict(decimation=1), ["1.5 samples", "whole number of samples"]),
    ],
)
def test_run_refuses_a_duration_that_is_not_whole_recorded_blocks(seconds, kwargs, expect):
    array = sa.Array.simulated(n_tips=2, seed=1)
    with pytest.raises(ValueError, match="recorded blocks") as err:
        array.run(seconds, **kwargs)
    for text in expect:
        assert text in str(err.value)
    assert array.time_s == 0.0  # nothing ran


def test_consecutive_whole_block_runs_join_without_gaps_and_timeouts_round_up():
    array = sa.Array.simulated(n_tips=2, seed=1)
    rec = array.run(0.002).concat(array.run(0.003)).concat(array.run(0.0015, decimation=50))
    assert rec.current_A.shape == (2, 5 + 3)
    assert np.allclose(np.diff(rec.time_s[:5]), 1e-3)
    assert array.time_s == pytest.approx(rec.time_s[-1])
    # A procedure's timeout is an upper bound: rounded up to whole blocks, never refused.
    report = array.approach(timeout_s=0.0155, progress=False, strict=False)
    assert report.timed_out == [True, True]


# 2 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "origin, exc, match",
    [
        ((math.nan, 0.0), ValueError, "finite"),
        ((0.0, math.inf), ValueError, "finite"),
        ((1.0,), ValueError, "two numbers"),
        ("ab", TypeError, "two numbers"),
    ],
)
def test_line_origin_must_be_two_finite_numbers(origin, exc, match):
    array = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(exc, match=match):
        array.run(0.001, line_length_nm=1.0, line_speed_nm_per_s=10.0, line_origin_nm=origin)
    assert array.time_s == 0.0
    array.run(0.001)
    assert np.all(np.isfinite(array.bank.true_x_nm))
    with pytest.raises(ValueError, match="line scan"):
        array.run(0.001, line_origin_nm=(1.0, 2.0))  # an origin without a line is a mistake
    array.run(0.001, line_length_nm=1.0, line_speed_nm_per_s=10.0, line_origin_nm=(1.0, 2.0))
    assert np.all(np.isfinite(array.bank.true_x_nm))


# 3 ------------------------------------------------------------------------------------------
def test_approach_checks_every_tip_before_starting_any():
    array = sa.Array.simulated(n_tips=2, seed=1)
    array.approach(tips=[1], progress=False)
    t = array.time_s
    with pytest.raises(RuntimeError, match="tip 1: approach needs a withdrawn tip; it is constant_current"):
        array.approach(tips=[0, 1], progress=False)
    assert array.tips[0].mode == "withdrawn"
    assert array.tips[1].mode == "constant_current"
    assert array.time_s == t


def test_approach_timeout_withdraws_the_unfinished_tips_strict_or_not():
    array = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(RuntimeError, match="timeout_s=0.01 ran out, withdrawn") as err:
        array.approach(timeout_s=0.01, progress=False)
    assert err.value.report.timed_out == [True]
    assert array.tips[0].mode == "withdrawn"
    rec = array.run(0.01)  # nothing keeps moving it
    assert np.all(rec.mode == int(sa.ZMode.withdrawn))
    assert np.ptp(rec.u_V) == 0.0

    report = array.approach(timeout_s=0.01, progress=False, strict=False)
    assert not report.ok and report.timed_out == [True]
    assert report.mode == ["withdrawn"] and array.tips[0].mode == "withdrawn"
    assert "timed out" in repr(report)


def test_a_long_procedure_timeout_needs_no_record_memory():
    # The timeout is an upper bound: the approach runs in pieces and stops once engaged, instead
    # of reserving a record for the whole timeout up front (std::bad_alloc before).
    array = sa.Array.simulated(n_tips=1, seed=1)
    report = array.approach(timeout_s=1e9, progress=False)
    assert report.ok and report.duration_s < 3.0
    switch = array.switch_to_didz(timeout_s=1e9, progress=False)
    assert switch.switched == [True] and switch.record.time_s.shape == (600,)


# 4 ------------------------------------------------------------------------------------------
def test_switch_over_timeout_shorter_than_the_procedure_is_refused_before_anything_runs():
    array = _engaged_pair()
    t = array.time_s
    with pytest.raises(ValueError, match=r"settle_s \+ average_s = 0.6 s"):
        array.switch_to_didz(timeout_s=0.01, progress=False)
    assert [tip.mode for tip in array.tips] == ["constant_current"] * 2
    assert array.time_s == t


def test_switch_over_cut_short_returns_tips_to_constant_current_and_reports_nan(monkeypatch):
    array = _engaged_pair()
    # Cut the run short (as a timeout would): only 0.1 s of the 0.6 s switch-over runs.
    real = array._samples
    monkeypatch.setattr(array, "_samples", lambda *a, **k: min(real(*a, **k), 10000))
    with pytest.raises(RuntimeError, match="still switching over.*returned to constant current") as err:
        array.switch_to_didz(progress=False)
    assert err.value.report.timed_out == [True, True]
    assert [tip.mode for tip in array.tips] == ["constant_current"] * 2
    report = array.switch_to_didz(progress=False, strict=False)
    assert report.switched == [False, False]
    assert all(math.isnan(v) for v in report.didz_setpoint_A)
    rec = array.run(0.02)  # the loops still hold the current
    assert np.all(rec.mode == int(sa.ZMode.constant_current))


def test_switch_over_a_tip_lost_during_the_procedure_raises_or_gets_nan():
    array = _engaged_pair()
    array.tips[1].setpoint_A = 0.5e-11  # the present current is 100x too high: a crash
    with pytest.raises(RuntimeError, match="tip 1: withdrawn/tip_crash") as err:
        array.switch_to_didz(settle_s=0.1, average_s=0.05, progress=False)
    assert err.value.report.switched == [True, False]
    assert math.isnan(err.value.report.didz_setpoint_A[1])
    assert array.tips[0].mode == "constant_didz"
    assert array.tips[1].mode == "withdrawn"

    other = _engaged_pair()
    other.tips[1].setpoint_A = 0.5e-11
    report = other.switch_to_didz(settle_s=0.1, average_s=0.05, progress=False, strict=False)
    assert report.switched == [True, False]
    assert report.didz_setpoint_A[0] == pytest.approx(0.165e-9, rel=0.05)
    assert math.isnan(report.didz_setpoint_A[1])


# 5 ------------------------------------------------------------------------------------------
def test_an_unapplied_frequency_plan_does_not_become_the_arrays_plan():
    array = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=1)
    tones = [t.frequency_hz for t in array.tips]
    plan = array.plan_frequencies(apply=False)
    assert array.frequency_plan is None
    assert [t.frequency_hz for t in array.tips] == tones
    assert list(plan.frequencies_hz) != tones
    applied = array.plan_frequencies()
    assert array.frequency_plan is applied
    assert [t.frequency_hz for t in array.tips] == pytest.approx(list(applied.frequencies_hz))
    array.plan_frequencies(apply=False, band_hz=(2.5e3, 9e3))
    assert array.frequency_plan is applied


# 6 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "n_tips, tips_per_channel, gain_V_per_A",
    [(4, 9, 1e9), (3, 300, 1e9), (8, 8, 1e9), (20, 300, 4.0 / 20e-9), (20, 10, 4.0 / 10e-9)],
)
def test_default_preamp_gain_follows_the_largest_channel_actually_built(n_tips, tips_per_channel, gain_V_per_A):
    array = sa.Array.simulated(n_tips=n_tips, channels="shared", tips_per_channel=tips_per_channel)
    assert array.bank.config.preamp.gain_V_per_A == pytest.approx(gain_V_per_A)


# 7 ------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "kwargs, exc, match",
    [
        (dict(n_tips=2.7), ValueError, "n_tips"),
        (dict(n_tips="3"), TypeError, "n_tips"),
        (dict(n_tips=True), TypeError, "n_tips"),
        (dict(n_tips=10**20), ValueError, r"n_tips must be in \[1, "),
        (dict(seed=2**64), ValueError, r"seed must be in \[0, 18446744073709551615\]"),
        (dict(seed=1.5), ValueError, "seed"),
        (dict(lpf_order=2.9), ValueError, "lpf_order"),
        (dict(noise="no"), TypeError, "noise must be True or False"),
        (dict(quantization=1), TypeError, "quantization"),
        (dict(first_tip_id=-1), ValueError, "first_tip_id"),
        (dict(channels="shared", tips_per_channel=2.5), ValueError, "tips_per_channel"),
        (dict(bias_V=True), TypeError, "bias_V"),
        (dict(threads="2"), TypeError, "threads"),
        (dict(calibration_errors="yes"), TypeError, "calibration_errors"),
        (dict(surface="corrugated"), TypeError, "surface must be a surface object"),
        (dict(self_capacitance_F=-1e-15), ValueError, r"self_capacitance_F must be in \[0, 1 nF\).*got -1e-15"),
        (dict(neighbour_capacitance_F=2e-9), ValueError, r"neighbour_capacitance_F must be in \[0, 1 nF\)"),
    ],
)
def test_construction_arguments_are_not_coerced(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        sa.Array.simulated(**kwargs)


def test_integer_like_arguments_that_are_whole_are_accepted():
    array = sa.Array.simulated(n_tips=np.int64(2), seed=np.uint64(3), lpf_order=8.0, noise=np.bool_(False))
    assert array.n_tips == 2
    assert array.tips[np.int32(1)].index == 1
    assert array.run(0.001, decimation=np.int64(50)).time_s.shape == (2,)


def test_call_arguments_are_not_coerced():
    array = sa.Array.simulated(n_tips=3, seed=1)
    with pytest.raises(TypeError, match="tip indices"):
        array.tips[1.9]
    with pytest.raises(TypeError, match="tip indices"):
        array.tips["2"]
    with pytest.raises(TypeError, match="tips must hold integer"):
        array.withdraw(tips=[1.0])
    with pytest.raises(ValueError, match="decimation"):
        array.run(0.001, decimation=1.5)
    with pytest.raises(TypeError, match="seconds"):
        array.run(True)
    with pytest.raises(TypeError, match="frequency_hz"):
        array.tips[0].frequency_hz = True
    with pytest.raises(TypeError, match="progress"):
        array.run(0.001, progress="no")
    with pytest.raises(TypeError, match="strict"):
        array.approach(strict="no", progress=False)
    with pytest.raises(TypeError, match="apply"):
        array.plan_frequencies(apply=0)
    with pytest.raises(ValueError, match=r"memory"):
        array.run(1e12)
    with pytest.raises(ValueError, match=r"2\*\*63"):
        array.run(1e15)
    assert array.time_s == 0.0
    assert array.tips[0].frequency_hz == pytest.approx(2000.0)
    assert [t.mode for t in array.tips] == ["withdrawn"] * 3


# 8 ------------------------------------------------------------------------------------------
def test_record_rate_and_decimation_together_are_refused():
    array = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(ValueError, match="record_rate_hz or decimation, not both"):
        array.run(0.01, record_rate_hz=1000, decimation=10)
    with pytest.raises(ValueError, match="above the sample rate"):
        array.run(0.01, record_rate_hz=1e6)
    assert array.time_s == 0.0
    assert array.run(0.01, record_rate_hz=2000).time_s.shape == (20,)


# 9 ------------------------------------------------------------------------------------------
def test_tip_views_compare_equal_and_index_like_a_python_sequence():
    array = sa.Array.simulated(n_tips=4, seed=1)
    tips = array.tips
    assert tips[2] == tips[2] and tips[2] != tips[1]
    assert tips.index(tips[2]) == 2
    assert tips[0] in tips
    assert len({tips[1], tips[1], tips[3]}) == 2
    assert tips[-1] == tips[3] and tips[-1].index == 3
    assert tips[-4] == tips[0]
    with pytest.raises(IndexError, match="tip index -5"):
        tips[-5]
    other = sa.Array.simulated(n_tips=4, seed=1)
    assert other.tips[0] != tips[0] and other.tips[0] not in tips
    # tips= takes indices 0..n-1 and views of this array; negatives and repeats are refused.
    array.withdraw(tips=tips[1:3])
    with pytest.raises(IndexError, match="no negative"):
        array.withdraw(tips=[-1])
    with pytest.raises(ValueError, match="more than once"):
        array.withdraw(tips=[0, 0])
    with pytest.raises(ValueError, match="another array"):
        array.withdraw(tips=[other.tips[0]])


# 10 -----------------------------------------------------------------------------------------
def test_barrier_is_nan_on_shared_channels_as_the_record_documents():
    doc = sa.Record.__doc__
    assert "barrier_eV" in doc and "NaN" in doc and "shared channel" in doc
    array = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, seed=3, initial_gap_nm=2.0)
    array.plan_frequencies()
    array.approach(progress=False)
    rec = array.run(0.02)
    assert np.all(rec.mode == int(sa.ZMode.constant_didz))
    assert np.all(np.isnan(rec.barrier_eV))
    assert np.all(np.isfinite(rec.didz_raw_A))


# Engine-side refusals, as Python sees them -----------------------------------------------------
@pytest.mark.parametrize("name", ["mode", "status", "last_event", "event_time_s", "coarse_steps_taken",
                                  "busy", "gains", "lock_in_params", "cc_setpoint_A", "safety"])
@pytest.mark.parametrize("tip", [2, -1, 10**10])
def test_engine_accessors_refuse_a_tip_out_of_range(name, tip):
    array = sa.Array.simulated(n_tips=2, seed=1)
    with pytest.raises(IndexError, match=f"tip {tip} is out of range: this engine has 2 tips"):
        getattr(array.engine, name)(tip)


def test_retuning_a_tip_in_didz_is_refused_and_setting_its_present_tone_is_a_no_op():
    array = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=3,
                               initial_gap_nm=20)
    array.plan_frequencies()
    array.approach(progress=False)
    array.switch_to_didz(progress=False)
    array.run(0.02)
    f = [t.frequency_hz for t in array.tips]
    array.tips[0].frequency_hz = f[0]  # the present tone: nothing restarts
    with pytest.raises(RuntimeError, match="tip 1: cannot change its modulation while it is constant_didz"):
        array.tips[1].frequency_hz = f[1] + 100.0
    with pytest.raises(RuntimeError, match="cannot apply a frequency plan"):
        array.plan_frequencies(band_hz=(3e3, 12e3))
    plan = array.frequency_plan
    assert [t.frequency_hz for t in array.tips] == f
    array.run(0.1)
    assert [t.mode for t in array.tips] == ["constant_didz"] * 4  # nothing was restarted
    assert array.frequency_plan is plan
    array.tips[1].hold()
    array.tips[1].frequency_hz = f[1] + 100.0  # a held tip may be retuned
    assert array.tips[1].frequency_hz == f[1] + 100.0


def test_frequency_plans_keep_tones_off_the_piezotube_resonance():
    array = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=1)
    req = array.engine.frequency_plan_request()
    assert req.actuator_resonance_hz == pytest.approx(4000.0)
    assert req.resonance_guard_2f is True  # every 2f kept clear, whatever the actuator
    plan = array.plan_frequencies()
    assert all(abs(f - 4000.0) >= 500.0 for f in plan.frequencies_hz), plan.frequencies_hz
    assert all(abs(2 * f - 4000.0) >= 500.0 for f in plan.frequencies_hz), plan.frequencies_hz
    # 2f on the resonance only with the explicit opt-out: in 1.8-2.2 kHz every 2f is within
    # 400 Hz of 4 kHz.
    one = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(sa.InfeasiblePlanError, match="for f and 2f"):
        one.plan_frequencies(band_hz=(1.8e3, 2.2e3), apply=False)
    loose = one.plan_frequencies(band_hz=(1.8e3, 2.2e3), resonance_guard_2f=False, apply=False)
    assert abs(2 * loose.frequencies_hz[0] - 4000.0) < 500.0
    mems = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, actuator="mems", seed=1)
    r = mems.engine.frequency_plan_request()
    assert r.resonance_guard_2f is True and r.actuator_resonance_hz > 0
    rc = array.plan_frequencies(lpf_kind="rc_cascade", lpf_cutoff_hz=100.0, apply=False)
    assert "RC cascade" in rc.describe()
    with pytest.raises(ValueError, match="lpf_kind must be"):
        array.plan_frequencies(lpf_kind="bessel", apply=False)


def test_barrier_is_nan_while_the_modulation_is_off_and_finite_in_didz():
    array = sa.Array.simulated(n_tips=1, seed=3, initial_gap_nm=2.0)
    array.approach(progress=False)  # constant current: modulation off
    rec = array.run(0.02)
    assert np.all(rec.mode == int(sa.ZMode.constant_current))
    assert np.all(np.isnan(rec.barrier_eV))
    array.switch_to_didz(progress=False)
    rec = array.run(0.05)
    assert np.all(rec.mode == int(sa.ZMode.constant_didz))
    assert np.all(np.isfinite(rec.barrier_eV)) and 0.5 < np.median(rec.barrier_eV) < 8.0


def test_the_engine_binding_refuses_a_record_that_cannot_fit_and_a_non_finite_line_origin():
    array = sa.Array.simulated(n_tips=2, seed=1)
    with pytest.raises(ValueError, match="record less often"):
        array.engine.run(10**15, 1)
    with pytest.raises(ValueError, match="origin must be finite"):
        array.engine.run(100, 100, line_scan=(1.0, 10.0, math.nan, 0.0))
    assert array.time_s == 0.0


# Runs and threads ----------------------------------------------------------------------------
def test_calls_from_another_thread_while_a_run_steps_are_refused_not_raced():
    import threading
    import time

    array = sa.Array.simulated(n_tips=64, seed=3, initial_gap_nm=3.0, pitch_nm=2.0)
    array.approach(progress=False)
    stop = threading.Event()

    def progress(f):
        if stop.is_set():
            raise KeyboardInterrupt  # ends the run at this callback

    def long_run():
        try:
            array.engine.run(10_000_000, decimation=1000, progress=progress)
        except KeyboardInterrupt:
            pass

    t = threading.Thread(target=long_run)
    t.start()
    calls = {"set_surface": lambda: array.bank.set_surface(array.surface),
             "withdraw": lambda: array.tips[0].withdraw(),
             "run": lambda: array.engine.run(100)}
    errors = {}
    deadline = time.monotonic() + 30
    while not array.engine.running() and time.monotonic() < deadline:
        time.sleep(0.001)
    # Any time during the run, in its callbacks' windows too (the surface cache was freed under
    # the step from one of them): 200 rounds of each call, every one refused.
    refused = {name: 0 for name in calls}
    for _ in range(200):
        for name, call in calls.items():
            try:
                call()
            except RuntimeError as e:
                errors[name] = str(e)
                refused[name] += 1
        time.sleep(0.0005)
    still_running = array.engine.running()
    stop.set()
    t.join()
    assert still_running
    assert refused == {name: 200 for name in calls}, refused
    assert "stepping this tip bank" in errors["set_surface"]
    assert "ArrayEngine::withdraw: a run is stepping this engine" in errors["withdraw"]
    assert "already in progress" in errors["run"]
    assert array.tips[0].mode == "constant_current"   # the refused withdraw changed nothing
    assert not array.engine.running()
    # A run called from a run's own progress callback is refused too, and the outer run completes.
    seen = []

    def nested(f):
        if not seen:
            try:
                array.engine.run(100)
            except RuntimeError as e:
                seen.append(str(e))
    t0 = array.time_s
    d = array.engine.run(2000, decimation=100, progress=nested)
    assert d["samples"] == 2000 and math.isclose(array.time_s - t0, 0.02)
    assert seen and "already in progress" in seen[0]


# Shared channels: constant current keeps mates away ---------------------------------------------
def test_a_mate_cannot_approach_while_a_tip_holds_constant_current_on_the_shared_channel():
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, seed=5, initial_gap_nm=3)
    a.plan_frequencies()
    a.approach(progress=False)
    a.tips[1].withdraw()
    a.run(0.05)
    a.engine.engage_constant_current(0, 0.5e-9)
    bias = a.bank.bias_V(1)
    with pytest.raises(RuntimeError, match="tip 0, on the same current channel, is constant_current"):
        a.approach(tips=[1], bias_V=-1.0, progress=False)
    assert [t.mode for t in a.tips] == ["constant_current", "withdrawn"]
    assert a.bank.bias_V(1) == bias


def test_a_refused_multi_tip_approach_leaves_every_tip_as_it_was():
    a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, seed=5, initial_gap_nm=3)
    a.plan_frequencies()
    a.approach(progress=False)
    a.withdraw()
    a.run(0.05)
    a.tips[2].frequency_hz = a.tips[1].frequency_hz + 5.0   # tips 1 and 2 cannot be told apart
    before = [(t.mode, t.status, t.last_event, a.bank.bias_V(t.index)) for t in a.tips]
    with pytest.raises(ValueError, match="could not be told apart"):
        a.approach(bias_V=-1.0, tips=[0, 1], progress=False)
    assert [(t.mode, t.status, t.last_event, a.bank.bias_V(t.index)) for t in a.tips] == before


def test_a_held_tip_with_coupled_neighbours_approaches_without_throwing_them_off():
    a = sa.Array.simulated(n_tips=6, seed=5, initial_gap_nm=3.0, grid_cols=3, mechanical_coupling=1e-2)
    a.plan_frequencies()
    a.approach(progress=False)
    a.switch_to_didz(settle_s=0.1, average_s=0.05, progress=False)
    a.run(0.05)
    z0 = a.run(0.01).topography_nm[:, -1]
    a.tips[4].hold()
    a.approach(tips=[4], progress=False, strict=False, timeout_s=0.05)
    r = a.run(0.3)
    others = [k for k in range(6) if k != 4]
    assert all(a.tips[k].status == "tracking" for k in others), [(t.mode, t.status) for t in a.tips]
    assert np.abs(r.topography_nm[others, -1] - z0[others]).max() < 0.5


# Hold, error, plan warnings, durations ---------------------------------------------------------
def test_hold_keeps_the_modulation_so_the_lock_in_keeps_reading():
    a = sa.Array.simulated(n_tips=2, seed=2, initial_gap_nm=3.0)
    a.approach(progress=False)
    a.switch_to_didz(settle_s=0.1, average_s=0.05, progress=False)
    reading = a.run(0.05).didz_raw_A[1, -1]
    a.tips[1].hold()
    r = a.run(0.05)
    assert a.tips[1].mode == "hold"
    assert r.didz_raw_A[1, -1] == pytest.approx(reading, rel=0.05)
    assert np.isfinite(r.barrier_eV[1, -1])
    # engage_didz needs a lock-in that reads something: with the modulation off it is refused.
    a.engine.hold(0, False)
    a.run(0.05)
    with pytest.raises(RuntimeError, match="modulation is off"):
        a.engine.engage_didz(0, 1e-10)


def test_the_error_record_is_zero_once_a_tip_leaves_its_loop():
    a = sa.Array.simulated(n_tips=2, seed=2, initial_gap_nm=3.0)
    a.approach(setpoint_A=0.5e-9, progress=False)
    a.tips[0].setpoint_A = 0.7e-9   # an error the loop is still working off
    a.tips[0].withdraw()
    r = a.run(0.02)
    assert np.all(r.error[0] == 0.0)


def test_a_plan_whose_tones_need_more_modulation_than_the_dac_leaves_warns():
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=1)
    asked = [a.engine.tip_modulation_nm(k) for k in range(4)]
    with pytest.warns(UserWarning, match="lost modulation amplitude"):
        a.plan_frequencies(band_hz=(30e3, 45e3))
    assert all(a.engine.tip_modulation_nm(k) < 0.8 * asked[k] for k in range(4))
    import warnings
    with warnings.catch_warnings():   # a plan in a band that fits gets the modulation back
        warnings.simplefilter("error")
        a.plan_frequencies()
    assert [a.engine.tip_modulation_nm(k) for k in range(4)] == pytest.approx(asked, rel=1e-9)
    b = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        b.plan_frequencies()


def test_durations_in_float32_and_empty_runs_join_like_any_other():
    a = sa.Array.simulated(n_tips=2, seed=2)
    r = a.run(np.float32(0.01))
    assert r.time_s.size == 10
    empty = a.run(0)
    assert empty.gap_nm is not None and empty.gap_nm.shape == (2, 0)
    joined = empty.concat(a.run(0.002))
    assert joined.gap_nm is not None and joined.gap_nm.shape == (2, 2)


# QA round: inputs that crashed, ran wrong or wrote half ---------------------------------------
def test_the_raw_engine_checks_the_tip_of_z_gain():
    e = sa.Array.simulated(n_tips=2, seed=1).engine
    assert e.z_gain_nm_per_V(1) > 0
    for k in (2, -1, 10**6):  # had read out of bounds (10**6: a segfault)
        with pytest.raises(IndexError, match="out of range"):
            e.z_gain_nm_per_V(k)


def test_a_new_tone_that_would_move_the_tip_past_the_limit_is_refused():
    a = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(ValueError, match="0.2 nm allowed"):
        a.tips[0].frequency_hz = 4e3  # the piezotube's resonance: 0.8 mV is 0.56 nm there
    assert a.tips[0].frequency_hz == 2e3 and a.tips[0].modulation_nm < 0.2
    b = sa.Array.simulated(n_tips=1, seed=1, actuator="mems")
    with pytest.raises(ValueError, match="nm at the tip"):
        b.tips[0].frequency_hz = 25e3


def test_empty_tip_selections_are_refused_not_taken_for_every_tip():
    a = sa.Array.simulated(n_tips=2, seed=1, initial_gap_nm=2)
    for call in (lambda: a.approach(tips=[], progress=False),
                 lambda: a.scan(tips=[], tile_nm=2, pixels=8, speed_nm_per_s=10, progress=False),
                 lambda: a.withdraw(tips=[])):
        with pytest.raises(ValueError, match="tips is empty"):
            call()
    assert a.time_s == 0.0


def test_approach_and_line_scans_refuse_speeds_and_places_they_cannot_keep():
    a = sa.Array.simulated(n_tips=1, seed=1, initial_gap_nm=50)
    with pytest.raises(ValueError, match="at most 400"):
        a.approach(speed_nm_per_s=1e4, progress=False)  # had crashed the tip
    with pytest.raises(ValueError, match="scanner field"):
        a.run(0.01, line_length_nm=5, line_speed_nm_per_s=10, line_origin_nm=(1e9, 1e9))
    with pytest.raises(ValueError, match="scanner field"):
        a.run(0.01, line_length_nm=1e6, line_speed_nm_per_s=1e4)
    with pytest.raises(ValueError, match="at most 100000"):
        a.run(0.01, line_length_nm=5, line_speed_nm_per_s=1e9)
    assert a.time_s == 0.0
    a.run(0.001, line_length_nm=5, line_speed_nm_per_s=10, line_origin_nm=(1.0, 2.0))


def test_a_scan_too_slow_to_count_is_refused_before_anything_moves():
    a = sa.Array.simulated(n_tips=1, seed=1, initial_gap_nm=2)
    a.approach(progress=False)
    t = a.time_s
    for speed in (1e-14, 1e-15):  # had overflowed into one sample a pixel (1e5 nm/s and more)
        with pytest.raises(ValueError, match="scan faster"):
            a.scan(progress=False, tile_nm=2, pixels=2, speed_nm_per_s=speed)
    assert a.time_s == t


def test_scan_arguments_are_checked_for_type_before_the_scan_starts():
    a = sa.Array.simulated(n_tips=1, seed=1, initial_gap_nm=2)
    a.approach(progress=False)
    t = a.time_s
    bad = [dict(tile_nm=True), dict(tile_nm="2"), dict(line_settle_s=True), dict(job_id=None),
           dict(on_line=5)]
    for kw in bad:
        with pytest.raises(TypeError):
            a.scan(progress=False, pixels=8, speed_nm_per_s=10, **{"tile_nm": 2, **kw})
    assert a.time_s == t  # on_line=5 had scanned 0.5 s before it failed


def test_a_tone_too_shallow_to_detect_on_a_shared_channel_is_refused_at_approach():
    a = sa.Array.simulated(n_tips=2, seed=1, channels="shared", tips_per_channel=2, initial_gap_nm=3,
                           modulation_nm=1e-6)
    a.plan_frequencies()
    with pytest.raises(ValueError, match="at least 0.001 nm"):
        a.approach(progress=False)  # had driven both tips into the surface
    assert a.time_s == 0.0


def test_records_join_only_in_time_order_and_with_the_same_fields():
    a = sa.Array.simulated(n_tips=2, seed=1, noise=False)
    r1, r2 = a.run(0.01), a.run(0.01)
    assert r1.concat(r2).time_s.size == 20
    with pytest.raises(ValueError, match="time order"):
        r2.concat(r1)
    with pytest.raises(ValueError, match="time order"):
        r1.concat(r1)
    with pytest.raises(TypeError, match="another Record"):
        r1.concat(5)
    r3 = a.run(0.01)
    r3.gap_nm = None  # a record without the simulation's truth (e.g. from a hardware bank)
    with pytest.raises(ValueError, match="gap_nm"):
        r2.concat(r3)


def test_counts_and_seeds_are_not_truncated_or_coerced():
    # 1.5 had given seed 1's surface, order 2.5 order 2, True order 1, 2.7 harmonics 2.
    with pytest.raises(ValueError, match="whole number"):
        sa.Surface.si100_h(seed=1.5)
    with pytest.raises(TypeError, match="bool"):
        sa.Surface.si100_h(seed=True)
    with pytest.raises(TypeError, match="size_nm"):
        sa.Surface.si100_h(size_nm="50")
    assert sa.Surface.si100_h(size_nm=np.float32(50), seed=np.int64(2)).size_nm == (50.0, 50.0)
    with pytest.raises(ValueError, match="whole number"):
        sa.dsp.LockIn(lpf_order=2.5)
    with pytest.raises(TypeError, match="bool"):
        sa.dsp.LockIn(lpf_order=True)
    with pytest.raises(ValueError, match="whole number"):
        sa.dsp.NotchBank(harmonics=2.7)
    assert sa.dsp.LockIn(lpf_order=4.0).lpf_order == 4


def test_zero_dimensional_arrays_are_taken_as_their_value():
    a = sa.Array.simulated(n_tips=2, seed=1)
    a.withdraw(tips=np.array(1))
    assert sa.dsp.NotchBank(frequencies_hz=np.array(2e3)).frequencies_hz == [2e3]


def test_gsf_refuses_values_float32_cannot_hold_and_topologies_check_their_channel(tmp_path):
    with pytest.raises(ValueError, match="float32"):
        sa.io.write_gsf(tmp_path / "big.gsf", np.full((2, 2), 1e300), pixel_nm=0.1)  # had become inf
    assert not (tmp_path / "big.gsf").exists()
    sa.io.write_gsf(tmp_path / "ok.gsf", np.array([[np.nan, 1.0], [2.0, -3e38]]), pixel_nm=0.1)
    topo = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=2, seed=1).bank.topology
    assert list(topo.tips_on(1)) == [2, 3]
    with pytest.raises(IndexError, match="out of range"):
        topo.tips_on(9)


def test_plan_frequencies_names_the_python_argument_and_the_valid_range():
    array = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, seed=1)
    with pytest.raises(ValueError, match=r"band_hz = \(9000, 2000\) Hz is invalid: the low edge band_hz\[0\]"):
        array.plan_frequencies(band_hz=(9e3, 2e3))
    with pytest.raises(ValueError, match=r"band_hz\[1\] = 60000 Hz is invalid: .*Nyquist"):
        array.plan_frequencies(band_hz=(2e3, 60e3))
    with pytest.raises(ValueError, match=r"lpf_order must be in \[1, 8\]"):
        array.plan_frequencies(lpf_order=10**12)
    with pytest.raises(ValueError, match=r"harmonics must be in \[1, 100\]"):
        array.plan_frequencies(harmonics=10**10)
    with pytest.raises(ValueError, match=r"intermod_order must be in \[0, 10\]"):
        array.plan_frequencies(intermod_order=11)
    with pytest.raises(ValueError, match=r"lpf_cutoff_hz = 1e-09 is invalid; it must lie in \[0.1, 50000\)"):
        array.plan_frequencies(lpf_cutoff_hz=1e-9)
    with pytest.raises(ValueError, match=r"resonance_guard_hz = 0 is invalid; it must be > 0 with an actuator"):
        array.plan_frequencies(resonance_guard_hz=0)
    # Nearer than the LPF cutoff, the resonance would sit inside a tone's passband.
    with pytest.raises(ValueError, match=r"resonance_guard_hz = 1e-09 is invalid; it must be at least "
                                         r"lpf_cutoff_hz \(300 Hz\)"):
        array.plan_frequencies(resonance_guard_hz=1e-9)
    assert array.frequency_plan is None  # nothing applied by a refused call
    # Left out, the guard widens with the LPF.
    wide = array.plan_frequencies(band_hz=(2e3, 20e3), lpf_cutoff_hz=600.0, apply=False)
    res = array.engine.frequency_plan_request(False).actuator_resonance_hz
    assert all(abs(f - res) >= 600.0 for f in wide.frequencies_hz)
