import numpy as np
import pytest

import stmarray as sa


@pytest.fixture(scope="module")
def didz_array():
    array = sa.Array.simulated(n_tips=1, seed=3)
    approach = array.approach(setpoint_A=0.5e-9, bias_V=-2.5, progress=False)
    switch = array.switch_to_didz(progress=False)
    return array, approach, switch


def test_approach_engages_constant_current(didz_array):
    _, approach, _ = didz_array
    assert approach.ok
    assert approach.coarse_steps == [0]
    assert approach.mode == ["constant_current"]


def test_switch_over_setpoint_near_the_papers_value(didz_array):
    array, _, switch = didz_array
    assert switch.switched == [True]
    assert switch.didz_setpoint_A[0] == pytest.approx(0.165e-9, rel=0.03)
    assert switch.duration_s <= 1.0
    assert array.tips[0].mode == "constant_didz"
    assert array.tips[0].didz_setpoint_A == pytest.approx(switch.didz_setpoint_A[0])


def test_run_returns_numpy_record_per_tip(didz_array):
    array, _, switch = didz_array
    rec = array.run(0.2, record_rate_hz=1000)
    assert isinstance(rec, sa.Record)
    assert rec.time_s.shape == (200,)
    for name in ("topography_nm", "current_A", "didz_raw_A", "didz_A_per_m", "u_V", "mode", "status"):
        assert getattr(rec, name).shape == (1, 200), name
    assert np.all(rec.mode == int(sa.ZMode.constant_didz))
    assert np.all(rec.status == int(sa.TipStatus.tracking))
    assert np.mean(rec.didz_raw_A) == pytest.approx(switch.didz_setpoint_A[0], rel=0.01)
    assert np.nanmean(rec.barrier_eV) == pytest.approx(2.0, rel=0.05)
    assert np.all(rec.gap_nm > 0.5)
    assert np.all(np.diff(rec.time_s) > 0)


def test_mems_actuator_array_runs():
    array = sa.Array.simulated(n_tips=1, actuator="mems", seed=5, initial_gap_nm=300)
    array.approach(progress=False)
    array.switch_to_didz(progress=False)
    rec = array.run(0.1)
    assert np.all(rec.status == int(sa.TipStatus.tracking))


def test_mems_default_modulation_is_the_papers_amplitude_at_the_tip_and_reads_the_barrier():
    # The paper's 0.8 mV moves a MEMS tip ~1.4 pm; by default a MEMS array gets the paper's
    # 0.05 nm at the tip instead, and reads the barrier (2 eV on the default surface) as well as
    # the piezotube does, noise on.
    array = sa.Array.simulated(n_tips=1, actuator="mems", seed=5, initial_gap_nm=300)
    assert array.tips[0].modulation_nm == pytest.approx(0.05, rel=1e-9)
    assert array.tips[0].modulation_V > 20e-3
    array.approach(progress=False)
    array.switch_to_didz(progress=False)
    rec = array.run(0.3, decimation=100)
    assert np.nanmean(rec.barrier_eV[0]) == pytest.approx(2.0, rel=0.02)
    assert np.nanstd(rec.barrier_eV[0]) < 0.05
    volts = sa.Array.simulated(n_tips=1, actuator="mems", modulation_V=0.8e-3)
    assert volts.tips[0].modulation_nm < 2e-3
    assert sa.Array.simulated(n_tips=1).tips[0].modulation_V == pytest.approx(0.8e-3)


def test_modulation_at_the_tip_is_settable_and_checked():
    array = sa.Array.simulated(n_tips=2, actuator="mems", channels="shared", tips_per_channel=2)
    array.plan_frequencies(band_hz=(2000, 6000))
    assert array.rejection_db is not None
    tip = array.tips[1]
    tip.modulation_nm = 0.02
    assert tip.modulation_nm == pytest.approx(0.02, rel=1e-9)
    assert array.rejection_db is None  # the plan's bounds were for the old modulation depth
    with pytest.raises(ValueError, match="reaches at most"):
        tip.modulation_nm = 0.19
    assert tip.modulation_nm == pytest.approx(0.02, rel=1e-9)
    with pytest.raises(ValueError, match="not both"):
        sa.Array.simulated(n_tips=1, modulation_V=1e-3, modulation_nm=0.01)
    with pytest.raises(ValueError, match="modulation_nm"):
        sa.Array.simulated(n_tips=1, modulation_nm=0)
    with pytest.raises(ValueError, match="reaches at most"):
        sa.Array.simulated(n_tips=1, actuator="mems", modulation_nm=0.19)
    assert sa.Array.simulated(n_tips=1, modulation_nm=0.01).tips[0].modulation_nm == pytest.approx(0.01)


