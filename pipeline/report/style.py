"""The one figure style of Boresight, and the one way to save a figure.

Every figure of every analysis goes through this module::

    from pipeline.report.style import new_figure, save_figure, axis_label

    fig, ax = new_figure()                      # style applied, Agg backend
    ax.plot(bins, dcp_mm, marker="o")
    ax.set_xlabel(axis_label("Bin (3 s)"))
    ax.set_ylabel(axis_label("Distance from Center Point", "mm"))
    res.figures += save_figure(fig, study.name, "settling_trend",
                               caption="Fig. 6.1: Distance from Center Point per 3 s bin ...")

:func:`save_figure` writes ``reports/<study>/figures/<name>.png`` (300 dpi, losslessly
compacted) and ``<name>.svg`` (vectors; rasterised artists embedded at 150 dpi), plus
``<name>.json`` holding the caption that the HTML report prints under the figure, and returns
the two image paths relative to ``reports/<study>/`` (what ``AnalysisResult.figures`` holds).
The figure is laid out and measured once for both files (:func:`_layout_once`): with
constrained layout on a grid of shared axes, that layout was most of the time a figure took. Output is deterministic: the SVG hash salt is fixed and no
date or software string is written into either file, so an unchanged analysis gives identical
figure bytes (checked in tests/test_report_style.py). Files are written atomically.

Rules the style encodes (DESIGN.md section 4, rule 6): axis labels carry their unit in
parentheses (:func:`axis_label`), a figure has a caption, and colours for condition levels come
from one fixed, colour-blind-safe cycle (Okabe and Ito 2008) so a level keeps its colour across
figures of a study (:func:`level_colors`).

References
----------
Okabe, M. and Ito, K. (2008). Color Universal Design (CUD): how to make figures and
presentations that are friendly to colorblind people. https://jfly.uni-koeln.de/color/
"""

from __future__ import annotations

import contextlib
import io
import threading

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402

from .. import paths  # noqa: E402
from ..store import atomic_write_bytes, write_json  # noqa: E402

__all__ = [
    "apply_style",
    "new_figure",
    "save_figure",
    "axis_label",
    "level_colors",
    "PanelGrid",
    "PALETTE",
    "DPI",
    "FIGSIZE_SINGLE_IN",
    "FIGSIZE_DOUBLE_IN",
]

#: raster resolution of every PNG, dots per inch
DPI = 300
#: resolution of the rasterised artists (dense scatters, long traces) inside an SVG, dots per
#: inch: the SVG keeps axes, text and lines as vectors; its point clouds are a raster layer,
#: and the 300 dpi PNG beside it is the print version of the same figure
SVG_RASTER_DPI = 150
#: one-column and two-column figure sizes, inches (width, height)
FIGSIZE_SINGLE_IN = (3.5, 2.6)
FIGSIZE_DOUBLE_IN = (7.0, 3.2)
#: Okabe-Ito colour-blind-safe cycle (black last, used for fits and references)
PALETTE = ["#0072B2", "#E69F00", "#009E73", "#D55E00", "#CC79A7", "#56B4E9", "#F0E442", "#000000"]

#: fixed SVG id salt: the same figure gives the same SVG bytes
SVG_HASHSALT = "boresight"
#: no timestamps, no version strings in files
SVG_METADATA = {"Date": None, "Creator": None}  # SVG calls the software "Creator"
PNG_METADATA = {"Software": None}

STYLE = {
    "figure.dpi": 100,
    "savefig.dpi": DPI,
    "savefig.bbox": "tight",
    "savefig.pad_inches": 0.03,
    "figure.figsize": FIGSIZE_SINGLE_IN,
    "figure.constrained_layout.use": True,
    "font.family": "DejaVu Sans",
    "font.size": 8,
    "axes.titlesize": 9,
    "axes.labelsize": 8,
    "xtick.labelsize": 7,
    "ytick.labelsize": 7,
    "legend.fontsize": 7,
    "legend.frameon": False,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.5,
    "lines.linewidth": 1.2,
    "lines.markersize": 4,
    "axes.prop_cycle": matplotlib.cycler(color=PALETTE),
    "image.cmap": "viridis",
    "svg.hashsalt": SVG_HASHSALT,
    "svg.fonttype": "path",
    "path.simplify": True,
}


def apply_style() -> None:
    """Set Boresight's rcParams (idempotent); :func:`new_figure` calls it."""
    matplotlib.rcParams.update(STYLE)


