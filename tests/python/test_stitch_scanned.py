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


@pytest.fixture(scope="module")
def default_spread():
    # The simulator's default spread (offsets ±3 nm, drift 0.05 nm/s, scale 0.3 %, rotation
    # 0.2°, creep 1 %): nominal positions ~20 px (2.5 nm) off, more than a 6 nm tile's overlap.
    return _scan(True)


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
    mosaic = sa.stitch(perfect.tiles, progress=seen.append)
    assert seen[-1] == 1.0 and len(seen) > len(mosaic.pairs)
    assert all(b >= a for a, b in zip(seen, seen[1:]))


def test_default_spread_never_accepts_a_wrong_period_match(default_spread):
    tiles = default_spread.tiles
    # what the scan knows from the chip's spec (the spread, never the drawn errors)
    sigma = default_spread.prior_uncertainty_nm
    # offsets 3/sqrt(3) nm, drift 0.05 nm/s x 30 s / sqrt(6), scale/rotation/creep x 6 nm half field
    assert sigma == pytest.approx(1.84, abs=0.02)
    # Before: a window of 0.45 dimer periods around priors 20 px off accepted lattice-equivalent
    # matches (every accepted window wrong).
    blind = sa.stitch(tiles)
    _, wrong_blind, total_blind = _report("default spread, prior unknown", tiles, blind)
    assert wrong_blind > 0
    # With the spread's uncertainty the window (3 sqrt(2) sigma + 1 px = 7.9 nm) is wider than
    # these tiles' overlaps: every pair is flagged, none guessed.
    # the scan result carries it: stitching the result (not its bare tiles) uses it unasked
    mosaic = sa.stitch(default_spread)
    _, wrong, total = _report("default spread, prior from the spread", tiles, mosaic)
    assert tuple(mosaic.summary.prior_uncertainty_nm) == (sigma, sigma)
    assert mosaic.summary.search_radius_nm[0] == pytest.approx(3 * 2**0.5 * sigma + tiles[0].pixel_nm)
    assert mosaic.summary.window_holds_several_periods
    assert wrong == 0 and total == 0
    assert mosaic.flags.count("ok") == 0 and set(mosaic.flags) == {"low_overlap"}


def test_prior_uncertainty_wider_than_half_a_period_on_scanned_tiles(calibrated):
    # sigma 0.05 nm: R = 0.34 nm, more than half the 0.384 nm dimer period — lattice-equivalent
    # peaks are inside, and only pairs whose true peak clearly beats them are accepted.
    tiles = calibrated.tiles
    mosaic = sa.stitch(tiles, prior_uncertainty_nm=0.05)
    rms, wrong, _ = _report("scanned, sigma 0.05 nm", tiles, mosaic)
    assert mosaic.summary.window_holds_several_periods
    assert wrong == 0
    assert mosaic.flags.count("ok") >= REGISTRABLE_PAIRS // 2
    assert rms <= 0.15


def test_prior_uncertainty_for_a_spread():
    spread = sa._core.scan.CalibrationErrorSpread.none()
    spread.offset_max_nm = 3.0
    assert sa.stitching.prior_uncertainty_for(spread, time_s=0.0, field_nm=10.0) == pytest.approx(3 / 3**0.5)
    spread.offset_max_nm = 0.0
    spread.drift_max_nm_per_s = 0.1
    assert sa.stitching.prior_uncertainty_for(spread, time_s=60.0, field_nm=10.0) == pytest.approx(6 / 6**0.5)
    with pytest.raises(ValueError, match="field_nm"):
        sa.stitching.prior_uncertainty_for(spread, time_s=1.0)
    with pytest.raises(ValueError, match="prior_uncertainty_nm"):
        sa.stitch([sa.Tile(np.zeros((8, 8)), pixel_nm=0.1, origin_nm=(0, 0))], prior_uncertainty_nm=-1)
