"""Results of an array scan: per tip and tile, forward and backward images of every channel.

Thin over ``core/scan`` (scan_runner.hpp). A scan job rasters every target tip over a grid of
tiles inside its field, all tips at once; each tile records, forward (trace, +x) and backward
(retrace), the topography (nm, from the controller output), the current (A), the raw lock-in
amplitude (A), the calibrated di/dz (A/m) and the barrier height (eV; NaN on shared channels).
A pixel during which its tip was not tracking is NaN in every channel; the stitcher gives such
pixels no weight and uses the rest of the tile.

Geometry (nm, sample frame, x right, y = increasing line): the nominal centre of pixel (c, r)
is ``nominal_origin_nm + (c, r) * pixel_nm``; on a simulated array ``truth_forward.x_nm`` /
``.y_nm`` hold where every pixel truly was (scanner scale, rotation, offset, drift and creep
applied) and ``truth_forward.height_nm`` the surface height there.

A :class:`ScanTile` follows the stitcher's tile protocol (``.forward.topography_nm``,
``.pixel_nm``, ``.nominal_origin_nm``, ``.tip``, ``.id``), so ``stmarray.stitch(scan.tiles)``
works on it as it is.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ScanChannels", "ScanResult", "ScanTile", "ScanTruth", "CHANNELS"]

CHANNELS = ("topography_nm", "current_A", "didz_raw_A", "didz_A_per_m", "barrier_eV")


@dataclass
class ScanChannels:
    """One direction of a tile: 2-D float32 arrays (lines, pixels) and per-line validity."""

    topography_nm: np.ndarray
    current_A: np.ndarray
    didz_raw_A: np.ndarray
    didz_A_per_m: np.ndarray
    barrier_eV: np.ndarray
    line_valid: np.ndarray  # bool, one per line

    def __getitem__(self, name: str) -> np.ndarray:
        if name not in CHANNELS:
            raise KeyError(f"no channel {name!r}; channels are {', '.join(CHANNELS)}")
        return getattr(self, name)

    @property
    def valid(self) -> bool:
        return bool(np.all(self.line_valid))

    @classmethod
    def _from_core(cls, c) -> "ScanChannels":
        return cls(**{n: np.array(getattr(c, n), dtype=np.float32) for n in CHANNELS},
                   line_valid=np.array(c.line_valid, dtype=bool))


@dataclass
class ScanTruth:
    """Simulation truth for one direction of a tile (pixels in the images' order)."""

    x_nm: np.ndarray          # mean true pixel positions (float64)
    y_nm: np.ndarray
    height_nm: np.ndarray     # mean surface height over each pixel's true positions
    sampled_gap_nm: np.ndarray | None = None     # the bank's own per-sample gap, averaged
    sampled_height_nm: np.ndarray | None = None

    @classmethod
    def _from_core(cls, t) -> "ScanTruth":
        def opt(a):
            a = np.array(a, dtype=np.float32)
            return a if a.size else None
        return cls(x_nm=np.array(t.x_nm), y_nm=np.array(t.y_nm), height_nm=np.array(t.height_nm, dtype=np.float32),
                   sampled_gap_nm=opt(t.sampled_gap_nm), sampled_height_nm=opt(t.sampled_height_nm))


@dataclass
class ScanTile:
    """One tile of one tip. ``id`` is unique within the scan; ``index`` counts the tip's tiles."""

    id: int
    tip: int
    tip_id: int
    index: int
    tile_x: int
    tile_y: int
    pixel_nm: float
    nominal_origin_nm: tuple[float, float]
    start_time_s: float
    forward: ScanChannels
    backward: ScanChannels
    true_origin_nm: tuple[float, float] | None = None
    truth_forward: ScanTruth | None = field(default=None, repr=False)
    truth_backward: ScanTruth | None = field(default=None, repr=False)

    @property
    def height_nm(self) -> np.ndarray:
        """The forward topography (what the stitcher takes as the tile's height)."""
        return self.forward.topography_nm

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.forward.topography_nm.shape)

    @property
    def valid(self) -> bool:
        return self.forward.valid and self.backward.valid

    @property
    def has_truth(self) -> bool:
        return self.truth_forward is not None

    def __repr__(self) -> str:
        r, c = self.shape
        x, y = self.nominal_origin_nm
        truth = ""
        if self.true_origin_nm is not None:
            truth = f", true_origin_nm=({self.true_origin_nm[0]:.3f}, {self.true_origin_nm[1]:.3f})"
        return (f"ScanTile(id={self.id}, tip={self.tip}, tile={self.index} ({self.tile_x}, {self.tile_y}), "
                f"{r}x{c} px of {self.pixel_nm:g} nm, nominal_origin_nm=({x:.3f}, {y:.3f}){truth}"
                f"{'' if self.valid else ', INVALID LINES'})")


