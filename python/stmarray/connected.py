"""An array whose tips live on nodes, driven over DDS: ``Array.connect`` and in-process nodes.

Thin over ``core/dds`` (orchestrator.hpp, node.hpp). Every job goes to the nodes as a
JobCommand and comes back as JobStatus (state, progress, reason); scan lines stream back as
ScanLines and are assembled into tiles exactly once; telemetry arrives batched per node.

- :meth:`ConnectedArray.connect` joins a DDS domain (loopback-only configuration, the given
  domain id and discovery tag) and waits for the nodes, which run in other processes
  (``python -m stmarray node ...`` or ``stmarray-node``).
- :meth:`ConnectedArray.in_process` starts the nodes inside this process, each on its own
  threads and its own DDS participant, still talking over DDS: one code path for one machine
  and many.

Approach and switch-over end when each node's tips are idle; afterwards every node is run to
the latest engine time among them (``synchronise``), so a split array behaves exactly like one
engine over all tips (bit for bit, without crosstalk). A node that dies is noticed within its
liveliness lease (1 s): its part of the job fails with the reason, its tiles stay missing,
:meth:`rescan_missing` re-runs only those once the node is back. Ctrl-C during a job withdraws
every tip and raises KeyboardInterrupt.
"""

from __future__ import annotations

import itertools
import math
import numbers
import os
import time

import numpy as np

from . import _core
from .progress import ProgressBar
from .scan import ScanChannels, ScanResult, ScanTile
from ._args import _INT32_MAX, _UINT64_MAX, _flag, _int, _modulation, _positive, _real

__all__ = ["ConnectedArray", "JobFailed", "JobRejected"]

_counter = itertools.count()


class JobFailed(RuntimeError):
    """A job did not finish ``done`` on every node; ``.job`` holds the per-node record."""

    def __init__(self, what: str, job: dict) -> None:
        super().__init__(f"{what} {job['phase']}: {job['reason'] or 'timeout'}")
        self.job = job


class JobRejected(JobFailed, ValueError):
    """A node refused the job as given (its arguments), before doing anything: raised whatever
    ``strict`` says, like the ValueError a local array raises for the same arguments."""


class _Closed:
    """Stands in for the orchestrator of a closed ConnectedArray."""

    def __getattr__(self, name):
        raise RuntimeError("this ConnectedArray is closed (its DDS participant is gone); "
                           "Array.connect again to reach the nodes")


def _node_spec(nodes) -> int | list[str]:
    """``nodes=``: a count of alive nodes (>= 1), or node ids (one id as a str; no repeats)."""
    if isinstance(nodes, np.ndarray) and nodes.ndim == 0:
        nodes = nodes.item()
    if isinstance(nodes, (str, np.str_)):
        return [str(nodes)]
    if isinstance(nodes, numbers.Integral) and not isinstance(nodes, (bool, np.bool_)):
        return _int("nodes", nodes, lo=1, hi=_INT32_MAX)
    if isinstance(nodes, (bytes, bool, np.bool_)) or not hasattr(nodes, "__iter__"):
        raise TypeError(f"nodes must be a count of nodes or node ids, got {type(nodes).__name__} {nodes!r}")
    out = [str(n) if isinstance(n, np.str_) else n for n in nodes]
    if not out or not all(isinstance(n, str) for n in out):
        raise ValueError(f"nodes must be a count >= 1 or a non-empty list of node ids (str), got {nodes!r}")
    if len(set(out)) != len(out):
        raise ValueError(f"nodes lists a node more than once: {nodes!r}")
    return out


def _dds():
    dds = getattr(_core, "dds", None)
    if dds is None:
        raise RuntimeError("this stmarray build has no DDS support (configure with STMARRAY_WITH_DDS=ON)")
    return dds


