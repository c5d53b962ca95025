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
    with pytest.raises(sa.InfeasiblePlanError, match=r"4 tones per channel hold at most 2 tips per channel") as err:
        a.plan_frequencies(disjoint_neighbour_channels=True)
    assert err.value.requested_count == 8 and err.value.largest_feasible_count == 4
    assert err.value.largest_feasible_tips_per_channel == 2
    # Without disjoint sets the counts are tips already: nothing is added.
    b = sa.Array.simulated(n_tips=40, channels="shared", tips_per_channel=40)
    with pytest.raises(sa.InfeasiblePlanError) as plain:
        b.plan_frequencies(band_hz=(2e3, 4e3))
    assert not hasattr(plain.value, "largest_feasible_tips_per_channel")


def test_a_comb_base_of_zero_is_the_planners_choice_as_the_advice_says():
    a = sa.Array.simulated(n_tips=4, channels="shared", tips_per_channel=4)
    chosen = a.plan_frequencies(periodic_comb=True, apply=False)
    zero = a.plan_frequencies(periodic_comb=True, comb_base_hz=0, apply=False)
    assert list(zero.frequencies_hz) == list(chosen.frequencies_hz)
    with pytest.raises(ValueError, match="comb_base_hz"):
        a.plan_frequencies(periodic_comb=True, comb_base_hz=-5.0, apply=False)
