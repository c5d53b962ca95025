"""stmarray.stitch on tiles built in NumPy: accuracy against known truth, wrong-period safety,
ambiguity flags, the tile protocol, files (GSF + JSON sidecar), plots and input validation.

Surface: an Si(100)-2x1:H-like lattice (dimer spacing a = 0.384 nm along x, row spacing
b = 0.768 nm along y, two H bumps per dimer) with seeded vacancies (2 %) and dangling bonds (5 %)
— the sparse defects are what tells the true offset from lattice-equivalent ones. 3 x 3 tiles of
160 x 160 px at 0.06 nm, 25 % overlap, one tip per column; every tile's true position is its
nominal one plus an error uniform in +-0.2 period per axis (under a quarter period).
"""

import json
import math
import os
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

import stmarray as sa

A_NM, B_NM = 0.384, 0.768
PX_NM = 0.06
# every pair of a 3 x 3 grid: 12 edge-sharing and 8 corner-overlapping, all above min_overlap_area_px
REGISTRABLE_PAIRS = 20


def _lattice_sites(rng, extent_nm, defects):
    i = np.arange(-2, int(extent_nm / A_NM) + 3)
    j = np.arange(-2, int(extent_nm / B_NM) + 3)
    x, y = (v.ravel() for v in np.meshgrid(i * A_NM, j * B_NM))
    u = rng.random(x.size)
    vac = (u < 0.02) & defects
    db = (u >= 0.02) & (u < 0.07) & defects
    return np.stack([x[vac], y[vac]], 1), np.stack([x[db], y[db]], 1)


def _height_nm(sites, x, y):
    vacancies, dangling = sites
    s2 = 2 * 0.10**2
    h = np.zeros_like(x)
    dx = np.mod(x + A_NM / 2, A_NM) - A_NM / 2
    for off in (-0.115, 0.115):  # the two H of a dimer, 0.23 nm apart across the row
        dy = np.mod(y - off + B_NM / 2, B_NM) - B_NM / 2
        h += 0.03 * np.exp(-(dx**2 + dy**2) / s2)
    for px, py in vacancies:
        m = (np.abs(x - px) < 0.6) & (np.abs(y - py) < 0.8)
        for off in (-0.115, 0.115):
            h[m] -= 0.03 * np.exp(-((x[m] - px) ** 2 + (y[m] - py - off) ** 2) / s2)
    for px, py in dangling:
        m = (np.abs(x - px) < 0.8) & (np.abs(y - py) < 0.9)
        h[m] += 0.06 * np.exp(-((x[m] - px) ** 2 + (y[m] - py - 0.115) ** 2) / (2 * 0.15**2))
    return h


