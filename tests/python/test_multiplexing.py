import numpy as np
import pytest

import stmarray as sa


def test_plan_frequencies_assigns_tones_per_channel_slot():
    array = sa.Array.simulated(n_tips=8, channels="shared", tips_per_channel=4, seed=1)
    plan = array.plan_frequencies(band_hz=(2e3, 9e3), lpf_cutoff_hz=300, lpf_order=8, harmonics=5)
    assert isinstance(plan, sa.FrequencyPlan)
    assert len(plan.frequencies_hz) == 4
    assert plan.guaranteed_rejection_db >= 60.0
    assert all(2e3 <= f <= 9e3 for f in plan.frequencies_hz)
    got = [array.tips[k].frequency_hz for k in range(8)]
    assert got == list(plan.frequencies_hz) * 2
    # every tip keeps the same modulation amplitude at the tip, whatever its tone
    mods = [array.tips[k].modulation_nm for k in range(8)]
    assert max(mods) == pytest.approx(min(mods), rel=1e-9)
    assert plan.max_scan_speed_nm_per_s(0.384) > 0
    assert "rejection" in repr(plan)


def test_impossible_plan_raises_with_the_largest_count_that_fits():
    array = sa.Array.simulated(n_tips=8, channels="shared", tips_per_channel=8, seed=1)
    with pytest.raises(sa.InfeasiblePlanError) as err:
        array.plan_frequencies(band_hz=(2e3, 3e3))
    assert isinstance(err.value, ValueError)
    assert err.value.requested_count == 8
    assert 0 <= err.value.largest_feasible_count < 8
    assert "cannot place" in str(err.value)
    # Every suggested value plans when applied alone (a cutoff is below the refused one).
    changes = err.value.suggested_changes
    assert changes and changes.get("lpf_cutoff_hz", 0.0) < 300.0
    for field, value in changes.items():
        kw = dict(band_hz=(2e3, 3e3))
        if field == "band_lo_hz":
            kw["band_hz"] = (value, 3e3)
        elif field == "band_hi_hz":
            kw["band_hz"] = (2e3, value)
        else:
            kw[field] = value
        assert len(array.plan_frequencies(apply=False, **kw).frequencies_hz) == 8, (field, value)


def test_shared_channel_array_approaches_by_tone_and_images_in_didz():
    array = sa.Array.simulated(n_tips=8, channels="shared", tips_per_channel=4, seed=3, initial_gap_nm=2.0)
    array.plan_frequencies(band_hz=(2e3, 9e3))
    report = array.approach(setpoint_A=0.5e-9, bias_V=-2.5, progress=False)
    assert report.ok
    assert set(report.mode) == {"constant_didz"}
    rec = array.run(0.1, record_rate_hz=1000)
    assert rec.didz_raw_A.shape == (8, 100)
    assert np.all(rec.status == int(sa.TipStatus.tracking))
    assert np.all(np.isnan(rec.barrier_eV))  # the DC current is the sum of four tips
    assert np.all(rec.gap_nm > 0.6)
    with pytest.raises(RuntimeError, match="shared channel"):
        array.engine.engage_constant_current(0, 0.5e-9)
    array.tips[2].withdraw()
    rec = array.run(0.3)
    assert array.tips[2].mode == "withdrawn"
    assert array.tips[3].mode == "constant_didz"
    assert rec.gap_nm[2, -1] >= 1.95  # back at full retraction (2 nm from the surface here)
    assert rec.didz_raw_A[2, -1] < 1e-2 * rec.didz_raw_A[3, -1]  # only noise and leakage left


def test_threads_give_identical_records():
    out = []
    for threads in (1, 2):
        array = sa.Array.simulated(n_tips=256, channels="shared", tips_per_channel=4, seed=2,
                                   initial_gap_nm=1.5, threads=threads, min_tips_per_thread=64)
        array.plan_frequencies(band_hz=(2e3, 9e3))
        for k in range(256):
            array.engine.begin_approach(k, 0.5e-9, -2.5)
        out.append(array.run(0.05, record_rate_hz=1000))
        assert array.engine.effective_threads() == threads
    np.testing.assert_array_equal(out[0].topography_nm, out[1].topography_nm)
    np.testing.assert_array_equal(out[0].didz_raw_A, out[1].didz_raw_A)


