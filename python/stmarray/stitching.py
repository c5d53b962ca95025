"""Stitch tiles into one mosaic: tiles with nominal positions in; heights, transforms, flags out.

Thin over ``core/stitch`` (stitcher.hpp). Each tile is placed by

    p(c, r) = T + s * R(theta) * [c, r] * pixel_nm                      (nm, x right, y down)

with ``T`` per tile (offsets, drift) and ``s``, ``theta`` shared by the tiles of one tip (its
scanner calibration). Pairs of overlapping tiles are registered only within a search radius
around their nominal offset. The radius comes from how well the nominal positions are known,
``prior_uncertainty_nm`` (sigma of each tile's position error): R = 3 * sqrt(2) * sigma + 1 px.
Where R exceeds half a lattice period several lattice-equivalent matches lie inside, and a pair
is accepted only if its best match clearly beats all of them (defects, dangling bonds and steps
make the true one unique); otherwise it is flagged ``ambiguous`` and never used. Without
``prior_uncertainty_nm`` the radius is 0.45 lattice periods, which is only right if the nominal
positions are good to ~0.1 period (0.04 nm on Si(100)) — pass the uncertainty for real data
(:func:`prior_uncertainty_for` derives it from a simulated chip's error spread). Pairs whose
windows along the overlap disagree (drift during the scan shears the tiles) are flagged
``sheared``. A global weighted least squares solves all transforms, heights are levelled
(offset + plane per tile) and feather-blended.

Tiles are :class:`Tile` objects or anything that looks like a scan tile (the *tile protocol*):

* a height image: ``.height_nm`` (2-D, nm), or ``.topography_nm`` (2-D, or (2, rows, cols) with
  the forward scan first), or ``.forward.topography_nm``;
* ``.pixel_nm`` (square pixel pitch, nm) and ``.nominal_origin_nm`` or ``.origin_nm`` (x, y):
  the nominal mosaic position, nm, of the centre of pixel (0, 0);
* optional ``.tip`` (tiles of one tip share scale and rotation; default 0), ``.id`` (unique int;
  default: the tile's index in the list) and ``.channels`` (dict name -> 2-D array). Channels
  named in ``stitch(..., channels=[...])`` are also looked up as ``.<name>`` or
  ``.forward.<name>``.

So ``stmarray.stitch(scan.tiles)`` works on a scan's tiles as they are, and so does any
instrument's images wrapped in :class:`Tile`. Image rows are scan lines (y), columns pixels (x).

>>> import stmarray as sa
>>> tiles = [sa.Tile(h, pixel_nm=0.06, origin_nm=(x0, y0), tip=k) for k, (h, x0, y0) in ...]
>>> mosaic = sa.stitch(tiles)
>>> mosaic.save("out/mosaic.gsf", metadata={"speed_nm_per_s": 100}, seeds={"surface": 7})
>>> mosaic.plot("out/mosaic.png")
"""

from __future__ import annotations

import copy
import math
import numbers
import operator
import os
import re
from dataclasses import dataclass
from typing import Callable, Iterable, Mapping, Sequence

import numpy as np

from . import _core
from ._args import _flag, _int as _count, _number_or_pair, _positive, _real
from .io import _pair
from .progress import ProgressBar

__all__ = ["Mosaic", "PairMatch", "StitchSummary", "Tile", "TileTransform", "WindowMatch", "prior_uncertainty_for",
           "stitch"]

_CHANNEL_NAME = re.compile(r"^[A-Za-z0-9_]+$")
_RESERVED_CHANNELS = ("height", "weight")


def _int(value, what: str) -> int:
    try:
        v = operator.index(value)
    except TypeError:
        raise ValueError(f"{what} must be an integer, got {value!r}") from None
    if not -(2**31) <= v < 2**31:
        raise ValueError(f"{what} = {v} does not fit in a 32-bit int")
    return v


def _image(array, what: str, shape: tuple[int, int] | None = None) -> np.ndarray:
    a = np.asarray(array)
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{what} must hold real numbers, got dtype {a.dtype}")
    if a.ndim != 2:
        raise ValueError(f"{what} must be a 2-D array (rows = scan lines along y, columns = pixels "
                         f"along x); got a {a.ndim}-D array of shape {a.shape}")
    if shape is not None and a.shape != shape:
        raise ValueError(f"{what} has shape {a.shape}, the height image {shape}; they must match")
    return np.ascontiguousarray(a, dtype=np.float32)


