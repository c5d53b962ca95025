"""02 — an array of tips scans Si(100)-2x1:H in constant di/dz mode, all tips at once.

Four simulated tips share one preamp (frequency-division multiplexed: each has its own tone,
planned so no harmonic or intermodulation product lands in another tip's lock-in), approach
(tunnelling detected from each tip's own tone), scan a grid of tiles each inside its field, and
the tiles are stitched into one mosaic. Every scanner has its own seeded calibration error
(scale, rotation, offset, drift, creep), recorded as ground truth, so the example prints how
well each tile agrees with the surface at its true pixel positions — and at its nominal ones.

    python 02_array_scan.py --out scan_out              # 4 tips x 2 x 2 tiles of 64 px (~1 min)
    STMARRAY_EXAMPLE_QUICK=1 python 02_array_scan.py    # 4 tips x 2 x 1 tiles of 32 x 24 px

Writes <out>/tiles.npz (every channel of every tile, forward and backward, with positions),
<out>/mosaic.gsf + mosaic.json (stitched height and sidecar) and <out>/mosaic.png.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import stmarray as sa


def correlation(a, b) -> float:
    a, b = np.asarray(a, float).ravel(), np.asarray(b, float).ravel()
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="scan_out", help="output directory")
    ap.add_argument("--seed", type=int, default=7)
    args = ap.parse_args()
    quick = os.environ.get("STMARRAY_EXAMPLE_QUICK", "") not in ("", "0")
    os.makedirs(args.out, exist_ok=True)

    # Tiles: 0.125 nm pixels, scanned at 10 nm/s (the di/dz loop follows steps and dimer rows).
    # The stitcher keeps a search margin of ~8 px inside each side of an overlap and needs 8 px
    # more to register: overlaps of ~26 px. The quick mode's tiles are too small for that (its
    # mosaic places them at their nominal positions); the full mode's 64 px tiles overlap 29 px.
    pixels, lines, tiles_per_tip, overlap = (32, 24, (2, 1), 0.5) if quick else (64, 64, (2, 2), 0.45)
    tile_nm, speed = pixels * 0.125, 10.0
    # Tips one tile-grid apart, so neighbouring tips' tiles overlap like a tip's own tiles do.
    pitch_nm = tiles_per_tip[0] * tile_nm * (1 - overlap)
    surface = sa.Surface.si100_h(size_nm=4 * pitch_nm, seed=args.seed, terrace_width_nm=12.0,
                                 sb_meander_nm=1.5, sa_meander_nm=0.5)
    # Scale and rotation errors as PHYSICS.md has them; offsets and drift small. Offsets of a few
    # nm (the default spread) put tiles more than a lattice period from where they were meant to
    # be, and lattice registration cannot then tell the right match from a period away.
    errors = {"offset_max_nm": 0.1, "drift_max_nm_per_s": 0.0, "creep_fraction_max": 0.002}
    array = sa.Array.simulated(n_tips=4, surface=surface, channels="shared", tips_per_channel=4,
                               pitch_nm=pitch_nm, field_nm=2 * pitch_nm, calibration_errors=errors,
                               seed=args.seed, initial_gap_nm=20.0)
    plan = array.plan_frequencies(band_hz=(2e3, 9e3), lpf_cutoff_hz=300, lpf_order=8)
    print(f"tones      {', '.join(f'{f:.0f}' for f in plan.frequencies_hz)} Hz on one preamp, "
          f"{plan.guaranteed_rejection_db:.0f} dB rejection guaranteed")
    t0 = time.perf_counter()
    array.approach(setpoint_A=0.5e-9, bias_V=-2.5)
    array.switch_to_didz()  # shared channel: the tips already engaged di/dz on their tones
    print(f"engaged    {[t.mode for t in array.tips]}")

    result = array.scan(tile_nm=tile_nm, pixels=pixels, lines=lines, speed_nm_per_s=speed, overlap=overlap,
                        tiles_per_tip=tiles_per_tip)
    wall = time.perf_counter() - t0
    print(f"scan       {result}")
    print(f"           {result.duration_s:.1f} s simulated in {wall:.1f} s")
    n_tiles = len(result.tiles)
    print(f"tiles      {n_tiles} of {pixels}x{lines} px")

    c_true, c_nominal = [], []
    for t in result.tiles:
        # The surface at the tile's nominal pixel positions (what a perfect scanner would see).
        r, c = np.mgrid[0:t.shape[0], 0:t.shape[1]]
        xs = (t.nominal_origin_nm[0] + c * t.pixel_nm).ravel()
        ys = (t.nominal_origin_nm[1] + r * t.pixel_nm).ravel()
        h_nominal, _, _ = surface.sample_many(xs, ys)
        c_true.append(correlation(t.forward.topography_nm, t.truth_forward.height_nm))
        c_nominal.append(correlation(t.forward.topography_nm, h_nominal))
        dx, dy = np.subtract(t.true_origin_nm, t.nominal_origin_nm)
        print(f"  tip {t.tip} tile {t.index}: true - nominal origin ({dx:+.2f}, {dy:+.2f}) nm; correlation "
              f"with h at true positions {c_true[-1]:.3f}, at nominal {c_nominal[-1]:.3f}")
    print(f"correlation with the surface: mean {np.mean(c_true):.3f} at true positions, "
          f"{np.mean(c_nominal):.3f} at nominal")

    arrays = {}
    for t in result.tiles:
        for d, ch in (("fwd", t.forward), ("bwd", t.backward)):
            for name in sa.scan.CHANNELS:
                arrays[f"tile{t.id}_{d}_{name}"] = ch[name]
        arrays[f"tile{t.id}_true_x_nm"] = t.truth_forward.x_nm
        arrays[f"tile{t.id}_true_y_nm"] = t.truth_forward.y_nm
        arrays[f"tile{t.id}_truth_height_nm"] = t.truth_forward.height_nm
        arrays[f"tile{t.id}_nominal_origin_nm"] = np.array(t.nominal_origin_nm)
    np.savez_compressed(os.path.join(args.out, "tiles.npz"), **arrays)

    mosaic = sa.stitch(result.tiles, min_overlap_area_px=100)
    print(f"mosaic     {mosaic}")
    # How far the solved tile positions are from the truth (after the mean shift, which images
    # alone cannot fix).
    solved = {tr.id: np.asarray(tr.translation_nm) for tr in mosaic.transforms}
    err = np.array([solved[t.id] - np.asarray(t.true_origin_nm) for t in result.tiles])
    err -= err.mean(axis=0)
    prior = np.array([np.subtract(t.nominal_origin_nm, t.true_origin_nm) for t in result.tiles])
    prior -= prior.mean(axis=0)
    print(f"positions  RMS error {np.sqrt((err**2).sum(1).mean()):.3f} nm after stitching, "
          f"{np.sqrt((prior**2).sum(1).mean()):.3f} nm nominal")
    mosaic.save(os.path.join(args.out, "mosaic.gsf"),
                metadata={"example": "02_array_scan", "quick": quick, "speed_nm_per_s": speed,
                          "tile_nm": tile_nm, "pixels": pixels, "overlap": overlap,
                          "mean_true_correlation": float(np.mean(c_true))},
                seeds={"surface": args.seed, "chip": args.seed})
    mosaic.plot(os.path.join(args.out, "mosaic.png"), show_tiles=True)
    print(f"wrote      {args.out}/tiles.npz, mosaic.gsf, mosaic.json, mosaic.png")


if __name__ == "__main__":
    main()
