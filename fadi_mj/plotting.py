"""The look of every figure the package draws: a journal-column preset, how figures are saved,
and what the ``plot`` methods return.

Two presets, one per width of an IEEE page: ``"column"`` (3.5 in, the default) and
``"two-column"`` (7.16 in, for wide figures). Both set 8 pt labels and titles (7 pt tick labels
and legends), thin lines, and the fonts a publisher's PDF check accepts: TrueType (Type 42) in
PDF and PostScript, mathtext included, never Type 3. PNGs are written at 300 dpi.

The presets are applied through :func:`matplotlib.rc_context` (:func:`style`) while a figure is
drawn and again while it is saved (:func:`save`, :meth:`FigurePlot.savefig`): matplotlib's own
global ``rcParams`` are never changed. matplotlib is imported inside the functions only: the
control core and the default install do without it, and a missing ``[plots]`` extra is one line
saying what to install.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

#: Widths of the presets [in]: an IEEE column and the full two-column text width.
WIDTHS = {"column": 3.5, "two-column": 7.16}
#: The height a preset's figure gets unless told [in].
HEIGHTS = {"column": 2.4, "two-column": 2.8}
#: Size of labels and titles [pt]; tick labels and legends are one point smaller.
FONT_SIZE = 8.0
#: Resolution of a saved PNG [dots per inch].
DPI = 300
#: Line styles, one per run where runs are overlaid (with a colour each).
LINESTYLES = ("-", "--", "-.", ":")
#: Marks of data beyond an axis across the x range, at most (:func:`mark_beyond`).
MARKS = 60
#: What a figure's markers of data beyond the axis look like (▲ above, ▼ below).
BEYOND = {"above": "▲", "below": "▼"}


def _preset(preset: str) -> str:
    if preset not in WIDTHS:
        raise ValueError(f"preset: expected one of {', '.join(WIDTHS)}, got {preset!r}")
    return preset


def rc_params(preset: str = "column") -> dict[str, Any]:
    """The matplotlib rcParams of a preset.

    Parameters
    ----------
    preset : {"column", "two-column"}
        3.5 in or 7.16 in wide.

    Returns
    -------
    dict
        rcParams for :func:`matplotlib.rc_context`.
    """
    w = WIDTHS[_preset(preset)]
    small = FONT_SIZE - 1.0
    return {
        "figure.figsize": (w, HEIGHTS[preset]),
        "savefig.dpi": DPI,
        # Times-like text (STIX, shipped with matplotlib) beside an IEEE paper's Times body,
        # and mathtext from the same STIX fonts: their glyphs embed as TrueType (below)
        "font.family": "serif",
        "font.serif": ["STIXGeneral", "DejaVu Serif"],
        "mathtext.fontset": "stix",
        "font.size": FONT_SIZE,
        "axes.titlesize": FONT_SIZE,
        "axes.labelsize": FONT_SIZE,
        "figure.titlesize": FONT_SIZE,
        "xtick.labelsize": small,
        "ytick.labelsize": small,
        "legend.fontsize": small,
        "legend.framealpha": 0.9,
        "legend.borderaxespad": 0.3,
        "legend.handlelength": 1.8,
        "legend.columnspacing": 1.0,
        "lines.linewidth": 1.0,
        "lines.markersize": 4.0,
        "axes.linewidth": 0.6,
        "grid.linewidth": 0.5,
        "grid.alpha": 0.3,
        "xtick.major.width": 0.6,
        "ytick.major.width": 0.6,
        # TrueType (Type 42) in PDF and PostScript, never Type 3 (IEEE's PDF checks refuse
        # Type 3). With these, matplotlib embeds mathtext's glyphs as TrueType too
        # (tests/test_figures.py reads a written PDF's fonts).
        "pdf.fonttype": 42,
        "ps.fonttype": 42,
        # SVG keeps its text as text ("none"), not outlines ("path"): one asks for SVG to edit
        # the figure (an editor can then set the labels in the journal's font) and to search
        # its labels; the PDF is the format whose glyphs are fixed, embedded.
        "svg.fonttype": "none",
    }


def pyplot(what: str = "the figure") -> Any:
    """``matplotlib.pyplot``, or an ImportError of one line saying what to install (``what``
    needs matplotlib, which is not installed: ``pip install "fadi-mj[plots]"``)."""
    from .results import _optional

    _optional("matplotlib", what, '"fadi-mj[plots]"')
    import matplotlib.pyplot as plt

    return plt


@contextlib.contextmanager
def style(preset: str = "column") -> Iterator[None]:
    """A context in which matplotlib draws and saves at ``preset`` (:func:`rc_params`); the
    global rcParams are as before once it ends."""
    pyplot()
    import matplotlib

    with matplotlib.rc_context(rc_params(preset)):
        yield


def subplots(nrows: int = 1, ncols: int = 1, *, preset: str = "column",
             height: float | None = None, figsize: tuple[float, float] | None = None,
             **kw: Any) -> tuple[Any, np.ndarray]:
    """A new figure at ``preset``'s width, laid out by matplotlib's constrained layout.

    Parameters
    ----------
    nrows, ncols : int
        The grid of axes.
    preset : {"column", "two-column"}
        The width, fonts and line widths.
    height : float, optional
        The height [in] (default :data:`HEIGHTS` of the preset).
    figsize : (float, float), optional
        Width and height [in] instead of the preset's.
    **kw
        Passed to :func:`matplotlib.pyplot.subplots` (``sharex=True``).

    Returns
    -------
    (Figure, ndarray of Axes)
        The axes always as a 2D array (nrows, ncols).
    """
    plt = pyplot()
    size = figsize or (WIDTHS[_preset(preset)], height or HEIGHTS[preset])
    with style(preset):
        fig, axes = plt.subplots(nrows, ncols, figsize=size, squeeze=False,
                                 layout="constrained", **kw)
    return fig, axes


def axes_or_new(ax: Any, shape: tuple[int, int], what: str, **kw: Any
                ) -> tuple[np.ndarray, bool]:
    """The axes a ``plot(ax=...)`` draws into: the caller's (:func:`given_axes`), or, for
    ``ax=None``, those of a new figure (:func:`subplots` with ``**kw``).

    Returns
    -------
    (ndarray of Axes, bool)
        The axes shaped ``shape``, and whether the figure is new (drawn at its preset).
    """
    pyplot(what)
    if ax is None:
        return subplots(*shape, **kw)[1], True
    _preset(kw.get("preset", "column"))
    return given_axes(ax, shape, what), False


def given_axes(ax: Any, shape: tuple[int, int], what: str) -> np.ndarray:
    """The axes a caller passed as ``ax=``, as an array of ``shape``.

    Parameters
    ----------
    ax : Axes or sequence of Axes
        One Axes (where ``shape`` holds one), or as many as ``shape`` holds, flat or shaped.
    shape : (int, int)
        The axes the figure needs.
    what : str
        Who asks, for the message (``SimulationResult.plot``).

    Raises
    ------
    ValueError
        A number of axes other than the figure needs, or something that is not an Axes.
    """
    from matplotlib.axes import Axes

    arr = np.empty(1, dtype=object)
    if isinstance(ax, Axes):
        arr[0] = ax
    else:
        arr = np.asarray(ax, dtype=object).ravel()
    need = shape[0] * shape[1]
    bad = [type(a).__name__ for a in arr if not isinstance(a, Axes)]
    if bad:
        raise ValueError(f"{what}: ax must be matplotlib Axes, got {bad[0]}")
    if arr.size != need:
        raise ValueError(f"{what}: ax must be {need} Axes ({shape[0]} x {shape[1]}) for this "
                         f"figure, got {arr.size}")
    return arr.reshape(shape)


def mark_beyond(ax: Any, x: np.ndarray, y: np.ndarray, low: float, high: float,
                color: Any) -> str:
    """Mark where ``y`` leaves the axis range [low, high]: a ▲ on the top edge at each sample
    above it, a ▼ on the bottom edge at each sample below, in the line's colour, so that no
    data leaves the figure unmarked.

    At most :data:`MARKS` marks span the x range: one in each stretch of it where some
    sample is beyond.

    Returns
    -------
    str
        The marks drawn ("▲", "▼", "▲▼" or ""), for the line's legend entry.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    drawn = ""
    span = float(np.nanmax(x) - np.nanmin(x)) if x.size else 0.0
    for edge, where, marker, name in ((high, y > high, "^", "above"),
                                      (low, y < low, "v", "below")):
        if np.any(where):
            xs = x[where]
            if span > 0:  # one mark per 1/MARKS of the x range that has any: not a solid bar
                bins = np.minimum(np.floor((xs - np.nanmin(x)) / span * MARKS), MARKS - 1)
                _, first = np.unique(bins, return_index=True)
                xs = xs[first]
            ax.plot(xs, np.full(xs.size, edge), linestyle="none",
                    marker=marker, markersize=3.5, color=color, clip_on=False,
                    label="_beyond")
            drawn += BEYOND[name]
    return drawn


