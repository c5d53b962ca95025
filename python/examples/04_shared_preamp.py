"""04 — sixteen tips on one current preamp: plan the tones, approach, hold di/dz tip by tip.

On a shared channel the preamp sees the sum of all its tips' currents; only each tip's own
modulation tone tells them apart (frequency-division multiplexing). This example

1. asks the planner for 16 tones in a band too narrow for them, and prints its refusal (the
   largest count that fits and what to change);
2. plans 16 tones that fit, with the rejection the plan guarantees against every harmonic,
   intermodulation product and alias in every other tip's passband;
3. approaches all tips at once (each detects tunnelling from its own lock-in amplitude) and
   gives every tip its own di/dz set-point, 10 % apart across the array;
4. measures how closely each tip holds its own set-point, then withdraws one tip and measures
   how far the other fifteen move, against the plan's guaranteed rejection.

    python 04_shared_preamp.py --out shared_out            # ~2 s simulated
    STMARRAY_EXAMPLE_QUICK=1 python 04_shared_preamp.py    # shorter runs

Writes <out>/shared_preamp.npz (block means of every tip before and after the withdrawal, the
tones and set-points) and, with matplotlib, <out>/shared_preamp.png.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

import stmarray as sa

N_TIPS = 16
BAND_HZ = (10e3, 19e3)      # above the piezotube resonance (4 kHz) and its guard
LPF_CUTOFF_HZ = 50.0        # 16 tones in 9 kHz: the spacing sets how wide each passband can be


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="shared_out", help="output directory")
    ap.add_argument("--seed", type=int, default=11)
    ap.add_argument("--ideal", action="store_true",
                    help="no noise and no DAC/ADC quantisation: what is left is the tone leakage alone")
    args = ap.parse_args()
    quick = os.environ.get("STMARRAY_EXAMPLE_QUICK", "") not in ("", "0")
    hold_s, after_s = (0.3, 0.3) if quick else (1.0, 1.0)
    os.makedirs(args.out, exist_ok=True)

    def build() -> "sa.Array":
        # Tips 2 nm apart on the corrugated default surface: each sits on its own part of it.
        return sa.Array.simulated(n_tips=N_TIPS, channels="shared", tips_per_channel=N_TIPS,
                                  pitch_nm=2.0, seed=args.seed, initial_gap_nm=3.0,
                                  noise=not args.ideal, quantization=not args.ideal)

    array = build()
    print(f"array      {N_TIPS} tips on {array.bank.n_channels} preamp, "
          f"gain {array.bank.config.preamp.gain_V_per_A * 1e-9:.3g} V/nA")

    # 1. A request that cannot fit: the planner says how many would, and what to change.
    try:
        array.plan_frequencies(band_hz=(2e3, 6e3), lpf_cutoff_hz=300.0, apply=False)
    except sa.InfeasiblePlanError as e:
        print(f"refused    {N_TIPS} tones in 2-6 kHz at a 300 Hz LPF; largest count that fits: "
              f"{e.largest_feasible_count}. Each of these fits on its own (the planner tried it):")
        print("           " + ", ".join(f"{k} = {v}" for k, v in e.suggested_changes.items()))

    # 2. A plan that fits, on this array and on a twin built with the same seed.
    twin = build()
    for a in (array, twin):
        plan = a.plan_frequencies(band_hz=BAND_HZ, lpf_cutoff_hz=LPF_CUTOFF_HZ)
    tones = np.asarray(plan.frequencies_hz)
    print(f"plan       {len(tones)} tones {tones.min():.0f}-{tones.max():.0f} Hz, closest "
          f"{np.diff(np.sort(tones)).min():.0f} Hz apart, {plan.guaranteed_rejection_db:.1f} dB "
          f"guaranteed (worst: {plan.worst_interferer})")
    print(f"           {plan.removal_rejection_db:.1f} dB for all that one tone brings, "
          f"{array.rejection_db:.1f} dB against each tip's own signal (the preamp favours lower tones)")
    print(f"           di/dz loop bandwidth <= {plan.loop_bandwidth_limit_hz:.1f} Hz with this LPF")

    # 3. Approach: every tip detects tunnelling from its own tone and engages di/dz there. Then
    # every tip gets its own set-point, 0.9x to 1.1x the one it engaged at.
    for a in (array, twin):
        report = a.approach(setpoint_A=0.5e-9, bias_V=-2.5, progress=False)
        factors = np.linspace(0.9, 1.1, N_TIPS)
        setpoints = np.array([t.didz_setpoint_A for t in a.tips]) * factors
        for t, sp in zip(a.tips, setpoints):
            t.didz_setpoint_A = sp
        a.run(0.3)  # let the loops walk to their new set-points
    print(f"approach   {report}")
    detected = np.asarray(report.detected_at_s)
    print(f"           tunnelling detected tip by tip from {detected.min() * 1e3:.2f} to "
          f"{detected.max() * 1e3:.2f} ms")
    before, _ = array.run(hold_s), twin.run(hold_s)
    held = before.didz_raw_A.mean(axis=1)
    err = held / setpoints - 1.0
    print(f"hold       each tip at its own set-point (0.9x-1.1x): worst |error| {np.abs(err).max() * 100:.3f} %, "
          f"RMS {np.sqrt(np.mean(err ** 2)) * 100:.3f} %")

    # 4. Withdraw one tip of the array and none of the twin. Same seeds, same noise: the twin's
    # difference is what the withdrawal did to the others, free of their noise.
    gone = 5
    array.tips[gone].withdraw()
    after, control = array.run(after_s), twin.run(after_s)
    others = np.arange(N_TIPS) != gone
    dz_pm = (after.topography_nm - control.topography_nm)[others] * 1e3
    noise_pm = control.topography_nm[others].std(axis=1).mean() * 1e3
    print(f"withdraw   tip {gone} is {array.tips[gone].mode}; against the twin the other {others.sum()} "
          f"moved {np.abs(dz_pm).max():.3f} pm at most, {np.abs(dz_pm.mean(axis=1)).max():.3f} pm "
          f"on average (their own z noise: {noise_pm:.3f} pm RMS)")
    # The planner rates an interferer against its own amplitude; the loudest one tip leaves
    # behind is its DC current stepping away plus its tone, against a mate's first harmonic.
    # Rejected by R dB, it moves the mate's ln(di/dz) by 10^(-R/20) times that ratio, which its
    # loop cancels by moving z by as much over 2 kappa.
    ratio = (0.5e-9 + held[gone]) / held[others].min()
    two_kappa = sa._core.two_kappa_per_nm(array.surface.sample(0.0, 0.0).barrier_eV)
    bound_pm = 10 ** (-plan.guaranteed_rejection_db / 20) * ratio / two_kappa * 1e3
    print(f"           the guaranteed {plan.guaranteed_rejection_db:.1f} dB bounds what leaks through "
          f"at {bound_pm:.2g} pm")
    if not args.ideal:
        lsb_pm = 2 * 10.0 / 2 ** 20 * array.engine.z_gain_nm_per_V(0) * 1e3
        print(f"           the rest: the z loops dither between the 20-bit DAC's {lsb_pm:.2f} pm codes and "
              "any change reshuffles the dither; the tip's shot noise leaves the shared preamp too "
              "(--ideal: neither)")
    dz_pm = (after.topography_nm - control.topography_nm) * 1e3

    np.savez_compressed(os.path.join(args.out, "shared_preamp.npz"), tones_hz=tones, setpoints_A=setpoints,
                        before_time_s=before.time_s, before_didz_raw_A=before.didz_raw_A,
                        before_topography_nm=before.topography_nm, after_time_s=after.time_s,
                        after_didz_raw_A=after.didz_raw_A, after_topography_nm=after.topography_nm,
                        control_topography_nm=control.topography_nm, withdrawn_tip=gone)
    try:
        import matplotlib
        matplotlib.use(os.environ.get("MPLBACKEND", "Agg"))
        import matplotlib.pyplot as plt
    except ImportError:
        print(f"wrote      {args.out}/shared_preamp.npz (no matplotlib: no plot)")
        return
    fig, (a0, a1) = plt.subplots(1, 2, figsize=(10, 4))
    a0.plot(tones * 1e-3, setpoints * 1e12, "o", label="set-point")
    a0.plot(tones * 1e-3, held * 1e12, "x", label="held")
    a0.set_xlabel("tone (kHz)")
    a0.set_ylabel("di/dz lock-in amplitude (pA)")
    a0.legend()
    for k in np.flatnonzero(others):
        a1.plot(after.time_s, dz_pm[k], lw=0.8)
    a1.set_xlabel("time (s)")
    a1.set_ylabel(f"z minus the twin's after tip {gone} withdrew (pm)")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "shared_preamp.png"), dpi=110)
    print(f"wrote      {args.out}/shared_preamp.npz, shared_preamp.png")


if __name__ == "__main__":
    main()