def new_figure(
    nrows: int = 1,
    ncols: int = 1,
    width: str | float = "single",
    height_in: float | None = None,
    **subplots_kw,
):
    """A styled figure and its axes, as ``plt.subplots`` returns them.

    Parameters
    ----------
    nrows, ncols : int
        Grid of axes.
    width : {"single", "double"} or float
        One-column (3.5 in) or two-column (7 in) width, or a width in inches.
    height_in : float, optional
        Height in inches; by default the style's height, times ``nrows`` beyond one row.
    **subplots_kw
        Passed to ``plt.subplots`` (``sharex``, ``sharey``, ``subplot_kw`` ...).
    """
    apply_style()
    if width == "single":
        w, h = FIGSIZE_SINGLE_IN
    elif width == "double":
        w, h = FIGSIZE_DOUBLE_IN
    else:
        w, h = float(width), FIGSIZE_SINGLE_IN[1]
    if height_in is None:
        height_in = h * max(1, nrows) if nrows > 1 else h
    return plt.subplots(nrows, ncols, figsize=(w, height_in), **subplots_kw)


def axis_label(quantity: str, unit: str | None = None) -> str:
    """``"Distance from Center Point (mm)"``: the quantity with its unit in parentheses."""
    return f"{quantity} ({unit})" if unit else quantity


def level_colors(levels) -> dict:
    """Fixed colour per factor level, in the order given (cycles past eight levels)."""
    return {lv: PALETTE[i % len(PALETTE)] for i, lv in enumerate(levels)}


def _tick_labels(ticks) -> list[str]:
    """Tick labels with as many decimals as the ticks need (the same for all, as
    matplotlib's ScalarFormatter writes them), with a minus sign for negative values."""
    import numpy as np

    t = np.asarray(ticks, float)
    dec = next((k for k in range(12) if np.allclose(np.round(t, k), t, rtol=0, atol=1e-9)), 12)
    out = [f"{v:.{dec}f}" for v in t]
    return [("\N{MINUS SIGN}" + x[1:]) if x.startswith("-") else x for x in out]


