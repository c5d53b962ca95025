"""The lock-in background (mostly capacitive feedthrough of the drive): measured before a
tone-detecting tip detects anything, taken off its lock-in input, and kept off other channels."""
import numpy as np
import pytest

import stmarray as sa


@pytest.mark.parametrize("actuator,capacitance", [("mems", dict(self_capacitance_F=8e-15)),
                                                  ("piezotube", dict(self_capacitance_F=10e-15)),
                                                  ("mems", dict(self_capacitance_F=4e-15, neighbour_capacitance_F=4e-15))])
def test_capacitive_feedthrough_is_taken_off_the_tone_before_it_detects_anything(actuator, capacitance):
    # Feedthrough of the drive (PHYSICS.md: 1-10 fF) read 13-23 pA with no surface in reach,
    # above the detection threshold: MEMS tips used up their 40 coarse steps 39 nm from the
    # surface, piezotube tips reported "tracking" 30-34 nm away. Each approach now measures the
    # lock-in's background at full retraction and takes it off.
    def engaged(**kw):
        a = sa.Array.simulated(n_tips=3, actuator=actuator, channels="shared", tips_per_channel=3, seed=8,
                               initial_gap_nm=40.0, **kw)
        a.plan_frequencies(band_hz=(5e3, 15e3))
        report = a.approach(progress=False)
        rec = a.run(0.1, progress=False)
        return a, report, rec.gap_nm.mean(axis=1)

    _, _, clean = engaged()
    a, report, gaps = engaged(**capacitance)
    assert report.engaged == [True] * 3 and report.coarse_steps == [0, 0, 0]
    assert np.abs(gaps - clean).max() < 2e-3, (gaps, clean)
    assert min(a.engine.feedthrough_null_A(k) for k in range(3)) > 1e-12


def _feedthrough_case(capacitance_F, actuator="piezotube", **kwargs):
    a = sa.Array.simulated(n_tips=3, actuator=actuator, channels="shared", tips_per_channel=3, seed=8,
                           self_capacitance_F=capacitance_F, neighbour_capacitance_F=capacitance_F / 2, **kwargs)
    a.plan_frequencies(band_hz=(5e3, 15e3))
    return a


@pytest.mark.parametrize("actuator", ["piezotube", "mems"])
def test_tips_started_inside_their_gap_measure_their_background_once_the_channel_clears(actuator):
    # All three started 0.6 nm away clip the channel: the background windows were thrown away,
    # and a tip reported tracking 404 nm from the surface on the unsubtracted feedthrough; MEMS
    # tips stepped back twice on it and took 14 s.
    results = []
    for cap in (0.0, 10e-15):
        a = _feedthrough_case(cap, actuator, initial_gap_nm=0.6, noise=False)
        report = a.approach(progress=False)
        a.run(0.2, progress=False)
        results.append((report, a.run(0.1, progress=False).gap_nm.mean(axis=1), a))
    (clean_report, clean, _), (report, gaps, a) = results
    assert report.coarse_steps == clean_report.coarse_steps == [1, 1, 1]
    assert report.duration_s < 3.0
    assert np.abs(gaps - clean).max() < 2e-3, (gaps, clean)
    assert min(a.engine.feedthrough_null_A(k) for k in range(3)) > 0.5e-12


def test_the_ramps_own_feedthrough_does_not_toggle_its_speed_into_the_tone_band():
    # At 10 fF the fast ramp's C dV/dt lay above the fast-ramp threshold and the slow one's below:
    # the speed flipped every 14 samples, a 7 kHz sawtooth read as a tone, and MEMS tips with a
    # 0.01 nm modulation stepped back 40 times.
    a = _feedthrough_case(10e-15, "mems", initial_gap_nm=40.0, modulation_nm=0.01, noise=False)
    report = a.approach(progress=False)
    assert report.coarse_steps == [0, 0, 0]
    assert np.abs(a.run(0.1, progress=False).gap_nm.mean(axis=1) - 0.8965).max() < 0.02


def test_a_background_window_cut_short_leaves_nothing_in_the_next_one():
    # An approach timed out inside its window, a new tone, a new approach: the old window's sums
    # went into the new background (+9.4 pm).
    def gaps(cap):
        a = _feedthrough_case(cap, initial_gap_nm=40.0, noise=False)
        a.approach(progress=False, strict=False, timeout_s=0.04)
        a.run(0.2, progress=False)
        a.plan_frequencies(band_hz=(16e3, 30e3))
        a.approach(progress=False)
        a.run(0.2, progress=False)
        return a.run(0.1, progress=False).gap_nm.mean(axis=1)

    assert np.abs(gaps(10e-15) - gaps(0.0)).max() < 1e-4


