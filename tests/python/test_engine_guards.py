"""Guards on what a setter may change under a running loop: a refused tone, a bias that does not
tunnel, a set-point the channel cannot carry, and exceptions from signal handlers during a run."""

import signal

import numpy as np
import pytest

import stmarray as sa


def _engaged(n_tips=2, **kwargs):
    a = sa.Array.simulated(n_tips=n_tips, seed=4, initial_gap_nm=4.0, **kwargs)
    if kwargs.get("channels") == "shared":
        a.plan_frequencies()
    a.approach(progress=False)
    return a


def test_a_refused_tone_leaves_the_amplitude_and_its_calibration_as_they_were():
    a = sa.Array.simulated(n_tips=2, seed=1)
    e = a.engine
    before = (e.modulation_frequency_hz(0), e.modulation_amplitude_V(0), e.tip_modulation_nm(0),
              e.requested_modulation_nm(0))
    for f, v in [(400.0, 0.0), (500.0, 0.4e-3)]:  # the 300 Hz LPF is not below half of either
        with pytest.raises(ValueError, match=rf"must be below {f / 2:g} Hz, half the {f:g} Hz tone"):
            e.set_modulation(0, f, v)
        assert (e.modulation_frequency_hz(0), e.modulation_amplitude_V(0), e.tip_modulation_nm(0),
                e.requested_modulation_nm(0)) == before
    # A negative amplitude is refused; leaving it out keeps the present one.
    with pytest.raises(ValueError, match=r"modulation amplitude must be in \[0, 0.1\] V, got -0.0005 \(leave it out"):
        e.set_modulation(0, 2.5e3, -0.5e-3)
    assert e.modulation_amplitude_V(0) == before[1]
    # The tip still switches over at the paper's set-point, like its twin.
    a.approach(progress=False)
    report = a.switch_to_didz(progress=False)
    sp = [a.tips[k].didz_setpoint_A for k in range(2)]
    assert sp[0] == pytest.approx(sp[1], rel=0.02), report


@pytest.mark.parametrize("mode", ["constant_current", "constant_didz"])
def test_a_bias_that_does_not_tunnel_is_refused_under_a_loop_and_interlocked_on_the_bank(mode):
    a = _engaged()
    if mode == "constant_didz":
        a.switch_to_didz(progress=False, settle_s=0.1, average_s=0.05)
    assert a.tips[0].mode == mode
    with pytest.raises(ValueError, match=r"\|bias_V\| must be at least 0.001 V"):
        a.tips[0].bias_V = 0.0
    assert a.tips[0].bias_V == -2.5 and a.tips[0].mode == mode
    a.tips[0].bias_V = -1.0  # a bias that tunnels is fine
    assert a.bank.bias_V(0) == -1.0
    # Set on the bank directly, the engine finds it at the next run and withdraws the tip: its
    # loop had driven it 39 nm into the sample, still "tracking".
    a.bank.set_bias_V(0, 0.0)
    rec = a.run(0.05)
    assert (a.tips[0].mode, a.tips[0].status, a.tips[0].last_event) == ("withdrawn", "fault", "bias_withdrawn")
    assert a.bank.contact_samples(0) == 0 and np.nanmin(rec.gap_nm[0]) > 0.5
    assert a.tips[1].mode == mode and a.tips[1].status == "tracking"
    a.tips[0].bias_V = 0.0  # withdrawn: nothing reads the junction
    with pytest.raises(ValueError, match="bias_V"):
        a.approach(tips=[0], progress=False)


def test_a_constant_current_set_point_beyond_the_channel_is_refused_before_anything_changes():
    a = _engaged(preamp_gain_V_per_A=1e9)  # 10 nA full scale
    a.tips[0].setpoint_A = 5e-9
    a.run(0.05)
    assert a.tips[0].status == "tracking"
    for sp in (9.5e-9, 50e-9):
        with pytest.raises(ValueError, match=r"past 80 % of the ADC's 1e-08 A full scale"):
            a.tips[0].setpoint_A = sp
    assert a.tips[0].setpoint_A == pytest.approx(5e-9)
    b = sa.Array.simulated(n_tips=2, seed=4, initial_gap_nm=4.0)
    with pytest.raises(ValueError, match="an approach to 2e-08 A"):
        b.approach(setpoint_A=20e-9, progress=False)
    assert [b.tips[k].mode for k in range(2)] == ["withdrawn"] * 2