class ConnectedArray:
    """Tips on DDS nodes with the job API of :class:`stmarray.Array`.

    Build one with :meth:`connect` or :meth:`in_process` (or ``stmarray.Array.connect``).
    """

    def __init__(self, orchestrator, *, domain_id: int, tag: str, nodes=(), lease_s: float = 1.0) -> None:
        self.orchestrator = orchestrator
        self.domain_id = _int("domain_id", domain_id)
        self.tag = tag
        self.lease_s = _positive("lease_s", lease_s)
        self._local_nodes = list(nodes)

    # ------------------------------------------------------------------ construction
    @classmethod
    def connect(cls, *, domain_id: int, nodes=None, tag: str = "", timeout_s: float = 30.0,
                lease_s: float = 1.0) -> "ConnectedArray":
        """Join ``domain_id`` (loopback only) and wait for ``nodes`` (a count, or node ids)."""
        dds = _dds()
        domain_id = _int("domain_id", domain_id)
        if not 0 <= domain_id <= 230:
            raise ValueError(f"domain_id must be in [0, 230], got {domain_id}")
        if not isinstance(tag, str):
            raise TypeError(f"tag must be a str, got {type(tag).__name__} {tag!r}")
        _positive("timeout_s", timeout_s)  # before joining: nan and -1 had waited "nan s"
        if nodes is not None:
            nodes = _node_spec(nodes)
        orc = dds.Orchestrator(domain_id, tag, lease_s=_positive("lease_s", lease_s))
        arr = cls(orc, domain_id=domain_id, tag=tag, lease_s=lease_s)
        del orc
        if nodes is not None:
            try:
                arr.wait_for_nodes(nodes, timeout_s=timeout_s)
            except BaseException:
                arr.close()  # frees the domain: a retry in this process can join it again
                raise
        return arr

    @classmethod
    def in_process(cls, n_tips: int = 4, *, nodes: int = 1, seed: int = 1, actuator: str = "piezotube",
                   channels: str = "dedicated", tips_per_channel: int = 1, surface: str = "corrugated",
                   surface_seed: int = 1, pitch_nm: float = 0.0, field_nm: float = 100.0,
                   grid_cols: int = 0, initial_gap_nm: float = 20.0, bias_V: float = -2.5,
                   noise: bool = True, modulation_V: float | None = None,
                   modulation_nm: float | None = None, domain_id: int | None = None,
                   tag: str | None = None, lease_s: float = 1.0) -> "ConnectedArray":
        """A simulated array split over ``nodes`` in-process nodes (contiguous tip ranges).

        ``modulation_V`` / ``modulation_nm``: as :meth:`stmarray.Array.simulated` (one or
        neither; default 0.8 mV on a piezotube, 0.05 nm at the tip on a MEMS actuator).

        What to expect against :meth:`stmarray.Array.simulated`: any split over nodes gives the
        same bits as one node (every tip draws from its own seeded streams), but not the same
        bits as a local array of the same seed. A node steps its tips in its own runs, which
        the orchestrator starts and aligns (``synchronise``), so procedures end on different
        samples: a 4-tip scan measured pm apart (tile means within 0.04 pm). The defaults differ
        too, for the demo's sake: ``seed`` 1 (0 locally), ``initial_gap_nm`` 20 (600 locally),
        ``field_nm`` 100. Give them explicitly to compare the two."""
        dds = _dds()
        n_tips, nodes = _int("n_tips", n_tips, lo=1, hi=65536), _int("nodes", nodes)
        if n_tips < 1 or not 1 <= nodes <= n_tips:
            raise ValueError(f"need n_tips >= 1 and 1 <= nodes <= n_tips, got {n_tips} tips, {nodes} nodes")
        if domain_id is None:
            domain_id = 1 + (os.getpid() + 7 * next(_counter)) % 200
        if tag is None:
            tag = f"stmarray-py-{os.getpid()}-{next(_counter)}"
        spec = dds.SimulatedChipSpec()
        spec.n_tips_total = n_tips
        spec.seed = _int("seed", seed, lo=0, hi=_UINT64_MAX)
        spec.actuator = actuator
        spec.channels = channels
        spec.tips_per_channel = _int("tips_per_channel", tips_per_channel, lo=1, hi=65536)
        spec.surface = surface
        spec.surface_seed = _int("surface_seed", surface_seed, lo=0, hi=_UINT64_MAX)
        spec.pitch_nm = _real("pitch_nm", pitch_nm)
        spec.field_nm = _real("field_nm", field_nm)
        spec.grid_cols = _int("grid_cols", grid_cols, lo=0, hi=65536)
        spec.initial_gap_nm = _real("initial_gap_nm", initial_gap_nm)
        spec.bias_V = _real("bias_V", bias_V)
        spec.noise = _flag("noise", noise)
        modulation_V, modulation_nm = _modulation(modulation_V, modulation_nm)
        if modulation_V is not None:
            spec.modulation_V = modulation_V
            spec.modulation_nm = 0.0
        elif modulation_nm is not None:
            spec.modulation_nm = modulation_nm
        spec.validate()
        bounds = [round(i * n_tips / nodes) for i in range(nodes + 1)]
        started = []
        try:
            for i in range(nodes):
                c = dds.NodeConfig()
                c.node_id = f"node-{i}"
                c.chip = spec
                c.first_tip = bounds[i]
                c.n_tips = bounds[i + 1] - bounds[i]
                c.domain_id = domain_id
                c.tag = tag
                c.local_domain_id = (domain_id + 1 + i) % 231
                c.lease_s = float(lease_s)
                node = dds.Node(c)
                node.start()
                started.append(node)
            orc = dds.Orchestrator(domain_id, tag, local_domain_id=domain_id, lease_s=float(lease_s))
        except Exception:
            for n in started:
                n.stop()
            started.clear()  # the raise keeps this frame: nothing in it may keep a domain
            node = n = None
            raise
        arr = cls(orc, domain_id=domain_id, tag=tag, nodes=started, lease_s=lease_s)
        del orc, started, node
        try:
            arr.wait_for_nodes(nodes, timeout_s=30.0)
        except BaseException:
            arr.close()
            raise
        return arr

    def close(self) -> None:
        """Stop the in-process nodes (they withdraw their tips first) and leave the domain, so
        that this process can join it again; nodes in other processes keep running. Anything
        but close() on a closed array raises RuntimeError. The domain is left once nothing else
        holds the orchestrator (a reference kept to ``arr.orchestrator`` keeps it joined)."""
        for n in self._local_nodes:
            n.stop()
        self._local_nodes = []
        # The last reference: the orchestrator stops its thread and deletes its participant.
        self.orchestrator = _Closed()

    @property
    def closed(self) -> bool:
        return isinstance(self.orchestrator, _Closed)

    def __enter__(self) -> "ConnectedArray":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # ------------------------------------------------------------------ nodes
    def wait_for_nodes(self, nodes, *, timeout_s: float = 30.0) -> list[dict]:
        """Wait for ``nodes``: a count of alive nodes, or node ids (one id as a str)."""
        timeout_s = _positive("timeout_s", timeout_s)
        nodes = _node_spec(nodes)
        if not isinstance(nodes, int):
            # The named nodes themselves, not as many nodes as names (another node found first
            # had failed the check at once).
            deadline = time.monotonic() + timeout_s
            while True:
                alive = {n["node_id"] for n in self.nodes if n["state"] == "alive"}
                missing = [n for n in nodes if n not in alive]
                if not missing:
                    return self.nodes
                if time.monotonic() >= deadline:
                    raise TimeoutError(f"nodes {missing} are not alive on domain {self.domain_id} (tag "
                                       f"{self.tag!r}) after {timeout_s} s; alive: {sorted(alive)}"
                                       + self._not_alive_reasons(missing))
                time.sleep(0.02)
        count = nodes
        if not self.orchestrator.wait_for_nodes(count, float(timeout_s)):
            seen = [n["node_id"] for n in self.nodes if n["state"] == "alive"]
            raise TimeoutError(f"{count} nodes expected on domain {self.domain_id} (tag {self.tag!r}), "
                               f"{len(seen)} alive after {timeout_s} s: {seen}"
                               + self._not_alive_reasons())
        return self.nodes

    def _not_alive_reasons(self, ids=None) -> str:
        """'; node-b: <reason>' for seen nodes that are not alive (among ``ids`` if given)."""
        out = [f"{n['node_id']}: {n['reason']}" for n in self.nodes
               if n["state"] != "alive" and (ids is None or n["node_id"] in ids)]
        return "".join("; " + r for r in out)

    @property
    def nodes(self) -> list[dict]:
        """Every node seen: id, state, reason, tip ids and positions.

        state is alive, lost, left, or conflict: more than one node announces that node_id
        (``announced_by`` lists them). Commands go out by node id, so no job is sent to an id
        in conflict until one of its nodes is gone.
        """
        return self.orchestrator.nodes()

    @property
    def tip_ids(self) -> list[int]:
        return sorted(t for n in self.nodes if n["state"] == "alive" for t in n["tip_ids"])

    @property
    def n_tips(self) -> int:
        return len(self.tip_ids)

    def telemetry(self, node_id: str | None = None) -> dict | None:
        """Latest batched telemetry of a node (default: the first alive one), NumPy per tip."""
        if node_id is None:
            alive = [n["node_id"] for n in self.nodes if n["state"] == "alive"]
            if not alive:
                return None
            node_id = alive[0]
        return self.orchestrator.telemetry(node_id)

    # ------------------------------------------------------------------ jobs
    def _tips(self, tips) -> list[int]:
        """``tips=``: None (every tip: the empty list the orchestrator takes for all), a tip id or
        an iterable of them; an empty selection is refused, not taken for every tip."""
        if tips is None:
            return []
        if isinstance(tips, np.ndarray) and tips.ndim == 0:
            tips = tips.item()
        if isinstance(tips, (numbers.Integral, float)) and not isinstance(tips, (bool, np.bool_)):
            tips = [tips]
        if isinstance(tips, (str, bytes)) or not hasattr(tips, "__iter__"):
            raise TypeError(f"tips must be a tip id or an iterable of tip ids, got {type(tips).__name__} {tips!r}")
        out = [_int("tips", t, lo=0, hi=_INT32_MAX) for t in tips]
        if not out:
            raise ValueError("tips is empty: give at least one tip (tips=None means every tip)")
        return out

    @staticmethod
    def _nodes(nodes) -> list[str]:
        """A job's ``nodes=``: None (every node), one node id, or node ids; an empty list is refused."""
        if nodes is None:
            return []
        spec = _node_spec(nodes)
        if isinstance(spec, int):
            raise TypeError(f"nodes must be node ids (str) here, not a count: got {nodes!r}")
        return spec

    def _wait(self, job_id: str, label: str, timeout_s: float, progress, strict: bool = True) -> dict:
        bar = ProgressBar(label, enabled=progress)
        try:
            job = self.orchestrator.wait(job_id, float(timeout_s), bar)
        except KeyboardInterrupt:
            self.withdraw()
            raise
        finally:
            bar.close()
        if job["phase"] == "rejected":
            raise JobRejected(f"{label} job {job_id}", job)
        if strict and job["phase"] != "done":
            raise JobFailed(f"{label} job {job_id}", job)
        return job

    def _run(self, kind: str, label: str, values: dict, *, tips=None, nodes=None, timeout_s: float,
             progress=None, strict: bool = True) -> dict:
        job_id = self.orchestrator.submit(kind, {k: _real(k, v, finite=False) for k, v in values.items()},
                                          tips=self._tips(tips), nodes=self._nodes(nodes))
        return self._wait(job_id, label, timeout_s, progress, strict)

    def approach(self, setpoint_A: float = 0.5e-9, bias_V: float | None = None, *, tips=None, nodes=None,
                 timeout_s: float = 60.0, progress: bool | None = None, strict: bool = True,
                 synchronise: bool = True) -> dict:
        """Approach tips until tunnelling (every node at once), then align the nodes' clocks."""
        values = {"setpoint_A": setpoint_A, "timeout_s": timeout_s}
        if bias_V is not None:
            # On the wire 0 means the chip's bias: a bias that does not tunnel is refused here.
            if isinstance(bias_V, numbers.Real) and not isinstance(bias_V, bool) and not abs(bias_V) >= 1e-3:
                raise ValueError(f"|bias_V| must be at least 0.001 V (no tunnelling current to detect below it), "
                                 f"got {bias_V!r}; leave it out (None) for the chip's bias")
            values["bias_V"] = bias_V
        job = self._run("approach", "approach", values, tips=tips, nodes=nodes, timeout_s=timeout_s + 60.0,
                        progress=progress, strict=strict)
        if synchronise:
            self.synchronise()
        return job

    def switch_to_didz(self, *, settle_s: float = 0.4, average_s: float = 0.2, timeout_s: float = 10.0,
                       tips=None, nodes=None, progress: bool | None = None, strict: bool = True,
                       synchronise: bool = True) -> dict:
        """Switch tips from constant current to constant di/dz (set-points from the measurement)."""
        job = self._run("switch_over", "switch-over",
                        {"settle_s": settle_s, "average_s": average_s, "timeout_s": timeout_s},
                        tips=tips, nodes=nodes, timeout_s=timeout_s + 60.0, progress=progress, strict=strict)
        if synchronise:
            self.synchronise()
        return job

    def run(self, seconds: float, *, progress: bool | None = None) -> dict:
        """Advance every node's engine by ``seconds`` (loops keep running)."""
        seconds = _real("seconds", seconds)
        if not (seconds >= 0 and math.isfinite(seconds)):
            raise ValueError(f"seconds must be finite and >= 0, got {seconds!r}")
        return self._run("run", "run", {"duration_s": seconds}, timeout_s=3600.0, progress=progress)

    def set_parameters(self, *, tips=None, nodes=None, **values: float) -> dict:
        """Set loop and tip parameters, e.g. ``bias_V=-1.5, didz_ki_V_per_s=0.8``, all or nothing
        across every node: each node first checks the change (applies it and puts it back), and
        only when all have accepted it is it applied. A refusal raises JobFailed with the nodes'
        reasons and nothing changed anywhere (one node refusing had left the others changed)."""
        if not values:
            raise ValueError("give at least one parameter, e.g. bias_V=-2.0")
        if "check_only" in values:
            raise ValueError("check_only is set_parameters' own first phase, not a parameter")
        self._run("set_parameters", "set parameters (check)", {**values, "check_only": 1.0}, tips=tips,
                  nodes=nodes, timeout_s=30.0, progress=False)
        return self._run("set_parameters", "set parameters", values, tips=tips, nodes=nodes, timeout_s=30.0,
                         progress=False)

    def withdraw(self, tips=None) -> dict | None:
        """Withdraw tips (default: all, on every alive node, and on every node of an id in
        conflict); cancels running jobs."""
        self._tips(tips)  # a bad selection raises even with no node left
        if not any(n["state"] in ("alive", "conflict") for n in self.nodes):
            return None  # nothing left to withdraw
        return self._run("withdraw", "withdraw", {}, tips=tips, timeout_s=10.0, progress=False,
                         strict=False)

    def synchronise(self, timeout_s: float = 60.0) -> int:
        """Run every alive node up to the latest engine sample among them; returns it."""
        return int(self.orchestrator.synchronise(float(timeout_s)))

    # ------------------------------------------------------------------ scanning
    def scan(self, *, tile_nm: float = 24.0, pixels: int = 256, lines: int | None = None,
             speed_nm_per_s: float = 100.0, overlap: float = 0.1, tiles_per_tip=(1, 1), tips=None,
             progress: bool | None = None, timeout_s: float = 3600.0, job_id: str = "",
             line_settle_s: float = 0.005, tile_settle_s: float = 0.05,
             tile_move_speed_nm_per_s: float = 200.0, strict: bool = False) -> ScanResult:
        """Scan every tip (or ``tips``) over ``tiles_per_tip`` = (x, y) tiles, on every node at once.

        Returns a :class:`stmarray.scan.ScanResult` of the tiles that arrived complete (tile
        protocol: ``stmarray.stitch(result.tiles)``); ``result.missing`` lists (tip_id, tile) of
        the rest (a node was lost, a job was rejected, a tip was not tracking), see
        :meth:`rescan_missing`. ``job_id``: none (default) for one unique to this session; an id
        given must be new to every node, since nodes answer an id they have seen (from any
        session) with its old status instead of running it.
        """
        if isinstance(tiles_per_tip, numbers.Integral) and not isinstance(tiles_per_tip, (bool, np.bool_)):
            tiles_per_tip = (tiles_per_tip, 1)
        if isinstance(tiles_per_tip, (str, bytes)) or not hasattr(tiles_per_tip, "__iter__") \
                or len(list(tiles_per_tip)) != 2:
            raise ValueError(f"tiles_per_tip must be an int or (x, y) tiles, got {tiles_per_tip!r}")
        tx, ty = (_int(f"tiles_per_tip[{i}]", v, lo=-_INT32_MAX, hi=_INT32_MAX) for i, v in enumerate(tiles_per_tip))
        if not isinstance(job_id, str):
            raise TypeError(f"job_id must be a str, got {type(job_id).__name__} {job_id!r}")
        job_id = self.orchestrator.submit_scan(
            _real("tile_nm", tile_nm, finite=False), _int("pixels", pixels, lo=-_INT32_MAX, hi=_INT32_MAX),
            _int("lines", lines or 0, lo=-_INT32_MAX, hi=_INT32_MAX),
            _real("speed_nm_per_s", speed_nm_per_s, finite=False), _real("overlap", overlap, finite=False),
            tx, ty, _real("line_settle_s", line_settle_s, finite=False),
            _real("tile_settle_s", tile_settle_s, finite=False),
            _real("tile_move_speed_nm_per_s", tile_move_speed_nm_per_s, finite=False),
            tips=self._tips(tips), job_id=job_id)
        job = self._wait(job_id, "scan", timeout_s, progress, strict=strict)
        return self.scan_result(job_id, job=job)

    def missing_tiles(self, job_id: str) -> list[tuple[int, int]]:
        return [tuple(k) for k in self.orchestrator.missing_tiles(job_id)]

    def rescan_missing(self, job_id: str, *, timeout_s: float = 3600.0, progress: bool | None = None) -> ScanResult:
        """Re-run only the tiles of ``job_id`` still missing: those that never arrived, and those
        with pixels where the tip was not tracking (their nodes must be alive and their tips
        tracking again). A re-run that does not finish raises JobFailed with the nodes' reasons
        (``scan_result(job_id)`` still gives what has arrived); it had returned the old result,
        so a loop until nothing is missing never ended while a tip stayed withdrawn.

        The result's ``state`` and ``reason`` stay those of the scan ``job_id``; ``missing`` and
        ``tips_failed`` (tips with a tile still missing) say what the re-runs left."""
        rerun = self.orchestrator.rescan_missing(job_id)
        if rerun:
            job = self._wait(rerun, "re-scan", timeout_s, progress, strict=False)
            if job["phase"] != "done":
                raise JobFailed(f"re-scan job {rerun} of {job_id}", job)
        return self.scan_result(job_id)

    def scan_result(self, job_id: str, *, job: dict | None = None) -> ScanResult:
        """The tiles of scan ``job_id`` assembled so far, as a ScanResult."""
        job = job or self.orchestrator.job(job_id)
        try:
            counts = self.orchestrator.scan_counts(job_id)
        except IndexError:
            # No tiles were laid out: the job was malformed (the nodes' reasons say why) and
            # refused before any tile existed. pixels=0 had raised this IndexError instead.
            if job["phase"] == "done":
                raise
            raise JobFailed(f"scan job {job_id}", job) from None
        missing = set(self.missing_tiles(job_id))
        tiles = []
        per_tip = None
        for n in self.nodes:
            for tip in n["tip_ids"]:
                m = 0
                while True:
                    t = self.orchestrator.tile(job_id, int(tip), m)
                    if t is None:
                        break
                    per_tip = m + 1
                    if (tip, m) not in missing:
                        tiles.append(_scan_tile(t, len(tiles)))
                    m += 1
        tiles.sort(key=lambda t: (t.tip_id, t.index))
        for i, t in enumerate(tiles):
            t.id = t.tip_id * (per_tip or 1) + t.index
        result = ScanResult(
            job_id=job_id, tiles=tiles, tips=sorted({t.tip_id for t in tiles}), tiles_per_tip=per_tip or 0,
            samples_per_pixel=0, effective_speed_nm_per_s=float("nan"), start_time_s=float("nan"),
            end_time_s=float("nan"), state=job["phase"], reason=job["reason"],
            lines_done=int(counts["added"]), lines_total=int(counts["lines_expected"]),
            # Tips with a tile still missing (a lost node reports none; a re-scan repairs them).
            tips_failed=len({tip for tip, _ in missing}), cancelled=False)
        result.missing = sorted(missing)
        result.counts = counts
        return result

    def __repr__(self) -> str:
        if self.closed:
            return f"ConnectedArray(domain {self.domain_id}, closed)"
        states = ", ".join(f"{n['node_id']}:{n['state']}" for n in self.nodes)
        return f"ConnectedArray(domain {self.domain_id}, {self.n_tips} tips on [{states}])"


def _channels(d: dict) -> ScanChannels:
    arrays = {k: np.asarray(d[k], dtype=np.float32) for k in
              ("topography_nm", "current_A", "didz_raw_A", "didz_A_per_m", "barrier_eV")}
    received = np.asarray(d["line_received"], dtype=bool)
    finite = np.all(np.isfinite(arrays["topography_nm"]), axis=1)
    return ScanChannels(**arrays, line_valid=received & finite)


def _scan_tile(t: dict, i: int) -> ScanTile:
    return ScanTile(id=i, tip=int(t["tip_id"]), tip_id=int(t["tip_id"]), index=int(t["tile"]),
                    tile_x=int(t["tile_x"]), tile_y=int(t["tile_y"]), pixel_nm=float(t["pixel_nm"]),
                    nominal_origin_nm=tuple(t["nominal_origin_nm"]), start_time_s=float(t["start_time_s"]),
                    forward=_channels(t["forward"]), backward=_channels(t["backward"]))
