"""Array scans from Python: the Si(100) surface factory, chip geometry with calibration errors,
Array.scan results as NumPy tiles with ground truth, validation errors and invalid lines, and
example 02 in its quick mode."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import stmarray as sa

EXAMPLE = Path(__file__).resolve().parents[2] / "python" / "examples" / "02_array_scan.py"


def test_si100_factory_takes_keywords_and_reports_bad_ones():
    s = sa.Surface.si100_h(size_nm=(50, 30), seed=3, steps="none", row_corrugation_nm=0.03)
    assert s.size_nm == (50.0, 30.0)
    assert s.params.seed == 3 and s.params.row_corrugation_nm == 0.03
    assert s.params.steps == sa._core.Si100Steps.none
    # Row maxima along y = 0 and troughs between rows: 2 * 0.03 nm across a row period.
    top, between = s.sample(0.0, 0.0).height_nm, s.sample(0.0, 0.384).height_nm
    assert top - between == pytest.approx(0.06 + s.params.dimer_corrugation_nm, abs=0.01)
    with pytest.raises(TypeError, match="unknown parameter 'row_corugation_nm'"):
        sa.Surface.si100_h(row_corugation_nm=0.03)
    with pytest.raises(ValueError, match="steps must be"):
        sa.Surface.si100_h(steps="staircase")
    with pytest.raises(ValueError, match="terrace_width_nm"):
        sa.Surface.si100_h(terrace_width_nm=1.0)  # the C++ message


def test_calibration_errors_are_seeded_bounded_and_in_the_bank():
    surface = sa.Surface.si100_h(steps="none")
    a = sa.Array.simulated(n_tips=6, surface=surface, pitch_nm=500, calibration_errors=True, seed=4)
    b = sa.Array.simulated(n_tips=6, surface=surface, pitch_nm=500, calibration_errors=True, seed=4)
    c = sa.Array.simulated(n_tips=6, surface=surface, pitch_nm=500, seed=4)
    g = a.geometry
    assert (g.rows, g.cols, g.field_nm) == (2, 3, 625.0)
    lat = a.bank.config.lateral_error
    for k in range(6):
        cal = g.calibration(k)
        assert abs(cal.lateral.scale) <= 0.003 and abs(cal.lateral.rotation_rad) <= np.deg2rad(0.2)
        assert max(abs(cal.lateral.offset_x_nm), abs(cal.lateral.offset_y_nm)) <= 3.0
        assert lat[k].offset_x_nm == cal.lateral.offset_x_nm and lat[k].scale == cal.lateral.scale
        assert b.geometry.calibration(k).lateral.offset_y_nm == cal.lateral.offset_y_nm
        assert c.geometry.calibration(k).lateral.scale == 0.0
        assert tuple(a.bank.origin_nm(k)) == tuple(g.tip_position_nm(k))
    assert len({g.calibration(k).lateral.offset_x_nm for k in range(6)}) == 6
    d = sa.Array.simulated(n_tips=2, surface=surface, calibration_errors={"offset_max_nm": 0.5}, seed=1)
    assert abs(d.geometry.calibration(1).lateral.offset_x_nm) <= 0.5
    with pytest.raises(TypeError, match="unknown calibration error"):
        sa.Array.simulated(n_tips=2, calibration_errors={"offset_nm": 1})


@pytest.fixture(scope="module")
def scanned():
    surface = sa.Surface.si100_h(seed=5, steps="vicinal", terrace_width_nm=6.0, sb_meander_nm=1.0,
                                 sa_meander_nm=0.4, db_fraction=0.0, defect_density_per_nm2=0.0)
    array = sa.Array.simulated(n_tips=2, surface=surface, pitch_nm=10.0, field_nm=12.0, calibration_errors=True,
                               seed=3, initial_gap_nm=20.0)
    array.approach()
    array.switch_to_didz()
    lines, fractions = [], []
    result = array.scan(tile_nm=3.0, pixels=24, lines=20, speed_nm_per_s=10.0, overlap=0.2, tiles_per_tip=(2, 1),
                        on_line=lines.append, progress=False, job_id="pytest-scan")
    return array, surface, result, lines


def test_scan_returns_numpy_tiles_with_truth(scanned):
    array, surface, result, lines = scanned
    assert result.ok and result.state == "done" and result.job_id == "pytest-scan"
    assert len(result.tiles) == 4 and result.tiles_per_tip == 2
    assert result.lines_done == result.lines_total == 2 * 2 * 20 * 2 == len(lines)
    assert {(l.tip, l.tile, l.line, l.direction.name) for l in lines} == {
        (k, m, r, d) for k in (0, 1) for m in (0, 1) for r in range(20) for d in ("forward", "backward")}
    assert result.effective_speed_nm_per_s == pytest.approx(10.0, rel=1e-3)
    for t in result.tiles:
        assert t.valid and t.shape == (20, 24) and t.pixel_nm == pytest.approx(0.125)
        for ch in (t.forward, t.backward):
            for name in sa.scan.CHANNELS:
                assert ch[name].dtype == np.float32 and ch[name].shape == (20, 24)
            assert np.isfinite(ch.topography_nm).all() and np.isfinite(ch.didz_A_per_m).all()
        # Truth: the scanner's errors moved the tile; the image matches h at the true positions.
        assert np.hypot(*np.subtract(t.true_origin_nm, t.nominal_origin_nm)) > 0.05
        c = np.corrcoef(t.forward.topography_nm.ravel(), t.truth_forward.height_nm.ravel())[0, 1]
        assert c > 0.9, (t, c)
        assert t.truth_forward.x_nm[0, 0] == pytest.approx(t.true_origin_nm[0])
    # Records carry the same numbers as the images (tip 1, tile 1, line 7, backward).
    rec = next(l for l in lines if (l.tip, l.tile, l.line, l.direction.name) == (1, 1, 7, "backward"))
    np.testing.assert_array_equal(rec.topography_nm, result.tile(1, 1).backward.topography_nm[7])
    assert rec.x_start_nm == pytest.approx(result.tile(1, 1).nominal_origin_nm[0])
    assert "pytest-scan" in repr(result) and "ScanTile" in repr(result.tiles[0])


def test_scan_tiles_follow_the_stitch_tile_protocol(scanned):
    _, _, result, _ = scanned
    tiles = [sa.Tile.from_tile_like(t) for t in result.tiles]
    assert [t.tip for t in tiles] == [0, 0, 1, 1]
    mosaic = sa.stitch(result.tiles, min_overlap_area_px=64)
    assert mosaic.shape[0] >= 20 and mosaic.shape[1] >= 24


def test_tracking_check_refuses_a_job_too_fast_for_its_loops_and_reports_the_limit(scanned):
    array, _, _, _ = scanned
    # A feature of ln slope 20 /nm (a dangling bond, given by hand) at 60 nm/s outruns the
    # ~39 Hz di/dz loops (limit ~ 3.4 x 245 /s / (1.22 x 20 /nm) ~ 34 nm/s): refused before
    # anything moves, the limit named.
    t0 = array.engine.time_s
    with pytest.raises(ValueError, match=r"tracking limit is [0-9.]+ nm/s"):
        array.scan(tile_nm=1.0, pixels=8, lines=2, speed_nm_per_s=60.0, feature_ln_slope_per_nm=20.0,
                   progress=False)
    assert array.engine.time_s == t0
    slow = array.scan(tile_nm=1.0, pixels=8, lines=2, speed_nm_per_s=2.0, feature_ln_slope_per_nm=20.0,
                      progress=False)
    assert slow.ok and 2.0 < slow.tracking_limit_nm_per_s < 60.0
    forced = array.scan(tile_nm=1.0, pixels=8, lines=2, speed_nm_per_s=60.0, feature_ln_slope_per_nm=20.0,
                        check_tracking=False, progress=False)
    assert forced.state == "done"  # the check is off: the job runs (nothing to cross here)


def test_invalid_jobs_raise_with_the_reason_and_withdrawn_tips_give_nan_lines(scanned):
    array, _, _, _ = scanned
    with pytest.raises(ValueError, match="field of 12"):
        array.scan(tile_nm=20.0, pixels=16)
    with pytest.raises(ValueError, match="overlap"):
        array.scan(tile_nm=2.0, pixels=16, overlap=1.5)
    array.tips[1].withdraw()
    r = array.scan(tile_nm=1.0, pixels=8, lines=2, speed_nm_per_s=20.0, progress=False)
    assert r.tile(0).valid and not r.tile(1).valid
    assert np.isnan(r.tile(1).forward.topography_nm).all()
    assert r.tips_failed == 1 and r.state == "done"
    only = array.scan(tile_nm=1.0, pixels=8, lines=2, speed_nm_per_s=20.0, tips=[1])
    assert only.state == "failed" and "not tracking" in only.reason


def test_scan_job_errors_print_counts_as_integers():
    # "%.6g" had given "pixels must be in [2, 16384], got 2.14748e+09".
    array = sa.Array.simulated(n_tips=1, seed=1)
    for kw, message in ((dict(pixels=2**31 - 1), "pixels must be in [2, 16384], got 2147483647"),
                        (dict(pixels=8, lines=2**31 - 1), "got 2147483647"),
                        (dict(pixels=8, tiles_per_tip=(1, 1234567)), "got 1 x 1234567")):
        with pytest.raises(ValueError) as e:
            array.scan(tile_nm=2.0, speed_nm_per_s=20.0, progress=False, **kw)
        assert str(e.value).endswith(message), str(e.value)


def test_example_02_quick_mode(tmp_path):
    out = tmp_path / "ex02"
    env = dict(os.environ, STMARRAY_EXAMPLE_QUICK="1")
    proc = subprocess.run([sys.executable, str(EXAMPLE), "--out", str(out)], capture_output=True, text=True,
                          env=env, timeout=300)
    assert proc.returncode == 0, proc.stderr
    print(proc.stdout)
    m = re.search(r"mean ([0-9.]+) at true positions, (-?[0-9.]+) at nominal", proc.stdout)
    assert float(m.group(1)) > 0.9 and float(m.group(1)) > float(m.group(2))
    assert "tiles      8 of 32x24 px" in proc.stdout
    data = np.load(out / "tiles.npz")
    assert data["tile0_fwd_topography_nm"].shape == (24, 32)
    assert (out / "mosaic.gsf").is_file() and (out / "mosaic.json").is_file()
    assert (out / "mosaic.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_callback_errors_stop_the_scan_and_ctrl_c_withdraws():
    surface = sa.Surface.si100_h(steps="none", seed=2)
    array = sa.Array.simulated(n_tips=1, surface=surface, seed=2, initial_gap_nm=20.0)
    array.approach()

    def boom(line):
        raise RuntimeError("stop here")

    t0 = array.time_s
    with pytest.raises(RuntimeError, match="stop here"):
        array.scan(tile_nm=1.0, pixels=8, lines=20, speed_nm_per_s=20.0, on_line=boom)
    assert array.time_s - t0 < 0.5  # cancelled after the first line, not the whole tile (~0.9 s)
    assert array.tips[0].mode == "constant_current"

    def interrupt(line):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        array.scan(tile_nm=1.0, pixels=8, lines=20, speed_nm_per_s=20.0, on_line=interrupt)
    assert array.tips[0].mode == "withdrawn"


def test_a_real_ctrl_c_stops_a_scan_within_a_fraction_of_a_second():
    # The scan's own callbacks can be seconds apart (a line, ~20 progress reports): the binding
    # also looks for Ctrl-C every ~50 ms between engine blocks. It took 5-10 s before.
    import os
    import signal
    import threading
    import time

    surface = sa.Surface.si100_h(steps="none", seed=2)
    array = sa.Array.simulated(n_tips=16, surface=surface, seed=2, initial_gap_nm=20.0, pitch_nm=2.0)
    array.approach(progress=False)
    sent = []

    def ctrl_c():
        time.sleep(0.3)
        sent.append(time.monotonic())
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=ctrl_c, daemon=True).start()
    with pytest.raises(KeyboardInterrupt):
        array.scan(tile_nm=8.0, pixels=128, speed_nm_per_s=10.0, progress=False, check_tracking=False)
    assert sent and time.monotonic() - sent[0] < 1.5
    assert all(t.mode == "withdrawn" for t in array.tips)
    assert not array.engine.running()
