"""stmarray.stitch on tiles scanned by a simulated array, scored against the scan's ground truth.

Nine tips on a 3x3 chip each scan one tile; neighbouring tips' tiles overlap by 60 %, so the 12
edge-sharing pairs overlap 29 x 48 px and the 8 diagonal ones 29 x 29 px (registrable); the 16
two pitches apart overlap by 10 px, less than the search margin (flagged low_overlap). The truth (every pixel's true position) scores the
stitch: accepted pairs, RMS position error of the stitched tiles, and wrong-period matches.
"""

import numpy as np
import pytest

import stmarray as sa

TILE_NM, PIXELS, OVERLAP, SPEED = 6.0, 48, 0.6, 20.0
REGISTRABLE_PAIRS = 12 + 8


def _scan(calibration_errors):
    surface = sa.Surface.si100_h(seed=5)
    pitch = TILE_NM * (1 - OVERLAP)
    array = sa.Array.simulated(n_tips=9, surface=surface, pitch_nm=pitch, field_nm=2 * TILE_NM, grid_cols=3,
                               calibration_errors=calibration_errors, seed=5, initial_gap_nm=20.0)
    array.approach(setpoint_A=0.5e-9, bias_V=-2.5)
    array.switch_to_didz()
    return array.scan(tile_nm=TILE_NM, pixels=PIXELS, speed_nm_per_s=SPEED, overlap=OVERLAP)


@pytest.fixture(scope="module")
def perfect():
    return _scan(False)


@pytest.fixture(scope="module")
def calibrated():
    # PHYSICS.md's scale (0.3 %) and rotation (0.2 deg) errors; offsets and drift small enough
    # that the nominal positions are within half a dimer period of the truth.
    return _scan({"offset_max_nm": 0.04, "drift_max_nm_per_s": 5e-4, "creep_fraction_max": 0.002})


def _true_point(tile, u):
    """True position (nm) of tile pixel coordinates u = (c, r), bilinear in the truth grid."""
    x, y = tile.truth_forward.x_nm, tile.truth_forward.y_nm
    c0, r0 = int(np.clip(np.floor(u[0]), 0, x.shape[1] - 2)), int(np.clip(np.floor(u[1]), 0, x.shape[0] - 2))
    fc, fr = u[0] - c0, u[1] - r0

    def lerp(g):
        top = g[r0, c0] * (1 - fc) + g[r0, c0 + 1] * fc
        bottom = g[r0 + 1, c0] * (1 - fc) + g[r0 + 1, c0 + 1] * fc
        return top * (1 - fr) + bottom * fr

    return np.array([lerp(x), lerp(y)])


def _true_pixel(tile, p_nm):
    """Tile pixel coordinates whose true position is p_nm (Newton on the bilinear truth map)."""
    u = np.array([(tile.shape[1] - 1) / 2, (tile.shape[0] - 1) / 2])
    for _ in range(20):
        e = _true_point(tile, u) - p_nm
        J = np.column_stack([_true_point(tile, u + d) - _true_point(tile, u) for d in ((1, 0), (0, 1))])
        u = u - np.linalg.solve(J, e)
    return u


def _position_rms_px(tiles, transforms):
    """RMS over tile corners and centres of solved minus true position, after removing the best
    global similarity (the absolute frame, which images cannot determine), in pixels."""
    est, true = [], []
    for t, tr in zip(tiles, transforms):
        rows, cols = t.shape
        for u in ((0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1), ((cols - 1) / 2, (rows - 1) / 2)):
            est.append(tr.to_mosaic_nm(np.array(u, float), t.pixel_nm))
            true.append(_true_point(t, u))
    est, true = np.array(est), np.array(true)
    A = np.zeros((2 * len(est), 4))
    A[0::2] = np.c_[est[:, 0], -est[:, 1], np.ones(len(est)), np.zeros(len(est))]
    A[1::2] = np.c_[est[:, 1], est[:, 0], np.zeros(len(est)), np.ones(len(est))]
    b = true.reshape(-1)
    g, *_ = np.linalg.lstsq(A, b, rcond=None)
    return float(np.sqrt(np.mean(np.sum((A @ g - b).reshape(-1, 2) ** 2, axis=1))) / tiles[0].pixel_nm)


