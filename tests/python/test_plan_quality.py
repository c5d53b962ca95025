"""What an accepted frequency plan guarantees, beyond being accepted."""

import pytest

import stmarray as sa


@pytest.mark.parametrize("harmonics", [1, 2, 5])
def test_a_plan_a_harmonic_left_out_would_limit_is_maximised_with_that_harmonic_kept_clear(harmonics):
    # 0.2 nm of modulation makes strong high harmonics. Asking to keep fewer clear had returned
    # tones held to 60.2-60.4 dB by a 7th harmonic, where keeping 8 clear guarantees 95.5 dB.
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4, modulation_nm=0.2)
    kw = dict(band_hz=(5e3, 15e3), lpf_order=4, lpf_cutoff_hz=100.0, apply=False)
    few = a.plan_frequencies(harmonics=harmonics, **kw)
    many = a.plan_frequencies(harmonics=8, **kw)
    assert many.guaranteed_rejection_db > 90.0
    assert few.guaranteed_rejection_db >= many.guaranteed_rejection_db - 0.01


def test_a_refusal_with_disjoint_tone_sets_says_how_many_tips_fit_not_only_tones():
    # 16 tips, 4 per channel: disjoint sets on neighbouring channels need 8 tones per channel. The
    # refusal had said "at most 4 tips" per channel, which is what the channels already hold.
    a = sa.Array.simulated(n_tips=16, channels="shared", tips_per_channel=4)
    with pytest.raises(sa.InfeasiblePlanError, match=r"settings: 2 tips per channel \(4 tones\)") as err:
        a.plan_frequencies(disjoint_neighbour_channels=True)
    assert err.value.requested_count == 8 and err.value.largest_feasible_count == 4
    assert err.value.largest_feasible_tips_per_channel == 2
    # Without disjoint sets the counts are tips already: nothing is added.
    b = sa.Array.simulated(n_tips=40, channels="shared", tips_per_channel=40)
    with pytest.raises(sa.InfeasiblePlanError) as plain:
        b.plan_frequencies(band_hz=(2e3, 4e3))
    assert not hasattr(plain.value, "largest_feasible_tips_per_channel")


@pytest.mark.parametrize("n_tips, tips_per_channel, grid_cols, band_hz, fit", [
    (12, 5, 4, (5e3, 20e3), 4),  # QA's case: 10 tones asked, 8 fit
    (16, 8, None, (5e3, 20e3), 4),  # 16 tones asked, 8 fit
    # 12 tones asked, 8 fit, but channels of 4 tips on 5 columns touch two others: 3 sets, 12
    # tones (3 tips: 9, 2 tips: 8). 8 tones // 2 sets had offered 4.
    (24, 6, None, (5e3, 20e3), 2),
    (9, 3, 3, (5e3, 12e3), 1),  # 5 tones fit; 2 tips need 6 (3 sets), 1 tip 2
    # One channel holds every tip: its tones are its tips, but fewer tips per channel make
    # several channels, which need more (it had offered 4 tips, which needed 8 tones).
    (9, 9, 3, (5e3, 9e3), 1),
    (8, 8, 8, (5e3, 7e3), 1),
])
def test_a_refusal_in_tips_states_a_tip_count_that_plans(n_tips, tips_per_channel, grid_cols, band_hz, fit):
    # The message's main sentences had counted tones ("Largest count that fits: 8", "To fit 10",
    # "at most 8" tips) where a channel of 5 tips needs 10 tones.
    def array(k):
        return sa.Array.simulated(n_tips=n_tips, channels="shared", tips_per_channel=k, grid_cols=grid_cols,
                                  mechanical_coupling=5e-3, seed=1)

    kw = dict(band_hz=band_hz, disjoint_neighbour_channels=True, apply=False)
    with pytest.raises(sa.InfeasiblePlanError) as err:
        array(tips_per_channel).plan_frequencies(**kw)
    e, m = err.value, str(err.value)
    tips = f"{fit} tip{'s' if fit > 1 else ''} per channel"
    assert f"Largest count that fits with these settings: {tips}" in m, m
    assert f"To fit {tips_per_channel} tips per channel" in m, m
    assert f"put fewer tips on each channel (at most {fit})" in m, m
    assert e.largest_feasible_tips_per_channel == fit
    assert e.requested_count >= tips_per_channel and e.largest_feasible_count >= fit  # tones
    # The count stated plans, with the tones its own channels need; one more tip does not.
    plan = array(fit).plan_frequencies(**kw)
    assert len(plan.frequencies_hz) == array(fit).engine.frequency_plan_request(True).tips_per_channel
    with pytest.raises(sa.InfeasiblePlanError):
        array(fit + 1).plan_frequencies(**kw)


def test_a_request_counting_tips_refuses_a_tone_count_that_does_not_match():
    a = sa.Array.simulated(n_tips=12, channels="shared", tips_per_channel=5, grid_cols=4)
    req = a.engine.frequency_plan_request(True)
    req.band_lo_hz, req.band_hi_hz = 5e3, 20e3
    assert req.tips_per_channel == 10 and list(req.tones_for_tips)[-1] == 10
    req.tips_per_channel = 8
    with pytest.raises(ValueError, match="tones_for_tips ends with 10, not tips_per_channel = 8"):
        sa._core.plan_frequencies(req)
    req.tones_for_tips = []  # tones counted as tips: plans as before
    assert len(sa._core.plan_frequencies(req).frequencies_hz) == 8


def test_a_comb_base_of_zero_is_the_planners_choice_as_the_advice_says():
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4)
    chosen = a.plan_frequencies(periodic_comb=True, apply=False)
    zero = a.plan_frequencies(periodic_comb=True, comb_base_hz=0, apply=False)
    assert list(zero.frequencies_hz) == list(chosen.frequencies_hz)
    with pytest.raises(ValueError, match="comb_base_hz"):
        a.plan_frequencies(periodic_comb=True, comb_base_hz=-5.0, apply=False)