def _leak_after_removing_a_tone(disjoint):
    """8 tips on 2 channels along the rows of a 4-column grid, mechanical coupling 5e-3, loops
    held at fixed gaps: relative change of every tip's lock-in amplitude when tip 4's tone goes."""
    array = sa.Array.simulated(n_tips=8, channels="shared", tips_per_channel=4, noise=False,
                               quantization=False, initial_gap_nm=3.0, mechanical_coupling=5e-3,
                               grid_cols=4, seed=2)
    plan = array.plan_frequencies(band_hz=(2e3, 20e3), disjoint_neighbour_channels=disjoint)
    report = array.approach(progress=False)
    assert all(report.engaged)
    for k in range(8):
        array.engine.hold(k, True)  # fixed gap, modulation on
    a0 = array.run(0.1).didz_raw_A[:, -20:].mean(axis=1)
    array.engine.hold(4, False)  # tip 4's tone off
    a1 = array.run(0.12).didz_raw_A[:, -20:].mean(axis=1)
    return plan, (a1 - a0) / a0


def test_mechanical_crosstalk_is_kept_off_other_channels_by_disjoint_tone_sets():
    plan_r, rotated = _leak_after_removing_a_tone(False)
    plan_d, disjoint = _leak_after_removing_a_tone(True)
    assert len(plan_r.frequencies_hz) == 4 and len(plan_d.frequencies_hz) == 8
    print(f"[measured] tip 4's tone removed, coupling 5e-3: other channel (tips 0-3) max |dA/A| "
          f"rotated {np.abs(rotated[:4]).max():.2e}, disjoint {np.abs(disjoint[:4]).max():.2e}; "
          f"same channel (5-7) rotated {np.abs(rotated[5:]).max():.2e}, "
          f"disjoint {np.abs(disjoint[5:]).max():.2e}; tip 4 keeps {1 + rotated[4]:.1e} / "
          f"{1 + disjoint[4]:.1e} of its amplitude")
    # Disjoint sets: a leak reaches the other channel only at tones nobody there demodulates.
    assert np.abs(disjoint[:4]).max() < 1e-5
    assert abs(1 + disjoint[4]) < 1e-5  # nothing else left at tip 4's tone
    # Shared (rotated) sets: the leak meets its tone on the other channel at some tip.
    assert np.abs(rotated[:4]).max() > 10 * np.abs(disjoint[:4]).max()
    # A same-channel neighbour returns tips' own tones through its junction: about the coupling.
    assert np.abs(disjoint[5:]).max() < 5e-3


@pytest.mark.parametrize("how", ["crash", "withdraw"])
def test_a_crash_or_withdrawal_does_not_throw_mechanically_coupled_neighbours_off(how):
    # Coupling 1e-2, the top of PHYSICS.md's range: a tip jumping back by its whole range would
    # move its neighbours ~4.6 nm at once, and every one of them crashed. Retraction is now a
    # small step and a ramp their loops follow.
    array = sa.Array.simulated(n_tips=6, seed=5, initial_gap_nm=3.0, grid_cols=3,
                               mechanical_coupling=1e-2)
    array.plan_frequencies()
    array.approach(progress=False)
    array.switch_to_didz(progress=False, settle_s=0.1, average_s=0.05)
    before = array.run(0.01)
    if how == "crash":
        # The crash detector trips on a reading 1e-6 above the set-point: at once. (A set-point
        # 50x up used to crash it by clipping the channel; that set-point is now refused.)
        safety = sa._core.SafetyParams()
        safety.crash_ln_margin, safety.crash_samples = 1e-6, 1
        array.engine.set_safety(4, safety)
    else:
        array.engine.withdraw(4)
    # Started 3 nm away, the tips step back to engage mid-range (their neighbours' pushes need
    # the room): the ramp down from there takes ~0.6 s.
    rec = array.run(0.3)
    rest = array.run(0.6)
    assert array.tips[4].mode == "withdrawn"
    assert array.tips[4].status == ("tip_crash" if how == "crash" else "idle")
    others = [k for k in range(6) if k != 4]
    assert [array.tips[k].mode for k in others] == ["constant_didz"] * 5
    for r in (rec, rest):
        assert np.nanmin(r.gap_nm[others]) > np.nanmin(before.gap_nm[others]) - 0.1
    assert rest.u_V[4, -1] == pytest.approx(-9.9)  # fully retracted (the bank's z command minimum)
    assert rec.u_V[4, -1] < before.u_V[4, -1] - 0.3


