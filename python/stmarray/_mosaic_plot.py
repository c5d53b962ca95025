"""Preview of a stitched mosaic: nm axes, a scale bar, a colour bar, markers on unused pairs.

Uses matplotlib's object API on an Agg canvas (no pyplot, no global backend switch), so it is
safe in headless runs and inside applications that use another backend. The file format is the
path's extension (any the Agg canvas writes: png, pdf, svg, jpg, tif, eps, ...; PNG for a path
without one); another extension is refused before anything is drawn.
"""

from __future__ import annotations

import math
import os

import numpy as np

_FLAG_STYLE = {  # marker, colour: why a pair was not used
    "ambiguous": ("X", "#1f77b4"),
    "no_match": ("s", "#7f7f7f"),
    "low_overlap": (".", "#bcbd22"),
    "outlier": ("D", "#d62728"),
    "sheared": ("^", "#9467bd"),
}


def nice_length(span: float) -> float:
    """The 1-2-5 number nearest below a fifth of ``span`` (scale bar length)."""
    target = span / 5.0
    if not (target > 0 and math.isfinite(target)):
        return 0.0
    e = math.floor(math.log10(target))
    for m in (5.0, 2.0, 1.0):
        if m * 10**e <= target:
            return m * 10**e
    return 10**e


def _tile_centres_nm(mosaic) -> np.ndarray:
    out = []
    for tile, tr in zip(mosaic.tiles, mosaic.transforms):
        rows, cols = tile.shape
        out.append(tr.to_mosaic_nm(((cols - 1) / 2, (rows - 1) / 2), tile.pixel_nm))
    return np.array(out).reshape(-1, 2)


def _plane_removed(img: np.ndarray, covered: np.ndarray, pixel_nm: float) -> np.ndarray:
    """img minus its least-squares plane over the covered pixels (SPM 'plane level' for display)."""
    rows, cols = np.nonzero(covered)
    if rows.size < 3:
        return img
    a = np.column_stack([np.ones(rows.size), cols * pixel_nm, rows * pixel_nm])
    coef, *_ = np.linalg.lstsq(a, np.asarray(img, dtype=float)[rows, cols], rcond=None)
    yy, xx = np.mgrid[0:img.shape[0], 0:img.shape[1]]
    return img - (coef[0] + coef[1] * xx * pixel_nm + coef[2] * yy * pixel_nm)


def plot_mosaic(mosaic, path=None, *, channel="height", show_flags=True, show_tiles=False, cmap="afmhot",
                title=None, dpi=150, level="plane"):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Polygon, Rectangle

    if path is not None:
        path = os.fspath(path)
        fmt = os.path.splitext(os.path.basename(path))[1][1:].lower() or "png"
        formats = FigureCanvasAgg.get_supported_filetypes()
        if fmt not in formats:
            raise ValueError(f"plot: cannot write '.{fmt}' ({path!r}); the extension names the format, one of "
                             f"{', '.join(sorted(formats))} (none: png). For Gwyddion files use Mosaic.save")

    if channel == "height":
        img, label = mosaic.height, "height (nm)"
    elif channel in mosaic.channels:
        img, label = mosaic.channels[channel], channel
    else:
        raise ValueError(f"plot: no channel '{channel}'; choose 'height' or one of {sorted(mosaic.channels)}")
    covered = mosaic.weight > 0
    if level == "plane":
        # The stitcher levels tiles against each other; the mosaic's own plane (sample tilt, the
        # controller's absolute z) is a gauge the overlaps cannot see and would swamp the lattice.
        img = _plane_removed(img, covered, mosaic.pixel_nm)
        label = "height, plane removed (nm)" if channel == "height" else f"{label}, plane removed"
    elif level != "none":
        raise ValueError(f"plot: level must be 'plane' or 'none', got {level!r}")
    data = np.ma.masked_where(~covered, img)
    finite = np.asarray(img)[covered]
    vmin, vmax = (np.percentile(finite, [0.5, 99.5]) if finite.size else (0.0, 1.0))

    rows, cols = mosaic.shape
    aspect = rows / max(cols, 1)
    fig = Figure(figsize=(7.0, max(3.0, 6.0 * aspect) + 0.6))
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    im = ax.imshow(data, cmap=cmap, origin="upper", extent=mosaic.extent_nm, vmin=vmin, vmax=vmax,
                   interpolation="nearest")
    ax.set_xlabel("x (nm)")
    ax.set_ylabel("y (nm)")
    fig.colorbar(im, ax=ax, label=label, shrink=0.85)

    if show_tiles:
        for tile, tr in zip(mosaic.tiles, mosaic.transforms):
            r, c = tile.shape
            corners = tr.to_mosaic_nm([(-0.5, -0.5), (c - 0.5, -0.5), (c - 0.5, r - 0.5), (-0.5, r - 0.5)],
                                      tile.pixel_nm)
            ax.add_patch(Polygon(corners, closed=True, fill=False, lw=0.5, ec="c", alpha=0.6))

    if show_flags and mosaic.pairs:
        centres = _tile_centres_nm(mosaic)
        for flag, (marker, colour) in _FLAG_STYLE.items():
            idx = [(p.i, p.j) for p in mosaic.pairs if p.flag == flag]
            if not idx:
                continue
            mid = np.array([(centres[i] + centres[j]) / 2 for i, j in idx])
            ax.scatter(mid[:, 0], mid[:, 1], marker=marker, s=40, c=colour, edgecolors="k", linewidths=0.5,
                       label=f"{flag} ({len(idx)})", zorder=3)
        if any(p.flag != "ok" for p in mosaic.pairs):
            ax.legend(loc="upper right", fontsize=7, framealpha=0.8, title="unused pairs", title_fontsize=7)

    left, right, bottom, top = mosaic.extent_nm
    bar = nice_length(right - left)
    if bar > 0:
        height = 0.012 * (bottom - top)
        x0, y0 = left + 0.05 * (right - left), bottom - 0.06 * (bottom - top)
        ax.add_patch(Rectangle((x0, y0), bar, height, fc="w", ec="k", lw=0.6, zorder=4))
        ax.text(x0 + bar / 2, y0 - 0.8 * height, f"{bar:g} nm", ha="center", va="bottom", color="w", fontsize=9,
                zorder=4, bbox=dict(fc="k", alpha=0.35, lw=0, pad=1.5))
    ax.set_xlim(left, right)
    ax.set_ylim(bottom, top)
    s = mosaic.summary
    ax.set_title(title if title is not None else
                 f"{len(mosaic.tiles)} tiles, {s.ok}/{s.pairs} pairs used, residual RMS {s.residual_rms_px:.3f} px",
                 fontsize=10)
    fig.tight_layout()
    if path is not None:
        parent = os.path.dirname(path)
        if parent:
            os.makedirs(parent, exist_ok=True)
        tmp = f"{path}.tmp.{os.getpid()}.{fmt}"
        try:
            fig.savefig(tmp, dpi=dpi, format=fmt)
            os.replace(tmp, path)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)
    return fig