def test_tip_view_controls_and_withdraw():
    array = sa.Array.simulated(n_tips=1, seed=4)
    tip = array.tips[0]
    assert tip.mode == "withdrawn"
    assert tip.frequency_hz == pytest.approx(2000.0)
    tip.set_gains(cc_ki_V_per_s=1.0)
    assert tip.gains.cc_ki_V_per_s == pytest.approx(1.0)
    with pytest.raises(IndexError):
        array.tips[5]
    array.approach(progress=False)
    tip.withdraw()
    rec = array.run(0.01)
    assert tip.mode == "withdrawn"
    assert rec.gap_nm[0, -1] > 100


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(n_tips=0), "n_tips"),
        (dict(actuator="voicecoil"), "actuator"),
        (dict(channels="optical"), "channels"),
        (dict(sample_rate_hz=-1), "sample_rate_hz"),
        (dict(lpf_order=12), "order"),
        (dict(seed=-3), "seed"),
        (dict(bias_V=100.0), "bias"),
    ],
)
def test_bad_construction_raises_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.Array.simulated(**kwargs)


def test_bad_calls_raise_clear_errors():
    array = sa.Array.simulated(n_tips=1, seed=1)
    with pytest.raises(ValueError, match="setpoint_A"):
        array.approach(setpoint_A=-1e-9)
    with pytest.raises(ValueError, match="seconds"):
        array.run(-1.0)
    with pytest.raises(RuntimeError, match="approach first"):
        array.switch_to_didz()
    with pytest.raises(IndexError):
        array.approach(tips=[3])


def test_an_exception_in_a_progress_callback_ends_the_run_and_is_raised():
    # The engine runs without the GIL, on two threads here; the callback's exception must come
    # back as itself after the run has stopped (not terminate the process).
    array = sa.Array.simulated(n_tips=256, channels="shared", tips_per_channel=4, seed=2, threads=2)
    assert array.engine.effective_threads() == 2
    calls = []

    def progress(fraction):
        calls.append(fraction)
        if fraction > 0.2:
            raise RuntimeError("stop here")

    t0 = array.engine.sample
    with pytest.raises(RuntimeError, match="stop here"):
        array.engine.run(20000, decimation=100, progress=progress)
    stopped = array.engine.sample - t0
    assert 0.2 * 20000 < stopped < 20000  # stopped at the next recorded block, not at the end
    # The array is still usable.
    array.engine.run(1000, decimation=100)
    assert array.engine.sample - t0 == stopped + 1000


def test_approach_keeps_the_constructed_bias_and_refuses_one_too_small_to_tunnel():
    array = sa.Array.simulated(n_tips=2, seed=2, bias_V=-1.0)
    with pytest.raises(ValueError, match="bias_V"):
        array.approach(bias_V=0.0, progress=False)
    with pytest.raises(ValueError, match="bias_V"):
        array.approach(bias_V=1e-9, progress=False)
    assert array.bank.bias_V(0) == -1.0 and array.tips[0].mode == "withdrawn"  # nothing changed
    array.approach(progress=False)
    assert [array.bank.bias_V(k) for k in range(2)] == [-1.0, -1.0]
    rec = array.run(0.05, decimation=100)
    # The junction law's gap for 0.5 nA at -1 V (0.824 nm), not at the paper's -2.5 V (0.888 nm).
    assert np.mean(rec.gap_nm) == pytest.approx(0.824, abs=0.01)
    array.bank.set_bias_V(1, -2.0)
    array.withdraw()
    array.run(0.05)
    with pytest.raises(ValueError, match="different biases"):
        array.approach(progress=False)


def test_switch_over_refuses_a_settle_time_shorter_than_the_lock_in_and_modulation_off_in_didz():
    array = sa.Array.simulated(n_tips=1, seed=2)
    array.approach(progress=False)
    with pytest.raises(ValueError, match="settle"):
        array.switch_to_didz(settle_s=0.0, progress=False)
    assert array.tips[0].mode == "constant_current"
    array.switch_to_didz(progress=False)
    with pytest.raises(RuntimeError, match="modulation off"):
        array.tips[0].modulation_nm = 0.0
    sp = array.tips[0].didz_setpoint_A
    array.tips[0].modulation_nm = 0.04  # the set-point follows: the tip keeps its gap
    assert array.tips[0].didz_setpoint_A < 0.85 * sp
    with pytest.raises(ValueError, match="more than the 0.2 nm"):
        sa.Array.simulated(n_tips=1, modulation_V=0.1)


