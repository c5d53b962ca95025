import json
import os
import subprocess
import sys


def test_demo_quick_mode_writes_figure_and_numbers(tmp_path):
    env = dict(os.environ)
    out = tmp_path / "demo"
    proc = subprocess.run([sys.executable, "-m", "stmarray", "demo", "--quick", "--out", str(out)],
                          capture_output=True, text=True, env=env, timeout=600)
    assert proc.returncode == 0, proc.stderr
    assert "di/dz set-point" in proc.stdout
    summary = json.loads((out / "switchover.json").read_text())
    assert abs(summary["didz_setpoint_raw_nA"] - 0.165) < 0.005
    assert summary["z_transient_at_swap_pm"] < summary["corrugation_pp_pm"]
    png = out / "switchover.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