class Tile:
    """One image with its nominal position, ready to stitch.

    Args:
        height_nm: 2-D topography in nm (rows = scan lines along y, columns = pixels along x),
            at least 2x2; stored as float32 (copied once). NaN marks a pixel without data (a
            line where the tip was not tracking, as :meth:`Array.scan` delivers it): it carries
            no weight in registration, levelling and blending, and the mosaic takes that place
            from the other tiles (weight 0 where none has it). inf is refused, as is a tile
            without any finite pixel.
        pixel_nm: square pixel pitch in nm, positive and finite.
        origin_nm: (x, y) nominal mosaic position in nm of the centre of pixel (0, 0) — the prior
            the stitcher refines.
        tip: which tip (scanner) took it; tiles of one tip share a scale and rotation.
        id: unique label carried to the results; None = the tile's index in the list passed to
            :func:`stitch`.
        channels: optional extra images (e.g. ``{"didz_A_per_m": ...}``) of the same shape, blended
            with the same weights (a NaN channel pixel counts for that channel only; a covered
            mosaic pixel without any is NaN); names are letters, digits and ``_``, not
            "height"/"weight".

    Raises:
        ValueError: with a message saying which argument is wrong and what would be valid.
    """

    def __init__(self, height_nm, *, pixel_nm: float, origin_nm: tuple[float, float], tip: int = 0,
                 id: int | None = None, channels: Mapping[str, object] | None = None) -> None:
        h = _image(height_nm, "Tile: height_nm")
        if h.shape[0] < 2 or h.shape[1] < 2:
            raise ValueError(f"Tile: height_nm is {h.shape[0]}x{h.shape[1]}; need at least 2x2 pixels")
        if isinstance(pixel_nm, (bool, np.bool_)) or not isinstance(pixel_nm, numbers.Real):
            raise ValueError(f"Tile: pixel_nm must be a number (nm), got {type(pixel_nm).__name__} {pixel_nm!r}")
        px = float(pixel_nm)
        if not (math.isfinite(px) and px > 0):
            raise ValueError(f"Tile: pixel_nm must be a positive, finite pixel size in nm; got {pixel_nm!r}")
        origin = _pair(origin_nm, "Tile: origin_nm")
        chans = {}
        for name, img in (channels or {}).items():
            if not isinstance(name, str) or not _CHANNEL_NAME.match(name) or name in _RESERVED_CHANNELS:
                raise ValueError(f"Tile: channel name {name!r} must be letters, digits and '_' (it becomes "
                                 f"part of a file name) and not one of {_RESERVED_CHANNELS}")
            chans[name] = _image(img, f"Tile: channel '{name}'", h.shape)
        self._id = None if id is None else _int(id, "Tile: id")
        self._core = _core.stitch.Tile(h, pixel_nm=px, nominal_origin_nm=origin, tip=_int(tip, "Tile: tip"),
                                       id=0 if self._id is None else self._id, channels=chans)

    @classmethod
    def from_tile_like(cls, obj, *, channels: Sequence[str] = ()) -> "Tile":
        """A :class:`Tile` from any object following the tile protocol (module docstring)."""
        if isinstance(obj, Tile):
            missing = [name for name in channels if name not in obj.channels]
            if missing:
                raise ValueError(f"Tile has no channel {missing[0]!r} (its channels: {sorted(obj.channels)}); "
                                 f"give it in Tile(..., channels=...) or leave it out of channels")
            return obj
        kind = type(obj).__name__
        height = _find_height(obj)
        if height is None:
            raise TypeError(f"{kind} is not a tile: it has no .height_nm, .topography_nm or "
                            f".forward.topography_nm image")
        if not hasattr(obj, "pixel_nm"):
            raise TypeError(f"{kind} is not a tile: it has no .pixel_nm")
        origin = getattr(obj, "nominal_origin_nm", None)
        if origin is None:
            origin = getattr(obj, "origin_nm", None)
        if origin is None:
            raise TypeError(f"{kind} is not a tile: it has no .nominal_origin_nm (or .origin_nm)")
        chans = dict(getattr(obj, "channels", None) or {})
        forward = getattr(obj, "forward", None)
        for name in channels:
            if name in chans:
                continue
            for src in (obj, forward):
                val = _get(src, name) if src is not None else None
                if val is not None:
                    chans[name] = val
                    break
            else:
                raise ValueError(f"{kind} has no channel '{name}' (looked for .channels['{name}'], "
                                 f".{name} and .forward.{name})")
        return cls(height, pixel_nm=obj.pixel_nm, origin_nm=origin, tip=getattr(obj, "tip", 0),
                   id=getattr(obj, "id", None), channels=chans)

    height_nm = property(lambda self: self._core.height_nm, doc="read-only float32 view, nm")
    channels = property(lambda self: self._core.channels, doc="dict of read-only float32 views")
    pixel_nm = property(lambda self: self._core.pixel_nm)
    origin_nm = property(lambda self: tuple(self._core.nominal_origin_nm), doc="(x, y) nm of pixel (0, 0)")
    nominal_origin_nm = origin_nm
    tip = property(lambda self: self._core.tip)
    id = property(lambda self: self._id, doc="the caller's id, or None (assigned by stitch)")
    shape = property(lambda self: tuple(self._core.shape), doc="(rows, cols)")

    def __repr__(self) -> str:
        r, c = self.shape
        x, y = self.origin_nm
        return (f"Tile({r}x{c} px, pixel_nm={self.pixel_nm:g}, origin_nm=({x:g}, {y:g}), tip={self.tip}, "
                f"id={self._id}, channels={sorted(self.channels)})")