def test_mems_tips_on_a_shared_channel_approach_and_hold_their_set_point_current():
    # An electrostatic actuator's nm per V grows along its range: the approach ramps at a
    # constant nm/s (it used to crawl near full retraction and time out), and the modulation is
    # scaled along the range so the di/dz set-point predicted at full retraction holds where the
    # loop ends up (the tips held ~1/4 of the requested current).
    array = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, actuator="mems",
                               noise=False, seed=1)
    array.plan_frequencies()
    report = array.approach(setpoint_A=0.5e-9, progress=False)
    assert all(report.engaged) and report.duration_s < 60.0
    rec = array.run(0.1)
    assert [t.mode for t in array.tips] == ["constant_didz"] * 2
    per_tip = -rec.current_A[0, -20:].mean() / 2  # the channel carries both tips' currents
    assert per_tip == pytest.approx(0.5e-9, rel=0.1)
    dedicated = sa.Array.simulated(n_tips=1, actuator="mems", noise=False, seed=1)
    assert dedicated.approach(progress=False).duration_s < 5.0


def test_an_approach_waits_for_a_rate_limited_retraction_to_finish():
    array = sa.Array.simulated(n_tips=6, seed=5, initial_gap_nm=3.0, grid_cols=3,
                               mechanical_coupling=1e-2)
    array.plan_frequencies()
    array.approach(progress=False)
    array.tips[4].withdraw()
    array.run(0.001)
    with pytest.raises(RuntimeError, match="still retracting"):
        array.approach(tips=[4], progress=False)
    assert array.tips[4].mode == "withdrawn"
    array.run(2.0)  # ~0.5 um/s at this coupling: fully back
    report = array.approach(tips=[4], progress=False)
    assert report.engaged == [True]


@pytest.mark.parametrize("initial_gap_nm", [1.2, 40.0])
def test_mems_modulation_at_the_tip_is_what_the_engine_assumes_anywhere_along_its_range(initial_gap_nm):
    # A MEMS tip engaged near full retraction (1.2 nm) or far along its range (40 nm): the V^2
    # law and the electrostatic spring change its response at the tone along the way, and the
    # engine rescales the modulation voltage so the tip still moves by tip_modulation_nm. The
    # barrier from the first-harmonic/DC ratio then reads the surface's 2 eV (PHYSICS target 3).
    a = sa.Array.simulated(n_tips=1, actuator="mems", noise=False, quantization=False,
                           initial_gap_nm=initial_gap_nm, seed=1)
    a.approach(progress=False)
    a.switch_to_didz(progress=False)
    a.run(0.1)
    r = a.run(0.02, decimation=1)
    f, t, g = a.tips[0].frequency_hz, r.time_s, r.gap_nm[0]
    amp = np.hypot(2 * np.mean(g * np.cos(2 * np.pi * f * t)), 2 * np.mean(g * np.sin(2 * np.pi * f * t)))
    assert amp / a.engine.tip_modulation_nm(0) == pytest.approx(1.0, abs=3e-3)
    assert np.nanmean(r.barrier_eV[0]) == pytest.approx(2.0, rel=5e-3)


def test_a_coupled_mems_array_stays_still_and_a_coupling_it_cannot_simulate_stably_is_refused():
    # 4 x 4 MEMS tips held at 5 nm, coupling 1e-2 (the top of PHYSICS.md's range, 4 neighbours):
    # the sampled coupling must not ring the 25 kHz, Q 100 resonance up (it did, to contact,
    # within 20 ms, before the force took the neighbours' mid-sample extension).
    flat = sa.Surface.corrugated(amplitude_x_nm=0, amplitude_y_nm=0)
    a = sa.Array.simulated(n_tips=16, actuator="mems", mechanical_coupling=1e-2, pitch_nm=1000.0,
                           initial_gap_nm=5.0, surface=flat)
    for k in range(16):
        a.engine.hold(k, False)
    g = a.run(0.3, decimation=100).gap_nm
    spread = lambda block: np.std(block - block.mean(axis=1, keepdims=True))  # motion, not offsets
    assert spread(g[:, -100:]) < 1.5 * spread(g[:, 10:110]) + 1e-4
    assert g.min() > 4.9
    with pytest.raises(ValueError, match=r"negative damping\. Keep it <= 0\.022"):
        sa.Array.simulated(n_tips=16, actuator="mems", mechanical_coupling=2.5e-2, pitch_nm=1000.0,
                           initial_gap_nm=5.0, surface=flat)