@dataclass
class ScanResult:
    """What :meth:`stmarray.Array.scan` returns: tiles tip-major, the job and its outcome."""

    job_id: str
    tiles: list[ScanTile]
    tips: list[int]
    tiles_per_tip: int
    samples_per_pixel: int
    effective_speed_nm_per_s: float
    start_time_s: float
    end_time_s: float
    state: str
    reason: str
    lines_done: int
    lines_total: int
    tips_failed: int
    cancelled: bool
    calibration: list = field(default_factory=list, repr=False)  # per target tip (simulation truth)
    spec: object = field(default=None, repr=False)               # the C++ ScanJobSpec
    # The tracking check (core/scan/tracking_limit.hpp): the speed above which a tip is predicted
    # to lose tracking (inf: nothing limits it or the check was off) and, when the job ran within
    # 10 % of it, why.
    tracking_limit_nm_per_s: float = math.inf
    tracking_note: str = ""
    # Sigma (nm, per axis) of a tile's nominal position error implied by the chip's calibration
    # error *spread* (its specification, never the drawn errors): stmarray.stitch() sizes its
    # search window from it. 0 for perfect scanners.
    prior_uncertainty_nm: float = 0.0

    @property
    def ok(self) -> bool:
        return self.state == "done" and self.tips_failed == 0

    @property
    def duration_s(self) -> float:
        """Engine (simulated) time the scan took."""
        return self.end_time_s - self.start_time_s

    def tile(self, tip: int, index: int = 0) -> ScanTile:
        for t in self.tiles:
            if t.tip == tip and t.index == index:
                return t
        raise IndexError(f"no tile {index} of tip {tip} in this scan (tips {self.tips}, "
                         f"{self.tiles_per_tip} tiles each)")

    def by_tip(self, tip: int) -> list[ScanTile]:
        return [t for t in self.tiles if t.tip == tip]

    @classmethod
    def _from_core(cls, r) -> "ScanResult":
        tiles = []
        for i, t in enumerate(r.tiles):
            truth_f = ScanTruth._from_core(t.truth_forward) if t.has_truth else None
            truth_b = ScanTruth._from_core(t.truth_backward) if t.has_truth else None
            tiles.append(ScanTile(
                id=i, tip=t.tip, tip_id=t.tip_id, index=t.tile, tile_x=t.tile_x, tile_y=t.tile_y,
                pixel_nm=float(t.pixel_nm), nominal_origin_nm=tuple(float(v) for v in t.nominal_origin_nm),
                start_time_s=float(t.start_time_s), forward=ScanChannels._from_core(t.forward),
                backward=ScanChannels._from_core(t.backward),
                true_origin_nm=tuple(float(v) for v in t.true_origin_nm) if t.has_truth else None,
                truth_forward=truth_f, truth_backward=truth_b))
        s = r.status
        return cls(job_id=r.job_id, tiles=tiles, tips=list(r.tips), tiles_per_tip=r.spec.n_tiles,
                   samples_per_pixel=int(r.samples_per_pixel),
                   effective_speed_nm_per_s=float(r.effective_speed_nm_per_s),
                   start_time_s=float(r.start_time_s), end_time_s=float(r.end_time_s), state=s.state.name,
                   reason=s.reason, lines_done=int(s.items_done), lines_total=int(s.items_total),
                   tips_failed=int(s.tips_failed), cancelled=bool(r.cancelled), calibration=list(r.calibration),
                   spec=r.spec, tracking_limit_nm_per_s=float(r.tracking_limit_nm_per_s),
                   tracking_note=str(r.tracking_note))

    def __repr__(self) -> str:
        n = len(self.tiles)
        shape = "x".join(map(str, self.tiles[0].shape)) if n else "-"
        return (f"ScanResult({self.job_id!r}: {self.state}, {len(self.tips)} tips x {self.tiles_per_tip} tiles of "
                f"{shape} px, {self.effective_speed_nm_per_s:g} nm/s, lines {self.lines_done}/{self.lines_total}, "
                f"{self.tips_failed} tips failed, {self.duration_s:.3f} s simulated)")


# ---------------------------------------------------------------------------------------------
# Chip geometry and running a scan on an Array (used by stmarray.Array).