def _get(obj, name: str):
    if isinstance(obj, Mapping):
        return obj.get(name)
    return getattr(obj, name, None)


def _find_height(obj):
    for name in ("height_nm", "topography_nm"):
        v = getattr(obj, name, None)
        if v is None:
            continue
        if isinstance(v, Mapping):
            v = v.get("forward")
        else:
            a = np.asarray(v)
            if a.ndim == 3 and a.shape[0] == 2:  # (forward, backward)
                v = a[0]
        if v is not None:
            return v
    forward = getattr(obj, "forward", None)
    return None if forward is None else _get(forward, "topography_nm")


@dataclass(frozen=True)
class TileTransform:
    """Solved placement of one tile: p(c, r) = T + s·R(θ)·[c, r]·pixel_nm; levelled height
    h − (z_offset_nm + slope_x·x_t + slope_y·y_t), x_t/y_t in nm about the tile centre."""

    id: int
    tip: int
    scale: float
    rotation_rad: float
    translation_nm: tuple[float, float]  # T: mosaic position of pixel (0, 0) centre
    z_offset_nm: float
    slope_x: float  # nm per nm
    slope_y: float
    connected: bool  # False: no accepted pair, placed by its prior only

    def to_mosaic_nm(self, u_px, pixel_nm: float) -> np.ndarray:
        """Mosaic positions (nm) of tile pixel coordinates ``u_px[..., (c, r)]``."""
        u = np.asarray(u_px, dtype=float)
        a, b = self.scale * math.cos(self.rotation_rad), self.scale * math.sin(self.rotation_rad)
        x = self.translation_nm[0] + pixel_nm * (a * u[..., 0] - b * u[..., 1])
        y = self.translation_nm[1] + pixel_nm * (b * u[..., 0] + a * u[..., 1])
        return np.stack([x, y], axis=-1)

    def to_tile_px(self, p_nm, pixel_nm: float) -> np.ndarray:
        """Inverse of :meth:`to_mosaic_nm`."""
        p = np.asarray(p_nm, dtype=float)
        a, b = self.scale * math.cos(self.rotation_rad), self.scale * math.sin(self.rotation_rad)
        qx = (p[..., 0] - self.translation_nm[0]) / pixel_nm
        qy = (p[..., 1] - self.translation_nm[1]) / pixel_nm
        det = a * a + b * b
        return np.stack([(a * qx + b * qy) / det, (-b * qx + a * qy) / det], axis=-1)


@dataclass(frozen=True)
class WindowMatch:
    """One registered window: tile i's point ``u_a_px`` matched tile j's ``u_b_px`` (c, r)."""

    u_a_px: tuple[float, float]
    u_b_px: tuple[float, float]
    status: str  # ok, ambiguous, no_peak, low_quality, refine_failed, out_of_bounds