def beyond_label(label: str, marks: str) -> str:
    """``label`` with what :func:`mark_beyond` drew: ``raw u (beyond the axis: ▲▼)``, ``raw u
    (FADI; beyond the axis: ▲)``."""
    if not marks:
        return label
    if label.endswith(")"):
        return f"{label[:-1]}; beyond the axis: {marks})"
    return f"{label} (beyond the axis: {marks})"


def _hides_data(ax: Any, box: Any) -> bool:
    """Whether the window-space box covers a data line, marker or filled area of ``ax``."""
    for line in ax.get_lines():
        if not line.get_visible():
            continue
        path = line.get_transform().transform_path(line.get_path())
        if line.get_linestyle() in ("None", "none", "", " "):  # markers only: their extents
            half = 0.5 * line.get_markersize() * ax.figure.dpi / 72.0
            if box.padded(half).count_contains(path.vertices):
                return True
        elif path.intersects_bbox(box, filled=False):
            return True
    for coll in ax.collections:
        for path in coll.get_paths():
            if coll.get_transform().transform_path(path).intersects_bbox(box, filled=True):
                return True
    for container in ax.containers:  # bars (a shaded span is no data: not among them)
        for patch in container:
            if hasattr(patch, "get_window_extent") and patch.get_window_extent().overlaps(box):
                return True
    return False


