"""The command-line tool (``python -m stmarray``): usage errors end like argparse's (exit status 2,
one error line, no traceback), failed runs in one line with status 1, options that do not apply
are refused rather than ignored, and the banner says what the run used."""

import json
import os
import subprocess
import sys

import pytest

from stmarray import _core, cli, demo

needs_dds = pytest.mark.skipif(getattr(_core, "dds", None) is None, reason="built without DDS")


def _usage_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as e:
        cli.main(argv)
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


@pytest.mark.parametrize("argv, message", [
    (["--seed", "-1"], "argument --seed: must be an integer in [0, 2**64 - 1], got -1"),
    (["--seed", str(2**64)], "argument --seed: must be an integer in [0, 2**64 - 1]"),
    (["--seed", "1.5"], "argument --seed: expects an integer, got '1.5'"),
    (["--out", "{file}"], "is a file, not a folder"),
    (["--out", "{file}/sub"], "argument --out: cannot create the folder"),
    (["--out", ""], "argument --out: expects a folder name"),
    (["--domain", "190"], "argument --domain: the single-tip demo runs no DDS nodes"),
])
def test_single_tip_demo_usage_errors_exit_2_without_a_traceback(capsys, tmp_path, argv, message):
    afile = tmp_path / "afile"
    afile.write_text("")
    argv = [a.replace("{file}", str(afile)) for a in argv]
    line = _usage_error(capsys, ["demo", "--single-tip", "--quick", *argv])
    assert line.startswith("stmarray demo: error: ") and message in line
    assert afile.read_text() == ""


@pytest.mark.parametrize("argv, message", [
    (["--domain", "231"], "argument --domain: must be an integer in [0, 230], got 231"),
    (["--domain", "x"], "argument --domain: expects an integer, got 'x'"),
])
def test_array_demo_refuses_options_it_would_ignore_or_cannot_use(capsys, tmp_path, argv, message):
    line = _usage_error(capsys, ["demo", "--quick", "--out", str(tmp_path), *argv])
    assert message in line


def test_the_tool_prints_usage_errors_not_tracebacks_end_to_end(tmp_path):
    afile = tmp_path / "afile"
    afile.write_text("")
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    for argv in (["--seed", "-1"], ["--out", str(afile)]):
        p = subprocess.run([sys.executable, "-m", "stmarray", "demo", "--single-tip", "--quick", *argv],
                           capture_output=True, text=True, timeout=120, env=env, cwd=tmp_path)
        assert p.returncode == 2, p.stderr
        assert "Traceback" not in p.stderr
        assert p.stderr.splitlines()[0].startswith("usage: stmarray demo")


def test_a_demo_that_fails_while_running_says_so_in_one_line_with_status_1(capsys, tmp_path, monkeypatch):
    def full_disk(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(demo, "run_switchover_demo", full_disk)
    assert cli.main(["demo", "--single-tip", "--out", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert err == "stmarray demo: error: [Errno 28] No space left on device\n"


# The volts on z where the tip is engaged: 0.05 nm over a MEMS tip's ~50 nm/V there (28 mV at
# full retraction, where it responds least).
@pytest.mark.parametrize("actuator, mV, pm", [("piezotube", 0.8, 50.0), ("mems", 1.0, 50.0)])
def test_single_tip_banner_gives_the_modulation_the_run_used(capsys, tmp_path, actuator, mV, pm):
    # It said "0.8 mV" for a MEMS tip too, which gets 0.05 nm at the tip instead.
    assert cli.main(["demo", "--single-tip", "--quick", "--actuator", actuator, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"stmarray demo: one simulated tip on a {actuator} actuator")
    assert "0.8 mV" not in out[0]
    summary = json.loads((tmp_path / "switchover.json").read_text())
    assert summary["actuator"] == actuator
    assert summary["modulation_mV"] == pytest.approx(mV, rel=0.01)
    assert summary["modulation_at_tip_pm"] == pytest.approx(pm, rel=0.01)
    assert out[1] == (f"  modulation          2 kHz, {summary['modulation_mV']:.3g} mV on z, "
                      f"{summary['modulation_at_tip_pm']:.3g} pm at the tip")


@needs_dds
def test_node_help_describes_every_option_with_its_default(capsys):
    assert cli.main(["node", "--help"]) == 0
    out = capsys.readouterr().out
    synopsis = out[:out.index("Hosts tips")]
    options = {w.strip("[]") for w in synopsis.split() if w.strip("[]").startswith("--")}
    assert len(options) == 25
    lines = out.splitlines()
    for option in options:
        at = next((i for i, line in enumerate(lines) if line.startswith(f"  {option}")), None)
        assert at is not None, option
        text = " ".join(line.strip() for line in lines[at:at + 4])
        if option != "--die-with-parent":
            assert "default" in text or "required" in text, text
    assert "(default 600)" in out and "(default -2.5)" in out and "(default piezotube)" in out


@needs_dds
def test_node_tips_is_a_count_of_at_least_one(capsys):
    # --tips 0 meant "to the end", while the range check said "count >= 1": here it had run into
    # that check ("tip range [4, 4) ... count >= 1") instead of naming --tips.
    argv = ["node", "--domain", "199", "--n-tips-total", "4", "--first-tip", "4", "--tips", "0"]
    assert cli.main(argv) == 2
    assert capsys.readouterr().err == "stmarray node: --tips must be an integer in [1, 65536], got 0\n"


@needs_dds
def test_a_node_that_cannot_start_says_so_in_one_line_with_status_1(capsys, tmp_path):
    bad = tmp_path / "bad.xml"
    bad.write_text("<CycloneDDS><bogus")
    assert cli.main(["node", "--domain", "199", "--config", str(bad)]) == 1
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert err.splitlines()[-1].startswith("stmarray node: error: ")


@needs_dds
def test_the_array_demo_runs_on_mems_actuators_too(capsys, tmp_path):
    # Half its tips had lost tracking on MEMS actuators (unscheduled loops, and the DDS chip's
    # tones planned at 1.5 pm), so --actuator was refused without --single-tip.
    domain = 1 + (os.getpid() * 29 + 7) % 200
    assert cli.main(["demo", "--quick", "--actuator", "mems", "--domain", str(domain),
                     "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "mems actuators" in out and "50 pm at the tip" in out
    assert "16 scanned, 0 missing" in out