@dataclass(frozen=True)
class PairMatch:
    """The registration of one overlapping pair (indices i < j into the tiles list)."""

    i: int
    j: int
    id_i: int
    id_j: int
    flag: str  # ok, ambiguous, no_match, low_overlap, outlier, sheared; only "ok" pairs are used
    residual_px: float  # RMS misfit of its windows after the global solve
    peak_ncc: float
    peak_ratio: float  # (1 - second) / (1 - best) of the NCC map; 0 = no second peak
    measured_offset_nm: tuple[float, float]  # mean measured correction to the prior offset
    registrations: int  # 2 if re-registered around the solved geometry
    windows: tuple[WindowMatch, ...]


@dataclass(frozen=True)
class StitchSummary:
    pairs: int
    ok: int
    ambiguous: int
    no_match: int
    low_overlap: int
    outlier: int
    sheared: int
    reregistered_ok: int
    disconnected_tiles: int
    residual_rms_px: float
    residual_max_px: float
    overlap_height_rms_nm: float
    search_radius_nm: tuple[float, float]
    prior_uncertainty_nm: tuple[float, float]  # as passed; (0, 0) = unknown
    lattice_period_nm: tuple[float, float]  # (0, 0) where none was found
    window_holds_several_periods: bool  # lattice-equivalent matches were inside the search window
    registration_blur_px: float  # Gaussian sigma used on the registration copies
    registration_s: float
    solve_s: float
    level_s: float
    blend_s: float
    total_s: float
    tile_pixels: int
    mosaic_pixels: int


def _summary(s) -> StitchSummary:
    kw = {}
    for name in StitchSummary.__dataclass_fields__:
        v = getattr(s, name)
        kw[name] = tuple(float(x) for x in v) if isinstance(v, np.ndarray) else v
    return StitchSummary(**kw)


def _transform(t) -> TileTransform:
    return TileTransform(id=t.id, tip=t.tip, scale=t.scale, rotation_rad=t.rotation_rad,
                         translation_nm=tuple(float(v) for v in t.translation_nm), z_offset_nm=t.z_offset_nm,
                         slope_x=t.slope_x, slope_y=t.slope_y, connected=t.connected)


def _pair_match(p) -> PairMatch:
    wins = tuple(WindowMatch(u_a_px=tuple(float(v) for v in w.u_a), u_b_px=tuple(float(v) for v in w.u_b),
                             status=w.status.name) for w in p.windows)
    return PairMatch(i=p.i, j=p.j, id_i=p.id_i, id_j=p.id_j, flag=p.flag_name, residual_px=p.residual_px,
                     peak_ncc=p.peak_ncc, peak_ratio=p.peak_ratio,
                     measured_offset_nm=tuple(float(v) for v in p.measured_offset_nm),
                     registrations=p.registrations, windows=wins)