def test_a_harmonic_the_plan_does_not_keep_clear_is_in_its_guarantee_and_measures_at_least_that():
    # 10 and 15 kHz: 6 x 15 kHz aliases onto 10 kHz exactly. With harmonics=5 the model does not
    # see it; the guarantee for these tones is capped at the junction's 6th harmonic for this
    # modulation, and the simulation measures no less. The planner itself keeps that harmonic
    # clear as well and picks other tones, at either modulation.
    flat = sa.Surface.corrugated(amplitude_x_nm=0, amplitude_y_nm=0)

    def hold_and_read(off):
        a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, noise=False, quantization=False,
                               initial_gap_nm=0.9, surface=flat, lpf_cutoff_hz=30)
        for k, f in enumerate((10000.0, 15000.0)):
            a.tips[k].frequency_hz = f
            a.tips[k].modulation_nm = 0.05
        for k in range(2):
            a.engine.hold(k, k != off)
        a.run(0.5, decimation=50000)
        return a, a.run(0.05, decimation=1).didz_raw_A

    a, both = hold_and_read(None)
    _, without_f1 = hold_and_read(1)
    req = a.engine.frequency_plan_request(False)
    req.band_lo_hz, req.band_hi_hz, req.lpf_cutoff_hz, req.min_rejection_db = 3e3, 15e3, 30.0, 100.0
    guarantee = sa._core.guaranteed_rejection_db([10000.0, 15000.0], req)
    assert guarantee == pytest.approx(101.63, abs=0.05)  # the 6th harmonic at 0.05 nm (2 kappa a = 0.725)
    # Against the victim's own reading: the guarantee less the mates' tone tilt (the preamp
    # passes 10 kHz ~3 dB better than 15 kHz).
    measured = -20 * np.log10(np.abs(both[0] - without_f1[0]).max() / both[0].mean())
    assert 2.0 < a.engine.tone_tilt_db() < 5.0
    assert guarantee - a.engine.tone_tilt_db() <= measured
    for modulation_V in (0.8e-3, 1.6e-3):
        planned = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, modulation_V=modulation_V)
        plan = planned.plan_frequencies(band_hz=(3e3, 15e3), lpf_cutoff_hz=30, min_rejection_db=100)
        assert sorted(plan.frequencies_hz) != [10000.0, 15000.0]
        assert plan.unmodelled_harmonic_db >= 100.0 and plan.guaranteed_rejection_db > guarantee


@pytest.mark.parametrize("band_hz", [(500.0, 3000.0), (2e3, 9e3)])
def test_removing_one_tone_changes_a_mates_reading_by_no_more_than_the_array_rejection(band_hz):
    # 2 and 3 kHz: tip 0's tone and its own second harmonic both land 1 kHz from tip 1's passband,
    # and add (83.5 dB measured against the 83.7 dB single-interferer guarantee); the removal
    # bound counts both, and array.rejection_db also the preamp's tilt between the two tones.
    flat = sa.Surface.corrugated(amplitude_x_nm=0, amplitude_y_nm=0)

    def hold_and_read(off):
        a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, noise=False, quantization=False,
                               initial_gap_nm=0.9, surface=flat)
        plan = a.plan_frequencies(band_hz=band_hz)
        for k in range(2):
            a.engine.hold(k, k != off)
        a.run(0.1, decimation=10000)
        return a, plan, a.run(0.05, decimation=1).didz_raw_A

    a, plan, both = hold_and_read(None)
    _, _, without_f0 = hold_and_read(0)
    change = np.abs(both[1] - without_f0[1]).max()
    assert plan.removal_rejection_db <= plan.guaranteed_rejection_db
    assert -20 * np.log10(change / both[0].mean()) >= plan.removal_rejection_db      # vs the interferer
    assert -20 * np.log10(change / both[1].mean()) >= a.rejection_db                 # vs the victim
    assert a.rejection_db >= plan.required_rejection_db


def _mean_shift_db(sim, remove):
    # Twin arrays (same seed), held at their gaps with the tones on; in one, one tip's tone is
    # taken away. The worst mean change of a channel mate's reading, relative to its own.
    twins = []
    for _ in range(2):
        a = sa.Array.simulated(seed=3, noise=False, **sim)
        a.plan_frequencies()
        a.approach(progress=False)
        for t in a.tips:
            t.hold()
        a.run(0.3, decimation=1000)
        twins.append(a)
    twins[1].tips[remove].modulation_nm = 0.0
    skip = 15000
    ra, rb = twins[0].run(0.5, decimation=1), twins[1].run(0.5, decimation=1)
    mates = [k for k in range(twins[0].n_tips)
             if k != remove and twins[0].tips[k].channel == twins[0].tips[remove].channel]
    worst = max(abs(np.mean(rb.didz_raw_A[k, skip:] - ra.didz_raw_A[k, skip:])) / np.mean(ra.didz_raw_A[k, skip:])
                for k in mates)
    return 20 * np.log10(worst), twins[0]