def place_legend(ax: Any, ncols: int | None = None, **kw: Any) -> Any:
    """A legend inside ``ax`` where it hides no data, else below the axes (under its tick
    labels and x label; constrained layout makes room for it).

    Parameters
    ----------
    ax : Axes
    ncols : int, optional
        Columns of the legend below the axes (default: two for four entries or more).
    **kw
        Passed to :meth:`~matplotlib.axes.Axes.legend`.

    Returns
    -------
    Legend or None
        None where ``ax`` has nothing labelled.
    """
    handles, labels = ax.get_legend_handles_labels()
    if not handles:
        return None
    fig = ax.figure
    leg = ax.legend(handles, labels, loc="best", **kw)
    fig.draw_without_rendering()  # "best" is found, and the layout done, at draw time
    box = leg.get_window_extent()
    if not _hides_data(ax, box):
        return leg
    leg.remove()
    from matplotlib.transforms import offset_copy

    renderer = fig.canvas.get_renderer()
    under = ax.get_tightbbox(renderer)
    gap = (ax.bbox.y0 - under.y0) * 72.0 / fig.dpi + 2.0  # the x axis's labels [pt]
    ncols = ncols or (2 if len(handles) >= 4 else 1)
    return ax.legend(handles, labels, loc="upper center", ncols=ncols,
                     bbox_to_anchor=(0.5, 0.0),
                     bbox_transform=offset_copy(ax.transAxes, fig, y=-gap, units="points"),
                     **kw)