def stitch(
    tiles: Iterable,
    *,
    search_radius_nm: float | tuple[float, float] | None = None,
    prior_uncertainty_nm: float | tuple[float, float] | None = None,
    prior_uncertainty_k: float | None = None,
    refine_margin_px: float | None = None,
    max_shear: float | None = None,
    shear_floor_px: float | None = None,
    radius_fraction_of_period: float | None = None,
    fallback_radius_px: float | None = None,
    ambiguity_ratio: float | None = None,
    min_peak_margin: float | None = None,
    min_peak_ncc: float | None = None,
    registration_blur_px: float | None = None,
    windows_per_pair: int | None = None,
    min_window_px: int | None = None,
    min_overlap_px: int | None = None,
    min_overlap_area_px: int | None = None,
    prior_sigma_nm: float | None = None,
    scale_prior_sigma: float | None = None,
    estimate_similarity: bool | None = None,
    outlier_k: float | None = None,
    min_outlier_px: float | None = None,
    reregister_flagged: bool | None = None,
    level: bool | None = None,
    mosaic_pixel_nm: float | None = None,
    feather_px: float | None = None,
    threads: int | None = None,
    options: "_core.stitch.StitchOptions | None" = None,
    channels: Sequence[str] = (),
    progress: bool | Callable[[float], None] | None = None,
) -> "Mosaic":
    """Stitch tiles into a :class:`Mosaic`.

    Args:
        tiles: :class:`Tile` objects or tile-like objects (module docstring), e.g. a scan's
            ``.tiles``; an object with a ``.tiles`` attribute is taken as its tiles. All tiles must
            have the same pixel size within 0.5 %.
        prior_uncertainty_nm: standard deviation, nm, of each tile's nominal position error
            (one value or (x, y)): what the instrument's spec says about offsets, drift and
            scale x field. The search window is then R = ``prior_uncertainty_k`` (3) x sqrt(2) x
            sigma + ``refine_margin_px`` (1) px. None = the tiles' own ``.prior_uncertainty_nm``
            if they carry one, else unknown: R = 0.45 lattice periods, right only if the nominal
            positions are good to ~0.1 period. See :func:`prior_uncertainty_for`. A window wider
            than the usable overlap flags the pair ``low_overlap``.
        search_radius_nm: the registration window around the nominal offset, nm, one value or
            (x, y), overriding the above; None/0 = from ``prior_uncertainty_nm``, else
            ``radius_fraction_of_period`` (0.45) x the lattice period found in the tiles, or
            ``fallback_radius_px`` pixels where there is no lattice. Larger than half a period
            lets lattice-equivalent matches in; a pair is then accepted only if its best match
            clearly beats every one of them, else flagged ambiguous.
        max_shear, shear_floor_px: the windows of a pair must agree within max(shear_floor_px,
            max_shear x their distance) px (defaults 0.5 px, 2 %), else the pair is flagged
            ``sheared`` (relative drift during the scan: no single offset describes it).
        ambiguity_ratio, min_peak_margin: a pair is ambiguous unless its best NCC peak beats the
            second by both (1 - second) >= ratio x (1 - best) and best - second >= margin, or if
            a peak just outside the search window clearly beats it in the same sense.
        min_peak_ncc: a pair's NCC peak below this is flagged (no_match); in [-1, 1], default 0.3.
        threads: worker threads, >= 0 (0 = automatic, up to 2).
        mosaic_pixel_nm: mosaic pixel (default: mean tile pixel).
        feather_px: blending ramp at tile edges (default: a quarter of the smaller tile side).
        options: a full ``_core.stitch.StitchOptions``; keyword arguments given here override it.
            The other keywords are the fields of StitchOptions (stitcher.hpp); None keeps the
            C++ default.
        channels: extra channel names (a list of str) every tile must have: looked up on tile-like
            objects (see the protocol), required in a :class:`Tile`'s ``channels``; the mosaic
            blends the channels that every tile has either way.
        progress: True for a progress bar on stderr, or a callable taking a fraction in [0, 1];
            reported after every registered pair and at each later stage (solve, levelling,
            blending), from the calling thread's point of view one call at a time.

    The C++ work runs without the GIL; with ``progress`` given, Ctrl-C takes effect at the next
    progress report (raised from it), else when the stitch returns.

    Raises:
        ValueError: no tiles, invalid tiles (the message names the tile by its index in the list
            and its id), pixel sizes that differ by more than 0.5 %, duplicate ids, or invalid
            options. NaN pixels are not invalid (see :class:`Tile`).
        TypeError: an element is not a tile.
    """
    if isinstance(channels, (str, bytes)) or not isinstance(channels, Iterable) or \
            not all(isinstance(name, str) for name in channels):
        raise TypeError(f"stitch: channels must be a list of channel names (str), e.g. ['didz_A_per_m'], "
                        f"got {channels!r}")
    channels = list(channels)
    if prior_uncertainty_nm is None:
        prior_uncertainty_nm = getattr(tiles, "prior_uncertainty_nm", None)
    if hasattr(tiles, "tiles") and not isinstance(tiles, (list, tuple)):
        tiles = tiles.tiles
    converted = []
    for k, t in enumerate(tiles):
        try:
            converted.append(Tile.from_tile_like(t, channels=channels))
        except (ValueError, TypeError) as e:  # say which element it was: the list index and id
            tid = getattr(t, "id", None)
            raise type(e)(f"stitch: tiles[{k}]{'' if tid is None else f' (id {tid})'}: {e}") from e
    tiles = converted
    if not tiles:
        raise ValueError("stitch: got no tiles; pass a non-empty list of stmarray.Tile or scan tiles")
    explicit = {t.id for t in tiles if t.id is not None}
    for k, t in enumerate(tiles):
        if t.id is None:
            if k in explicit:
                raise ValueError(f"stitch: tile {k} has id=None and would get its index {k} as id, but "
                                 f"another tile has id={k}; give every tile an id or none")
            t._core.id = k
        else:
            t._core.id = t.id

    if options is not None and not isinstance(options, _core.stitch.StitchOptions):
        raise TypeError(f"stitch: options must be a StitchOptions (stmarray._core.stitch.StitchOptions) or None, "
                        f"got {type(options).__name__}")
    if progress is not None and not isinstance(progress, bool) and not callable(progress):
        raise TypeError(f"stitch: progress must be True, False, None or a callable taking a fraction, got "
                        f"{type(progress).__name__} {progress!r}")
    opt = _core.stitch.StitchOptions() if options is None else copy.copy(options)
    fields = dict(radius_fraction_of_period=radius_fraction_of_period, fallback_radius_px=fallback_radius_px,
                  ambiguity_ratio=ambiguity_ratio, min_peak_margin=min_peak_margin, min_peak_ncc=min_peak_ncc,
                  registration_blur_px=registration_blur_px, windows_per_pair=windows_per_pair,
                  min_window_px=min_window_px, min_overlap_px=min_overlap_px,
                  min_overlap_area_px=min_overlap_area_px, prior_sigma_nm=prior_sigma_nm,
                  scale_prior_sigma=scale_prior_sigma, estimate_similarity=estimate_similarity,
                  outlier_k=outlier_k, min_outlier_px=min_outlier_px, reregister_flagged=reregister_flagged,
                  level=level, threads=threads, prior_uncertainty_k=prior_uncertainty_k,
                  refine_margin_px=refine_margin_px, max_shear=max_shear, shear_floor_px=shear_floor_px)
    for name, value in fields.items():
        if value is None:
            continue
        # The option's own type decides: a flag takes a bool, a number no bool and no str, a
        # count a whole number (pybind11 would take True for 1 and '1' nowhere, with its own words).
        current = getattr(opt, name)
        if isinstance(current, bool):
            value = _flag(name, value)
        elif isinstance(current, int):
            value = _count(name, value)
        elif isinstance(current, float):
            value = _real(name, value, finite=False)
        setattr(opt, name, value)
    if search_radius_nm is not None:
        r = _number_or_pair("search_radius_nm", search_radius_nm)
        if not all(math.isfinite(v) and v > 0 for v in r):
            raise ValueError(f"stitch: search_radius_nm must be positive and finite, got {search_radius_nm!r}")
        opt.search_radius_nm = np.array(r)
    if prior_uncertainty_nm is not None:
        u = _number_or_pair("stitch: prior_uncertainty_nm", prior_uncertainty_nm)
        if not all(math.isfinite(v) and v >= 0 for v in u):
            raise ValueError(f"stitch: prior_uncertainty_nm must be >= 0 nm (sigma of each tile's nominal "
                             f"position error, per axis), got {prior_uncertainty_nm!r}")
        opt.prior_uncertainty_nm = np.array(u)
    blend = opt.blend
    if mosaic_pixel_nm is not None:
        blend.pixel_nm = _positive("mosaic_pixel_nm", mosaic_pixel_nm)  # nan failed after the stitch
    if feather_px is not None:
        feather_px = _real("feather_px", feather_px)
        if feather_px < 0:
            raise ValueError(f"stitch: feather_px must be >= 0, got {feather_px!r}")
        blend.feather_px = feather_px
    opt.blend = blend
    opt.make_mosaic = True

    bar = ProgressBar("stitch", enabled=True) if progress is True else None
    report = bar if bar is not None else (progress if callable(progress) else None)
    try:
        result = _core.stitch.stitch([t._core for t in tiles], opt,
                                     None if report is None else (lambda f, _stage: report(f)))
    finally:
        if bar is not None:
            bar.close()
    return Mosaic(result, tiles)


