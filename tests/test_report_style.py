"""The figure style module: deterministic bytes, 300 dpi PNG, SVG without timestamps."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from pipeline.report import style
from pipeline.report.html import figure_caption


def _plot(study, name, seed=1, caption="A caption"):
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    fig, ax = style.new_figure()
    ax.plot(np.arange(10), rng.normal(size=10), marker="o")
    ax.set_xlabel(style.axis_label("Bin", None))
    ax.set_ylabel(style.axis_label("Distance from Center Point", "mm"))
    return style.save_figure(fig, study, name, caption=caption)


def _png_dpi(path):
    """Pixels per metre from the PNG pHYs chunk (PNG spec 11.3.5.3), converted to dpi."""
    data = path.read_bytes()
    i = data.index(b"pHYs")
    ppx, ppy, unit = struct.unpack(">IIB", data[i + 4 : i + 13])
    assert unit == 1  # metre
    return ppx * 0.0254, ppy * 0.0254


def test_same_figure_same_bytes(project):
    rel = _plot("s", "a")
    assert rel == ["figures/a.png", "figures/a.svg"]
    fig_dir = project / "reports" / "s" / "figures"
    first = {p: (fig_dir / p.split("/")[1]).read_bytes() for p in rel}
    _plot("s", "a")
    second = {p: (fig_dir / p.split("/")[1]).read_bytes() for p in rel}
    assert first == second
    # a different figure gives different bytes (the comparison above can fail)
    _plot("s", "b", seed=2)
    assert (fig_dir / "b.png").read_bytes() != first["figures/a.png"]


def test_no_timestamps_and_dpi(project):
    _plot("s", "a")
    fig_dir = project / "reports" / "s" / "figures"
    svg = (fig_dir / "a.svg").read_text()
    assert "<dc:date>" not in svg and "matplotlib.org" not in svg
    png = (fig_dir / "a.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    assert b"Software" not in png
    # 300 dpi = 11811 pixels per metre, rounded (hand calculation: 300 / 0.0254)
    dx, dy = _png_dpi(fig_dir / "a.png")
    assert abs(dx - 300) < 0.1 and abs(dy - 300) < 0.1


def test_caption_stored(project):
    _plot("s", "a", caption="Fig. 6.1 <b>")
    assert figure_caption("s", "figures/a.png") == "Fig. 6.1 <b>"
    assert figure_caption("s", "figures/missing.png") == ""


def test_bad_name_rejected(project):
    import pytest

    fig, _ = style.new_figure()
    with pytest.raises(ValueError):
        style.save_figure(fig, "s", "../escape")


def test_level_colors_stable():
    a = style.level_colors(["EyesClosed", "EyesOpen", "Boresight"])
    assert a["EyesClosed"] == style.PALETTE[0] and a["Boresight"] == style.PALETTE[2]
    assert len(set(a.values())) == 3


def test_png_palette_keeps_frequent_colours_and_svg_rasters_at_their_dpi(project):
    """The written PNG is a palette image of matplotlib's 300 dpi rendering (compared with
    Pillow's decoding of matplotlib's own PNG): the 128 most frequent colours (here the white
    background and the points' densest shades) exactly, every pixel within 24 of 255 per
    channel and the mean change below 0.5; smaller than matplotlib's file. The SVG's
    rasterised layer is embedded at SVG_RASTER_DPI (its pixel width is the axes width times
    that dpi, a hand calculation), also as a palette image."""
    import base64
    import io
    import re

    from PIL import Image

    rng = np.random.default_rng(np.random.SeedSequence(4))
    fig, ax = style.new_figure()
    ax.scatter(*rng.normal(size=(2, 3000)), s=0.5, alpha=0.3, lw=0, rasterized=True)
    ref = io.BytesIO()
    fig.savefig(ref, format="png", dpi=style.DPI, metadata=style.PNG_METADATA)
    style.save_figure(fig, "s", "dense", close=False)
    fig_dir = project / "reports" / "s" / "figures"
    want = np.asarray(Image.open(io.BytesIO(ref.getvalue())).convert("RGBA"))
    assert (want[..., 3] == 255).all()  # opaque: stored without alpha
    want = want[..., :3].astype(int)
    with Image.open(fig_dir / "dense.png") as im:
        assert im.mode == "P"
        got = np.asarray(im.convert("RGB")).astype(int)
    key = want @ [65536, 256, 1]  # one number per colour
    colours, counts = np.unique(key, return_counts=True)
    assert len(colours) > 256  # the quantised case
    same = np.isin(key, colours[np.argsort(-counts, kind="stable")[:128]])
    np.testing.assert_array_equal(got[same], want[same])
    assert (want[0, 0] == 255).all() and (got[0, 0] == 255).all()  # white stays white
    assert np.abs(got - want).max() <= 24 and np.abs(got - want).mean() < 0.5
    assert (fig_dir / "dense.png").stat().st_size < len(ref.getvalue())
    dx, _ = _png_dpi(fig_dir / "dense.png")
    assert abs(dx - 300) < 0.1
    svg = (fig_dir / "dense.svg").read_text()
    imgs = re.findall(r'<image[^>]*xlink:href="data:image/png;base64,([^"]*)"', svg)
    assert len(imgs) == 1
    with Image.open(io.BytesIO(base64.b64decode(imgs[0]))) as r:
        w_px = r.size[0]
        assert r.mode == "P"
    bbox = ax.get_window_extent()  # pixels at the figure's dpi
    w_in = bbox.width / fig.dpi
    # the raster layer covers the scatter's extent, within the axes: at most its width in px
    assert w_px <= w_in * style.SVG_RASTER_DPI + 2
    assert w_px > 0.5 * w_in * style.SVG_RASTER_DPI


def test_png_palette_is_exact_up_to_256_colours():
    """An image with 256 colours or fewer (RGB, or RGBA with translucent pixels as in an SVG's
    raster layer) comes back pixel for pixel; one more colour and it is quantised."""
    import io

    from PIL import Image

    rng = np.random.default_rng(7)
    for mode, n in (("RGB", 256), ("RGBA", 200)):
        colours = rng.integers(0, 256, (n, len(mode)), dtype=np.uint8)
        a = colours[rng.integers(0, n, (60, 90))]
        im = Image.frombytes(mode, (90, 60), a.tobytes())
        data = io.BytesIO()
        im.save(data, format="png")
        out = style._compact_png(data.getvalue(), dpi=None)
        with Image.open(io.BytesIO(out)) as back:
            assert back.mode == "P"
            np.testing.assert_array_equal(np.asarray(back.convert(mode)), a)
    a = rng.integers(0, 256, (60, 90, 3), dtype=np.uint8)  # about 5400 colours
    q = np.asarray(
        style._palette_image(Image.frombytes("RGB", (90, 60), a.tobytes())).convert("RGB")
    )
    assert len(np.unique(q.reshape(-1, 3), axis=0)) <= 256


def test_tick_labels_have_the_decimals_the_ticks_need():
    # hand: ScalarFormatter writes 0.00 beside -0.02; whole numbers get none
    assert style._tick_labels([-0.02, 0.0, 0.02]) == ["\N{MINUS SIGN}0.02", "0.00", "0.02"]
    assert style._tick_labels([-10.0, 0.0, 10.0]) == ["\N{MINUS SIGN}10", "0", "10"]
    assert style._tick_labels([0.0, 0.25, 0.5]) == ["0.00", "0.25", "0.50"]


def test_panel_grid_square_panels_one_scale_points_and_lines_kept_inside():
    """PanelGrid: every panel shows [-lim, lim]² as a square on the page (equal aspect), the
    same size for all; a point outside the window is left out; a line is clipped to its panel;
    the tick labels are on the bottom row and the left column only."""
    from matplotlib.collections import PathCollection

    g = style.PanelGrid(2, 3, 1.0, width="double", height_in=3.0)
    g.scatter(0, 0, [0.0, 0.5, 1.5], [0.0, -0.5, 0.0])  # the third is outside
    g.scatter(1, 2, [0.25], [0.75])
    lines = g.plot(1, 1, [-5, 5], [0, 0], "--")
    g.title(0, 0, "(0°, 10°)")
    g.finish("Yaw (deg)", "Pitch (deg)", s=1)
    fig, ax = g.fig, g.ax
    fig.canvas.draw()
    (sc,) = [c for c in ax.collections if isinstance(c, PathCollection)]
    cx, cy = g.centre(0, 0)
    cx2, cy2 = g.centre(1, 2)
    np.testing.assert_allclose(
        sc.get_offsets(), [[cx, cy], [cx + 0.5, cy - 0.5], [cx2 + 0.25, cy2 + 0.75]]
    )
    sizes = []
    for i in range(2):
        for j in range(3):
            x, y = g.centre(i, j)
            (x0, y0), (x1, y1) = ax.transData.transform([(x - 1, y - 1), (x + 1, y + 1)])
            sizes.append((x1 - x0, y1 - y0))
    np.testing.assert_allclose(sizes, [sizes[0]] * 6, rtol=1e-9)
    assert sizes[0][0] == pytest.approx(sizes[0][1], rel=1e-9)
    x, y = g.centre(1, 1)
    # a rectangle clip path becomes the line's clip box (matplotlib), in display pixels
    clip = lines[0].get_clip_box()
    np.testing.assert_allclose(
        clip.get_points(), ax.transData.transform([(x - 1, y - 1), (x + 1, y + 1)])
    )
    labels = [t.get_text() for t in ax.get_xticklabels()]
    assert len(labels) == 3 * len(g.ticks) and labels[: len(g.ticks)] == style._tick_labels(g.ticks)
    assert len(ax.get_yticklabels()) == 2 * len(g.ticks)


def _panels(seed=5):
    """A grid like the direction figures: shared axes, equal aspect, a rasterised scatter per
    panel, titles, a legend and a colour bar, under constrained layout."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    fig, axes = style.new_figure(2, 2, width="double", squeeze=False, sharex=True, sharey=True)
    for ax in axes.flat:
        xy = rng.normal(size=(2, 500))
        sc = ax.scatter(*xy, c=xy[0], s=0.5, lw=0, rasterized=True)
        ax.plot([0, 1], [0, 1], label="fit")
        ax.set_title(f"({rng.integers(-60, 60)}°, 0°): {rng.random():.3f}°", fontsize=7)
        ax.set_aspect("equal")
    axes[0, 0].legend(loc="upper left")
    axes[-1, 0].set_xlabel(style.axis_label("Yaw", "deg"))
    fig.colorbar(sc, ax=axes, label=style.axis_label("Yaw", "deg"))
    return fig


def test_laid_out_once_same_pixels_as_savefig_tight(project):
    """save_figure lays a figure out once for both files; its PNG has the pixels of
    matplotlib's own ``savefig(dpi=300, bbox_inches="tight")`` of the same figure, stored as
    the same palette image (built
    twice from one seed), the same bytes when rendered again, and the figure keeps its
    layout engine afterwards."""
    import io

    from PIL import Image

    ref = io.BytesIO()
    _panels().savefig(ref, format="png", dpi=style.DPI, bbox_inches="tight")
    # the pixels as save_figure stores them (a palette image of the same rendering)
    rendered = Image.open(io.BytesIO(ref.getvalue())).convert("RGB")
    want = np.asarray(style._palette_image(rendered).convert("RGB"))
    fig = _panels()
    engine = fig.get_layout_engine()
    style.save_figure(fig, "s", "grid", close=False)
    assert fig.get_layout_engine() is engine
    fig_dir = project / "reports" / "s" / "figures"
    with Image.open(fig_dir / "grid.png") as im:
        got = np.asarray(im.convert("RGB"))
    assert got.shape == want.shape
    np.testing.assert_array_equal(got, want)
    first = {e: (fig_dir / f"grid.{e}").read_bytes() for e in ("png", "svg")}
    style.save_figure(_panels(), "s", "grid")
    assert {e: (fig_dir / f"grid.{e}").read_bytes() for e in ("png", "svg")} == first
    # the SVG is cut to the same area (its size in points is the PNG's in pixels x 72/300)
    import re

    svg = first["svg"].decode()
    w_pt, h_pt = (
        float(v) for v in re.search(r'width="([\d.]+)pt" height="([\d.]+)pt"', svg).groups()
    )
    assert abs(w_pt - want.shape[1] * 72 / style.DPI) < 1
    assert abs(h_pt - want.shape[0] * 72 / style.DPI) < 1


def test_palette_maps_every_pixel_to_its_nearest_palette_colour():
    """Above 256 colours (RGB, and RGBA as an SVG's raster layer has), each pixel becomes the
    palette colour nearest to it (squared distance, the first of equals: a brute-force argmin
    over the palette here), the 128 most frequent colours stay exact, and the first pixel
    (counted apart from the others) need not be the most frequent colour."""
    from PIL import Image

    rng = np.random.default_rng(11)
    for mode in ("RGB", "RGBA"):
        nch = len(mode)
        common = rng.integers(0, 256, (40, nch), dtype=np.uint8)
        a = common[rng.integers(0, 40, (70, 110))]
        noise = rng.random((70, 110)) < 0.3  # about 2300 rare colours
        a[noise] = rng.integers(0, 256, (int(noise.sum()), nch), dtype=np.uint8)
        a[0, 0] = (1, 2, 3, 4)[:nch]  # a colour of one pixel first
        im = Image.frombytes(mode, (110, 70), a.tobytes())
        out = style._palette_image(im)
        assert out.mode == "P"
        pal = np.array(out.getpalette(rawmode=mode), dtype=np.int64).reshape(-1, nch)
        idx = np.asarray(out).astype(int)
        assert len(np.unique(pal, axis=0)) <= 256 and idx.max() < 256
        flat = a.reshape(-1, nch).astype(np.int64)
        brute = ((flat[:, None, :] - pal[None, :, :]) ** 2).sum(-1).argmin(1)
        np.testing.assert_array_equal(pal[idx.ravel()], pal[brute])
        key = flat @ (256 ** np.arange(nch)[::-1])
        colours, counts = np.unique(key, return_counts=True)
        same = np.isin(key, colours[np.argsort(-counts, kind="stable")[:128]])
        np.testing.assert_array_equal(pal[idx.ravel()][same], flat[same])


def _texts(seed=3):
    """Texts that share strings but differ in what their layout depends on: size, weight,
    rotation, alignment, line spacing, mathtext; rotated tick labels, a legend, a title."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    fig, axes = style.new_figure(1, 2, width="double")
    for k, ax in enumerate(axes):
        ax.plot(rng.normal(size=20), label="fit")
        ax.tick_params(axis="x", labelrotation=30 * k)
        ax.set_ylabel(style.axis_label("Distance", "mm"))
        ax.set_title("Label\nsecond line", linespacing=1.2 + k)
        ax.legend(loc="best")
    ax = axes[0]
    # each differs from the first in one thing that its layout depends on
    variants = [{}, {"fontsize": 9}, {"fontweight": "bold"}, {"rotation": 45}, {"ha": "right"}]
    variants += [{"va": "top"}, {"fontstyle": "italic"}, {"family": "DejaVu Serif"}]
    for i, kw in enumerate(variants):
        ax.text(2 * i, 0, "Label", **{"ha": "center", "va": "center", **kw})
    ax.text(2, 1, "Label\nline two", linespacing=1.0)
    ax.text(8, 1, "Label\nline two", linespacing=2.0)
    ax.text(2, -1, r"$\sigma_x$ (mm)", ha="center")
    ax.text(8, -1, r"$\sigma_x$ (mm)", ha="center", parse_math=False)
    fig.suptitle("Label")
    return fig


def test_text_layouts_kept_during_a_save_change_no_byte(project, monkeypatch):
    """save_figure keeps each text's layout while it saves a figure; the PNG and the SVG are
    byte for byte those of matplotlib computing every layout again (the keeping switched
    off), for texts that share a string but not their size, weight, rotation, alignment,
    line spacing or mathtext; afterwards matplotlib's own layout is back."""
    import contextlib

    from matplotlib.text import Text

    own = Text._get_layout
    fig_dir = project / "reports" / "s" / "figures"
    style.save_figure(_texts(), "s", "kept")
    assert Text._get_layout is own
    monkeypatch.setattr(style, "_text_layouts_kept", contextlib.nullcontext)
    style.save_figure(_texts(), "s", "again")
    for ext in ("png", "svg"):
        assert (fig_dir / f"kept.{ext}").read_bytes() == (fig_dir / f"again.{ext}").read_bytes()


def test_text_layouts_kept_by_one_thread_at_a_time_and_put_back(project):
    """Figures saved from two threads at once: matplotlib's own Text layout method is in
    place afterwards (the kept layouts are installed by one save at a time; without the lock
    the later save would put back the earlier one's method), and both files are written."""
    import threading

    from matplotlib.text import Text

    from pipeline.report import style

    own = Text._get_layout

    def save(k):
        fig, ax = style.new_figure()
        ax.plot([0, 1, 2], [k, 2 * k, 0])
        ax.set_title(f"figure {k}")
        style.save_figure(fig, "threads", f"f{k}")

    threads = [threading.Thread(target=save, args=(k,)) for k in (1, 2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert Text._get_layout is own
    figs = project / "reports" / "threads" / "figures"
    assert all((figs / f"f{k}.{ext}").is_file() for k in (1, 2) for ext in ("png", "svg"))


def _log_plot(k):
    fig, ax = style.new_figure()
    ax.plot([1, 2, 3, 4], [3.0, 40.0, 700.0, 2000.0 + k], marker="o")
    ax.set_yscale("log")
    ax.set_ylabel(r"Condition number $\sigma_1/\sigma_{11}$")
    return fig


def test_mathtext_parsed_once_across_saves_and_the_same_bytes(project, monkeypatch):
    """Log-axis tick labels (mathtext) are parsed once and kept from one save to the next:
    a second figure with the same labels parses nothing, matplotlib's own parse method is
    back afterwards, and the PNG and SVG are byte for byte those of matplotlib parsing every
    time (the keeping switched off)."""
    import contextlib

    from matplotlib.mathtext import MathTextParser

    own = MathTextParser._parse_cached
    calls = []

    def counted(self, *a):
        calls.append(a[0])
        return own(self, *a)

    monkeypatch.setattr(MathTextParser, "_parse_cached", counted)
    style._MATH_KEPT.clear()
    style.save_figure(_log_plot(0), "m", "first")
    first = len(calls)
    assert first > 0 and any("10^{3}" in s for s in calls)
    style.save_figure(_log_plot(1), "m", "second")
    assert len(calls) == first  # every label of the second figure was kept
    assert MathTextParser._parse_cached is counted
    monkeypatch.setattr(style, "_text_layouts_kept", contextlib.nullcontext)
    style.save_figure(_log_plot(1), "m", "again")
    assert len(calls) > first  # matplotlib's own: new renderers parse again
    figs = project / "reports" / "m" / "figures"
    for ext in ("png", "svg"):
        assert (figs / f"second.{ext}").read_bytes() == (figs / f"again.{ext}").read_bytes()


def _ticked(seed=7):
    """Ticks that depend on more than the data: two Axes sharing x at widths 1:3 (an automatic
    locator places as many ticks as fit, and the shared locator asks the Axis it was set on),
    y values with an offset (the shared formatter keeps it), a log axis with minor ticks, a
    colour bar, a legend; under constrained layout, which resizes the Axes between its passes
    (no suptitle: with one, constrained layout places the Axes differently in the last bits
    from one process to another, with or without this module's keeping)."""
    rng = np.random.default_rng(np.random.SeedSequence(seed))
    fig, axes = style.new_figure(
        1, 3, width="double", sharex=True, gridspec_kw={"width_ratios": [1, 3, 1.5]}
    )
    x = np.linspace(0, 97, 40)
    for k, ax in enumerate(axes[:2]):
        ax.plot(x, 10000.0 + 0.01 * (k + 1) * rng.normal(size=40), label=f"series {k}")
    axes[0].sharey(axes[1])
    axes[1].legend(loc="best")
    axes[1].set_xlabel(style.axis_label("Time", "s"))
    sc = axes[2].scatter(x, np.exp(x / 10.0), c=x, s=3)
    axes[2].set_yscale("log")
    fig.colorbar(sc, ax=axes[2], label=style.axis_label("Time", "s"))
    return fig


def test_tick_updates_kept_during_a_save_change_no_byte(project, monkeypatch):
    """While it saves a figure, save_figure updates each Axis' ticks once per view interval,
    tick space (its own and the shared locator's Axis') and tick settings instead of on every
    query (constrained layout, the tight box and each file ask every Axis and its shared
    siblings many times): far fewer updates, and the PNG and SVG are byte for byte those of
    matplotlib updating the ticks on every query (the keeping switched off); afterwards
    matplotlib's own method is back."""
    import contextlib

    from matplotlib.axis import Axis

    calls = []
    own = Axis._update_ticks

    def counted(self):
        calls.append(self)
        return own(self)

    monkeypatch.setattr(Axis, "_update_ticks", counted)
    fig_dir = project / "reports" / "s" / "figures"
    style.save_figure(_ticked(), "s", "kept")
    kept = len(calls)
    assert Axis._update_ticks is counted
    monkeypatch.setattr(style, "_text_layouts_kept", contextlib.nullcontext)
    calls.clear()
    style.save_figure(_ticked(), "s", "again")
    assert 0 < 3 * kept < len(calls)
    for ext in ("png", "svg"):
        assert (fig_dir / f"kept.{ext}").read_bytes() == (fig_dir / f"again.{ext}").read_bytes()


def test_tick_key_follows_the_axis_a_shared_locator_asks():
    """Two Axes sharing x share the first one's locator, which counts the ticks that fit
    along the first Axes: narrowing the first changes the second's key (its ticks can change)
    though the second keeps its size; widening the second changes it too (its own filter)."""
    fig, (a, b) = style.new_figure(1, 2, width="double", sharex=True)
    a.plot([0, 100], [0, 1])
    assert b.xaxis.major.locator.axis is a.xaxis  # matplotlib: the locator of the first
    before, space_a, space_b = (
        style._ticks_key(b.xaxis),
        a.xaxis.get_tick_space(),
        b.xaxis.get_tick_space(),
    )
    assert style._ticks_key(b.xaxis) == before  # a function of the state
    x0, y0, w, h = a.get_position().bounds
    a.set_position((x0, y0, w / 4, h))
    assert b.xaxis.get_tick_space() == space_b and a.xaxis.get_tick_space() < space_a
    assert style._ticks_key(b.xaxis) != before
    fig.set_size_inches(fig.get_size_inches() * [2, 1])
    assert style._ticks_key(b.xaxis) != before