def test_a_di_dz_set_point_that_would_clip_a_shared_channel_is_refused_and_the_mates_keep_tracking():
    a = _engaged(n_tips=3, channels="shared", tips_per_channel=3)
    sp = a.tips[1].didz_setpoint_A
    with pytest.raises(ValueError, match="blind every tip on it"):
        a.tips[1].didz_setpoint_A = 30 * sp
    assert a.tips[1].didz_setpoint_A == sp
    a.tips[1].didz_setpoint_A = 1.2 * sp  # within the channel: followed
    a.run(0.1)
    assert [a.tips[k].status for k in range(3)] == ["tracking"] * 3
    # Three tips approached together at a set-point that fits one but not three: refused.
    b = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, seed=4, initial_gap_nm=4.0)
    b.plan_frequencies()
    with pytest.raises(ValueError, match="with the mates approached with it"):
        b.approach(setpoint_A=3e-9, progress=False)


class _Budget(Exception):
    pass


def test_an_exception_from_a_signal_handler_leaves_the_run_as_itself():
    a = _engaged(n_tips=16)

    def on_alarm(signum, frame):
        raise _Budget("wall-clock budget")

    old = signal.signal(signal.SIGALRM, on_alarm)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.05)
        with pytest.raises(_Budget):
            a.run(20.0, progress=False)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
    # Not taken for Ctrl-C: the tips were not withdrawn.
    assert [a.tips[k].mode for k in range(16)] == ["constant_current"] * 16


def test_raising_a_sounding_modulation_past_the_channel_is_refused_at_the_gap_it_holds():
    # di/dz at ~4 nA on a 10 nA channel: 0.2 nm of modulation at that gap peaks at ~64 nA.
    a = _engaged(n_tips=1, preamp_gain_V_per_A=1e9)
    a.tips[0].setpoint_A = 4e-9
    a.run(0.05)
    a.switch_to_didz(progress=False, settle_s=0.1, average_s=0.05)
    assert a.tips[0].mode == "constant_didz"  # ~7.3 nA peaks at 0.05 nm: fits
    before = (a.tips[0].modulation_nm, a.tips[0].didz_setpoint_A)
    with pytest.raises(ValueError, match="at the gap it holds"):
        a.tips[0].modulation_nm = 0.2
    assert (a.tips[0].modulation_nm, a.tips[0].didz_setpoint_A) == before
    a.tips[0].modulation_nm = 0.053  # a little more fits (~7.6 nA peaks)
    a.run(0.05)
    assert a.tips[0].status == "tracking"


def test_a_switch_over_whose_modulation_would_clip_the_channel_is_refused_and_the_tip_keeps_tracking():
    a = _engaged(n_tips=1, preamp_gain_V_per_A=1e9)
    a.tips[0].setpoint_A = 7e-9  # fits without the modulation, not with it (~12.7 nA peaks)
    a.run(0.05)
    with pytest.raises(ValueError, match="switching over at 7e-09 A"):
        a.engine.begin_switch_over(0)
    a.run(0.05)
    assert (a.tips[0].mode, a.tips[0].status) == ("constant_current", "tracking")


def test_constant_current_is_not_engaged_on_a_junction_biased_below_what_tunnels():
    a = _engaged(n_tips=1)
    a.tips[0].hold()
    a.bank.set_bias_V(0, 5e-4)
    with pytest.raises(ValueError, match=r"constant current: \|bias_V\| must be at least 0.001 V"):
        a.engine.engage_constant_current(0, 0.5e-9)
    assert a.tips[0].mode == "hold"


def test_a_coarse_step_near_the_whole_range_is_refused_and_one_below_it_never_touches():
    a = sa.Array.simulated(n_tips=1, seed=4, initial_gap_nm=900.0)
    with pytest.raises(ValueError, match=r"coarse_step_nm = 890 nm must be at most 0.9 of the fine range"):
        a.approach(coarse_step_nm=890.0, progress=False)
    assert a.tips[0].mode == "withdrawn"
    # 800 nm after a sweep that found nothing: the step waits for the actuator's ring-down (it
    # came while the tip was still 164 nm out, and put it 64 nm into the sample).
    report = a.approach(coarse_step_nm=800.0, progress=False)
    assert report.ok and a.bank.contact_samples(0) == 0 and a.bank.min_gap_nm(0) > 0.5


@pytest.mark.parametrize("actuator", ["piezotube", "mems"])
def test_mechanically_coupled_tips_start_at_the_initial_gap(actuator):
    # The neighbours' extensions push at rest too: a 2x2 piezotube grid at c = 1e-2 started from
    # the uncoupled equilibrium and drifted from 10 to 19.6 nm.
    a = sa.Array.simulated(n_tips=4, actuator=actuator, grid_cols=2, mechanical_coupling=1e-2,
                           initial_gap_nm=10.0, seed=2)
    rec = a.run(0.02, decimation=10)
    assert np.abs(rec.gap_nm - 10.0).max() < 0.01


