"""Retunes of tips whose tones still sound or fade: a held tip, a tip on its way out, a plan
applied while tones change. A step of the command rings the actuator; the guards refuse it."""
import numpy as np
import pytest

import stmarray as sa


def _eight_tones_above_the_resonance():
    # 8 tips on one preamp, tones 10-30 kHz: above the 4 kHz piezotube resonance, so ~58 mV on
    # the command for 0.05 nm at the tip. Approached and tracking.
    array = sa.Array.simulated(n_tips=8, channels="shared", tips_per_channel=8, seed=7,
                               initial_gap_nm=1.5, lpf_cutoff_hz=120)
    array.plan_frequencies(band_hz=(10e3, 30e3), lpf_cutoff_hz=120)
    array.approach(progress=False)
    array.run(0.05)
    return array


def test_a_tone_switched_off_fades_out_instead_of_ringing_its_tip_into_a_shared_channel():
    # Stopped at once, tip 6's tone rang it from 0.94 to 0.42 nm within 0.1 ms, the current
    # clipped the preamp and every mate was withdrawn as channel_blinded.
    off, on = _eight_tones_above_the_resonance(), _eight_tones_above_the_resonance()
    off.engine.hold(6, False)
    on.engine.hold(6, True)
    rec_off, rec_on = off.run(0.05, decimation=10), on.run(0.05, decimation=10)
    assert rec_off.gap_nm[6].min() > 0.8  # the tip itself does not ring down into the surface
    mates = [k for k in range(8) if k != 6]
    assert [off.tips[k].status for k in mates] == ["tracking"] * 7
    # The mates' gaps follow their twins' within a few pm (they moved ~50 pm, then blinded).
    assert np.abs(rec_off.gap_nm[mates] - rec_on.gap_nm[mates]).max() < 5e-3
    # The public route (hold, then modulation off) fades the same way.
    off.tips[2].hold()
    off.tips[2].modulation_nm = 0.0
    off.run(0.05)
    assert [off.tips[k].status for k in (0, 1, 3, 4, 5, 7)] == ["tracking"] * 6


def test_a_held_tunnelling_tip_approached_again_engages_at_the_surface_not_where_it_jumped_back():
    # The approach starts from full retraction; the held tip's lock-in still read tunnelling, so
    # it engaged di/dz at once 2.5 nm from the surface and walked back over tens of ms. It now
    # waits out the lock-in's settling at full retraction before it may detect anything.
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, seed=13, initial_gap_nm=4.0)
    a.plan_frequencies(band_hz=(2e3, 9e3), lpf_cutoff_hz=150, lpf_order=6)
    a.approach(progress=False)
    a.tips[0].hold()
    for k in (1, 2, 3):
        a.tips[k].withdraw()
    a.run(0.2)
    held_gap = a.bank.gap_nm[0]
    assert held_gap < 1.0
    t0 = a.time_s
    a.engine.begin_approach([0, 1], 0.5e-9, -2.5, [sa._core.ApproachParams() for _ in range(2)])
    rec = sa.Record._from_core(a.engine.run(20000, decimation=10, until_idle=True), 10)
    assert a.tips[0].last_event == "tunnelling_detected" and a.tips[0].mode == "constant_didz"
    at = np.searchsorted(rec.time_s, a.engine.event_time_s(0))
    assert a.engine.event_time_s(0) > t0  # not on the first sample, from its old reading
    assert rec.gap_nm[0, at] < 1.2        # found at the surface, not where it jumped back to
    a.run(0.05)
    assert abs(a.bank.gap_nm[0] - held_gap) < 0.05


