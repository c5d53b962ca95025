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