def test_an_approach_out_of_coarse_steps_says_which_way_it_was_stepping():
    close = sa.Array.simulated(n_tips=1, seed=4, initial_gap_nm=0.3)
    with pytest.raises(RuntimeError, match=r"approach_failed_too_close\): max_coarse_steps=0 used up stepping back"):
        close.approach(max_coarse_steps=0, progress=False)
    far = sa.Array.simulated(n_tips=1, seed=4, initial_gap_nm=2000.0)
    with pytest.raises(RuntimeError, match=r"approach_failed\): max_coarse_steps=1 used up with no surface found"):
        far.approach(max_coarse_steps=1, progress=False)


def test_a_held_mate_counts_with_the_current_it_held_not_its_old_set_point():
    # Tip 0 holds 3.5 nA (raised in di/dz, then held); its constant-current set-point says 0.5.
    a = _engaged(n_tips=4, channels="shared", tips_per_channel=4)
    e = a.engine
    raw_per_A = e.predicted_didz_raw_A(0, 1e-9) / 1e-9
    a.tips[0].didz_setpoint_A = 3.5e-9 * raw_per_A
    a.run(0.3)
    a.tips[0].hold()
    assert e.held_current_A(0) == pytest.approx(3.5e-9, rel=1e-6)
    with pytest.raises(ValueError, match=r"plus 4\.5\d*e-09 A of its channel mates'"):  # not 1.5e-09
        a.tips[1].didz_setpoint_A = 2.5e-9 * raw_per_A


def test_a_held_tip_whose_own_current_clips_its_channel_can_be_approached_back():
    # The sample rose 0.75 nm under a held tip: its own current clipped the channel and blinded
    # its mates, and its approach (which steps it back) was refused for 9.5 nA "of its channel
    # mates'", all of them withdrawn.
    surface = lambda h: sa.Surface.corrugated(step_x_nm=7.5, step_nm=h)  # noqa: E731
    a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, grid_cols=3, pitch_nm=5.0, seed=8,
                           initial_gap_nm=40.0, noise=False, surface=surface(0.0))
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.approach(progress=False)
    a.run(0.2, progress=False)
    a.tips[2].hold()
    a.bank.set_surface(surface(0.75))  # under tip 2 only (x = 10 nm)
    a.run(1.0, progress=False)
    assert [t.status for t in a.tips[:2]] == ["channel_blinded"] * 2 and a.bank.gap_nm[2] < 0.2
    report = a.approach(tips=[2], progress=False)
    assert report.engaged == [True] and report.coarse_steps == [1]
    assert a.bank.gap_nm[2] > 0.6


def test_an_approach_that_would_push_a_held_coupled_neighbour_is_refused():
    # A held tip does not follow a coupled neighbour's sweep: held 1.67 nm out, it was driven to
    # 0.69 nm (9.3 nA) while its neighbour stepped back and swept 95 nm at c 0.01.
    a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, grid_cols=3, pitch_nm=5.0, seed=8,
                           initial_gap_nm=40.0, noise=False, mechanical_coupling=0.01)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.approach(progress=False)
    a.run(0.2, progress=False)
    a.tips[1].hold()
    a.tips[2].withdraw()
    a.run(3.0, progress=False)
    with pytest.raises(RuntimeError, match=r"tip 2: approach: its sweep can push its neighbour tip 1, held where it "
                                           r"tunnels, by up to 9\.\d+ nm \(mechanical coupling 0\.01\)"):
        a.approach(tips=[2], progress=False)
    assert a.tips[2].mode == "withdrawn" and a.tips[1].mode == "hold"
    report = a.approach(tips=[1, 2], progress=False)  # together: both sweep and engage
    assert report.engaged == [True, True]
    a.tips[1].withdraw()  # a withdrawn neighbour is not pushed into anything
    a.run(3.0, progress=False)
    a.approach(tips=[1], progress=False)


def test_a_tip_held_mid_approach_far_out_does_not_count_as_tunnelling():
    # Held 40 nm out during its approach, it had counted as holding its 0.5 nA set-point, and a
    # neighbour's approach was refused as pushing a tunnelling tip.
    a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, grid_cols=3, pitch_nm=5.0, seed=8,
                           initial_gap_nm=40.0, noise=False, mechanical_coupling=0.01)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.engine.begin_approach([1], 0.5e-9, -2.5, [sa._core.ApproachParams()])
    a.run(0.05, progress=False)
    a.tips[1].hold()
    assert a.bank.gap_nm[1] > 30.0
    assert a.approach(tips=[0], progress=False).engaged == [True]