def test_a_held_tip_is_not_retuned_while_its_tone_fades_and_is_retuned_cleanly_after():
    # The fade runs on the tip's oscillator: carried to 4 kHz (the piezotube's resonance) within
    # its 5 ms, a 58 mV fade from 23.7 kHz drove the tip 12 nm into the surface; ended at the
    # retune instead, the cut rang the tip 0.25-0.28 nm closer, and by the oscillators' phases
    # then its current clipped the preamp and blinded all seven mates.
    a = _eight_tones_above_the_resonance()
    a.tips[6].hold()
    a.tips[6].modulation_nm = 0.0
    a.run(0.001, decimation=10)
    before = a.tips[6].frequency_hz
    with pytest.raises(RuntimeError, match=r"tip 6: cannot change its modulation frequency while its tone is "
                                           r"still ramping in or out \(4 ms left\)"):
        a.tips[6].frequency_hz = 4000.0
    assert a.tips[6].frequency_hz == before
    a.run(0.004, decimation=10)
    a.tips[6].frequency_hz = 4000.0
    rec = a.run(0.05, decimation=10)
    assert rec.gap_nm[6].min() > 0.85
    assert [a.tips[k].status for k in range(8) if k != 6] == ["tracking"] * 7


def test_a_sounding_tone_cannot_be_retuned_onto_an_engaged_mates_tone():
    # A held tip keeps its tone on: moved onto a mate's tone, the mate's loop read both tips and
    # moved 45 pm, still "tracking"; only engaging the held tip again was refused.
    a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, initial_gap_nm=3.0, seed=1,
                           noise=False, quantization=False)
    a.plan_frequencies(band_hz=(10e3, 19e3), lpf_cutoff_hz=150)
    a.approach(progress=False)
    a.tips[0].hold()
    before = [t.frequency_hz for t in a.tips]
    with pytest.raises(ValueError, match=r"tip 1's tone too.*tip 1 is constant_didz"):
        a.tips[0].frequency_hz = before[1]
    with pytest.raises(ValueError, match=r"Hz from tip 2's .*tip 2 is constant_didz"):
        a.tips[0].frequency_hz = before[2] + 20.0  # inside tip 2's passband
    assert [t.frequency_hz for t in a.tips] == before  # nothing changed
    # Its own lock-in, which nothing reads while it is held, may be widened: the mates read its
    # tone through their own filters (this had been refused by its own filter's rejection).
    p = a.engine.lock_in_params(0)
    p.lpf_cutoff_hz = 1000.0
    a.engine.set_lock_in(0, p)
    assert a.engine.lock_in_params(0).lpf_cutoff_hz == 1000.0
    a.tips[0].frequency_hz = before[0] + 0.5 * (before[1] - before[0])  # clear of both: allowed
    a.tips[2].withdraw()
    a.run(0.1)
    a.tips[0].frequency_hz = before[2]  # tip 2 reads nothing now
    a.tips[0].withdraw()
    a.run(0.1)  # the tone fades out as the tip retracts
    a.tips[0].frequency_hz = before[1]  # its tone is off: nothing hears it
    assert a.tips[0].frequency_hz == before[1]
    assert a.tips[1].mode == "constant_didz" and a.tips[1].status == "tracking"
    # Nor may the silent tone then be switched on there (a mate had been driven 2.1 nm out).
    with pytest.raises(ValueError, match=r"tip 1's tone too.*tip 1 is constant_didz"):
        a.engine.hold(0, True)
    assert a.tips[0].mode == "withdrawn"


def test_a_retune_right_after_switching_a_held_tone_off_is_refused_until_it_has_faded():
    # The fade starts only at the next samples: a plan applied at once took the 60-100 mV tones
    # to the new frequencies and rang the tips to 0.52 nm.
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, initial_gap_nm=40, noise=False)
    with pytest.warns(UserWarning):
        a.plan_frequencies(band_hz=(20e3, 45e3))
    a.approach(progress=False)
    a.engine.hold(0, False)
    a.engine.hold(1, False)
    with pytest.raises(RuntimeError, match=r"tip 0: cannot take a new tone from a frequency plan while its tone is "
                                           r"still ramping in or out \(5 ms left\)"):
        a.plan_frequencies(band_hz=(2e3, 3.45e3))
    a.run(0.01, progress=False)
    a.plan_frequencies(band_hz=(2e3, 3.45e3))
    a.run(0.1, progress=False)
    assert min(a.bank.min_gap_nm(k) for k in range(2)) > 0.8