class Mosaic:
    """The stitched mosaic and everything measured on the way.

    Attributes:
        height: levelled, blended topography, nm, float32 (rows = y); 0 where weight is 0.
        weight: sum of feather weights (coverage; 0 = no tile).
        channels: dict of blended extra channels present in every tile.
        pixel_nm: mosaic pixel pitch, nm.
        origin_nm: (x, y) nm of the centre of mosaic pixel (0, 0).
        transforms: one :class:`TileTransform` per input tile, same order.
        pairs: one :class:`PairMatch` per candidate pair; ``flags`` and ``residuals_px`` are their
            flags and residuals as a list and an array.
        summary: :class:`StitchSummary` (counts, residuals, search radius, lattice period, timings).
        tiles: the input tiles (as :class:`Tile`).
    The arrays are read-only views of the C++ result; copy them to modify.
    """

    def __init__(self, result, tiles: list[Tile]) -> None:
        self._result = result
        self.tiles = tiles
        self.height = result.mosaic_height_nm
        self.weight = result.weight
        self.channels = result.mosaic_channels
        self.pixel_nm = float(result.pixel_nm)
        self.origin_nm = tuple(float(v) for v in result.origin_nm)
        self.transforms = [_transform(t) for t in result.transforms]
        self.pairs = [_pair_match(p) for p in result.pairs]
        self.flags = [p.flag for p in self.pairs]
        self.residuals_px = np.array([p.residual_px for p in self.pairs], dtype=float)
        self.summary = _summary(result.summary)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.height.shape)

    @property
    def extent_nm(self) -> tuple[float, float, float, float]:
        """(left, right, bottom, top) pixel edges in nm, for ``imshow(..., origin="upper")``."""
        rows, cols = self.shape
        px, (x0, y0) = self.pixel_nm, self.origin_nm
        return (x0 - 0.5 * px, x0 + (cols - 0.5) * px, y0 + (rows - 0.5) * px, y0 - 0.5 * px)

    def to_json(self, *, metadata: Mapping | None = None, seeds: Mapping[str, int] | None = None) -> dict:
        """The sidecar document (format "stmarray.stitch/1") as a dict."""
        import json

        return json.loads(_core.stitch.stitch_result_json(self._result, metadata, seeds))

    def save(self, path: str | os.PathLike, *, metadata: Mapping | None = None,
             seeds: Mapping[str, int] | None = None, channel_units: Mapping[str, str] | None = None,
             tiles: bool = False) -> list[str]:
        """Write the mosaic as Gwyddion files plus a JSON sidecar; returns the paths written.

        For ``path = "out/mosaic.gsf"`` (or the stem "out/mosaic"): ``mosaic.gsf`` (height, in
        metres), ``mosaic_weight.gsf``, ``mosaic_<channel>.gsf`` for every channel, with
        ``tiles=True`` also ``mosaic_tile<id>_height.gsf`` / ``mosaic_tile<id>_<channel>.gsf`` (raw
        tiles placed by their solved translation; scale and rotation in the extra keys), and last
        ``mosaic.json`` (scan parameters ``metadata``, ``seeds``, mosaic geometry, summary,
        per-tile transforms, per-pair flags and residuals). A path ending in another file type's
        extension (".png", ".json", ".npz", ...) is refused (ValueError) rather than giving
        "c.png.gsf"; other dots belong to the stem ("run.v2" -> "run.v2.gsf"). Missing folders are
        made. Channel units come from ``channel_units`` or the channel name's unit suffix
        (``didz_A_per_m`` -> "A/m").

        All or nothing: every name is checked before anything is written, the whole set is
        written beside its final names, and only then do the files take their names, the
        sidecar last. A save that fails (bad metadata, a full disk, a name taken by a directory)
        leaves the set already there as it was; only an OS error during the final renames
        leaves a set without sidecar, so a sidecar always means a complete set.

        Raises:
            ValueError: a folder or a non-GSF extension as ``path``, invalid seeds, units or
                metadata.
            IsADirectoryError: a name of the set is taken by a directory.
            NotADirectoryError: the folder to write in is a file.
            OSError: a file cannot be written.
        """
        from ._mosaic_save import save_mosaic

        return save_mosaic(self, path, metadata=metadata, seeds=seeds, channel_units=channel_units, tiles=tiles)

    def plot(self, path: str | os.PathLike | None = None, *, channel: str = "height", show_flags: bool = True,
             show_tiles: bool = False, cmap: str = "afmhot", title: str | None = None, dpi: int = 150,
             level: str = "plane"):
        """A figure of the mosaic (nm axes, scale bar, colour bar); saved to ``path`` if given.

        The extension of ``path`` names the format: png, pdf, svg, jpg, tif, eps, ... (whatever
        matplotlib's Agg canvas writes; PNG for a name without extension); any other extension
        raises ValueError before anything is drawn or written. The file is written atomically.

        ``level="plane"`` (default) shows the image minus its least-squares plane, as SPM viewers
        do: the overlaps fix the tiles' planes relative to each other, not the mosaic's own plane
        (sample tilt, absolute z), which would hide the lattice. ``level="none"`` shows the data as
        stored; the GSF files always hold the data as stored.

        ``channel`` is "height" or one of ``channels``; uncovered pixels are blank. With
        ``show_flags`` every pair not used (ambiguous, no_match, low_overlap, outlier) is marked at
        the midpoint of its two tiles; ``show_tiles`` outlines every tile. Returns the matplotlib
        Figure (Agg canvas; no pyplot state is touched).
        """
        from ._mosaic_plot import plot_mosaic

        return plot_mosaic(self, path, channel=channel, show_flags=show_flags, show_tiles=show_tiles,
                           cmap=cmap, title=title, dpi=dpi, level=level)

    def __repr__(self) -> str:
        s = self.summary
        rows, cols = self.shape
        return (f"Mosaic({cols}x{rows} px at {self.pixel_nm:.4g} nm/px = {cols * self.pixel_nm:.1f} x "
                f"{rows * self.pixel_nm:.1f} nm, {len(self.tiles)} tiles, {s.pairs} pairs: ok {s.ok}, "
                f"ambiguous {s.ambiguous}, no_match {s.no_match}, low_overlap {s.low_overlap}, outlier "
                f"{s.outlier}, sheared {s.sheared}; residual RMS {s.residual_rms_px:.3f} px, channels {sorted(self.channels)})")