class PanelGrid:
    """Small multiples in one Axes: ``nrows x ncols`` square panels that all show the data
    window ``[-lim, lim]²`` at the same scale (equal aspect), each with its own frame, grid,
    ticks and title, the tick labels on the bottom row and the left column.

    It looks like a grid of shared, equal-aspect Axes, and costs what one Axes costs: on the
    15-panel direction figures (thesis figs. 6.5, 6.6, 6.8) the Axes' own layout and tick
    bookkeeping, repeated for the layout, the PNG and the SVG, took most of the figure's time.
    Panel ``(i, j)`` (row ``i`` from the top, column ``j``) is centred at :meth:`centre`; its
    data are drawn shifted by that centre. A point outside the window is left out
    (:meth:`scatter`), a line is clipped to the panel (:meth:`plot`), as an Axes would clip.
    """

    def __init__(
        self,
        nrows: int,
        ncols: int,
        lim: float,
        width: str | float = "double",
        height_in: float | None = None,
        hgap: float = 0.18,
        vgap: float = 0.32,
        nticks: int = 4,
    ):
        import numpy as np
        from matplotlib.ticker import MaxNLocator

        self.nrows, self.ncols, self.lim = int(nrows), int(ncols), float(lim)
        self.fig, self.ax = new_figure(width=width, height_in=height_in)
        ticks = MaxNLocator(nbins=nticks, steps=[1, 2, 2.5, 5, 10]).tick_values(-lim, lim)
        self.ticks = ticks[(ticks >= -lim - 1e-12 * lim) & (ticks <= lim + 1e-12 * lim)]
        side = 2.0 * self.lim
        self._cx = np.arange(self.ncols) * side * (1.0 + hgap)
        self._cy = (self.nrows - 1 - np.arange(self.nrows)) * side * (1.0 + vgap)
        self._points: list = []

    def centre(self, i: int, j: int) -> tuple[float, float]:
        """Data coordinates of the centre of panel ``(i, j)``."""
        return float(self._cx[j]), float(self._cy[i])

    def scatter(self, i: int, j: int, x, y) -> None:
        """Points of panel ``(i, j)`` (drawn by :meth:`finish`, all panels in one scatter);
        points outside the window are left out."""
        import numpy as np

        x, y = np.asarray(x, float), np.asarray(y, float)
        ok = (np.abs(x) <= self.lim) & (np.abs(y) <= self.lim)
        cx, cy = self.centre(i, j)
        self._points.append((x[ok] + cx, y[ok] + cy))

    def plot(self, i: int, j: int, x, y, *args, **kw):
        """``Axes.plot`` in panel ``(i, j)``'s coordinates, clipped to the panel."""
        import numpy as np
        from matplotlib.patches import Rectangle

        cx, cy = self.centre(i, j)
        lines = self.ax.plot(np.asarray(x, float) + cx, np.asarray(y, float) + cy, *args, **kw)
        box = Rectangle(
            (cx - self.lim, cy - self.lim), 2 * self.lim, 2 * self.lim, transform=self.ax.transData
        )
        for ln in lines:
            ln.set_clip_path(box)
        return lines

    def title(self, i: int, j: int, text: str, fontsize: float = 7) -> None:
        cx, cy = self.centre(i, j)
        self.ax.annotate(
            text,
            (cx, cy + self.lim),
            xytext=(0, 3),
            textcoords="offset points",
            ha="center",
            va="bottom",
            fontsize=fontsize,
            annotation_clip=False,
        )

    def finish(self, xlabel: str, ylabel: str, **scatter_kw) -> None:
        """Draw the points (one rasterised scatter, ``scatter_kw`` its style), the frames
        (left and bottom, as the style's Axes have), grid lines, ticks, tick labels and the
        axis labels."""
        import numpy as np
        from matplotlib.collections import LineCollection
        from matplotlib.markers import TICKDOWN, TICKLEFT
        from matplotlib.ticker import FixedFormatter, FixedLocator

        rc = matplotlib.rcParams
        ax, lim, t = self.ax, self.lim, self.ticks
        if self._points:
            x = np.concatenate([p[0] for p in self._points])
            y = np.concatenate([p[1] for p in self._points])
            ax.scatter(x, y, **{"rasterized": True, **scatter_kw})
        grid, frames, tx, ty = [], [], [], []
        for cy in self._cy:
            for cx in self._cx:
                x0, y0, x1, y1 = cx - lim, cy - lim, cx + lim, cy + lim
                grid += [[(cx + v, y0), (cx + v, y1)] for v in t]
                grid += [[(x0, cy + v), (x1, cy + v)] for v in t]
                frames.append([(x0, y1), (x0, y0), (x1, y0)])
                tx += [(cx + v, y0) for v in t]
                ty += [(x0, cy + v) for v in t]
        ax.add_collection(
            LineCollection(
                grid,
                colors=rc["grid.color"],
                linewidths=rc["grid.linewidth"],
                alpha=rc["grid.alpha"],
                zorder=0.5,
            )
        )
        ax.add_collection(
            LineCollection(frames, colors=rc["axes.edgecolor"], linewidths=rc["axes.linewidth"])
        )
        for pts, marker, kind in ((tx, TICKDOWN, "xtick"), (ty, TICKLEFT, "ytick")):
            a = np.asarray(pts, float)
            ax.plot(
                a[:, 0],
                a[:, 1],
                ls="none",
                marker=marker,
                markersize=rc[f"{kind}.major.size"],
                markeredgewidth=rc[f"{kind}.major.width"],
                color=rc[f"{kind}.color"],
                clip_on=False,
            )
        ax.grid(False)
        for sp in ax.spines.values():
            sp.set_visible(False)
        labels = _tick_labels(t)
        ax.xaxis.set_major_locator(FixedLocator(np.concatenate([cx + t for cx in self._cx])))
        ax.xaxis.set_major_formatter(FixedFormatter(labels * self.ncols))
        ax.yaxis.set_major_locator(FixedLocator(np.concatenate([cy + t for cy in self._cy])))
        ax.yaxis.set_major_formatter(FixedFormatter(labels * self.nrows))
        ax.minorticks_off()
        # the Axes' own tick marks would double the panels' (drawn above): labels only, at
        # the distance from the frame they have in a plain Axes
        pad = rc["xtick.major.size"] + rc["xtick.major.pad"]
        ax.tick_params(length=0, pad=pad)
        ax.set_xlim(self._cx[0] - lim, self._cx[-1] + lim)
        ax.set_ylim(self._cy[-1] - lim, self._cy[0] + lim)
        ax.set_aspect("equal")
        ax.set_xlabel(xlabel)
        ax.set_ylabel(ylabel)