def test_a_mems_tip_held_in_its_range_reports_and_keeps_the_volts_on_its_command():
    # Its volts are scaled along the range from where it was calibrated: kept across a retune,
    # 0.05 nm read as 0.328 nm and was refused, and half the reported volts gave 0.164 nm.
    a = sa.Array.simulated(n_tips=2, actuator="mems", channels="shared", tips_per_channel=2, initial_gap_nm=40)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.approach(progress=False)
    a.engine.hold(0)
    a.engine.hold(1)
    e = a.engine
    f, v = e.modulation_frequency_hz(0), e.modulation_amplitude_V(0)
    assert e.tip_modulation_nm(0) == pytest.approx(0.05, rel=1e-3)
    assert v == pytest.approx(0.05 / abs(a.bank.z_response_nm_per_V(0, f)), rel=1e-3)  # where it is held
    e.set_modulation(0, f + 37.0)
    assert e.tip_modulation_nm(0) == pytest.approx(0.05, rel=2e-3)
    e.set_modulation(0, f + 37.0, v / 2)
    assert e.tip_modulation_nm(0) == pytest.approx(0.025, rel=2e-3)


def test_a_held_sounding_tone_is_not_retuned_across_the_resonance():
    # From 20-45 kHz to 2-3.45 kHz the forced motion's phase flips across the 4 kHz resonance:
    # retuned while sounding, the held tips rang from 0.83 to 0.52 nm (7.3 nA on 0.5 nA).
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, initial_gap_nm=40, noise=False)
    with pytest.warns(UserWarning):
        a.plan_frequencies(band_hz=(20e3, 45e3))
    a.approach(progress=False)
    a.engine.hold(0)
    a.engine.hold(1)
    before = [t.frequency_hz for t in a.tips]
    with pytest.raises(RuntimeError, match=r"tip 0: cannot take a new tone from a frequency plan while its tone "
                                           r"sounds: at [0-9.]+ Hz its motion would jump by up to 0\.3"):
        a.plan_frequencies(band_hz=(2e3, 3.45e3))
    assert [t.frequency_hz for t in a.tips] == before
    a.engine.hold(0, False)
    a.engine.hold(1, False)
    a.run(0.01, progress=False)
    a.plan_frequencies(band_hz=(2e3, 3.45e3))
    a.run(0.1, progress=False)
    assert min(a.bank.min_gap_nm(k) for k in range(2)) > 0.8


def test_a_tip_on_its_way_out_is_retuned_only_once_withdrawn():
    # A shared channel's soft withdraw keeps the tone on near the surface for tens of ms: retuned
    # at once from 23.7 kHz to 1 kHz, the tip rang 0.23 nm closer (8.9 nA on 0.5 nA), where a held
    # tip's retune is refused.
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, initial_gap_nm=3.0, noise=False, seed=2)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.approach(progress=False)
    a.run(0.1, progress=False)
    before = a.tips[0].frequency_hz
    a.tips[0].withdraw()
    with pytest.raises(RuntimeError, match=r"tip 0: cannot change its modulation frequency while its tone sounds"
                                           r".*let its withdrawal finish first"):
        a.tips[0].frequency_hz = 1000.0
    assert a.tips[0].frequency_hz == before
    rec = a.run(0.5, progress=False)
    assert rec.gap_nm[0].min() > 0.84 and a.tips[1].status == "tracking"
    a.tips[0].frequency_hz = 1000.0  # back at full retraction: free to retune
    assert a.tips[0].frequency_hz == 1000.0


@pytest.mark.filterwarnings("ignore:1 tip\\(s\\) lost modulation amplitude")
@pytest.mark.parametrize("how", ["hold", "withdraw"])
def test_a_retune_that_deepens_the_modulation_counts_the_new_depth_under_its_ring(how):
    # The volts are kept: a MEMS tip retuned from 37 kHz to 5 or 8 kHz went from 0.05 to 0.15 nm
    # of modulation, and with the ring came 0.25 nm closer (3.5 nA on a 0.5 nA set-point). The
    # guard had added the old depth to the ring and let it through.
    a = sa.Array.simulated(n_tips=2, channels="shared", tips_per_channel=2, initial_gap_nm=3.0, noise=False,
                           seed=2, actuator="mems")
    a.plan_frequencies(band_hz=(20e3, 45e3))
    a.approach(progress=False)
    a.run(0.1, progress=False)
    before = a.tips[0].frequency_hz
    getattr(a.tips[0], how)()
    for f in (5000.0, 8000.0):
        with pytest.raises(RuntimeError, match=r"tip 0: cannot change its modulation frequency while its tone sounds"
                                               r".* with its 0\.1[45]\d* nm modulation there"):
            a.tips[0].frequency_hz = f
    assert a.tips[0].frequency_hz == before
    assert a.run(0.02, progress=False).gap_nm[0].min() > 0.8


