"""Runs python/examples/03_stitch_numpy_tiles.py in its quick mode and checks what it writes."""

import json
import os
import re
import subprocess
import sys
from pathlib import Path

import stmarray as sa

EXAMPLE = Path(__file__).resolve().parents[2] / "python" / "examples" / "03_stitch_numpy_tiles.py"


def test_example_03_stitches_numpy_tiles_saves_and_plots(tmp_path):
    out = tmp_path / "ex03"
    env = dict(os.environ, STMARRAY_EXAMPLE_QUICK="1")
    proc = subprocess.run([sys.executable, str(EXAMPLE), "--out", str(out)], capture_output=True, text=True,
                          env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    print(proc.stdout)
    rms = float(re.search(r"RMS position error ([0-9.]+) px", proc.stdout).group(1))
    assert rms < 0.1  # quick mode: 2 x 2 tiles, prior errors up to 0.2 period = 2.6 px
    assert "tiles      4 of 160x160 px" in proc.stdout

    doc = json.loads((out / "mosaic.json").read_text())
    assert doc["scan_params"]["example"] == "03_stitch_numpy_tiles" and doc["scan_params"]["quick"] is True
    assert abs(doc["scan_params"]["rms_position_error_px"] - rms) <= 5e-5  # printed to 4 decimals
    assert doc["seeds"] == {"tiles": 7}
    assert len(doc["tiles"]) == 4 and doc["summary"]["ok"] == 6  # 4 edge pairs, 2 diagonal
    h, meta = sa.io.read_gsf(out / "mosaic.gsf")
    assert h.shape == (doc["mosaic"]["rows"], doc["mosaic"]["cols"]) and meta["z_units"] == "m"
    assert (out / "mosaic_weight.gsf").is_file()
    assert (out / "mosaic.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