def chip_geometry(*, n_tips: int, pitch_nm: float, grid_cols: int | None = None, field_nm: float | None = None,
                  calibration_errors: bool | dict = False, seed: int = 0, first_tip_id: int = 0):
    """The ``_core.scan.ChipGeometry`` of a simulated array: tips on a grid (``grid_cols``
    columns, default ceil(sqrt(n))), ``pitch_nm`` apart, each reaching a square field of
    ``field_nm`` (default max(100 nm, 1.25 pitch)). ``calibration_errors``: False (perfect
    scanners), True (PHYSICS.md spreads: scale 0.3 %, rotation 0.2 deg, offset 3 nm, drift
    0.05 nm/s, creep 1 %) or a dict overriding fields of ``CalibrationErrorSpread``; drawn from
    ``seed``, recorded as ground truth."""
    from . import _core

    n = int(n_tips) + int(first_tip_id)
    cols = int(grid_cols) if grid_cols is not None else int(np.ceil(np.sqrt(n)))
    if cols < 1:
        raise ValueError(f"grid_cols must be >= 1, got {grid_cols}")
    p = _core.scan.ChipGeometryParams()
    p.cols = cols
    p.rows = int(np.ceil(n / cols))
    p.pitch_nm = float(pitch_nm)
    p.field_nm = float(field_nm) if field_nm is not None else max(100.0, 1.25 * float(pitch_nm))
    p.seed = int(seed)
    if calibration_errors is False or calibration_errors is None:
        p.errors = _core.scan.CalibrationErrorSpread.none()
    else:
        spread = _core.scan.CalibrationErrorSpread()
        if isinstance(calibration_errors, dict):
            for name, value in calibration_errors.items():
                if name.startswith("_") or not hasattr(spread, name):
                    valid = [n for n in dir(spread) if not n.startswith("_") and n not in ("none", "validate")]
                    raise TypeError(f"unknown calibration error {name!r}; valid: {', '.join(sorted(valid))}")
                setattr(spread, name, float(value))
        elif calibration_errors is not True:
            raise TypeError("calibration_errors must be True, False or a dict of CalibrationErrorSpread fields")
        p.errors = spread
    return _core.scan.ChipGeometry(p)


def _geometry_of(array):
    """The array's chip geometry, or one read from its simulated bank (perfect scanners)."""
    g = getattr(array, "geometry", None)
    if g is not None:
        return g
    cfg = array.bank.config
    g = chip_geometry(n_tips=array.n_tips, pitch_nm=cfg.pitch_nm, grid_cols=cfg.grid_cols or None,
                      first_tip_id=cfg.first_tip_id)
    array.geometry = g
    return g


def run_scan(array, *, tile_nm, pixels, lines, speed_nm_per_s, overlap, tiles_per_tip, progress, tips, on_line,
             truth, job_id, line_settle_s, tile_settle_s, tile_move_speed_nm_per_s, check_tracking=True,
             feature_ln_slope_per_nm=None) -> ScanResult:
    from . import _core
    from .progress import ProgressBar

    spec = _core.scan.ScanJobSpec()
    spec.job_id = str(job_id)
    spec.tile_nm = float(tile_nm)
    spec.pixels = int(pixels)
    spec.lines = 0 if lines is None else int(lines)
    spec.speed_nm_per_s = float(speed_nm_per_s)
    spec.overlap = float(overlap)
    if isinstance(tiles_per_tip, (int, np.integer)):
        tiles_per_tip = (int(tiles_per_tip), 1)
    tx, ty = (int(v) for v in tiles_per_tip)
    spec.tiles_x, spec.tiles_y = tx, ty
    if line_settle_s is not None:
        spec.line_settle_s = float(line_settle_s)
    if tile_settle_s is not None:
        spec.tile_settle_s = float(tile_settle_s)
    if tile_move_speed_nm_per_s is not None:
        spec.tile_move_speed_nm_per_s = float(tile_move_speed_nm_per_s)
    if tips is not None:
        spec.tips = array._tips(tips)
    # The tracking check runs in the C++ runner (it raises ValueError with the limit).
    spec.check_tracking = bool(check_tracking)
    if feature_ln_slope_per_nm is not None:
        spec.feature_ln_slope_per_nm = float(feature_ln_slope_per_nm)
    geometry = _geometry_of(array)
    spec.validate(geometry.field_nm, array.sample_rate_hz)  # ValueError with the reason, before anything runs
    runner = _core.scan.ScanRunner(array.engine, geometry)
    bar = ProgressBar(f"scan {spec.job_id}", enabled=progress)
    try:
        core = runner.run(spec, on_line=on_line, progress=bar, truth=bool(truth), truth_heights=bool(truth))
    except KeyboardInterrupt:
        array.withdraw()
        array.engine.run(int(0.05 * array.sample_rate_hz), decimation=100)
        raise
    finally:
        bar.close()
    result = ScanResult._from_core(core)
    from .stitching import prior_uncertainty_for  # stitching imports nothing from here
    result.prior_uncertainty_nm = float(prior_uncertainty_for(geometry, time_s=result.end_time_s))
    return result
