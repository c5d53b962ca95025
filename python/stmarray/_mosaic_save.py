"""Mosaic.save: a stitched mosaic's Gwyddion files and JSON sidecar, all or nothing.

Names, for ``path`` "out/mosaic.gsf" (".gsf" in any case) or the stem "out/mosaic":
mosaic.gsf (height, m), mosaic_weight.gsf, mosaic_<channel>.gsf, with tiles
mosaic_tile<id>_height.gsf / mosaic_tile<id>_<channel>.gsf, and mosaic.json. A path ending in
another file type's extension (.png, .json, .npz, ...) is refused: it is a mix-up with
Mosaic.plot or the sidecar, and the set would be named "c.png.gsf", "c.png.json". Any other dot
belongs to the stem ("run.v2" -> run.v2.gsf).

Order: every name is checked first (none may be a directory, the folder must be one); then the
whole set is written beside its final names (".pending"), the sidecar first, which checks what
it holds (metadata, seeds); only then does the old sidecar go, the files take their names and
the new sidecar comes last. So a save that fails before the renames leaves the set that was
there as it was, and one that fails during them (an OS error on a rename within one folder)
leaves no sidecar: no sidecar ever describes files it did not write.
"""

from __future__ import annotations

import numbers
import os
from typing import Callable, Iterator, Mapping

import numpy as np

from . import _core
from ._args import _flag
from .io import write_gsf

# Units from the project's naming convention (quantity_unit), for the GSF ZUnits of channels.
_UNIT_SUFFIXES = (("_A_per_m", "A/m"), ("_eV", "eV"), ("_nm", "nm"), ("_pA", "pA"), ("_nA", "nA"),
                  ("_A", "A"), ("_V", "V"), ("_S", "S"), ("_hz", "Hz"), ("_Hz", "Hz"))
# Extensions of files that a mosaic's set is not: images, documents, NumPy, text, the sidecar.
_OTHER_EXTENSIONS = frozenset({".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".gif", ".webp", ".pdf",
                               ".svg", ".eps", ".ps", ".json", ".npy", ".npz", ".csv", ".txt", ".gwy"})


def units_of(name: str) -> str:
    for suffix, unit in _UNIT_SUFFIXES:
        if name.endswith(suffix):
            return unit
    return ""


def gsf_stem(path: str) -> str:
    """The set's stem for ``path`` (module docstring); ValueError for a folder or another type."""
    stem = path[:-4] if path.lower().endswith(".gsf") else path
    if not os.path.basename(stem):
        raise ValueError(f"save: {path!r} names a directory; give a file name (e.g. 'out/mosaic.gsf')")
    ext = os.path.splitext(stem)[1]
    if ext.lower() in _OTHER_EXTENSIONS:
        raise ValueError(f"save: {path!r} ends in {ext!r}, but save writes Gwyddion files (.gsf) and a .json "
                         f"sidecar; give 'name.gsf' or the stem 'name' (for a picture: Mosaic.plot({path!r}))")
    return stem


def _check_folder(folder: str, path: str) -> None:
    """The nearest existing ancestor of ``folder`` must be a folder (makedirs would say "File exists")."""
    here = os.path.abspath(folder)
    while not os.path.exists(here):
        parent = os.path.dirname(here)
        if parent == here:
            return
        here = parent
    if not os.path.isdir(here):
        raise NotADirectoryError(f"save: '{here}' is a file, not a folder, so it cannot hold {path!r}")


def _gsf_files(mosaic, stem: str, units: Mapping[str, str], tiles: bool
               ) -> Iterator[tuple[str, Callable[[], np.ndarray], dict]]:
    """(final name, image maker, write_gsf keywords) of every GSF file of the set, images made lazily."""
    at = dict(pixel_nm=mosaic.pixel_nm, origin_nm=mosaic.origin_nm)
    yield stem + ".gsf", lambda: mosaic.height * np.float32(1e-9), dict(at, title="mosaic height", z_units="m")
    yield stem + "_weight.gsf", lambda: mosaic.weight, dict(at, title="mosaic weight", z_units="")
    for name, img in mosaic.channels.items():
        yield (f"{stem}_{name}.gsf", lambda img=img: img,
               dict(at, title=f"mosaic {name}", z_units=units.get(name, units_of(name))))
    if not tiles:
        return
    for tile, tr in zip(mosaic.tiles, mosaic.transforms):
        extra = {"Id": tr.id, "Tip": tr.tip, "Scale": repr(tr.scale), "RotationRad": repr(tr.rotation_rad)}
        base = f"{stem}_tile{tr.id}"
        placed = dict(pixel_nm=tile.pixel_nm, origin_nm=tr.translation_nm, extra=extra)
        yield (base + "_height.gsf", lambda tile=tile: tile.height_nm * np.float32(1e-9),
               dict(placed, title=f"tile {tr.id} height", z_units="m"))
        for name, img in tile.channels.items():
            yield (f"{base}_{name}.gsf", lambda img=img: img,
                   dict(placed, title=f"tile {tr.id} {name}", z_units=units.get(name, units_of(name))))


def _remove_pending(finals) -> None:
    for final in finals:
        if os.path.isfile(final + ".pending"):
            os.remove(final + ".pending")


def save_mosaic(mosaic, path, *, metadata=None, seeds=None, channel_units=None, tiles=False) -> list[str]:
    path = os.fspath(path)
    stem = gsf_stem(path)
    tiles = _flag("tiles", tiles)
    units = dict(channel_units or {})
    for name, value in dict(seeds or {}).items():
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not 0 <= value < 2**64:
            raise ValueError(f"seeds[{name!r}] must be an integer in [0, 2**64), got {value!r}")
    for name, unit in units.items():
        if not isinstance(unit, str) or "\n" in unit or "\r" in unit:
            raise ValueError(f"channel_units[{name!r}] must be a one-line str, got {unit!r}")
    files = list(_gsf_files(mosaic, stem, units, tiles))
    sidecar = stem + ".json"
    finals = [final for final, _, _ in files] + [sidecar]
    if len(set(finals)) != len(finals):
        twice = sorted({f for f in finals if finals.count(f) > 1})
        raise ValueError(f"save: the set would write {twice} twice (a channel named like a tile file?)")
    parent = os.path.dirname(stem)
    if parent:
        _check_folder(parent, path)
    for name in finals + [f + ".pending" for f in finals]:
        if os.path.isdir(name):
            raise IsADirectoryError(f"save: {name!r} is a directory, and the set needs that name for a file; "
                                    f"move it or save under another name (nothing was written)")
    if parent:
        os.makedirs(parent, exist_ok=True)

    staged: list[str] = []
    _core.stitch.write_stitch_sidecar(sidecar + ".pending", mosaic._result, metadata, seeds)
    try:
        for final, image, kw in files:
            write_gsf(final + ".pending", image(), **kw)
            staged.append(final)
    except BaseException:
        _remove_pending(staged + [sidecar])
        raise
    try:
        if os.path.exists(sidecar):
            os.remove(sidecar)
        for final in staged:
            os.replace(final + ".pending", final)
        os.replace(sidecar + ".pending", sidecar)
    except BaseException:
        _remove_pending(staged + [sidecar])  # what is not in place yet
        raise
    return staged + [sidecar]
