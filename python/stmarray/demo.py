"""The demo job: one simulated tip with the paper's defaults.

Approach at 0.5 nA and -2.5 V, image a line in constant current, switch over to constant di/dz,
image the same line in di/dz mode; print the measured numbers and write a PNG like the paper's
switch-over figure (topography, current and ln(di/dz) against time).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np

from .array import Array


def _fill_invalid_lines(height: np.ndarray) -> tuple[np.ndarray, int]:
    """Replace NaN pixels (lines a tip did not track) by interpolation along the slow axis.

    Returns the filled copy and how many lines were filled, so the summary can say so.
    """
    h = np.array(height, dtype=np.float32, copy=True)
    bad_rows = np.where(~np.isfinite(h).all(axis=1))[0]
    if len(bad_rows) == 0:
        return h, 0
    good = np.where(np.isfinite(h).all(axis=1))[0]
    if len(good) == 0:
        raise RuntimeError("a tile has no valid line at all")
    for c in range(h.shape[1]):
        h[bad_rows, c] = np.interp(bad_rows, good, h[good, c])
    return h, len(bad_rows)


def run_array_demo(out_dir: str = "out", *, seed: int = 7, quick: bool = False,
                   domain_id: int | None = None, actuator: str = "piezotube",
                   progress: bool | None = None) -> dict:
    """The main job: a 16-tip simulated array on in-process DDS nodes scans and stitches.

    16 tips on a 4x4 chip, four per preamp (each with its own tone), split over two nodes that
    talk to the orchestrator over Cyclone DDS on loopback. Approach (each tip detects tunnelling
    from its own tone), constant di/dz, one tile per tip where neighbouring tips' tiles overlap,
    stitch, and write the mosaic as GSF + JSON sidecar + PNG. ``actuator``: "piezotube"
    (default; the paper's 0.8 mV on z at 2 kHz, 50 pm at the tip, kept at every planned tone)
    or "mems" (50 pm at the tip).
    ``domain_id``: the DDS domain the nodes and the orchestrator meet on (default: one derived
    from the process id, as :meth:`stmarray.connected.ConnectedArray.in_process`).
    """
    from .connected import ConnectedArray
    from .stitching import Tile, stitch

    os.makedirs(out_dir, exist_ok=True)
    wall0 = time.perf_counter()
    # 0.125 nm pixels (the dimer period spans 3 px) at 20 nm/s: the di/dz loops track every line.
    # The stitcher keeps a search margin inside each overlap and needs ~1000 px beyond it: tiles
    # of 64 px overlapping by 60 % leave it ~22 px x 64 lines per neighbour pair.
    tile_nm, pixels, overlap, speed = (4.0, 32, 0.6, 20.0) if quick else (8.0, 64, 0.6, 20.0)
    pitch_nm = tile_nm * (1.0 - overlap)
    arr = ConnectedArray.in_process(16, nodes=2, channels="shared", tips_per_channel=4,
                                    surface="si100", surface_seed=seed, pitch_nm=pitch_nm,
                                    field_nm=2 * tile_nm, grid_cols=4, initial_gap_nm=20.0, seed=seed,
                                    domain_id=domain_id, actuator=actuator)
    try:
        arr.approach(setpoint_A=0.5e-9, bias_V=-2.5, progress=progress)
        arr.switch_to_didz(progress=progress)
        result = arr.scan(tile_nm=tile_nm, pixels=pixels, speed_nm_per_s=speed, overlap=overlap,
                          tiles_per_tip=(1, 1), progress=progress)
        telemetry = arr.telemetry()
    finally:
        arr.close()
    tiles, filled = [], 0
    for t in result.tiles:
        h, n = _fill_invalid_lines(t.forward.topography_nm)
        filled += n
        tiles.append(Tile(h, pixel_nm=t.pixel_nm, origin_nm=tuple(t.nominal_origin_nm), tip=t.tip, id=t.tip_id))
    mosaic = stitch(tiles)
    simulated_s = float(telemetry["time_s"]) if telemetry else float("nan")
    wall = time.perf_counter() - wall0
    meta = {"tiles": len(tiles), "tile_nm": tile_nm, "pixels": pixels, "speed_nm_per_s": speed,
            "overlap": overlap, "pitch_nm": pitch_nm, "channels": "shared, 4 tips per preamp",
            "surface": "Si(100)-2x1:H", "filled_invalid_lines": filled}
    mosaic.save(os.path.join(out_dir, "mosaic.gsf"), metadata=meta, seeds={"array": seed, "surface": seed})
    mosaic.plot(os.path.join(out_dir, "mosaic.png"))
    flags = list(mosaic.flags)
    used = [r for r, f in zip(mosaic.residuals_px, flags) if f == "ok"]
    return {
        "actuator": actuator,
        "modulation": _array_modulation(actuator),
        "tiles": len(tiles),
        "missing_tiles": len(result.missing),
        "filled_invalid_lines": filled,
        "pairs": len(flags),
        "pairs_used": len(used),
        "flags": {f: flags.count(f) for f in sorted(set(flags))},
        # The stitcher's own figure (over its accepted windows), as the plot's title and
        # mosaic.json give it.
        "residual_rms_px": float(mosaic.summary.residual_rms_px) if used else float("nan"),
        "mosaic_px": list(mosaic.height.shape),
        "simulated_s": simulated_s,
        "wall_s": wall,
        "realtime_factor": simulated_s / wall,
        "files": [os.path.join(out_dir, f) for f in ("mosaic.gsf", "mosaic.json", "mosaic.png")],
    }


def _array_modulation(actuator: str) -> str:
    """The array job's modulation: the chip's defaults (the paper's 0.8 mV on a piezotube's z at
    2 kHz, 50 pm at a MEMS tip), kept as a depth at the tip when the tones are planned."""
    from . import _core

    if actuator == "mems":
        return "50 pm at the tip at every tone"
    return (f"{_core.dds.SimulatedChipSpec().modulation_V * 1e3:g} mV on z at 2 kHz, "
            "the same depth at the tip at every planned tone")


def print_array_summary(s: dict) -> None:
    print(f"stmarray demo: 16 simulated tips (4 per shared preamp, {s['actuator']} actuators, "
          f"modulation {s['modulation']}) on 2 in-process DDS nodes")
    print(f"  tiles               {s['tiles']} scanned, {s['missing_tiles']} missing, "
          f"{s['filled_invalid_lines']} untracked lines filled")
    print(f"  stitching           {s['pairs']} overlapping pairs, {s['pairs_used']} registered; "
          f"flags {s['flags']}; residual RMS {s['residual_rms_px']:.3f} px")
    print(f"  mosaic              {s['mosaic_px'][1]} x {s['mosaic_px'][0]} px")
    print(f"  time                {s['simulated_s']:.1f} s simulated in {s['wall_s']:.1f} s wall "
          f"({s['realtime_factor']:.2f}x real time)")
    print(f"  files               {', '.join(s['files'])}")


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
    modulation_hz = array.engine.modulation_frequency_hz(0)
    modulation_mV = array.engine.modulation_amplitude_V(0) * 1e3
    modulation_pm = array.engine.tip_modulation_nm(0) * 1e3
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
        "actuator": actuator,
        "modulation_hz": modulation_hz,
        "modulation_mV": modulation_mV,
        "modulation_at_tip_pm": modulation_pm,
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
    # What this run used: 0.8 mV is the paper's modulation on a piezotube; a MEMS actuator moves
    # ~35x less per volt, so it is given the same 0.05 nm at the tip instead.
    print(f"stmarray demo: one simulated tip on a {s['actuator']} actuator, set-point 0.5 nA at -2.5 V")
    print(f"  modulation          {s['modulation_hz'] / 1e3:g} kHz, {s['modulation_mV']:.3g} mV on z, "
          f"{s['modulation_at_tip_pm']:.3g} pm at the tip")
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
