"""03 — stitch tiles from plain NumPy arrays (any instrument), save Gwyddion files, plot.

The stitcher needs only images and where they were meant to be: each tile is a 2-D array of
heights in nm (rows = scan lines along y), its pixel size and the nominal position of its first
pixel. Here the tiles come from a synthetic Si(100)-2x1:H-like surface made in NumPy — dimer
rows (0.384 nm x 0.768 nm cell) with vacancies and dangling bonds, one monatomic step
(0.136 nm) — scanned by an array of tips, each with its own small scale and rotation error,
every tile off its nominal position by up to 0.2 lattice periods, with its own height offset
and tilt. Because the truth is known, the example prints how far the solved tile positions are
from it (after removing the overall similarity, which images alone cannot fix).

    python 03_stitch_numpy_tiles.py --out stitch_out          # 4 x 4 tiles of 256 px
    STMARRAY_EXAMPLE_QUICK=1 python 03_stitch_numpy_tiles.py  # 2 x 2 tiles of 160 px

Writes <out>/mosaic.gsf (height, m), mosaic_weight.gsf, mosaic.json (sidecar: parameters,
seeds, per-tile transforms, per-pair flags and residuals) and mosaic.png.
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

import stmarray as sa

A_NM, B_NM = 0.384, 0.768  # dimer spacing along the rows (x), row spacing (y)
H_SEPARATION_NM = 0.23
STEP_HEIGHT_NM = 0.136


def make_defects(rng, extent_nm: float) -> dict:
    """Lattice sites that are vacant (2 %) or carry a dangling bond (5 %)."""
    i = np.arange(-3, int(extent_nm / A_NM) + 4)
    j = np.arange(-3, int(extent_nm / B_NM) + 4)
    x, y = (v.ravel() for v in np.meshgrid(i * A_NM, j * B_NM))
    u = rng.random(x.size)
    return {"vacancy": np.stack([x[u < 0.02], y[u < 0.02]], 1),
            "dangling_bond": np.stack([x[(u >= 0.02) & (u < 0.07)], y[(u >= 0.02) & (u < 0.07)]], 1)}


def surface_nm(x, y, defects, step_x_nm):
    """Height (nm) at mosaic positions x, y (arrays, nm)."""
    s2 = 2 * 0.10**2
    h = np.zeros_like(x)
    dx = np.mod(x + A_NM / 2, A_NM) - A_NM / 2
    for off in (-H_SEPARATION_NM / 2, H_SEPARATION_NM / 2):
        dy = np.mod(y - off + B_NM / 2, B_NM) - B_NM / 2
        h += 0.03 * np.exp(-(dx**2 + dy**2) / s2)
    # defects: only those near the points asked for, each on its own neighbourhood
    lo_x, hi_x, lo_y, hi_y = x.min() - 1, x.max() + 1, y.min() - 1, y.max() + 1
    for kind, sites in defects.items():
        near = sites[(sites[:, 0] > lo_x) & (sites[:, 0] < hi_x) & (sites[:, 1] > lo_y) & (sites[:, 1] < hi_y)]
        for sx, sy in near:
            m = (np.abs(x - sx) < 0.8) & (np.abs(y - sy) < 0.9)
            if not m.any():
                continue
            xm, ym = x[m] - sx, y[m] - sy
            if kind == "vacancy":
                for off in (-H_SEPARATION_NM / 2, H_SEPARATION_NM / 2):
                    h[m] -= 0.03 * np.exp(-(xm**2 + (ym - off) ** 2) / s2)
            else:
                h[m] += 0.06 * np.exp(-(xm**2 + (ym - H_SEPARATION_NM / 2) ** 2) / (2 * 0.15**2))
    # a monatomic step, imaged over ~0.5 nm (a tip is not infinitely sharp)
    return h + STEP_HEIGHT_NM * 0.5 * (1 + np.tanh((x - step_x_nm) / 0.25))


def make_tiles(*, tips_x, tips_y, tiles_per_tip, size_px, pixel_nm, overlap, seed):
    """Tiles as any instrument would deliver them, plus the true placement of each."""
    rng = np.random.default_rng(seed)
    n_x, n_y = tips_x * tiles_per_tip, tips_y * tiles_per_tip
    step_nm = (1 - overlap) * size_px * pixel_nm
    extent = max(n_x, n_y) * step_nm + size_px * pixel_nm + 2
    defects = make_defects(rng, extent)
    step_x_nm = 1.0 + 0.5 * n_x * step_nm + 0.3 * step_nm
    scale = 1 + rng.uniform(-2e-3, 2e-3, tips_x * tips_y)  # per-tip scanner calibration errors
    rotation = np.deg2rad(rng.uniform(-0.1, 0.1, tips_x * tips_y))
    c, r = np.meshgrid(np.arange(size_px, dtype=float), np.arange(size_px, dtype=float))
    tiles, truth = [], []
    for ty in range(n_y):
        for tx in range(n_x):
            tip = (ty // tiles_per_tip) * tips_x + tx // tiles_per_tip
            nominal = np.array([1.0 + tx * step_nm, 1.0 + ty * step_nm])
            t_true = nominal + rng.uniform(-0.2, 0.2, 2) * (A_NM, B_NM)
            s, th = scale[tip], rotation[tip]
            x = t_true[0] + pixel_nm * s * (math.cos(th) * c - math.sin(th) * r)
            y = t_true[1] + pixel_nm * s * (math.sin(th) * c + math.cos(th) * r)
            z = surface_nm(x, y, defects, step_x_nm)
            # the instrument's own height offset and tilt, and noise
            xt, yt = (c - (size_px - 1) / 2) * pixel_nm, (r - (size_px - 1) / 2) * pixel_nm
            z += rng.uniform(-0.5, 0.5) + rng.uniform(-2e-3, 2e-3) * xt + rng.uniform(-2e-3, 2e-3) * yt
            z += 0.005 * rng.standard_normal(z.shape)
            tiles.append(sa.Tile(z, pixel_nm=pixel_nm, origin_nm=tuple(nominal), tip=tip, id=len(tiles)))
            truth.append((t_true, s, th))
    return tiles, truth


def position_error_px(mosaic, truth) -> float:
    """RMS of tile corner and centre positions against the truth, after the best similarity."""
    est, tru = [], []
    for tile, tr, (t_true, s, th) in zip(mosaic.tiles, mosaic.transforms, truth):
        rows, cols = tile.shape
        u = np.array([(0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1), ((cols - 1) / 2, (rows - 1) / 2)])
        est.append(tr.to_mosaic_nm(u, tile.pixel_nm))
        rot = s * np.array([[math.cos(th), -math.sin(th)], [math.sin(th), math.cos(th)]])
        tru.append(t_true + tile.pixel_nm * u @ rot.T)
    pe, pt = np.concatenate(est), np.concatenate(tru)
    a = np.zeros((2 * len(pe), 4))
    a[0::2] = np.column_stack([pe[:, 0], -pe[:, 1], np.ones(len(pe)), np.zeros(len(pe))])
    a[1::2] = np.column_stack([pe[:, 1], pe[:, 0], np.zeros(len(pe)), np.ones(len(pe))])
    g, *_ = np.linalg.lstsq(a, pt.reshape(-1), rcond=None)
    res = (a @ g - pt.reshape(-1)).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(res**2, axis=1))) / mosaic.tiles[0].pixel_nm)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="stitch_example_out", help="output folder")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--quick", action="store_true", help="small run (also STMARRAY_EXAMPLE_QUICK=1)")
    args = ap.parse_args(argv)
    quick = args.quick or os.environ.get("STMARRAY_EXAMPLE_QUICK") == "1"
    layout = (dict(tips_x=2, tips_y=2, tiles_per_tip=1, size_px=160, overlap=0.25) if quick
              else dict(tips_x=2, tips_y=2, tiles_per_tip=2, size_px=256, overlap=0.2))
    params = dict(layout, pixel_nm=0.06, seed=args.seed)

    t0 = time.perf_counter()
    tiles, truth = make_tiles(**params)
    t1 = time.perf_counter()
    mosaic = sa.stitch(tiles, progress=None)
    t2 = time.perf_counter()
    s = mosaic.summary
    err = position_error_px(mosaic, truth)
    print(f"tiles      {len(tiles)} of {tiles[0].shape[1]}x{tiles[0].shape[0]} px at {params['pixel_nm']} nm "
          f"(made in {t1 - t0:.2f} s)")
    print(f"pairs      {s.pairs}: ok {s.ok}, ambiguous {s.ambiguous}, no_match {s.no_match}, "
          f"low_overlap {s.low_overlap}, outlier {s.outlier}")
    print(f"lattice    period {s.lattice_period_nm[0]:.3f} x {s.lattice_period_nm[1]:.3f} nm, search radius "
          f"{s.search_radius_nm[0]:.3f} x {s.search_radius_nm[1]:.3f} nm")
    print(f"accuracy   RMS position error {err:.4f} px (vs truth), window residual RMS {s.residual_rms_px:.4f} px")
    print(f"levelling  overlap height RMS {s.overlap_height_rms_nm * 1e3:.2f} pm (noise 5 pm per tile)")
    print(f"time       stitch {t2 - t1:.2f} s ({s.tile_pixels / max(s.total_s, 1e-9) / 1e6:.1f} Mpx/s)")
    print(mosaic)

    os.makedirs(args.out, exist_ok=True)
    written = mosaic.save(os.path.join(args.out, "mosaic.gsf"),
                          metadata={"example": "03_stitch_numpy_tiles", "quick": quick, **params,
                                    "rms_position_error_px": err},
                          seeds={"tiles": args.seed})
    png = os.path.join(args.out, "mosaic.png")
    mosaic.plot(png, show_tiles=True)
    for path in written + [png]:
        print(f"wrote      {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
