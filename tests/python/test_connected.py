"""The DDS path from Python: in-process nodes, a node started with ``python -m stmarray node``
driven through ``Array.connect``, rejections as exceptions with the node's reason."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

import stmarray as sa
from stmarray import _core

pytestmark = pytest.mark.skipif(getattr(_core, "dds", None) is None, reason="built without DDS")


def _small_scan(arr):
    return arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.5, tiles_per_tip=(2, 2))


def test_in_process_nodes_scan_every_tile_once_and_stitch():
    with sa.Array.simulated_nodes(4, nodes=2, seed=3, pitch_nm=4.0, field_nm=20.0, grid_cols=2) as arr:
        assert [n["state"] for n in arr.nodes] == ["alive", "alive"]
        assert arr.tip_ids == [0, 1, 2, 3]
        assert arr.approach()["phase"] == "done"
        assert arr.switch_to_didz(settle_s=0.2, average_s=0.1)["phase"] == "done"
        result = _small_scan(arr)
        assert result.state == "done"
        assert result.missing == []
        assert result.counts["added"] == 4 * 4 * 16 * 2
        assert result.counts["duplicates"] == 0
        assert len(result.tiles) == 16
        t = result.tile(2, 3)
        assert t.shape == (16, 16) and t.pixel_nm == pytest.approx(0.25)
        assert (t.tile_x, t.tile_y) == (1, 1)
        assert np.all(np.isfinite(t.forward.topography_nm)) and t.valid
        # tip 2 sits at row 1, column 0 of the 2-column grid, 4 nm pitch
        assert t.nominal_origin_nm[1] == pytest.approx(4.0 - 3.0 + 2.0 + 0.125)
        mosaic = sa.stitch(result.tiles)
        assert mosaic.height.shape[0] > 16
        tel = arr.telemetry("node-1")
        assert list(tel["mode"]) == [int(sa.ZMode.constant_didz)] * 2
        assert arr.withdraw()["phase"] == "done"


def test_a_rejected_job_raises_with_the_nodes_reason():
    with sa.Array.simulated_nodes(2, nodes=1, seed=4) as arr:
        with pytest.raises(sa.connected.JobFailed, match="setpoint_A = 5 is out of range"):
            arr.approach(setpoint_A=5.0)
        with pytest.raises(sa.connected.JobFailed, match="unknown parameter 'gain'"):
            arr.set_parameters(gain=2.0)
        with pytest.raises(ValueError, match=r"\|bias_V\| must be at least 0.001 V"):
            arr.approach(bias_V=0.0)  # on the wire 0 would mean the chip's bias
        with pytest.raises(ValueError, match="not hosted by any alive node"):
            arr.approach(tips=[7])


def test_cli_node_driven_through_array_connect():
    domain = 1 + (os.getpid() * 13) % 200
    tag = f"pytest-cli-{os.getpid()}"
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    proc = subprocess.Popen(
        [sys.executable, "-m", "stmarray", "node", "--domain", str(domain), "--tag", tag, "--node-id", "cli-node",
         "--n-tips-total", "4", "--first-tip", "2", "--tips", "2", "--initial-gap-nm", "20", "--pitch-nm", "4",
         "--field-nm", "20", "--seed", "9"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)
    try:
        assert "ready cli-node" in proc.stdout.readline()
        arr = sa.Array.connect(domain_id=domain, tag=tag, nodes=["cli-node"], timeout_s=20)
        assert arr.tip_ids == [2, 3]
        assert arr.approach()["phase"] == "done"
        result = arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.5)
        assert result.state == "done" and len(result.tiles) == 2
        t0 = time.time()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0
        # the node said goodbye: it left (not lost), before its lease could have run out
        deadline = time.time() + 5
        while time.time() < deadline and arr.nodes[0]["state"] == "alive":
            time.sleep(0.01)
        assert arr.nodes[0]["state"] == "left"
        assert time.time() - t0 < 1.0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _cli_node(domain, tag, node_id, first_tip):
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
    return subprocess.Popen(
        [sys.executable, "-m", "stmarray", "node", "--domain", str(domain), "--tag", tag, "--node-id", node_id,
         "--n-tips-total", "4", "--first-tip", str(first_tip), "--tips", "2", "--initial-gap-nm", "20",
         "--pitch-nm", "4", "--field-nm", "20", "--seed", "9"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env, text=True)


def test_two_nodes_started_under_one_node_id_are_flagged_until_one_is_gone():
    # Commands go out by node id: both nodes had taken every job, unnoticed.
    domain = 1 + (os.getpid() * 19 + 3) % 200
    tag = f"pytest-dup-{os.getpid()}"
    procs = [_cli_node(domain, tag, "dup", 0), _cli_node(domain, tag, "dup", 2)]
    try:
        for p in procs:
            assert "ready dup" in p.stdout.readline()
        arr = sa.Array.connect(domain_id=domain, tag=tag)
        deadline = time.time() + 20
        while time.time() < deadline and not (arr.nodes and arr.nodes[0]["state"] == "conflict"):
            time.sleep(0.02)
        (node,) = arr.nodes
        assert node["state"] == "conflict", node
        assert len(node["announced_by"]) == 2
        assert "announced by 2 nodes" in node["reason"] and "--node-id" in node["reason"]
        assert arr.tip_ids == []
        with pytest.raises(TimeoutError, match="announced by 2 nodes"):
            arr.wait_for_nodes(["dup"], timeout_s=0.3)
        with pytest.raises(TimeoutError, match="announced by 2 nodes"):
            arr.wait_for_nodes(1, timeout_s=0.3)
        procs[0].send_signal(signal.SIGTERM)
        assert procs[0].wait(timeout=10) == 0
        arr.wait_for_nodes(["dup"], timeout_s=10)
        (node,) = arr.nodes
        assert node["state"] == "alive" and len(node["announced_by"]) == 1
        assert arr.tip_ids == [2, 3]  # the node that is left
        assert arr.approach()["phase"] == "done"
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()


def test_in_process_arguments_are_not_coerced():
    for kwargs, exc, match in [
        (dict(n_tips=2.5), ValueError, "n_tips"),
        (dict(n_tips=2, seed="1"), TypeError, "seed"),
        (dict(n_tips=2, noise="no"), TypeError, "noise"),
        (dict(n_tips=2, tips_per_channel=True), TypeError, "tips_per_channel"),
        (dict(n_tips=2, bias_V=True), TypeError, "bias_V"),
    ]:
        with pytest.raises(exc, match=match):
            sa.Array.simulated_nodes(**kwargs)


def test_in_process_modulation_arguments_are_checked_before_any_node_starts():
    with pytest.raises(ValueError, match="not both"):
        sa.Array.simulated_nodes(2, modulation_V=1e-3, modulation_nm=0.01)
    with pytest.raises(ValueError, match="modulation_nm"):
        sa.Array.simulated_nodes(2, modulation_nm=-0.01)


def test_a_second_client_session_runs_its_jobs_instead_of_getting_the_first_ones_answers():
    # Job ids had restarted at job-1 in every orchestrator, and nodes answer a job id they have
    # seen with its old status: a second session's withdraw came back "done" with the tips still
    # in constant current, and its runs advanced nothing. (One domain per process: the second
    # session is another process.)
    with sa.Array.simulated_nodes(2, nodes=1, seed=4, initial_gap_nm=2.0) as first:
        assert first.withdraw()["phase"] == "done"
        assert first.approach()["phase"] == "done"
        script = (
            "import stmarray as sa\n"
            f"arr = sa.Array.connect(domain_id={first.domain_id}, tag={first.tag!r}, nodes=1, timeout_s=20)\n"
            "w = arr.withdraw()\n"
            "arr.run(0.01)\n"
            "print(w['job_id'], w['phase'], list(map(int, arr.telemetry('node-0')['mode'])))\n")
        env = dict(os.environ, PYTHONPATH=os.pathsep.join(sys.path))
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, env=env)
        assert out.returncode == 0, out.stderr
        job_id, phase, modes = out.stdout.strip().split(" ", 2)
        assert phase == "done" and job_id != "job-1-withdraw"
        assert modes == str([int(sa.ZMode.withdrawn)] * 2)
        assert list(first.telemetry("node-0")["mode"]) == [int(sa.ZMode.withdrawn)] * 2


def test_connected_arrays_refuse_empty_selections_and_coerced_numbers():
    with sa.Array.simulated_nodes(2, nodes=1, seed=4, initial_gap_nm=2.0) as arr:
        for call in (lambda: arr.approach(tips=[]), lambda: arr.withdraw(tips=[]),
                     lambda: arr.scan(tips=[], tile_nm=2, pixels=8), lambda: arr.approach(nodes=[])):
            with pytest.raises(ValueError, match="empty"):
                call()  # had acted on every tip
        with pytest.raises(ValueError, match="not hosted"):
            arr.withdraw(tips=[99])  # had returned None
        for kw in (dict(tile_nm="2"), dict(tile_nm=True), dict(pixels=2.5), dict(job_id=5),
                   dict(tiles_per_tip=(1.9, 1))):
            with pytest.raises((TypeError, ValueError)):
                arr.scan(**{"tile_nm": 2, "pixels": 8, **kw})
        for kw in (dict(bias_V=True), dict(bias_V="-2")):
            with pytest.raises(TypeError):
                arr.set_parameters(**kw)
        with pytest.raises(TypeError):
            arr.approach(setpoint_A="5e-10")
        assert arr.approach(nodes="node-0")["phase"] == "done"  # one node id, not its letters


def test_a_parameter_change_one_node_refuses_changes_no_node():
    # All or nothing had held on each node only: node-1 took the new set-point while node-0
    # refused the change, and the message said "nothing changed".
    with sa.Array.simulated_nodes(4, nodes=2, seed=3, pitch_nm=4.0, field_nm=20.0, grid_cols=2) as arr:
        arr.approach()
        arr.switch_to_didz(settle_s=0.2, average_s=0.1, nodes=["node-0"])
        with pytest.raises(sa.connected.JobFailed, match="modulation off") as err:
            arr.set_parameters(cc_setpoint_A=1e-9, modulation_V=0.0)
        assert "tip 0: tip 0" not in str(err.value)
        arr.run(0.1)
        current_nA = np.asarray(arr.telemetry("node-1")["current_A"]) * 1e9
        assert np.allclose(current_nA, -0.5, atol=0.02)  # still the old set-point
        assert arr.set_parameters(cc_setpoint_A=1e-9, nodes=["node-1"])["phase"] == "done"
        arr.run(0.1)
        assert np.allclose(np.asarray(arr.telemetry("node-1")["current_A"]) * 1e9, -1.0, atol=0.04)


def test_tiles_of_tips_that_were_not_tracking_stay_missing_until_rescanned():
    # They had counted as delivered (all NaN), so rescan_missing returned [] and stitch failed.
    with sa.Array.simulated_nodes(4, nodes=2, seed=3, pitch_nm=4.0, field_nm=20.0, grid_cols=2) as arr:
        arr.approach(nodes=["node-0"])  # node-1's tips 2 and 3 stay withdrawn
        first = arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.5)
        assert sorted(first.missing) == [(2, 0), (3, 0)]
        assert sorted(t.tip_id for t in first.tiles) == [0, 1] and all(t.valid for t in first.tiles)
        sa.stitch(first.tiles)
        arr.approach(nodes=["node-1"])
        again = arr.rescan_missing(first.job_id)
        assert again.missing == []
        assert sorted(t.tip_id for t in again.tiles) == [0, 1, 2, 3] and all(t.valid for t in again.tiles)


def test_a_scan_every_node_rejects_raises_and_a_locally_refused_one_is_not_kept(capfd):
    # tile_nm past the field and zero tiles had come back quietly as state 'rejected'; an
    # overlap the wire refuses had been kept and re-sent, refused on stderr, by every later job.
    with sa.Array.simulated_nodes(2, nodes=1, seed=7, pitch_nm=3.0, field_nm=16.0) as arr:
        arr.approach()
        for bad, match in ((dict(tile_nm=100.0), "field"), (dict(tiles_per_tip=(0, 1)), "tiles")):
            with pytest.raises(sa.connected.JobRejected, match=match) as e:
                arr.scan(**{**dict(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.3), **bad})
            assert isinstance(e.value, ValueError) and e.value.job["phase"] == "rejected"
        with pytest.raises(ValueError, match="overlap"):
            arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=1.0)
        capfd.readouterr()
        good = arr.scan(tile_nm=4.0, pixels=8, speed_nm_per_s=200.0)
        assert good.state == "done" and good.missing == []
        time.sleep(1.2)  # past the orchestrator's re-send interval
        assert "overlap" not in capfd.readouterr().err


def test_a_malformed_scan_raises_with_the_nodes_reason():
    with sa.Array.simulated_nodes(2, nodes=1, seed=4, initial_gap_nm=2.0) as arr:
        arr.approach()
        with pytest.raises(sa.connected.JobFailed, match="pixels = 0 is out of range"):
            arr.scan(tile_nm=2, pixels=0)  # had raised IndexError: scan_counts: no tiles
        with pytest.raises(sa.connected.JobFailed, match="tile_nm must be in"):
            arr.scan(tile_nm=-4, pixels=8)


def test_connect_checks_its_arguments_before_joining():
    domain = 1 + (os.getpid() * 17 + 5) % 200
    for kw, exc in ((dict(timeout_s=-1), ValueError), (dict(timeout_s=float("nan")), ValueError),
                    (dict(tag=None), TypeError), (dict(nodes=2.7), TypeError), (dict(nodes=[]), ValueError),
                    (dict(nodes=0), ValueError)):
        with pytest.raises(exc):
            sa.Array.connect(domain_id=domain, **{"tag": "pytest-args", **kw})
    with pytest.raises(TimeoutError, match=r"\['nA'\] are not alive|1 nodes expected"):
        sa.Array.connect(domain_id=domain, tag="pytest-args", nodes="nA", timeout_s=0.5)  # one id, not 2


def test_a_refused_parameter_change_leaves_every_node_bit_for_bit_as_it_was():
    # The check phase put back every setting, gains included, and re-presetting the PI moved
    # the tips of the node that had accepted by pm.
    def scan(refuse):
        with sa.Array.simulated_nodes(4, nodes=2, seed=3, pitch_nm=4.0, field_nm=20.0, grid_cols=2) as arr:
            arr.approach()
            arr.switch_to_didz(settle_s=0.2, average_s=0.1, nodes=["node-0"])
            if refuse:
                with pytest.raises(sa.connected.JobFailed):
                    arr.set_parameters(bias_V=-2.0, modulation_V=0.0)
            return arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.5)
    a, b = scan(True), scan(False)
    assert len(a.tiles) == len(b.tiles) == 4
    for s, t in zip(a.tiles, b.tiles):
        assert np.array_equal(s.forward.topography_nm, t.forward.topography_nm)


def test_rescanning_tiles_of_a_tip_still_withdrawn_raises_with_the_reason():
    with sa.Array.simulated_nodes(2, nodes=1, seed=3, pitch_nm=4.0, field_nm=20.0, grid_cols=2) as arr:
        arr.approach()
        arr.withdraw(tips=[1])
        first = arr.scan(tile_nm=4.0, pixels=16, speed_nm_per_s=200.0, overlap=0.5)
        assert first.missing == [(1, 0)]
        assert first.counts["complete_tiles"] == 1
        with pytest.raises(sa.connected.JobFailed, match="re-scan"):
            arr.rescan_missing(first.job_id)  # had returned the old result: a loop never ended
        arr.approach(tips=[1])
        again = arr.rescan_missing(first.job_id)
        assert again.missing == [] and again.counts["complete_tiles"] == 2
        assert again.lines_done == again.lines_total
        assert first.tips_failed == 1 and again.tips_failed == 0  # had stayed 1


def test_the_demo_job_runs_end_to_end_in_quick_mode(tmp_path):
    # make demo's own path (16 shared tips on two DDS nodes, approach by tone, scan, stitch);
    # a refusal tightened past the demo's 1.5 pm tone had broken it with every test passing.
    from stmarray import demo
    r = demo.run_array_demo(str(tmp_path), quick=True, progress=False)
    assert r["tiles"] == 16 and r["missing_tiles"] == 0
    assert r["pairs"] > 0 and r["mosaic_px"][0] > 32  # quick tiles are too small to register
    assert all(os.path.exists(f) for f in r["files"])


def test_close_leaves_the_domain_so_the_process_can_join_it_again():
    # close() had freed nothing: a second connection to the domain in this process failed
    # (dds_create_domain: Precondition Not Met) until the first array was garbage-collected.
    domain = 1 + (os.getpid() * 23 + 11) % 200
    with sa.Array.simulated_nodes(2, nodes=1, seed=2, domain_id=domain) as arr:
        assert arr.run(0.01)["phase"] == "done"
    assert arr.closed and "closed" in repr(arr)
    with pytest.raises(RuntimeError, match="closed"):
        arr.nodes
    arr.close()  # again: nothing to do
    with sa.Array.simulated_nodes(2, nodes=1, seed=2, domain_id=domain) as again:
        assert again.tip_ids == [0, 1]
    plain = sa.Array.connect(domain_id=domain, tag="pytest-close")
    plain.close()
    with pytest.raises(TimeoutError):
        sa.Array.connect(domain_id=domain, tag="pytest-close", nodes=1, timeout_s=0.2)
    sa.Array.connect(domain_id=domain, tag="pytest-close").close()  # the failed one left too