@pytest.mark.parametrize("how", ["by hand", "by a plan"])
def test_a_sounding_tone_retuned_goes_on_from_its_phase(how):
    # The oscillator restarted from phase 0 on a retune: the tone jumped in phase, and by the
    # instant of the retune a held tip at 14.8 kHz rang 0.46 nm towards the surface (+30 Hz), its
    # three mates blinded; a plan applied to held tips took one to 0.428 nm.
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, initial_gap_nm=3.0, noise=False, seed=2)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    a.approach(progress=False)
    a.run(0.1, progress=False)
    a.tips[3].hold()
    a.run(0.01, progress=False)
    before = a.run(0.02, decimation=1, progress=False).gap_nm[3].min()
    if how == "by hand":
        a.tips[3].frequency_hz += 30.0
    else:
        for k in (0, 1, 2):
            a.tips[k].hold()
        a.plan_frequencies(band_hz=(5.3e3, 15.3e3))
    after = a.run(0.05, decimation=1, progress=False).gap_nm[3].min()
    assert after > before - 0.02, (before, after)
    assert "channel_blinded" not in [t.status for t in a.tips]


def test_a_new_lpf_on_the_same_tone_leaves_the_sounding_tone_untouched():
    # set_lock_in with the tone unchanged set the oscillator again, from phase 0: by the instant,
    # a held piezotube tip rang up to 0.33 nm below its held mean (10 nA on its channel) and its
    # tracking mates moved 24-33 pm.
    for wait in (1, 2, 3, 5):
        a = sa.Array.simulated(n_tips=3, channels="shared", tips_per_channel=3, initial_gap_nm=3.0, seed=1,
                               noise=False, quantization=False)
        a.plan_frequencies(band_hz=(10e3, 19e3), lpf_cutoff_hz=150)
        a.approach(progress=False)
        a.run(0.05, progress=False)
        a.tips[0].hold()
        held = a.run(0.02, decimation=1, progress=False).gap_nm[0]
        a.run(wait * 1e-5, decimation=1, progress=False)
        p = a.engine.lock_in_params(0)
        p.lpf_cutoff_hz = 1000.0
        a.engine.set_lock_in(0, p)
        after = a.run(0.05, decimation=1, progress=False).gap_nm[0]
        assert held.mean() - after.min() < 0.06, (wait, held.mean() - after.min())
        assert [t.status for t in a.tips[1:]] == ["tracking"] * 2


@pytest.mark.parametrize("actuator, band, df", [("piezotube", (10e3, 19e3), 1500.0), ("mems", (20e3, 30e3), 800.0)])
def test_a_held_tips_setpoint_follows_its_tone_to_what_an_approach_there_would_hold(actuator, band, df):
    # Retuned while held, it kept the set-point of its old tone: engaged again with the value it
    # reported, it moved 33 pm. It now reports the set-point for the same current at the new
    # tone, as an approach there predicts it.
    a = sa.Array.simulated(n_tips=3, actuator=actuator, channels="shared", tips_per_channel=3, initial_gap_nm=3.0,
                           seed=1, noise=False, quantization=False)
    a.plan_frequencies(band_hz=band, lpf_cutoff_hz=150)
    a.approach(progress=False)
    a.run(0.05, progress=False)
    old = a.engine.didz_setpoint_A(0)
    assert old == pytest.approx(a.engine.predicted_didz_raw_A(0, 0.5e-9), rel=1e-9)
    a.tips[0].hold()
    a.run(0.02, progress=False)
    a.tips[0].frequency_hz += df
    new = a.engine.didz_setpoint_A(0)
    assert new == pytest.approx(a.engine.predicted_didz_raw_A(0, 0.5e-9), rel=1e-9)
    assert abs(new / old - 1.0) > 0.2  # the tone's reading differs that much