@pytest.mark.parametrize("sim, remove", [
    # Undithered, a tip's modulation of ~30-250 DAC steps is a staircase whose harmonics alias onto
    # its mates' tones: 54.5 dB measured, where the plan (ideal converters) promises 78.8.
    (dict(n_tips=4, channels="shared", tips_per_channel=4, dac_dither=False), 1),
    # Dithered (the default), that error is noise: the plan's figure again (ADC undithered here,
    # noise off: its floor, 60.8 dB, is what rejection_db says).
    (dict(n_tips=4, channels="shared", tips_per_channel=4), 1),
    (dict(n_tips=4, channels="shared", tips_per_channel=4, actuator="mems", dac_dither=False), 3),
    # Coupled mates on one channel return each other's tones, scaled by their own modulation's
    # DC factor, at zero offset (two paths here: a tip's own tone, and its twin on the other channel).
    (dict(n_tips=4, channels="shared", tips_per_channel=2, quantization=False, mechanical_coupling=0.01,
          grid_cols=2, pitch_nm=1000.0), 1),
])
def test_a_tone_taken_away_moves_its_mates_readings_by_less_than_the_arrays_rejection(sim, remove):
    shift_db, a = _mean_shift_db(sim, remove)
    floors = a.rejection_floors
    assert a.rejection_db <= floors.min_db
    assert shift_db <= -a.rejection_db, (shift_db, a.rejection_db, floors)
    if not sim.get("dac_dither", True) or not sim.get("quantization", True) or "mechanical_coupling" in sim:
        assert floors.min_db < a.frequency_plan.removal_rejection_db  # a floor sets the figure
    if sim.get("dac_dither", True):
        assert floors.dac_db == float("inf")


def test_a_shared_channel_approach_from_microns_away_ramps_fast_until_the_channel_sees_current():
    # Tone detection needs the lock-in to settle (~20 nm/s of ramp); until the channel carries
    # any tunnelling current the tips ramp at the current-detection speed (400 nm/s). From 3 um
    # this took more than the default 120 s timeout; now ~11 s, and no tip overshoots its gap.
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=3, initial_gap_nm=3000.0,
                           pitch_nm=2.0)
    a.plan_frequencies()
    report = a.approach(progress=False, timeout_s=30)
    assert report.ok and report.duration_s < 20
    assert min(a.bank.min_gap_nm(k) for k in range(4)) > 0.75
    assert [t.mode for t in a.tips] == ["constant_didz"] * 4


def test_an_asked_approach_speed_on_a_shared_channel_ramps_only_until_the_channel_sees_current():
    # 1000 nm/s with tone detection had driven every tip to 0.16 nm (all channel_blinded): the
    # lock-in settles far slower than the tip moves. The speed asked for (now at most 400 nm/s)
    # ramps only until the channel carries current, the tone's pace after.
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=1, initial_gap_nm=600)
    a.plan_frequencies()
    with pytest.raises(ValueError, match="at most 400"):
        a.approach(speed_nm_per_s=1000, progress=False)
    report = a.approach(speed_nm_per_s=400, progress=False)
    assert report.ok
    assert min(a.bank.min_gap_nm(k) for k in range(4)) > 0.75


def test_constant_current_is_refused_before_any_sample_has_read_a_current():
    a = sa.Array.simulated(n_tips=1, seed=1)
    a.engine.hold(0)
    with pytest.raises(RuntimeError, match="approach it first"):
        a.engine.engage_constant_current(0, 0.5e-9)


def test_a_manual_retune_drops_the_planned_rejection_and_bad_harmonics_are_refused():
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2)
    a.plan_frequencies()
    assert a.rejection_db is not None
    a.tips[1].frequency_hz = a.tips[1].frequency_hz      # the same tone: nothing changes
    assert a.rejection_db is not None
    a.tips[1].frequency_hz = a.tips[1].frequency_hz + 100.0
    assert a.rejection_db is None
    with pytest.raises(ValueError, match="harmonic must be >= 1"):
        sa._core.harmonic_level_db(-1, 0.7)


