"""Files: GSF values come back as written or are refused, a mosaic's sidecar metadata holds what
was given (no NaN quietly turned into null), and a record is not saved beside a directory."""

import json
import os

import numpy as np
import pytest

import stmarray as sa
from stmarray import io


def test_gsf_values_that_a_reader_would_strip_are_refused(tmp_path):
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    path = tmp_path / "a.gsf"
    # The reader strips the blanks around "=" (Gwyddion's does too): "  v  " came back as "v".
    for kw in (dict(extra={"K": "  v  "}), dict(extra={"K": "v\t"}), dict(title=" t"), dict(z_units="m ")):
        with pytest.raises(ValueError, match="starts or ends with a space or tab"):
            io.write_gsf(path, a, pixel_nm=1.0, **kw)
        assert not path.exists()
    extra = {"K": "a  b = c", "Empty": "", "Num": 1.5}
    io.write_gsf(path, a, pixel_nm=1.0, title="two  spaces", extra=extra)
    data, meta = io.read_gsf(path)
    assert np.array_equal(data, a)
    assert meta["title"] == "two  spaces"
    assert meta["extra"] == {"K": "a  b = c", "Empty": "", "Num": "1.5"}


@pytest.fixture(scope="module")
def mosaic():
    rng = np.random.default_rng(3)
    height = rng.standard_normal((24, 24)).astype(np.float32)
    return sa.stitch([sa.Tile(height, pixel_nm=0.1, origin_nm=(0.0, 0.0))])


@pytest.mark.parametrize("metadata, where", [
    ({"x": float("nan")}, r"metadata\['x'\] = nan"),
    ({"runs": [1.0, np.float64(np.inf)]}, r"metadata\['runs'\]\[1\] = inf"),
    ({"a": {"b": -np.inf}}, r"metadata\['a'\]\['b'\] = -inf"),
    ({"v": np.array([0.0, np.nan])}, r"metadata\['v'\]\[1\] = nan"),
])
def test_sidecar_metadata_refuses_nan_and_infinity_instead_of_writing_null(mosaic, tmp_path, metadata, where):
    with pytest.raises(ValueError, match=where + ": JSON has no NaN or infinity"):
        mosaic.save(tmp_path / "m.gsf", metadata=metadata)
    assert os.listdir(tmp_path) == []
    with pytest.raises(ValueError, match=where):
        mosaic.to_json(metadata=metadata)
    # None stands for a missing value, and finite numbers are kept exactly.
    paths = mosaic.save(tmp_path / "m.gsf", metadata={"x": None, "y": 0.1, "n": np.int64(3)})
    with open(paths[-1]) as f:
        assert json.load(f)["scan_params"] == {"x": None, "y": 0.1, "n": 3}


def test_record_save_npz_refuses_a_directory(tmp_path):
    record = sa.Array.simulated(n_tips=1, seed=1, noise=False).run(0.005, decimation=100)
    folder = tmp_path / "runs"
    folder.mkdir()
    # NumPy had written tmp_path/runs.npz beside the directory.
    for path in (folder, str(folder) + os.sep):
        with pytest.raises(ValueError, match="is a directory; give a file name"):
            record.save_npz(path)
    assert sorted(os.listdir(tmp_path)) == ["runs"] and os.listdir(folder) == []
    assert record.save_npz(folder / "r") == str(folder / "r.npz")
    assert record.save_npz(str(folder / "s.npz")) == str(folder / "s.npz")
    saved = np.load(folder / "r.npz")
    assert np.array_equal(saved["time_s"], record.time_s) and int(saved["decimation"]) == 100
