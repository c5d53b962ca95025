"""stmarray.stitch at its edges: a single tile's mosaic, the pixel-size check, NaN scan lines,
argument checks, Mosaic.save's file names and atomicity, Mosaic.plot's formats."""

import numpy as np
import pytest

import stmarray as sa


def test_one_tile_mosaic_has_the_tile_shape_and_covers_every_pixel():
    # Flooring (hi - lo) / pixel = 29.999... dropped the last row: 31x45 at 0.1 nm, origin (2, 3)
    # gave a 30x45 mosaic, and 80 % of random origins at 0.1 nm lost pixels.
    rng = np.random.default_rng(1)
    h = rng.standard_normal((31, 45)).astype(np.float32)
    m = sa.stitch([sa.Tile(h, pixel_nm=0.1, origin_nm=(2.0, 3.0))])
    assert m.shape == (31, 45) and m.origin_nm == (2.0, 3.0)
    assert np.all(m.weight > 0)
    assert np.abs(m.height - (h - m.transforms[0].z_offset_nm)).max() < 1e-5  # a flat tile: no plane
    for k in range(120):
        px = (0.125, 0.1, 0.06, 0.0625, 0.3, 0.0537)[k % 6]
        rows, cols = rng.integers(2, 60, 2)
        origin = tuple(np.round(rng.uniform(-20, 20, 2), 3 if k % 2 else 12))
        tile = sa.Tile(np.zeros((rows, cols)), pixel_nm=px, origin_nm=origin)
        m = sa.stitch([tile])
        assert m.shape == (rows, cols), (px, origin)
        assert np.all(m.weight > 0), (px, origin)


def _overlapping_pair(with_channel=False, offset=0.0):
    rng = np.random.default_rng(3)
    h = rng.standard_normal((40, 60))
    tiles = []
    for k, x0 in enumerate((0.0, 3.0)):
        part = h[:, 30 * k:30 * k + 30] + offset
        chans = {"didz_A_per_m": np.ones(part.shape)} if with_channel else None
        tiles.append(sa.Tile(part, pixel_nm=0.1, origin_nm=(x0, 0.0), id=k, channels=chans))
    return sa.stitch(tiles, estimate_similarity=False)


def _listing(folder):
    return {p.name: (p.read_bytes() if p.is_file() else "<dir>") for p in sorted(folder.iterdir())}


def test_a_save_whose_final_name_is_a_directory_changes_nothing(tmp_path):
    # The old sidecar was deleted and m.gsf, m_weight.gsf renamed over before the rename onto
    # the directory failed: the docstring promises the previous set stays as it was.
    old, new = _overlapping_pair(), _overlapping_pair(with_channel=True, offset=1.0)
    old.save(tmp_path / "m.gsf")
    (tmp_path / "m_didz_A_per_m.gsf").mkdir()
    before = _listing(tmp_path)
    with pytest.raises(IsADirectoryError, match="m_didz_A_per_m.gsf"):
        new.save(tmp_path / "m.gsf")
    assert _listing(tmp_path) == before  # the old set, nothing pending left behind
    (tmp_path / "m_didz_A_per_m.gsf").rmdir()
    assert len(new.save(tmp_path / "m.gsf")) == 4  # height, weight, channel, sidecar


def test_save_names_gsf_files_refuses_other_extensions_and_a_file_as_folder(tmp_path):
    m = _overlapping_pair()
    written = m.save(tmp_path / "b.GSF")
    assert sorted(p.rsplit("/", 1)[-1] for p in written) == ["b.gsf", "b.json", "b_weight.gsf"]
    assert [p.rsplit("/", 1)[-1] for p in m.save(tmp_path / "run.v2")][0] == "run.v2.gsf"  # a stem
    for name in ("c.png", "c.PDF", "c.json", "c.npz"):
        with pytest.raises(ValueError, match="Gwyddion"):
            m.save(tmp_path / name)
    assert not any(p.name.startswith("c") for p in tmp_path.iterdir())
    (tmp_path / "a.gsf").write_bytes(b"x")
    for bad in ("a.gsf/x.gsf", "a.gsf/deeper/x.gsf"):
        with pytest.raises(NotADirectoryError, match="a.gsf' is a file, not a folder"):
            m.save(tmp_path / bad)
    assert (tmp_path / "a.gsf").read_bytes() == b"x"


def test_pixel_sizes_more_than_half_a_percent_apart_are_refused():
    # Each tile was compared with the mean, so two tiles 1 % apart (0.5 % from their mean each)
    # and even 0.06 vs 0.09 nm in a larger set could pass; the docs say any two within 0.5 %.
    h = np.random.default_rng(0).standard_normal((40, 40))
    for p2, pct in ((0.0606, "1.00"), (0.09, "50.00")):
        with pytest.raises(ValueError, match=rf"pixel sizes differ by {pct} % \(tile 1 \(id 1\) has pixel_nm "):
            sa.stitch([sa.Tile(h, pixel_nm=0.06, origin_nm=(0, 0)), sa.Tile(h, pixel_nm=p2, origin_nm=(3, 0))])
    three = [sa.Tile(h, pixel_nm=px, origin_nm=(3 * k, 0)) for k, px in enumerate((0.06, 0.06, 0.0604))]
    with pytest.raises(ValueError, match="within 0.5 %"):
        sa.stitch(three)
    m = sa.stitch([sa.Tile(h, pixel_nm=0.06, origin_nm=(0, 0)), sa.Tile(h, pixel_nm=0.06024, origin_nm=(3, 0))])
    assert len(m.transforms) == 2  # 0.4 % apart