def prior_uncertainty_for(calibration, *, time_s: float, field_nm: float | None = None) -> float:
    """Sigma (nm, per axis) of a tile's nominal position error implied by a calibration-error spread.

    ``calibration`` is what the user knows of the instrument, not its ground truth: a
    ``_core.scan.CalibrationErrorSpread`` (the bounds of the simulated chip's errors), a
    ``_core.scan.ChipGeometry`` (its ``params.errors`` and ``params.field_nm``), or an object with a
    ``.geometry`` (e.g. :class:`stmarray.Array`). Each bound is a uniform draw (chip_geometry.hpp),
    so it contributes bound / sqrt(3): the offset directly; the scale, rotation and creep times
    half the field (the largest command); the drift speed times ``time_s`` (bank time at the end
    of the scan, e.g. ``scan.end_time_s``: drift accumulates from the bank's start) over sqrt(2)
    for a uniform direction. Combined in quadrature. Pass the result as
    ``stitch(scan, prior_uncertainty_nm=...)``::

        mosaic = sa.stitch(scan, prior_uncertainty_nm=sa.stitching.prior_uncertainty_for(
            array, time_s=scan.end_time_s))
    """
    spread, field = calibration, field_nm
    geometry = getattr(calibration, "geometry", None)
    if geometry is not None:
        calibration = geometry
    params = getattr(calibration, "params", None)
    if params is not None:
        spread = params.errors
        field = params.field_nm if field is None else field
    else:
        spread = calibration
    if not hasattr(spread, "offset_max_nm"):
        raise TypeError(f"prior_uncertainty_for: {type(calibration).__name__} is not a CalibrationErrorSpread, "
                        f"ChipGeometry or object with .geometry")
    if field is None:
        raise ValueError("prior_uncertainty_for: give field_nm (the scanner field) with a bare spread")
    t = float(time_s)
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"prior_uncertainty_for: time_s must be >= 0 s, got {time_s!r}")
    half_field = 0.5 * float(field)
    r3 = math.sqrt(3.0)
    terms = (spread.offset_max_nm / r3,
             spread.scale_max / r3 * half_field,
             spread.rotation_max_rad / r3 * half_field,
             spread.creep_fraction_max / r3 * half_field,
             spread.drift_max_nm_per_s * t / (r3 * math.sqrt(2.0)))
    return float(math.sqrt(sum(v * v for v in terms)))