@pytest.mark.parametrize("channels", ["shared", "dedicated"])
def test_coupled_mems_tips_engage_with_range_left_to_follow_the_surface(channels):
    # Pushed by three extending neighbours (c 0.01, softened ~3.7x near pull-in) inner tips found
    # the surface at the very end of their range; when the corners retracted for their coarse
    # steps they lost it (5.6 nm away, u on its limit), and on a shared channel corner tips held
    # a neighbour's tone from 21-34 nm away. Engaging only with headroom left fixes both.
    kw = dict(tips_per_channel=4) if channels == "shared" else {}
    a = sa.Array.simulated(n_tips=8, channels=channels, actuator="mems", seed=3, mechanical_coupling=0.01,
                           grid_cols=4, pitch_nm=1000.0, **kw)
    if channels == "shared":
        a.plan_frequencies()
    report = a.approach(progress=False)
    assert report.ok
    rec = a.run(0.3, decimation=1000)
    nominal = 0.901 if channels == "shared" else 0.888  # di/dz holds a little further out
    assert np.all(np.abs(rec.gap_nm[:, -1] - nominal) < 0.03), rec.gap_nm[:, -1]
    assert np.all(rec.status[:, -1] == int(sa.TipStatus.tracking))


def test_a_coupled_mems_grid_approaches_no_faster_than_its_engaged_neighbours_can_follow():
    # 3x3 at c 0.02: the centre (4 neighbours, each pushing it c x ~3.7 per nm they extend) was
    # driven into the surface by neighbours still sweeping at 400 nm/s after it had engaged.
    a = sa.Array.simulated(n_tips=9, actuator="mems", seed=3, mechanical_coupling=0.02, grid_cols=3,
                           pitch_nm=1000.0, initial_gap_nm=530.0)
    report = a.approach(progress=False, strict=False)
    assert report.ok, report.status
    rec = a.run(0.2, decimation=1000)
    assert np.all(np.abs(rec.gap_nm[:, -1] - 0.888) < 0.03)
    assert a.bank.contact_samples(4) == 0


def test_a_refused_modulation_change_in_didz_changes_nothing_and_the_reach_holds_along_the_range():
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, seed=3)
    a.plan_frequencies()
    a.approach(progress=False)
    tip = a.tips[0]
    before = (tip.modulation_V, tip.didz_setpoint_A, a.rejection_db)
    with pytest.raises(ValueError, match="clip"):
        tip.modulation_nm = 0.2  # at the held gap the current would peak past the ADC
    assert (tip.modulation_V, tip.didz_setpoint_A, a.rejection_db) == before
    a.run(0.1)
    assert [t.status for t in a.tips] == ["tracking", "tracking"]
    # A MEMS tip held near the surface responds more than retracted: the reach is the least.
    m = sa.Array.simulated(n_tips=1, actuator="mems", seed=3, initial_gap_nm=300)
    m.approach(progress=False)
    m.tips[0].hold()
    with pytest.raises(ValueError, match="reaches at most"):
        m.tips[0].modulation_nm = 0.19


def test_a_mems_approach_at_a_speed_asked_for_keeps_it_along_the_range():
    # The speed in V was right only at the most sensitive end: 20 nm/s crawled near full
    # retraction and did not cover 40 nm in 20 s.
    a = sa.Array.simulated(n_tips=1, actuator="mems", seed=1, initial_gap_nm=40.0)
    report = a.approach(speed_nm_per_s=20, progress=False)
    assert report.duration_s < 3.0


def test_no_more_threads_than_the_machine_runs_and_the_same_results():
    # The threads meet every block: 3 threads on 2 cores ran 22x slower than 2.
    import os
    out = []
    for threads in (1, 8):
        a = sa.Array.simulated(n_tips=12, channels="shared", tips_per_channel=3, seed=4, noise=True, threads=threads,
                               min_tips_per_thread=1, min_tips_per_thread_sample_by_sample=1)
        assert a.engine.effective_threads() == min(threads, os.cpu_count() or 1, 4)  # 4 channels
        a.plan_frequencies(band_hz=(5e3, 15e3))
        a.approach(progress=False)
        out.append(a.run(0.05, decimation=1, progress=False))
    np.testing.assert_array_equal(out[0].gap_nm, out[1].gap_nm)
    np.testing.assert_array_equal(out[0].didz_raw_A, out[1].didz_raw_A)