def test_a_lost_scan_line_is_stitched_around_and_errors_name_the_list_index():
    # One NaN line aborted the whole stitch, and the message said "tile 0 (id 12)" for the
    # tile at index 2 (it was raised while that one tile was built).
    from stmarray.scan import ScanChannels, ScanTile

    surface = np.random.default_rng(0).standard_normal((64, 128))  # tiles 32 px apart, 64 px wide
    h = [surface[:, 32 * k:32 * k + 64] for k in range(3)]
    lost = h[2].copy()
    lost[5, :] = np.nan

    def scan_tiles(bad_k, bad):
        def chans(z):
            return ScanChannels(z, z, z, z, z, np.isfinite(z).all(1))
        return [ScanTile(id=10 + k, tip=0, tip_id=0, index=k, tile_x=k, tile_y=0, pixel_nm=0.1,
                         nominal_origin_nm=(3.2 * k, 0.0), start_time_s=0.0,
                         forward=chans(bad if k == bad_k else h[k]), backward=chans(h[k])) for k in range(3)]

    m = sa.stitch(scan_tiles(2, lost), channels=["didz_A_per_m"], estimate_similarity=False)
    assert np.isfinite(m.height).all() and m.flags == ["ok", "ok"]
    assert np.all(np.delete(m.weight[1:], 4, axis=0) > 0)  # row 0: the solved origins differ by ~0.003 px
    gap = np.flatnonzero(m.weight[5] == 0)  # the lost line beyond tile 1's reach, no data there
    assert 31 <= gap.size <= 33 and gap[-1] == m.shape[1] - 1 and np.all(np.diff(gap) == 1)
    didz = m.channels["didz_A_per_m"]
    assert np.isfinite(didz[m.weight > 0]).all()
    assert np.abs(didz[5, 66:94] - surface[5, 66:94]).max() < 0.05  # tile 1's data there
    inf = h[2].copy()
    inf[3, 3] = np.inf
    with pytest.raises(ValueError, match=r"^stitch: tiles\[2\] \(id 12\): Tile: height_nm contains inf"):
        sa.stitch(scan_tiles(2, inf))
    with pytest.raises(ValueError, match=r"^stitch: tiles\[1\] \(id 11\): Tile: height_nm has no finite pixel"):
        sa.stitch(scan_tiles(1, np.full((64, 64), np.nan)))


def test_nonsense_stitch_options_are_refused_naming_the_argument():
    tiles = _overlapping_pair().tiles
    cases = [
        (dict(channels=["didz_A_per_m"]), ValueError, r"tiles\[0\] \(id 0\): Tile has no channel 'didz_A_per_m'"),
        (dict(channels="didz_A_per_m"), TypeError, "channels must be a list of channel names"),
        (dict(channels=[3]), TypeError, "channels must be a list of channel names"),
        (dict(min_peak_ncc=float("nan")), ValueError, r"min_peak_ncc must be in \[-1, 1\]"),
        (dict(min_peak_ncc=2), ValueError, r"min_peak_ncc must be in \[-1, 1\]"),
        (dict(threads=-1), ValueError, "threads must be ≥ 0"),
        (dict(min_outlier_px=float("nan")), ValueError, "min_outlier_px must be"),
        (dict(min_overlap_area_px=-5), ValueError, "min_overlap_area_px must be"),
        (dict(prior_uncertainty_nm=(1, 2, 3)), ValueError, "prior_uncertainty_nm must be a number or"),
        (dict(prior_uncertainty_nm="a"), TypeError, "prior_uncertainty_nm must be a number or"),
        (dict(prior_uncertainty_nm=-1), ValueError, "prior_uncertainty_nm must be >= 0"),
    ]
    for kw, exc, match in cases:
        with pytest.raises(exc, match=match):
            sa.stitch(tiles, **kw)
    with_channel = [sa.Tile(t.height_nm, pixel_nm=t.pixel_nm, origin_nm=t.origin_nm, id=t.id,
                            channels={"didz_A_per_m": np.ones(t.shape)}) for t in tiles]
    m = sa.stitch(with_channel, channels=["didz_A_per_m"], prior_uncertainty_nm=np.array([0.05, 0.1]),
                  min_peak_ncc=-1, threads=1)
    assert list(m.channels) == ["didz_A_per_m"] and m.summary.prior_uncertainty_nm == (0.05, 0.1)


def test_plot_writes_the_format_its_extension_names(tmp_path):
    # PNG bytes were written whatever the name said.
    m = _overlapping_pair()
    magic = {"png": b"\x89PNG", "pdf": b"%PDF", "jpg": b"\xff\xd8\xff", "svg": b"<?xml"}
    for ext, head in magic.items():
        m.plot(tmp_path / f"m.{ext}")
        assert (tmp_path / f"m.{ext}").read_bytes().startswith(head), ext
    m.plot(tmp_path / "M.PDF")
    assert (tmp_path / "M.PDF").read_bytes().startswith(b"%PDF")
    m.plot(tmp_path / "preview")  # no extension: PNG
    assert (tmp_path / "preview").read_bytes().startswith(b"\x89PNG")
    with pytest.raises(ValueError, match=r"plot: cannot write '\.gsf'.*pdf.*png.*svg"):
        m.plot(tmp_path / "m.gsf")
    assert not (tmp_path / "m.gsf").exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["M.PDF", "m.jpg", "m.pdf", "m.png", "m.svg", "preview"]