@pytest.mark.parametrize("actuator", ["piezotube", "mems"])
def test_a_coupled_tip_retuned_while_held_measures_its_new_background_before_it_engages(actuator):
    # Coupled tips sweep on from where they are held. Retuned (which clears the background) and
    # approached again, tip 1 engaged at once on the new tone's unsubtracted feedthrough: +14 pm
    # (piezotube) and -5.6 pm (MEMS) at 10 fF. It now ramps back 3 nm, measures, and sweeps on.
    def retuned(cap):
        a = _feedthrough_case(cap, actuator, initial_gap_nm=40.0, noise=False, mechanical_coupling=1e-2)
        a.approach(progress=False)
        a.run(0.2, progress=False)
        a.tips[1].hold()
        a.tips[1].modulation_nm = 0.0
        a.run(0.02, progress=False)
        a.tips[1].frequency_hz -= 2100.0  # between its mates' tones
        a.tips[1].modulation_nm = 0.05
        report = a.approach(tips=[1], progress=False)
        a.run(0.3, progress=False)
        return a, report, a.run(0.1, progress=False).gap_nm.mean(axis=1)

    _, _, clean = retuned(0.0)
    a, report, gaps = retuned(10e-15)
    assert report.engaged == [True] and report.coarse_steps == [0]
    assert report.duration_s < 1.0  # a few nm back, not the whole range (2.1 s)
    assert np.abs(gaps - clean).max() < 1e-3, (gaps, clean)
    assert a.engine.feedthrough_null_A(1) > 1e-12


def test_neighbour_capacitance_across_channels_gets_disjoint_tones_by_default():
    # Tip 1 (channel 0) leaks its drive into tip 4's node (channel 1) through the neighbour
    # capacitance. With rotated tones that leak sat on tip 3's tone, inside tip 3's background,
    # which follows tip 3's drive only: withdrawing tip 1 moved tip 3 by -7.1 pm at 5 fF.
    def shift(cap, disjoint):
        a = sa.Array.simulated(n_tips=6, channels="shared", tips_per_channel=3, grid_cols=3, pitch_nm=5.0,
                               seed=8, initial_gap_nm=40.0, noise=False,
                               self_capacitance_F=cap, neighbour_capacitance_F=cap / 2)
        a.plan_frequencies(band_hz=(5e3, 15e3), disjoint_neighbour_channels=disjoint)
        a.approach(progress=False)
        a.run(0.2, progress=False)
        before = a.run(0.1, progress=False).gap_nm.mean(axis=1)
        a.tips[1].withdraw()
        a.run(0.3, progress=False)
        return a, a.run(0.1, progress=False).gap_nm.mean(axis=1) - before

    a, moved = shift(10e-15, None)
    assert a.engine.drive_leaks_across_channels()
    tones = [{round(a.tips[k].frequency_hz) for k in range(3 * c, 3 * c + 3)} for c in (0, 1)]
    assert not tones[0] & tones[1]
    _, clean = shift(0.0, True)  # the same plan, no feedthrough
    others = [0, 2, 3, 4, 5]
    assert np.abs(moved - clean)[others].max() < 2e-4, (moved, clean)
    _, rotated = shift(10e-15, False)
    _, rotated_clean = shift(0.0, False)
    assert abs(rotated[3] - rotated_clean[3]) > 3e-3  # the leak the default keeps off


def test_a_refusal_of_the_default_disjoint_tones_says_whether_rotated_ones_fit():
    # The refusal had advised disjoint_neighbour_channels=False where it did not help (dedicated
    # channels need the same 2 tones either way), and left it out where it planned at once.
    a = sa.Array.simulated(n_tips=6, channels="shared", tips_per_channel=3, grid_cols=3, neighbour_capacitance_F=5e-15)
    with pytest.raises(sa.InfeasiblePlanError, match=r"chosen because neighbour capacitance leaks each drive.*"
                                                     r"Rotated tones fit \(disjoint_neighbour_channels=False\)") as e:
        a.plan_frequencies(band_hz=(2e3, 9e3))
    assert e.value.suggested_changes["disjoint_neighbour_channels"] is False
    assert a.frequency_plan is None
    a.plan_frequencies(band_hz=(2e3, 9e3), disjoint_neighbour_channels=False)  # as it says
    d = sa.Array.simulated(n_tips=4, grid_cols=2, neighbour_capacitance_F=5e-15)
    with pytest.raises(sa.InfeasiblePlanError, match=r"Rotated tones \(disjoint_neighbour_channels=False\) do not "
                                                     r"fit either$") as e:
        d.plan_frequencies(band_hz=(5e3, 5.6e3))
    assert "disjoint_neighbour_channels" not in e.value.suggested_changes
