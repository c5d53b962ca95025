import numpy as np
import pytest

import stmarray as sa


def tone(fs, f, n, amp=1.0, phase=0.0):
    t = np.arange(n) / fs
    return amp * np.sin(2 * np.pi * f * t + phase)


def test_lockin_reads_amplitude_and_phase_of_a_pure_tone():
    fs, f = 100e3, 2e3
    li = sa.LockIn(sample_rate_hz=fs, frequency_hz=f, lpf_cutoff_hz=300, lpf_order=8, hpf_cutoff_hz=20)
    out = li.process(tone(fs, f, 50_000, amp=0.37, phase=0.4))
    assert isinstance(out, sa.LockInResult)
    assert out.amplitude.shape == (50_000,)
    a = out.amplitude[-10_000:].mean()
    ph = out.phase_rad[-10_000:].mean()
    assert abs(a - 0.37) / 0.37 < 1e-3
    assert abs(ph - 0.4) < 1e-3
    np.testing.assert_allclose(2 * np.hypot(out.x, out.y), out.amplitude, rtol=1e-12)


def test_lockin_rejects_a_tone_two_kilohertz_away_as_the_lpf_predicts():
    fs, f = 100e3, 2e3
    for order in (1, 2, 4):
        li = sa.LockIn(sample_rate_hz=fs, frequency_hz=f, lpf_cutoff_hz=300, lpf_order=order)
        out = li.process(tone(fs, f + 2e3, 100_000))
        ripple = out.amplitude[-20_000:].max()
        # Mixing puts the interferer at the offset (2 kHz) and at 2f + offset (6 kHz); the
        # amplitude ripple lies between the difference and the sum of the LPF's two gains.
        h_off = abs(sa._core.lowpass_response("butterworth", order, 300.0, fs, 2e3))
        h_sum = abs(sa._core.lowpass_response("butterworth", order, 300.0, fs, 2 * f + 2e3))
        assert ripple <= 1.01 * (h_off + h_sum)
        assert ripple >= 0.99 * (h_off - h_sum)


def test_lockin_state_carries_over_between_blocks():
    fs, f = 100e3, 2e3
    x = tone(fs, f, 20_000, amp=0.5)
    a = sa.LockIn(fs, f).process(x).amplitude
    li = sa.LockIn(fs, f)
    b = np.concatenate([li.process(x[:7_000]).amplitude, li.process(x[7_000:]).amplitude])
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(lpf_order=0), "order"),
        (dict(lpf_order=9), "order"),
        (dict(lpf_cutoff_hz=-1), "cutoff"),
        (dict(frequency_hz=60e3), "frequency"),
    ],
)
def test_lockin_bad_parameters_raise_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sa.LockIn(**kwargs)


def test_lockin_rejects_2d_input():
    with pytest.raises(ValueError, match="1-D"):
        sa.LockIn().process(np.zeros((3, 3)))


def test_notch_bank_suppresses_five_harmonics_by_40_db():
    fs, f = 100e3, 2e3
    nb = sa.NotchBank(sample_rate_hz=fs, frequencies_hz=[f])
    for h in range(1, 6):
        assert 20 * np.log10(abs(nb.response(h * f))) < -40
    assert abs(abs(nb.response(0.0)) - 1) < 1e-9
    x = tone(fs, 3 * f, 100_000)
    y = nb.process(x)
    assert np.abs(y[-20_000:]).max() < 0.01
    with pytest.raises(ValueError):
        sa.NotchBank(sample_rate_hz=fs, frequencies_hz=[])