def _wrong_windows(tiles, mosaic, tolerance_px=1.0):
    """Accepted windows whose match is more than tolerance_px from the true correspondence."""
    wrong, total = 0, 0
    for p in mosaic.pairs:
        if p.flag != "ok":
            continue
        for w in p.windows:
            if w.status != "ok":
                continue
            truth = _true_pixel(tiles[p.j], _true_point(tiles[p.i], np.array(w.u_a_px)))
            total += 1
            wrong += np.hypot(*(truth - np.array(w.u_b_px))) > tolerance_px
    return wrong, total


def _nominal(tiles):
    return [sa.stitching.TileTransform(id=0, tip=0, scale=1.0, rotation_rad=0.0, translation_nm=t.nominal_origin_nm,
                                       z_offset_nm=0.0, slope_x=0.0, slope_y=0.0, connected=False) for t in tiles]


def _report(name, tiles, mosaic):
    rms = _position_rms_px(tiles, mosaic.transforms)
    wrong, total = _wrong_windows(tiles, mosaic)
    counts = {f: mosaic.flags.count(f) for f in sorted(set(mosaic.flags))}
    print(f"[{name}] {counts}; RMS position error {rms:.3f} px ({rms * tiles[0].pixel_nm * 1e3:.1f} pm), nominal "
          f"{_position_rms_px(tiles, _nominal(tiles)):.3f} px; wrong windows {wrong} of {total}")
    return rms, wrong, total


def test_perfect_scanners_every_edge_pair_registers(perfect):
    tiles = perfect.tiles
    assert all(t.valid for t in tiles)
    mosaic = sa.stitch(tiles)
    rms, wrong, total = _report("perfect scanners", tiles, mosaic)
    # Scanned tiles sit ~450 nm up in controller z: before registration removed each tile's
    # plane, every NCC map came out 0 and no pair registered.
    assert mosaic.flags.count("ok") == REGISTRABLE_PAIRS
    assert set(mosaic.flags) <= {"ok", "low_overlap"}
    assert mosaic.summary.disconnected_tiles == 0
    assert wrong == 0 and total >= REGISTRABLE_PAIRS
    assert rms <= 0.1


def test_scale_rotation_errors_are_solved_against_the_truth(calibrated):
    tiles = calibrated.tiles
    mosaic = sa.stitch(tiles)
    rms, wrong, _ = _report("scale/rotation errors", tiles, mosaic)
    nominal = _position_rms_px(tiles, _nominal(tiles))
    assert mosaic.flags.count("ok") >= REGISTRABLE_PAIRS - 2
    assert wrong == 0
    assert rms <= 0.15 and rms < 0.5 * nominal


def test_wide_window_flags_lattice_equivalent_matches_never_accepts_them(perfect, calibrated):
    # 1.2 dimer periods: lattice-equivalent peaks are inside the window; a pair is accepted only
    # where an aperiodic feature (dangling bond, defect, step) singles out the true one.
    wrong, total, ambiguous = 0, 0, 0
    for result in (perfect, calibrated):
        mosaic = sa.stitch(result.tiles, search_radius_nm=1.2 * 0.384, reregister_flagged=False)
        _, w, t = _report("wide window", result.tiles, mosaic)
        wrong, total, ambiguous = wrong + w, total + t, ambiguous + mosaic.flags.count("ambiguous")
    assert wrong == 0
    assert ambiguous > 0


def test_progress_is_reported_per_pair_and_stage(perfect):
    seen = []
    sa.stitch(perfect.tiles, progress=seen.append)
    assert seen[-1] == 1.0 and len(seen) > len(perfect.tiles)
    assert all(b >= a for a, b in zip(seen, seen[1:]))