def minor_ticks_as_marks(axes) -> None:
    """Draw the unlabelled minor ticks of each Axes in ``axes`` (x and y) as one line of tick
    markers per axis, at the places, size, width, colour and direction of the Axis' own minor
    ticks, and switch those off.

    On a log axis matplotlib places eight minor ticks per decade, unlabelled when the axis
    spans more than a decade; each is a Tick of five artists that the layout and every saved
    file position and label again (the log-log spectrum figure's 70 minor ticks per y axis
    were half its drawing time). The marks are the same pixels, drawn once (the posture
    spectra and the Monte Carlo log-scale figures use it; tests/test_figures_posture_drawing.py
    compares the pixels). The view limits
    are fixed first (as autoscaling left them), so the ticks are where the Axis put them;
    minor ticks that carry a label are left to the Axis. Shared axes share their locators:
    every Axes of a group is passed in one call.
    """
    import numpy as np
    from matplotlib.lines import Line2D
    from matplotlib.ticker import NullLocator

    axes = list(np.atleast_1d(axes).ravel())
    for ax in axes:
        ax.set_xlim(ax.get_xlim())
        ax.set_ylim(ax.get_ylim())
    marks, off = [], []
    for ax in axes:
        for axis, name in ((ax.xaxis, "x"), (ax.yaxis, "y")):
            if isinstance(axis.get_minor_locator(), NullLocator):
                continue
            lo, hi = sorted(axis.get_view_interval())
            locs = np.asarray(axis.get_minorticklocs(), float)
            locs = locs[(locs >= lo) & (locs <= hi)]
            if any(axis.minor.formatter.format_ticks(locs)):
                continue  # labelled minor ticks: the Axis draws them
            tick = axis.get_minor_ticks(1)[0]
            for line, which, at in ((tick.tick1line, "tick1", 0.0), (tick.tick2line, "tick2", 1.0)):
                if not (line.get_visible() and len(locs)):
                    continue
                other = np.full(len(locs), at)
                xy = (locs, other) if name == "x" else (other, locs)
                tf = ax.get_xaxis_transform(which) if name == "x" else ax.get_yaxis_transform(which)
                m = Line2D(
                    *xy,
                    transform=tf,
                    linestyle="none",
                    marker=line.get_marker(),
                    markersize=line.get_markersize(),
                    markeredgewidth=line.get_markeredgewidth(),
                    color=line.get_color(),
                    clip_on=False,
                    zorder=axis.get_zorder(),
                )
                m.set_in_layout(False)  # as tick marks: not part of the tight bounding box
                marks.append((ax, m))
            off.append(axis)
    for ax, m in marks:
        ax.add_artist(m)
    for axis in off:
        axis.set_minor_locator(NullLocator())


#: most colours a PNG keeps: a figure with more is quantised to this many (a palette PNG)
PNG_COLOURS = 256
#: zlib level of the written PNGs (9 makes the palette PNGs of the dense figures 5 % smaller
#: and takes five times longer)
PNG_COMPRESS_LEVEL = 6


def _colour_keys(rgba, nch: int):
    """One number per pixel of ``rgba`` (an (H, W, 4) uint8 array): its first ``nch`` channels
    packed from the most significant byte (red first), so the numbers sort as the colours do
    channel by channel."""
    import numpy as np

    key = np.ascontiguousarray(rgba).view(">u4")[..., 0].astype(np.uint32)
    return key >> np.uint32(8) if nch == 3 else key


def _palette_image(im):
    """``im`` (RGB or RGBA) as a palette image of at most :data:`PNG_COLOURS` colours.

    A figure with that many colours or fewer keeps exactly its pixels. One with more
    (antialiased edges of translucent points, colour maps) keeps its 128 most frequent colours
    exactly (background, text, lines, the palette's colours) and adds a 128-colour palette of
    the rest (Pillow's fast octree); every other colour becomes its nearest palette colour
    (no dithering). A channel of a rare colour moves by at most about 15 of 255 on line and
    scatter figures; tests/test_report_style.py measures it."""
    import numpy as np

    nch = len(im.mode)
    rgba = np.asarray(im if im.mode == "RGBA" else im.convert("RGBA"))
    return _palette_of(rgba, nch, lambda: im)