def save(fig: Any, path: Any, *, fmt: str | None = None, dpi: float | None = None,
         preset: str = "column", **kw: Any) -> Any:
    """Write ``fig`` with the preset's fonts and resolution: TrueType fonts in PDF and PS,
    text kept as text in SVG, PNG at :data:`DPI` unless ``dpi`` is given. No timestamp or
    version goes into the file, so a figure drawn twice is the same file.

    Parameters
    ----------
    fig : Figure
    path : path or binary file
        Where to write; ``path`` is returned.
    fmt : str, optional
        png, svg, pdf or ps (default: from the path's suffix; needed for a file).
    dpi : float, optional
        Resolution of raster output (default :data:`DPI`).
    preset : str
        The preset whose save settings apply.
    **kw
        Passed to :meth:`~matplotlib.figure.Figure.savefig`.
    """
    if isinstance(path, (str, os.PathLike)):
        path = Path(path)
        fmt = fmt or path.suffix.lstrip(".").lower() or "png"
    elif fmt is None:
        raise ValueError("save: fmt is needed to write to a file object")
    meta = {"png": {"Software": None}, "pdf": {"Creator": None, "Producer": None},
            "svg": {"Date": None}}.get(fmt)
    if meta is not None:
        kw.setdefault("metadata", meta)
    with style(preset):
        fig.savefig(path, format=fmt, dpi=dpi or DPI, **kw)
    return path


@dataclass(frozen=True, eq=False)
class FigurePlot:
    """What a ``plot`` method returns (python-control's ``ControlPlot`` in spirit).

    Attributes
    ----------
    lines : ndarray of list of Line2D
        Shaped as ``axes``: the lines each axes got from this plot (data, limits, the marks of
        data beyond an axis), in the order drawn.
    axes : ndarray of Axes
        The axes drawn into, 2D.
    figure : Figure
        Their figure.
    legend : ndarray of Legend or None
        Shaped as ``axes``: each axes' legend (None: none).
    preset : str
        The preset the figure was made at, which :meth:`savefig` saves with.

    Notes
    -----
    It stands in for the Figure the plot methods returned before: an attribute it lacks is
    the figure's (``r.plot().get_axes()``).
    """

    lines: np.ndarray
    axes: np.ndarray
    figure: Any
    legend: np.ndarray
    preset: str = "column"

    def savefig(self, fname: Any, **kw: Any) -> Any:
        """Write the figure as :func:`save` does (TrueType fonts; PNG at 300 dpi unless
        ``dpi=`` says otherwise)."""
        return save(self.figure, fname, preset=self.preset, **kw)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_") or name in ("figure", "lines", "axes", "legend", "preset"):
            raise AttributeError(name)
        return getattr(self.figure, name)


def collect(axes: np.ndarray, before: Sequence[set[int]], legends: np.ndarray,
            preset: str = "column") -> FigurePlot:
    """The :class:`FigurePlot` of ``axes``: the lines each got since ``before`` (per axes, the
    ids of the lines it held when the plot began; see :func:`lines_before`)."""
    lines = np.empty(axes.shape, dtype=object)
    for k, ax in enumerate(axes.flat):
        lines.flat[k] = [ln for ln in ax.get_lines() if id(ln) not in before[k]]
    return FigurePlot(lines, axes, axes.flat[0].figure, legends, preset)


def lines_before(axes: np.ndarray) -> list[set[int]]:
    """Per axes, the ids of the lines it holds now (a caller's own, kept out of a plot's)."""
    return [{id(ln) for ln in ax.get_lines()} for ax in axes.flat]


def envelope(t: np.ndarray, y: np.ndarray, window: float
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The running extremes of ``y`` over consecutive windows of ``window`` seconds.

    For a signal that oscillates faster than a figure can draw (at 20 s to the column width, a
    35 rad/s sine is a solid block of aliased strokes): filled between its low and high, every
    sample lies inside the band, so the band hides none of the data.

    Returns
    -------
    (edges, low, high)
        ``edges`` the windows' starts and the last sample's time (one more than ``low`` and
        ``high``); for ``fill_between(edges, low + [low[-1]], ..., step="post")``.
    """
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if window <= 0:
        raise ValueError(f"window: expected > 0, got {window}")
    span = (t[-1] - t[0]) / window
    # the last window is closed: a run of 20 s in 0.25 s windows is 80, the end in the 80th
    k = np.minimum(np.floor((t - t[0]) / window), max(1.0, np.ceil(span - 1e-9)) - 1)
    k = k.astype(int)
    starts = np.flatnonzero(np.r_[True, k[1:] != k[:-1]])
    low = np.minimum.reduceat(y, starts)
    high = np.maximum.reduceat(y, starts)
    return np.r_[t[starts], t[-1]], low, high