@pytest.mark.parametrize("frequency_hz, modulation_nm", [(9000.0, 0.15), (6000.0, 0.2)])
def test_a_deep_modulation_ramps_in_at_switch_over_instead_of_ringing_the_piezo_into_the_surface(
        frequency_hz, modulation_nm):
    # Stepped on, the tone rang the 4 kHz Q 15 piezotube: 0.3 nm below the modulated gap, a crash.
    array = sa.Array.simulated(n_tips=1, seed=1, frequency_hz=frequency_hz, modulation_nm=modulation_nm)
    array.approach(progress=False)
    cc_gap = array.run(0.02, decimation=100).gap_nm.mean()
    switch = array.switch_to_didz(record_rate_hz=1e5, progress=False)
    assert switch.switched == [True]
    assert switch.record.gap_nm[0].min() > cc_gap - modulation_nm - 0.03


def test_records_join_only_the_same_tips_and_keep_their_decimation_on_disk(tmp_path):
    array = sa.Array.simulated(n_tips=2, seed=1, noise=False)
    a = array.run(0.01, decimation=100)
    other = sa.Array.simulated(n_tips=3, seed=1, noise=False).run(0.01, decimation=100)
    with pytest.raises(ValueError, match="tips"):
        a.concat(other)
    a.save_npz(tmp_path / "r.npz")
    saved = np.load(tmp_path / "r.npz")
    assert int(saved["decimation"]) == 100 and not bool(saved["cancelled"])
    with pytest.warns(UserWarning, match="records at"):
        array.run(0.01, record_rate_hz=7e4)  # every sample: 1e5 Hz, not 7e4


def _two_tips_in_didz(actuator, shared, *, seed, gap_nm):
    """Two noiseless tips 10 nm apart (on one preamp if shared), approached, in constant di/dz
    and settled for 0.3 s."""
    kw = dict(channels="shared", tips_per_channel=2) if shared else {}
    a = sa.Array.simulated(n_tips=2, actuator=actuator, seed=seed, initial_gap_nm=gap_nm, pitch_nm=10.0,
                           noise=False, quantization=False, **kw)
    if shared:
        a.plan_frequencies(band_hz=(10e3, 19e3), lpf_cutoff_hz=300)
    a.approach(progress=False)
    if not shared:
        a.switch_to_didz(progress=False)
    a.run(0.3)
    return a


@pytest.mark.parametrize("actuator, gap_nm, shared", [
    ("piezotube", 3.0, False), ("mems", 3.0, False), ("mems", 300.0, False), ("mems", 3.0, True)])
def test_the_didz_loop_keeps_its_designed_speed_wherever_the_actuator_holds_the_tip(actuator, gap_nm, shared):
    # An electrostatic actuator moves ~60x less per volt near full retraction than at its peak,
    # where the gains are designed: unscheduled, a MEMS loop took 262 ms (t63) to follow a 10 %
    # set-point step after a 3 nm approach, against the piezotube's 5 ms.
    a = _two_tips_in_didz(actuator, shared, seed=3, gap_nm=gap_nm)
    sp = a.tips[0].didz_setpoint_A
    a.tips[0].didz_setpoint_A = 1.1 * sp
    r = a.run(0.1, record_rate_hz=10e3)
    done = 1 - np.log(r.didz_raw_A[0] / (1.1 * sp)) / np.log(1 / 1.1)  # 0 before, 1 there
    t63_ms = 1e3 * (r.time_s[np.argmax(done > 0.632)] - r.time_s[0])
    assert 1.0 < t63_ms < 10.0
    assert abs(done[-1] - 1) < 0.01
    assert r.didz_raw_A[1, -1] == pytest.approx(a.tips[1].didz_setpoint_A, rel=1e-3)  # its mate holds