def lattice_tiles(seed, *, n=3, size=160, overlap=0.25, error_periods=0.2, defects=True, noise_nm=0.005,
                  with_channel=False):
    """Returns (tiles, true translations (n*n, 2) nm)."""
    rng = np.random.default_rng(seed)
    step = (1 - overlap) * size * PX_NM
    sites = _lattice_sites(rng, n * step + size * PX_NM + 2, defects)
    c, r = np.meshgrid(np.arange(size), np.arange(size))
    tiles, truth = [], []
    for k in range(n * n):
        nominal = np.array([1.0 + (k % n) * step, 1.0 + (k // n) * step])
        true = nominal + rng.uniform(-1, 1, 2) * error_periods * np.array([A_NM, B_NM])
        h = _height_nm(sites, true[0] + c * PX_NM, true[1] + r * PX_NM)
        h = h + noise_nm * rng.standard_normal(h.shape)
        channels = {"didz_A_per_m": 2.0 + 10 * h} if with_channel else None
        tiles.append(sa.Tile(h, pixel_nm=PX_NM, origin_nm=tuple(nominal), tip=k % n, id=100 + k, channels=channels))
        truth.append(true)
    return tiles, np.array(truth)


def position_rms_px(mosaic, truth_nm):
    """RMS placement error of every tile's corners and centre after removing the best similarity
    (4 dof: the absolute frame, which images cannot fix), in pixels."""
    est, tru = [], []
    for tile, tr, t_true in zip(mosaic.tiles, mosaic.transforms, truth_nm):
        rows, cols = tile.shape
        u = np.array([(0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1), ((cols - 1) / 2, (rows - 1) / 2)])
        est.append(tr.to_mosaic_nm(u, tile.pixel_nm))
        tru.append(t_true + u * tile.pixel_nm)  # truth: scale 1, no rotation
    pe, pt = np.concatenate(est), np.concatenate(tru)
    a = np.zeros((2 * len(pe), 4))
    a[0::2] = np.column_stack([pe[:, 0], -pe[:, 1], np.ones(len(pe)), np.zeros(len(pe))])
    a[1::2] = np.column_stack([pe[:, 1], pe[:, 0], np.zeros(len(pe)), np.ones(len(pe))])
    b = pt.reshape(-1)
    g, *_ = np.linalg.lstsq(a, b, rcond=None)
    res = (a @ g - b).reshape(-1, 2)
    return float(np.sqrt(np.mean(np.sum(res**2, axis=1))) / PX_NM)


def accepted_window_errors_px(mosaic, truth_nm):
    """For every accepted window: distance (px) between the measured match in tile j and the true one."""
    out = []
    for p in mosaic.pairs:
        if p.flag != "ok":
            continue
        for w in p.windows:
            if w.status != "ok":
                continue
            true_b = (truth_nm[p.i] + np.asarray(w.u_a_px) * PX_NM - truth_nm[p.j]) / PX_NM
            out.append(np.hypot(*(true_b - np.asarray(w.u_b_px))))
    return np.array(out)


@pytest.fixture(scope="module")
def stitched():
    runs = []
    for seed in (1, 2):
        tiles, truth = lattice_tiles(seed, with_channel=True)
        runs.append((sa.stitch(tiles), truth))
    return runs


def test_positions_recovered_to_a_tenth_of_a_pixel(stitched):
    for mosaic, truth in stitched:
        rms = position_rms_px(mosaic, truth)
        print(f"RMS position error {rms:.4f} px, {mosaic}")
        assert rms < 0.1
        assert mosaic.summary.ok == REGISTRABLE_PAIRS
        assert mosaic.flags.count("low_overlap") == 0
        # the prior alone is off by up to 0.2 period = 1.3 px along x, 2.6 px along y
        prior = SimpleNamespace(tiles=mosaic.tiles, transforms=[
            sa.TileTransform(id=0, tip=0, scale=1.0, rotation_rad=0.0, translation_nm=t.origin_nm, z_offset_nm=0.0,
                             slope_x=0.0, slope_y=0.0, connected=False) for t in mosaic.tiles])
        prior_rms = position_rms_px(prior, truth)
        print(f"  prior alone {prior_rms:.3f} px")
        assert prior_rms > 10 * rms
        # automatic search radius: 0.45 x the lattice period found in the tiles (to within the
        # spectral resolution of a 160 px tile: ~25 periods along x, so about 4 %)
        np.testing.assert_allclose(mosaic.summary.lattice_period_nm, (A_NM, B_NM), rtol=0.04)
        # both axes from the shortest period seen (rows turn 90 degrees across a step), which is
        # no longer than either axis's median period
        radius = mosaic.summary.search_radius_nm
        assert radius[0] == radius[1]
        assert radius[0] <= 0.45 * min(mosaic.summary.lattice_period_nm) * (1 + 1e-12)
        np.testing.assert_allclose(radius, 0.45 * A_NM, rtol=0.04)
        assert [t.id for t in mosaic.transforms] == list(range(100, 109))
        assert all(t.connected for t in mosaic.transforms)


def test_no_wrong_period_match_is_accepted(stitched):
    for mosaic, truth in stitched:
        err = accepted_window_errors_px(mosaic, truth)
        print(f"{err.size} accepted windows, worst {err.max():.3f} px (a period is {A_NM / PX_NM:.1f} px)")
        assert err.size >= 3 * 12  # three windows on each edge pair
        assert err.max() < 1.0


def test_defect_free_lattice_with_a_wide_search_is_flagged_ambiguous():
    # 1.2 periods: lattice-equivalent peaks lie inside the window and, without defects, tie.
    tiles, truth = lattice_tiles(5, defects=False)
    mosaic = sa.stitch(tiles, search_radius_nm=(1.2 * A_NM, 1.2 * B_NM), reregister_flagged=False)
    print(mosaic)
    assert mosaic.flags.count("ambiguous") == 12 == mosaic.summary.ambiguous  # edge pairs; corners are too small for the wider margin
    assert mosaic.summary.ok == 0
    assert not any(t.connected for t in mosaic.transforms)  # placed by their priors only
    assert mosaic.residuals_px.shape == (mosaic.summary.pairs,)
    for p in mosaic.pairs:
        if p.flag == "ambiguous":
            assert 0 < p.peak_ratio < 1.5  # the second peak is nearly as good as the best


def test_scan_like_tiles_are_stitched_as_they_are(stitched):
    tiles, truth = lattice_tiles(1)
    reference = sa.stitch(tiles)
    # (forward, backward) topography stack, no id (index is used), and a .forward record
    stacked = [SimpleNamespace(topography_nm=np.stack([t.height_nm, t.height_nm[:, ::-1]]), pixel_nm=t.pixel_nm,
                               nominal_origin_nm=np.array(t.origin_nm), tip=t.tip) for t in tiles]
    forward = [SimpleNamespace(forward=SimpleNamespace(topography_nm=t.height_nm, current_A=t.height_nm * 0 + 1e-9),
                               pixel_nm=t.pixel_nm, nominal_origin_nm=t.origin_nm, tip=t.tip) for t in tiles]
    for duck in (stacked, SimpleNamespace(tiles=forward)):
        m = sa.stitch(duck, channels=("current_A",) if duck is not stacked else ())
        assert [t.id for t in m.transforms] == list(range(9))
        for a, b in zip(m.transforms, reference.transforms):
            assert a.translation_nm == b.translation_nm and a.scale == b.scale
    assert set(m.channels) == {"current_A"}
    np.testing.assert_allclose(m.channels["current_A"][m.weight > 0], 1e-9, rtol=1e-5)
    with pytest.raises(TypeError, match="has no .pixel_nm"):
        sa.stitch([SimpleNamespace(height_nm=np.zeros((8, 8)), nominal_origin_nm=(0, 0))])


def test_save_writes_every_channel_and_a_sidecar(stitched, tmp_path):
    mosaic, _ = stitched[0]
    paths = mosaic.save(tmp_path / "run" / "mosaic.gsf", metadata={"speed_nm_per_s": 100.0, "tiles": [3, 3]},
                        seeds={"surface": 2**63 + 5, "noise": 1}, tiles=True)
    names = sorted(os.path.basename(p) for p in paths)
    for f in ("mosaic.gsf", "mosaic_weight.gsf", "mosaic_didz_A_per_m.gsf", "mosaic.json",
              "mosaic_tile100_height.gsf", "mosaic_tile108_didz_A_per_m.gsf"):
        assert f in names
        assert (tmp_path / "run" / f).stat().st_size > 0
    assert len(paths) == 4 + 2 * 9
    assert sorted(os.listdir(tmp_path / "run")) == names  # no temporaries left behind

    h, meta = sa.io.read_gsf(tmp_path / "run" / "mosaic.gsf")
    expected = mosaic.height * np.float32(1e-9)  # metres, rounded to float32 as written
    assert h.dtype == np.float32 and h.shape == mosaic.shape
    assert np.array_equal(h.view(np.uint32), expected.view(np.uint32))
    assert meta["z_units"] == "m" and meta["xy_units"] == "m"
    assert meta["pixel_nm"] == pytest.approx(mosaic.pixel_nm, rel=1e-12)
    np.testing.assert_allclose(meta["origin_nm"], mosaic.origin_nm, rtol=0, atol=1e-9)
    w, _ = sa.io.read_gsf(tmp_path / "run" / "mosaic_weight.gsf")
    assert np.array_equal(w.view(np.uint32), mosaic.weight.view(np.uint32))
    d, dmeta = sa.io.read_gsf(tmp_path / "run" / "mosaic_didz_A_per_m.gsf")
    assert np.array_equal(d.view(np.uint32), mosaic.channels["didz_A_per_m"].view(np.uint32))
    assert dmeta["z_units"] == "A/m"
    _, tmeta = sa.io.read_gsf(tmp_path / "run" / "mosaic_tile104_height.gsf")
    assert float(tmeta["extra"]["Scale"]) == mosaic.transforms[4].scale
    assert tmeta["origin_nm"] == pytest.approx(mosaic.transforms[4].translation_nm, abs=1e-9)

    doc = json.loads((tmp_path / "run" / "mosaic.json").read_text())
    assert doc["format"] == "stmarray.stitch/1"
    assert doc["scan_params"] == {"speed_nm_per_s": 100.0, "tiles": [3, 3]}
    assert doc["seeds"] == {"noise": 1, "surface": 2**63 + 5}
    assert len(doc["tiles"]) == 9 and len(doc["pairs"]) == mosaic.summary.pairs
    for rec, tr in zip(doc["tiles"], mosaic.transforms):
        assert rec["id"] == tr.id and tuple(rec["translation_nm"]) == tr.translation_nm  # bit-identical
        assert rec["scale"] == tr.scale and rec["rotation_rad"] == tr.rotation_rad
    assert [p["flag"] for p in doc["pairs"]] == mosaic.flags
    assert [p["residual_px"] for p in doc["pairs"]] == mosaic.residuals_px.tolist()
    assert doc["summary"]["ok"] == mosaic.summary.ok
    assert mosaic.to_json(metadata={"a": 1})["scan_params"] == {"a": 1}

    # the C++ exporter (tiles and mosaic, export_gsf.hpp names) through the thin binding
    (tmp_path / "cpp").mkdir()
    cpp = sa._core.stitch.write_stitch_gsf(str(tmp_path / "cpp"), "run", [t._core for t in mosaic.tiles],
                                           mosaic._result, {"didz_A_per_m": "A/m"})
    assert len(cpp) == 3 + 2 * 9 and all(os.path.isfile(p) for p in cpp)
    h2, _ = sa.io.read_gsf(tmp_path / "cpp" / "run_mosaic_height.gsf")
    assert np.array_equal(h2.view(np.uint32), expected.view(np.uint32))
    with pytest.raises(OSError, match="cannot"):
        sa._core.stitch.write_stitch_sidecar(str(tmp_path / "no" / "such" / "dir" / "x.json"), mosaic._result)


def test_cpp_synthetic_tiles_pass_through_the_tile_protocol():
    # make_synthetic_tiles (C++) with per-tip scale/rotation errors; its tiles are tile-like.
    p = sa._core.stitch.SyntheticLatticeParams()
    p.seed, p.tip_scale_error, p.tip_rotation_error_rad, p.drift_px = 3, 0.003, np.deg2rad(0.2), 1.0
    tiles, truth = sa._core.stitch.make_synthetic_tiles(p)
    mosaic = sa.stitch(tiles)
    est, tru = [], []
    for tile, tr, t_true in zip(mosaic.tiles, mosaic.transforms, truth):
        rows, cols = tile.shape
        for u in ((0, 0), (cols - 1, 0), (0, rows - 1), (cols - 1, rows - 1), ((cols - 1) / 2, (rows - 1) / 2)):
            est.append(tr.to_mosaic_nm(u, tile.pixel_nm))
            tru.append(t_true.to_mosaic(np.array(u, dtype=float), tile.pixel_nm))
    pe, pt = np.array(est), np.array(tru)
    a = np.zeros((2 * len(pe), 4))
    a[0::2] = np.column_stack([pe[:, 0], -pe[:, 1], np.ones(len(pe)), np.zeros(len(pe))])
    a[1::2] = np.column_stack([pe[:, 1], pe[:, 0], np.zeros(len(pe)), np.ones(len(pe))])
    g, *_ = np.linalg.lstsq(a, pt.reshape(-1), rcond=None)
    rms = float(np.sqrt(np.mean(np.sum(((a @ g - pt.reshape(-1)).reshape(-1, 2)) ** 2, axis=1))) / p.pixel_nm)
    print(f"C++ synthetic tiles via Python: RMS position error {rms:.4f} px, {mosaic}")
    assert rms < 0.1
    assert len(tiles) == 16 and mosaic.summary.ok >= 22


def test_plot_writes_a_png_with_flag_markers(tmp_path):
    tiles, _ = lattice_tiles(5, defects=False)
    mosaic = sa.stitch(tiles, search_radius_nm=(1.2 * A_NM, 1.2 * B_NM), reregister_flagged=False)
    fig = mosaic.plot(tmp_path / "m.png", show_tiles=True)
    png = (tmp_path / "m.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 10_000
    ax = fig.axes[0]
    assert ax.get_xlabel() == "x (nm)" and fig.axes[1].get_ylabel() == "height, plane removed (nm)"  # colour bar
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "ambiguous (12)" in labels
    assert any(t.get_text().endswith(" nm") for t in ax.texts)  # scale bar
    assert os.listdir(tmp_path) == ["m.png"]
    with pytest.raises(ValueError, match="no channel 'didz'"):
        mosaic.plot(channel="didz")
    with pytest.raises(ValueError, match="level must be"):
        mosaic.plot(level="median")


def test_plot_removes_the_mosaic_plane_for_display_only():
    tiles, _ = lattice_tiles(5, defects=False)
    mosaic = sa.stitch(tiles, search_radius_nm=(1.2 * A_NM, 1.2 * B_NM), reregister_flagged=False)
    stored = mosaic.height.copy()
    rows, cols = np.indices(stored.shape)
    mosaic.height = stored + 0.3 * cols + 0.1 * rows  # a tilt far above the lattice corrugation
    raw = mosaic.plot(level="none").axes[0].get_images()[0].get_array()
    flat = mosaic.plot().axes[0].get_images()[0].get_array()
    covered = mosaic.weight > 0
    assert np.ptp(raw[covered]) > 10 * np.ptp(flat[covered])
    assert np.ptp(flat[covered]) == pytest.approx(np.ptp(stored[covered]), rel=0.05)
    np.testing.assert_array_equal(mosaic.height, stored + 0.3 * cols + 0.1 * rows)  # data untouched


def test_gsf_round_trip_from_numpy(tmp_path):
    rng = np.random.default_rng(3)
    a = rng.standard_normal((37, 53)).astype(np.float32)
    sa.io.write_gsf(tmp_path / "a.gsf", a, pixel_nm=0.25, origin_nm=(10.0, -4.0), title="noise", z_units="A",
                    extra={"Seed": 3, "Bias_V": -2.5})
    b, meta = sa.io.read_gsf(tmp_path / "a.gsf")
    assert np.array_equal(a.view(np.uint32), b.view(np.uint32))
    assert meta["title"] == "noise" and meta["z_units"] == "A"
    assert meta["extra"] == {"Seed": "3", "Bias_V": "-2.5"}
    assert meta["x_real_m"] == 53 * 0.25e-9 and meta["x_offset_m"] == pytest.approx(9.875e-9, rel=1e-15)
    assert meta["origin_nm"] == pytest.approx((10.0, -4.0), abs=1e-12)
    with pytest.raises(ValueError, match="2-D"):
        sa.io.write_gsf(tmp_path / "c.gsf", np.zeros(5), pixel_nm=1.0)
    with pytest.raises(ValueError, match="not an identifier"):
        sa.io.write_gsf(tmp_path / "c.gsf", a, pixel_nm=1.0, extra={"bad key": 1})
    (tmp_path / "bad.gsf").write_bytes(b"Gwyddion Simple Field 1.0\nXRes = 4\n")
    with pytest.raises(ValueError, match="bad.gsf"):
        sa.io.read_gsf(tmp_path / "bad.gsf")
    with pytest.raises(FileNotFoundError):
        sa.io.read_gsf(tmp_path / "missing.gsf")


def test_bad_inputs_raise_value_errors_that_say_what_is_wrong():
    h = np.zeros((32, 32))
    with pytest.raises(ValueError, match=r"2-D array .* shape \(2, 32, 32\)"):
        sa.Tile(np.zeros((2, 32, 32)), pixel_nm=0.1, origin_nm=(0, 0))
    with pytest.raises(ValueError, match="pixel_nm must be a positive, finite pixel size in nm; got -0.1"):
        sa.Tile(h, pixel_nm=-0.1, origin_nm=(0, 0))
    with pytest.raises(ValueError, match="pixel_nm must be a positive"):
        sa.Tile(h, pixel_nm=float("nan"), origin_nm=(0, 0))
    with pytest.raises(ValueError, match="origin_nm must be a pair"):
        sa.Tile(h, pixel_nm=0.1, origin_nm=(0, 0, 0))
    with pytest.raises(ValueError, match="Tile: height_nm has no finite pixel"):  # the C++ message
        sa.Tile(np.full((8, 8), np.nan), pixel_nm=0.1, origin_nm=(0, 0))
    with pytest.raises(ValueError, match=r"channel 'x' has shape \(8, 8\)"):
        sa.Tile(h, pixel_nm=0.1, origin_nm=(0, 0), channels={"x": np.zeros((8, 8))})
    with pytest.raises(ValueError, match="channel name 'weight'"):
        sa.Tile(h, pixel_nm=0.1, origin_nm=(0, 0), channels={"weight": h})
    with pytest.raises(ValueError, match="got no tiles"):
        sa.stitch([])
    tiles, _ = lattice_tiles(1, n=2, size=64)
    odd = sa.Tile(tiles[1].height_nm, pixel_nm=PX_NM * 1.02, origin_nm=tiles[1].origin_nm, id=7)
    with pytest.raises(ValueError, match="resample tiles to one pixel size"):
        sa.stitch([tiles[0], odd])
    with pytest.raises(ValueError, match="used twice"):
        sa.stitch([tiles[0], sa.Tile(h, pixel_nm=PX_NM, origin_nm=(5, 5), id=tiles[0].id)])
    with pytest.raises(ValueError, match="ambiguity_ratio must be"):
        sa.stitch(tiles, ambiguity_ratio=0.5)
    with pytest.raises(TypeError, match="no option 'ambiguity'"):
        sa._core.stitch.StitchOptions(ambiguity=2.0)


def test_options_progress_repr_and_gil():
    tiles, _ = lattice_tiles(4, n=2)
    opts = sa._core.stitch.StitchOptions(windows_per_pair=4)
    seen = []
    m = sa.stitch(tiles, options=opts, ambiguity_ratio=2.0, progress=seen.append)
    # per registered pair, then solve, levelling, blending: rising to 1
    assert len(seen) > len(m.pairs) and seen[-1] == 1.0 and seen == sorted(seen)
    assert opts.ambiguity_ratio == 1.5  # the caller's options are not modified
    assert max(len(p.windows) for p in m.pairs if p.flag == "ok") == 4  # corner pairs hold fewer
    r = repr(m)
    assert r.startswith("Mosaic(") and f"{m.summary.pairs} pairs: ok {m.summary.ok}" in r
    assert "Tile(160x160 px" in repr(tiles[0])
    assert not m.height.flags.writeable and m.height.dtype == np.float32

    # stitch() releases the GIL: a Python thread keeps ticking while C++ works
    big, _ = lattice_tiles(6, n=4, size=256)
    ticks, done = [], threading.Event()
    result = {}

    def work():
        result["m"] = sa.stitch(big)
        done.set()

    th = threading.Thread(target=work)
    th.start()
    while not done.is_set():
        ticks.append(time.perf_counter())
        time.sleep(0.001)
    th.join()
    total = result["m"].summary.total_s
    gaps = np.diff(ticks) if len(ticks) > 1 else np.array([0.0])
    print(f"C++ stitch {total * 1e3:.1f} ms, {len(ticks)} ticks, longest gap {gaps.max() * 1e3:.1f} ms")
    assert total > 0.03
    assert gaps.max() < 0.5 * total


def test_a_save_that_fails_leaves_the_set_already_there_untouched(stitched, tmp_path):
    mosaic, _ = stitched[0]
    stem = tmp_path / "o" / "m"
    mosaic.save(str(stem) + ".gsf", metadata={"run": 1})
    before = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o")}
    bad = [dict(metadata={"run": 2, "bad": object()}), dict(seeds={"s": -1}), dict(seeds={"s": 1.5}),
           dict(channel_units={"didz_A_per_m": "A\n/m"})]
    other, _ = stitched[1]  # another mosaic: its files differ from the set on disk
    for kw in bad:  # had written the new height files first, under the old sidecar
        with pytest.raises((ValueError, TypeError)):
            other.save(str(stem) + ".gsf", **kw)
        after = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o")}
        assert after == before
    with pytest.raises(ValueError, match="directory"):
        mosaic.save(str(tmp_path / "o") + os.sep)
    # A file that cannot be written in the middle of the set (its name taken by a directory).
    os.mkdir(str(stem) + "_didz_A_per_m.gsf.pending")
    with pytest.raises(OSError):
        other.save(str(stem) + ".gsf")
    os.rmdir(str(stem) + "_didz_A_per_m.gsf.pending")
    after = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o")}
    assert after == before  # the old set, and no .pending left behind
    # A final name taken by a directory is found before anything is written (it used to fail
    # while renaming, after the old sidecar was gone): the set on disk stays as it is.
    os.remove(str(stem) + "_weight.gsf")
    os.mkdir(str(stem) + "_weight.gsf")
    before = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o") if f != "m_weight.gsf"}
    with pytest.raises(IsADirectoryError):
        other.save(str(stem) + ".gsf")
    after = {f: (tmp_path / "o" / f).read_bytes() for f in os.listdir(tmp_path / "o") if f != "m_weight.gsf"}
    assert after == before and os.path.isdir(str(stem) + "_weight.gsf")


def test_stitch_options_are_checked_for_type_and_range_before_the_stitch(stitched):
    tiles = stitched[0][0].tiles
    cases = [(dict(mosaic_pixel_nm=math.nan), ValueError), (dict(mosaic_pixel_nm=math.inf), ValueError),
             (dict(feather_px=math.nan), ValueError), (dict(feather_px=-1), ValueError),
             (dict(progress=5), TypeError), (dict(progress="yes"), TypeError),
             (dict(options={"blend": 1}), TypeError), (dict(search_radius_nm=(1, 2, 3)), ValueError),
             (dict(search_radius_nm="1"), TypeError), (dict(windows_per_pair=True), TypeError),
             (dict(windows_per_pair=1.5), ValueError), (dict(threads=1.5), ValueError)]
    for kw, exc in cases:
        with pytest.raises(exc):
            sa.stitch(tiles, **kw)
    with pytest.raises(ValueError, match="pixel_nm must be a number"):
        sa.Tile(np.zeros((4, 4)), pixel_nm=True, origin_nm=(0, 0))
    with pytest.raises(ValueError, match="pixel_nm must be a number"):
        sa.Tile(np.zeros((4, 4)), pixel_nm="0.1", origin_nm=(0, 0))
    ok = sa.stitch(tiles, search_radius_nm=np.array(1.0), feather_px=0, windows_per_pair=2)
    assert len(ok.transforms) == len(tiles) and ok.summary is not None
