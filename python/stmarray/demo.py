"""The demo job: one simulated tip with the paper's defaults.

Approach at 0.5 nA and -2.5 V, image a line in constant current, switch over to constant di/dz,
image the same line in di/dz mode; print the measured numbers and write a PNG like the paper's
switch-over figure (topography, current and ln(di/dz) against time).
"""

from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from .array import Array


def run_switchover_demo(out_dir: str = "out", *, seed: int = 7, quick: bool = False,
                        actuator: str = "piezotube", progress: bool | None = None) -> dict:
    os.makedirs(out_dir, exist_ok=True)
    wall0 = time.perf_counter()
    array = Array.simulated(n_tips=1, actuator=actuator, seed=seed)
    approach = array.approach(setpoint_A=0.5e-9, bias_V=-2.5, progress=progress)
    image_s = 0.3 if quick else 1.0
    line = dict(line_length_nm=2.0, line_speed_nm_per_s=4.0)
    cc = array.run(image_s, record_rate_hz=2000, progress=progress, **line)
    t_switch = array.time_s
    # The switch-over itself happens with the tip parked, so its z transient is measured cleanly.
    sw = array.switch_to_didz(progress=progress, record_rate_hz=2000)
    parked = array.run(0.15, record_rate_hz=2000, progress=progress)
    dz = array.run(image_s, record_rate_hz=2000, progress=progress, **line)
    wall = time.perf_counter() - wall0
    rec = cc.concat(sw.record).concat(parked).concat(dz)

    # Numbers: the set-point taken, the z transient at the controller swap (tip parked: the
    # largest excursion of the topography in the 100 ms after the swap from its mean over the
    # 50 ms before), and the barrier height in di/dz mode.
    t = rec.time_s
    swap_s = t_switch + sw.duration_s
    z = rec.topography_nm[0]
    before = (t > swap_s - 0.05) & (t <= swap_s)
    after = (t > swap_s) & (t <= swap_s + 0.1)
    transient_nm = float(np.max(np.abs(z[after] - z[before].mean()))) if after.any() else 0.0
    offset_nm = float(z[after].mean() - z[before].mean()) if after.any() else 0.0
    ccw = (t <= t_switch)
    corrugation_nm = float(np.ptp(rec.height_nm[0][ccw]))
    summary = {
        "approach_s": approach.duration_s,
        "coarse_steps": approach.coarse_steps[0],
        "cc_current_nA": float(np.mean(np.abs(cc.current_A[0]))) * 1e9,
        "didz_setpoint_raw_nA": sw.didz_setpoint_A[0] * 1e9,
        "paper_setpoint_nA": 0.165,
        "switch_over_s": sw.duration_s,
        "z_transient_at_swap_pm": transient_nm * 1e3,
        "z_offset_across_swap_pm": offset_nm * 1e3,
        "corrugation_pp_pm": corrugation_nm * 1e3,
        "didz_A_per_m": float(np.mean(dz.didz_A_per_m[0])),
        "barrier_eV": float(np.nanmean(dz.barrier_eV[0])),
        "mean_gap_nm": float(np.mean(dz.gap_nm[0])),
        "simulated_s": array.time_s,
        "wall_s": wall,
        "realtime_factor": array.time_s / wall,
    }
    png = os.path.join(out_dir, "switchover.png")
    _plot(rec, swap_s, t_switch, png)
    summary["figure"] = png
    with open(os.path.join(out_dir, "switchover.json"), "w") as f:
        json.dump(summary, f, indent=2)
    return summary


def _plot(rec, swap_s: float, t_switch: float, path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = rec.time_s
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    ax[0].plot(t, (rec.topography_nm[0] - rec.topography_nm[0].mean()) * 1e3, lw=0.7)
    ax[0].set_ylabel("topography (pm)")
    ax[1].plot(t, np.abs(rec.current_A[0]) * 1e9, lw=0.7)
    ax[1].set_ylabel("|i| notch-filtered (nA)")
    with np.errstate(divide="ignore"):
        ax[2].plot(t, np.log(rec.didz_raw_A[0] * 1e9), lw=0.7)
    ax[2].set_ylabel("ln(di/dz raw / nA)")
    ax[2].set_xlabel("time (s)")
    for a in ax:
        a.axvline(t_switch, color="0.5", ls="--", lw=0.8)
        a.axvline(swap_s, color="C3", ls="--", lw=0.8)
    ax[0].set_title("constant current → switch-over (modulation on) → constant di/dz")
    fig.tight_layout()
    tmp = path + ".tmp.png"
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    os.replace(tmp, path)


def print_summary(s: dict) -> None:
    print("stmarray demo: one simulated tip, paper defaults (0.5 nA, -2.5 V, 2 kHz, 0.8 mV)")
    print(f"  approach            {s['approach_s']:.3f} s simulated, {s['coarse_steps']} coarse steps")
    print(f"  constant current    |i| = {s['cc_current_nA']:.4f} nA")
    print(f"  di/dz set-point     {s['didz_setpoint_raw_nA']:.4f} nA raw lock-in (paper {s['paper_setpoint_nA']})")
    print(f"  switch-over         {s['switch_over_s']:.3f} s")
    print(f"  z at the swap       transient {s['z_transient_at_swap_pm']:.2f} pm, offset "
          f"{s['z_offset_across_swap_pm']:+.2f} pm (corrugation {s['corrugation_pp_pm']:.1f} pm p-p)")
    print(f"  di/dz (calibrated)  {s['didz_A_per_m']:.3f} A/m, barrier {s['barrier_eV']:.3f} eV, "
          f"gap {s['mean_gap_nm']:.3f} nm")
    print(f"  time                {s['simulated_s']:.3f} s simulated in {s['wall_s']:.2f} s wall "
          f"({s['realtime_factor']:.1f}x real time)")
    print(f"  figure              {s['figure']}")