def test_lock_in_filters_that_cannot_demodulate_the_tone_and_runaway_gains_are_refused():
    # A 5 kHz LPF on a 2 kHz tone had switched over on ripple 1.7x the mean (barrier 174 eV).
    with pytest.raises(ValueError, match=r"lpf_cutoff_hz = 5000 Hz must be below 1000 Hz, half the 2000 Hz tone"):
        sa.Array.simulated(lpf_cutoff_hz=5000, frequency_hz=2000)
    with pytest.raises(ValueError, match=r"lpf_cutoff_hz = 1000 Hz must be below 1000 Hz, half the 2000 Hz tone"):
        sa.Array.simulated(lpf_cutoff_hz=1000, frequency_hz=2000)
    with pytest.raises(ValueError, match=r"hpf_cutoff_hz = 3000 Hz must be below 1000 Hz, half the 2000 Hz tone"):
        sa.Array.simulated(hpf_cutoff_hz=3000, frequency_hz=2000)
    # Below half the tone, but a first-order LPF at 990 Hz passed the 4 kHz ripple (122 eV).
    with pytest.raises(ValueError, match=r"order-1 LPF at 990 Hz rejects the mixer's ripple .* by 12\.\d+ dB"):
        sa.Array.simulated(lpf_cutoff_hz=990, lpf_order=1, frequency_hz=2000)
    sa.Array.simulated(lpf_cutoff_hz=150, lpf_order=1, frequency_hz=2000)  # 28.5 dB: fine
    a = sa.Array.simulated(lpf_cutoff_hz=999, frequency_hz=2000)  # just inside, order 8
    with pytest.raises(ValueError, match=r"lpf_cutoff_hz = 999 Hz must be below 750 Hz, half the 1500 Hz tone"):
        a.tips[0].frequency_hz = 1500.0
    assert a.tips[0].frequency_hz == 2000.0
    g = a.tips[0].gains
    designed = g.didz_ki_V_per_s
    # Loops the sampled controller cannot hold: 1e9 V/s had blinded a shared channel, and 3x the
    # designed di/dz gain (or omega_c 100 rad/s, a huge proportional gain) crashed a tip.
    for kw, match in ((dict(didz_ki_V_per_s=1e9), "didz_ki_V_per_s = 1e\\+09 V/s"),
                      (dict(didz_ki_V_per_s=3 * designed), "di/dz loop a phase margin of -"),
                      (dict(omega_c_rad_s=100.0), "phase margin"),
                      (dict(cc_ki_V_per_s=30 * g.cc_ki_V_per_s), "constant-current loop a phase margin")):
        with pytest.raises(ValueError, match=match):
            a.tips[0].set_gains(**kw)
    assert a.tips[0].gains.didz_ki_V_per_s == designed
    m = a.engine.loop_margins(0, designed, g.omega_c_rad_s, True)
    assert 40 < m["phase_margin_deg"] < 70 and m["gain_margin"] > 2 and 20 < m["crossover_hz"] < 200
    a.tips[0].set_gains(didz_ki_V_per_s=1.4 * designed)  # faster, still stable
    assert a.tips[0].gains.didz_ki_V_per_s == 1.4 * designed
    with pytest.raises(TypeError, match=r"gains must be a LoopGains .* got str 'x'"):
        a.tips[0].gains = "x"
    assert a.tips[0].gains.didz_ki_V_per_s == 1.4 * designed


def test_an_approach_that_engages_a_loop_far_from_its_set_point_says_so(monkeypatch):
    # Every tip had reported constant_didz/tracking in the error with no reason given: the hidden
    # check was the loop's ln error over the settle block.
    a = sa.Array.simulated(n_tips=2, initial_gap_nm=3.0, seed=1)
    original = type(a)._run

    def far_off(self, *args, label, **kwargs):
        rec = original(self, *args, label=label, **kwargs)
        if label == "settle":
            rec.error[0, -1] = 0.9  # as a loop still settling would leave it
        return rec

    monkeypatch.setattr(type(a), "_run", far_off)
    with pytest.raises(RuntimeError, match=r"tip 0: constant_current/tracking but still far from its set-point "
                                           r".*\|ln error\| 0\.9 >= ln 2.*left in constant_current") as e:
        a.approach(progress=False)
    assert "tip 1" not in str(e.value)
    assert e.value.report.engaged == [False, True]
    assert all(type(x) is bool for x in e.value.report.engaged)
    assert a.tips[0].mode == "constant_current"  # left engaged, as the message says


@pytest.mark.parametrize("actuator, shared, factor", [
    ("piezotube", False, 2.0), ("piezotube", False, 0.5), ("mems", False, 2.0), ("piezotube", True, 1.5)])
def test_an_amplitude_change_in_constant_didz_leaves_the_gap_where_it_was(actuator, shared, factor):
    # The set-point had stepped with the amplitude while the lock-in reads it through its LPFs:
    # doubling a piezotube tip's modulation moved it 37 pm before the loop caught up.
    def gap(change):
        a = _two_tips_in_didz(actuator, shared, seed=2, gap_nm=3.0)
        sp = a.tips[0].didz_setpoint_A
        if change:
            a.tips[0].modulation_nm = a.tips[0].modulation_nm * factor
            assert a.tips[0].didz_setpoint_A != sp  # the destination, at once
        # Blocks of about whole periods of the tone, so they average the modulation out.
        periods = 1e5 / a.tips[0].frequency_hz
        d = round(round(200 / periods) * periods)
        return a.run(d * 100 / 1e5, decimation=d).gap_nm, a
    (base, _), (moved, a) = gap(False), gap(True)
    dz_pm = 1e3 * (moved - base)
    assert np.abs(dz_pm[0]).max() < 2.0  # was 37 pm for 2x (now ~0.8)
    assert abs(dz_pm[0, -1]) < 0.3
    assert np.abs(dz_pm[1]).max() < 0.5  # the other tip
    assert a.tips[0].mode == "constant_didz" and a.tips[0].status == "tracking"