def _palette_of(rgba, nch: int, image):
    """The palette image of :func:`_palette_image` from the pixels ``rgba`` ((H, W, 4) uint8)
    keeping ``nch`` channels (3: RGB, the alpha channel is left out; 4: RGBA); ``image()``
    gives the same pixels as a Pillow image of that mode (for the octree quantiser, only
    called when there are more than :data:`PNG_COLOURS` colours).

    The colours are counted with one sort of the pixels that are not the first pixel's colour
    (the background of a figure: most of its pixels), and each pixel finds its palette index
    in a table indexed by its colour (RGB) or by a binary search of the sorted colours (RGBA)."""
    import numpy as np
    from PIL import Image

    h, w = rgba.shape[:2]
    key = _colour_keys(rgba, nch).ravel()
    bg = key[0]
    others = key[key != bg]
    keys, counts = np.unique(others, return_counts=True)
    at = int(np.searchsorted(keys, bg))
    keys = np.insert(keys, at, bg)
    counts = np.insert(counts, at, key.size - others.size)
    shifts = np.array([8 * (nch - 1 - k) for k in range(nch)], dtype=np.uint32)
    px = ((keys[:, None] >> shifts) & 255).astype(np.int32)  # the colours, (U, channels)
    mode = "RGBA" if nch == 4 else "RGB"
    if len(keys) <= PNG_COLOURS:
        palette, near = px, np.arange(len(keys))
    else:
        top = px[np.argsort(-counts, kind="stable")[: PNG_COLOURS // 2]]
        q = image().quantize(
            PNG_COLOURS // 2, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE
        )
        used = np.flatnonzero(np.asarray(q.histogram(), dtype=np.int64))  # counts per index
        rest = np.array(q.getpalette(rawmode=mode), dtype=np.int32).reshape(-1, nch)[used]
        palette = np.unique(np.concatenate([top, rest]), axis=0)
        near = _nearest(px, palette)
    if nch == 3:  # 2**24 possible keys: a table of 16 MB, only its used pages touched
        table = np.zeros(1 << 24, dtype=np.uint8)
        table[keys] = near
        idx = table[key]
    else:
        idx = near.astype(np.uint8)[np.searchsorted(keys, key)]
    out = Image.frombuffer("P", (w, h), idx.astype(np.uint8).tobytes(), "raw", "P", 0, 1)
    out.putpalette(palette.astype(np.uint8).tobytes(), rawmode=mode)
    return out


def _nearest(px, palette):
    """Index of the nearest ``palette`` colour (squared distance; the first of equals) for each
    colour of ``px``; integers, so exact in float64: ``|p|^2 - 2 x.p`` orders the palette as
    ``|x - p|^2`` does for each ``x``."""
    import numpy as np

    p = palette.astype(np.float64)
    d = (p * p).sum(axis=1)[None, :] - 2.0 * (px.astype(np.float64) @ p.T)
    return d.argmin(axis=1)


def _png_bytes(im, dpi: int | None) -> bytes:
    """``im`` written as a PNG at :data:`PNG_COMPRESS_LEVEL`, with a pHYs chunk for ``dpi``
    (none if ``None``) and no text chunk."""
    buf = io.BytesIO()
    kw = {"dpi": (dpi, dpi)} if dpi else {}
    im.save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL, **kw)
    return buf.getvalue()


def _compact_rgba(rgba, dpi: int | None = DPI) -> bytes:
    """The pixels ``rgba`` ((H, W, 4) uint8, as Agg renders a figure) as a compact PNG: RGB
    when every pixel is opaque (the figure background is), then as a palette image
    (:func:`_palette_image`: exactly its pixels when it has at most 256 colours)."""
    import numpy as np
    from PIL import Image

    h, w = rgba.shape[:2]
    nch = 3 if (rgba[..., 3] == 255).all() else 4

    def image():
        im = Image.frombuffer("RGBA", (w, h), np.ascontiguousarray(rgba), "raw", "RGBA", 0, 1)
        return im.convert("RGB") if nch == 3 else im

    return _png_bytes(_palette_of(rgba, nch, image), dpi)


def _compact_png(data: bytes, dpi: int | None = DPI) -> bytes:
    """The PNG ``data`` (as matplotlib writes it: RGBA) stored as :func:`_compact_rgba` stores
    a figure's pixels; the ``dpi`` pHYs chunk (300) is written and no text chunk."""
    import numpy as np
    from PIL import Image

    with Image.open(io.BytesIO(data)) as im:
        im.load()
        rgba = np.asarray(im if im.mode == "RGBA" else im.convert("RGBA"))
    return _compact_rgba(rgba, dpi)


_SVG_PNG = None


def _compact_svg(svg: bytes) -> bytes:
    """The SVG with each embedded raster layer (a base64 PNG) stored as
    :func:`_compact_png` stores a figure, without a dpi chunk (its size is in the SVG)."""
    import base64
    import re

    global _SVG_PNG
    if _SVG_PNG is None:
        _SVG_PNG = re.compile(rb"(data:image/png;base64,\n)([A-Za-z0-9+/=]+)")

    def one(m):
        png = _compact_png(base64.b64decode(m.group(2)), dpi=None)
        return m.group(1) + base64.b64encode(png)

    return _SVG_PNG.sub(one, svg)


def save_figure(fig, study: str, name: str, caption: str = "", close: bool = True) -> list[str]:
    """Write ``reports/<study>/figures/<name>.png`` (300 dpi) and ``.svg`` deterministically.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure; closed afterwards unless ``close=False``.
    study : str
        Study name (the report folder).
    name : str
        File stem, e.g. ``"settling_trend"``; letters, digits, ``-``, ``_`` and ``.``.
    caption : str
        Printed under the figure in the HTML report (stored in ``<name>.json``).

    Returns
    -------
    list of str
        ``["figures/<name>.png", "figures/<name>.svg"]``, relative to ``reports/<study>/``.
    """
    import re

    if not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise ValueError(f"figure name {name!r}: use letters, digits, '-', '_' and '.'")
    out = paths.figures_dir(study)
    rel = []
    engine = fig.get_layout_engine()
    with _text_layouts_kept():
        _save_png_svg(fig, out, name, engine, rel)
    write_json(out / f"{name}.json", {"name": name, "caption": caption, "files": rel})
    if close:
        plt.close(fig)
    return rel


def _save_png_svg(fig, out, name: str, engine, rel: list) -> None:
    """Lay ``fig`` out once, write its PNG and SVG into ``out`` (their paths appended to
    ``rel``) and give it back its layout ``engine``."""
    bbox = _layout_once(fig)
    try:
        # no layout rcParams while saving: savefig, leaving, sets the layout engine it found
        # (None) again, which would otherwise bring constrained layout back for the SVG
        with matplotlib.rc_context({"svg.hashsalt": SVG_HASHSALT, **_NO_LAYOUT}):
            # the PNG: Agg's pixels taken from its buffer ("raw"), compacted once (not
            # written as a PNG by savefig, decoded and written again)
            grab = _Grab()
            fig.savefig(grab, format="raw", dpi=DPI, bbox_inches=bbox)
            atomic_write_bytes(out / f"{name}.png", _compact_rgba(grab.pixels(), DPI))
            rel.append(f"figures/{name}.png")
            buf = io.BytesIO()
            fig.savefig(
                buf, format="svg", dpi=SVG_RASTER_DPI, metadata=SVG_METADATA, bbox_inches=bbox
            )
            atomic_write_bytes(out / f"{name}.svg", _compact_svg(buf.getvalue()))
            rel.append(f"figures/{name}.svg")
    finally:
        _set_layout_engine(fig, engine)


def _text_key(text, renderer):
    """What a text's layout (:meth:`matplotlib.text.Text._get_layout`: its lines, their
    widths, ascents and descents, and the aligned, rotated box about its anchor) is computed
    from: the string, the font, the line spacing, alignments, rotation, mathtext and TeX
    switches, the figure's dpi and the kind and dpi of the renderer that measures it
    (``None`` for a wrapped text, whose lines depend on where it stands)."""
    if text.get_wrap():
        return None
    fp = text.get_fontproperties()
    inner = getattr(renderer, "_renderer", None)  # the mixed-mode renderer's current one
    return (
        type(renderer),
        type(inner),
        getattr(renderer, "dpi", None),
        getattr(inner, "dpi", None),
        text.get_figure(root=True).dpi,
        text.get_text(),
        tuple(fp.get_family()),
        fp.get_style(),
        fp.get_variant(),
        fp.get_weight(),
        fp.get_stretch(),
        fp.get_size(),
        fp.get_file(),
        fp.get_math_fontfamily(),
        text.get_usetex(),
        text.get_parse_math(),
        text._linespacing,
        text._get_multialignment(),
        text.get_rotation(),
        text.get_rotation_mode(),
        text.get_horizontalalignment(),
        text.get_verticalalignment(),
        text.get_fontfeatures(),
        text.get_language(),
    )


@contextlib.contextmanager
def _text_layouts_kept():
    """Within the block, each text layout is computed once per key (:func:`_text_key`).

    Saving a figure lays out every text (tick labels above all) about six times: twice in
    constrained layout, in the draw that measures the tight box, for that box, in the PNG
    and in the SVG; each time matplotlib shapes the string again (its metrics cache is per
    renderer, and the PNG's renderer is another than the layout's). The layout is a function
    of the key, so keeping it changes no pixel (tests/test_report_style.py renders with and
    without). Only for the block: the figure is not changed between its passes. One block at
    a time (a lock): two threads saving at once would otherwise put back each other's
    method in the wrong order.

    Mathtext (log-axis tick labels above all) is parsed once per expression, output kind,
    dpi, font, antialiasing, hinting and mathtext rcParams, and kept across saves
    (:data:`_MATH_KEPT`): matplotlib keeps its parses per renderer, and every save makes new
    renderers, so each label was parsed again three to six times per figure. A parse is a
    function of that key (the parser itself is one per class), and its result is only read.

    Each Axis' ticks are updated once per :func:`_ticks_key` (view interval, tick space,
    locators, formatters, scale): matplotlib updates them (places, labels, which to draw) on
    every query, and constrained layout, the tight box, the spines and each file ask every
    Axis, and every shared Axis its siblings, again (30 updates per Axis in one save of a
    figure of three shared Axes). An Axis' last update is kept with the attributes its
    locators and formatters had after it (shared Axes share those, and a formatter keeps the
    places it labelled last); a query with the same key gets the same ticks and puts those
    attributes back, a new key updates again. The ticks hold what the last update set, so
    nothing else is kept."""
    from matplotlib.axis import Axis
    from matplotlib.mathtext import MathTextParser
    from matplotlib.text import Text

    with _LAYOUT_LOCK:
        layout = Text._get_layout
        parse = MathTextParser._parse_cached
        kept: dict = {}

        def kept_layout(self, renderer):
            key = _text_key(self, renderer)
            if key is None:
                return layout(self, renderer)
            got = kept.get(key)
            if got is None:
                got = kept[key] = layout(self, renderer)
            return got

        def kept_parse(self, s, dpi, prop, antialiased, load_glyph_flags):
            rc = tuple(
                (k, repr(v)) for k, v in matplotlib.rcParams.items() if k.startswith("mathtext.")
            )
            key = (self._output_type, s, dpi, prop, antialiased, load_glyph_flags, rc)
            got = _MATH_KEPT.get(key)
            if got is None:
                if len(_MATH_KEPT) >= 512:
                    _MATH_KEPT.clear()
                got = _MATH_KEPT[key] = parse(self, s, dpi, prop, antialiased, load_glyph_flags)
            return got

        update = Axis._update_ticks
        last: dict = {}

        def kept_ticks(self):
            key = _ticks_key(self)
            if key is None:
                return update(self)
            got = last.get(id(self))
            if got is not None and got[1] == key:
                for obj, state in got[3]:
                    obj.__dict__.update(state)
                return list(got[2])
            ticks = update(self)
            # the objects whose ids the key holds stay alive with it: no other object can
            # take one of those ids while the key is kept
            last[id(self)] = (_key_objects(self), key, list(ticks), _ticker_states(self))
            return ticks

        Text._get_layout = kept_layout  # type: ignore[method-assign]
        MathTextParser._parse_cached = kept_parse  # type: ignore[method-assign]
        Axis._update_ticks = kept_ticks  # type: ignore[method-assign]
        try:
            yield
        finally:
            Text._get_layout = layout  # type: ignore[method-assign]
            MathTextParser._parse_cached = parse  # type: ignore[method-assign]
            Axis._update_ticks = update  # type: ignore[method-assign]


def _ticks_key(axis):
    """What :meth:`matplotlib.axis.Axis._update_ticks` (the tick places, labels and the
    ticks to draw) is computed from besides the tick settings: the locators, formatters and
    scale in use, the Axis' tick lists, and the view interval and the number of ticks that fit
    along (:meth:`~matplotlib.axis.Axis.get_tick_space`, the only size an automatic locator
    asks for) of the Axis and of each Axis its locators and formatters ask (a shared Axis
    shares them with the Axis they were set on); ``None`` (not kept) for a 3D Axes or an Axis
    without a tick space."""
    if axis.axes.name == "3d":
        return None
    objs = (axis.major.locator, axis.major.formatter, axis.minor.locator, axis.minor.formatter)
    asked = [axis] + [o.axis for o in objs if o.axis is not None and o.axis is not axis]
    key: list = [id(o) for o in objs]
    key += [id(axis._scale), id(axis.__dict__.get("majorTicks"))]
    key.append(id(axis.__dict__.get("minorTicks")))
    for a in dict.fromkeys(asked):  # each once, in order
        lo, hi = a.get_view_interval()  # first, as matplotlib's own: it may autoscale
        try:
            space = a.get_tick_space()
        except NotImplementedError:
            return None
        key += [id(a), float(lo), float(hi), space]
    return tuple(key)


def _key_objects(axis) -> list:
    """The objects whose ids :func:`_ticks_key` takes."""
    objs = [axis.major.locator, axis.major.formatter, axis.minor.locator, axis.minor.formatter]
    objs += [axis, axis._scale, axis.__dict__.get("majorTicks"), axis.__dict__.get("minorTicks")]
    return objs + [o.axis for o in objs[:4]]


def _ticker_states(axis) -> list:
    """The attributes of the axis' locators and formatters as a tick update left them (a
    formatter keeps the places it last labelled, e.g. for its offset; shared axes share them)."""
    objs = (axis.major.locator, axis.major.formatter, axis.minor.locator, axis.minor.formatter)
    return [(o, dict(o.__dict__)) for o in objs]


#: mathtext parses kept between saves (:func:`_text_layouts_kept`)
_MATH_KEPT: dict = {}


#: held while the text layouts are kept (:func:`_text_layouts_kept`)
_LAYOUT_LOCK = threading.RLock()


class _Grab(io.BytesIO):
    """A file for ``savefig(format="raw")``: keeps the Agg buffer it is given (a (H, W, 4)
    memoryview of the renderer's RGBA pixels) instead of copying it into bytes."""

    def __init__(self):
        super().__init__()
        self._view = None

    def write(self, data) -> int:
        self._view = data
        return len(data)

    def pixels(self):
        """The pixels, (H, W, 4) uint8, a copy."""
        import numpy as np

        if self._view is None:
            raise RuntimeError("savefig wrote no pixels")
        return np.array(self._view, dtype=np.uint8, copy=True)


#: rcParams under which ``set_layout_engine(None)`` means no layout engine
_NO_LAYOUT = {"figure.autolayout": False, "figure.constrained_layout.use": False}


def _layout_once(fig):
    """Lay the figure out once, as ``savefig`` does at 300 dpi, and return the area to save.

    ``savefig`` with ``bbox_inches="tight"`` and a layout engine draws the figure once to lay
    it out and measure it, and again to render it, for each format. Here the layout engine
    (constrained layout) runs once at :data:`DPI`, after the Axes' aspect is applied as a
    draw applies it first (``savefig`` runs it in a draw that renders nothing; the draw itself
    sets nothing the tight box or the files read: the tight box updates the ticks, titles and
    axis labels itself), the tight bounding box is measured once with that renderer and
    padded by ``savefig.pad_inches``, and the layout engine is then set aside
    (the axes keep their places), so that the PNG and the SVG are each rendered in one draw.
    The PNG has the pixels of ``savefig(dpi=300, bbox_inches="tight")``
    (tests/test_report_style.py); the SVG is laid out as the PNG is. The caller restores the
    layout engine. Returns ``None`` (the whole figure) unless ``savefig.bbox`` is ``"tight"``.
    """
    tight = matplotlib.rcParams["savefig.bbox"] == "tight"
    if fig.get_layout_engine() is None and not tight:
        return None
    dpi = fig.dpi
    try:
        fig.dpi = DPI
        renderer = fig.canvas.get_renderer()
        with renderer._draw_disabled():
            fig._get_draw_artists(renderer)  # the Axes' aspect, as a draw applies it first
            engine = fig.get_layout_engine()
            if fig.axes and engine is not None:
                with contextlib.suppress(ValueError):  # as Figure.draw: a layout that fails
                    engine.execute(fig)
        bbox = None
        if tight:
            pad = matplotlib.rcParams["savefig.pad_inches"]
            bbox = fig.get_tightbbox(renderer).padded(pad)
    finally:
        fig.dpi = dpi
    _set_layout_engine(fig, None)  # laid out above: savefig now renders without a pre-draw
    return bbox


def _set_layout_engine(fig, engine) -> None:
    """``fig.set_layout_engine(engine)``, where ``None`` means none (not the rcParams')."""
    with matplotlib.rc_context(_NO_LAYOUT):
        fig.set_layout_engine(engine)
