"""The figures' look (fadi_mj/plotting.py): the column preset, TrueType fonts, 300 dpi PNGs,
the report's figures drawn from synthetic traces, and the plot methods' ``ax=`` and returned
artists."""

from __future__ import annotations

import re
import struct
import zlib

import numpy as np
import pytest

from fadi_mj import plotting

pytestmark = pytest.mark.extras


@pytest.fixture(autouse=True)
def _agg():
    pytest.importorskip("matplotlib")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    yield
    plt.close("all")


def _trace(t: np.ndarray, n: int, u_peak: float) -> dict:
    """A run's decimated trace with the arrays the report's figures read: states that
    settle, a fast d_n (35 rad/s, as the arm's d3), a raw u that starts at ``u_peak``."""
    x = np.column_stack([np.exp(-t) * (k + 1) for k in range(n)])
    d = np.column_stack([np.sin(t * (k + 1)) for k in range(n - 1)] + [0.5 * np.cos(35 * t)])
    u = u_peak * np.exp(-t / 0.05) + np.sin(t)
    z_labels = [f"z{i + 1}_{k}" for i in range(n) for k in range(2)]
    z = np.column_stack([(x if k == 0 else d)[:, i] * 1.01 for i in range(n) for k in range(2)])
    return {"t": t[:, None], "x": x, "u": u[:, None], "u_applied": np.clip(u, -10, 10)[:, None],
            "d": d, "y_ref": (1 + np.sin(np.pi * t / 2))[:, None], "z": z,
            "z_labels": np.array(z_labels)}


def synthetic(points: int = 1500) -> tuple[dict, dict]:
    """Traces and numbers enough for every report figure (1-18)."""
    t1, t2 = np.linspace(0, 10, points), np.linspace(0, 20, points * 2)
    traces = {k: _trace(t1, 2, 300.0) for k in ("ex1_fadi", "ex1_abb", "ex1_noise_fadi",
                                               "ex1_noise_abb")}
    traces["ex2_fadi"], traces["ex2_abb"] = _trace(t2, 3, 100.0), _trace(t2, 3, 20.0)
    tm = np.linspace(0, 10, points)
    traces["mimo"] = {key: {"t": tm, "e": np.column_stack([g * np.exp(-tm) * np.cos(tm),
                                                           g * 0.02 * np.sin(3 * tm)])}
                      for key, g in (("track_coupled", 0.05), ("track_decentralized", 0.3),
                                     ("track_abb", 0.06))}
    sweep = {d: [{"mp": mp, "status": "ok", "worst_rms_error": e * mp}
                 for mp in (0.1, 0.5, 1.0)] for d, e in (("coupled FADI", 0.01),
                                                         ("decentralized FADI", 0.05))}
    sweep["coupled ABB"] = [{"mp": 0.1, "status": "ok", "worst_rms_error": 0.02},
                            {"mp": 0.5, "status": "diverged", "worst_rms_error": float("inf")}]
    return traces, {"mimo": {"payload_sweep": sweep}}


def _png_dpi(path) -> float:
    """The resolution a PNG declares (its pHYs chunk, pixels per metre) [dots per inch]."""
    data = path.read_bytes()
    pos = 8
    while pos < len(data):
        size, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + size]
        assert zlib.crc32(kind + body) == struct.unpack(">I", data[pos + 8 + size:][:4])[0]
        if kind == b"pHYs":
            x, y, unit = struct.unpack(">IIB", body)
            assert unit == 1 and x == y  # metres, square pixels
            return x * 0.0254
        pos += 12 + size
    raise AssertionError("no pHYs chunk")


def test_the_report_figures_are_a_column_wide_with_truetype_fonts_only(tmp_path, monkeypatch):
    import matplotlib.pyplot as plt

    from fadi_mj.studies.report import figures

    drawn = []
    monkeypatch.setattr(plt, "close", drawn.append)
    traces, numbers = synthetic()
    paths = figures(traces, tmp_path, "pdf", numbers=numbers)
    assert len(drawn) == 18
    for fig in drawn:
        renderer = fig.canvas.get_renderer()
        page = fig.bbox.padded(1.0)  # a pixel of rounding
        boxes = [ax.get_window_extent() for ax in fig.axes]
        for k, ax in enumerate(fig.axes):
            # titles, labels, ticks and legends inside the 3.5 in page, none over another axes
            assert page.contains(*ax.get_tightbbox(renderer).p0), ax.get_title()
            assert page.contains(*ax.get_tightbbox(renderer).p1), ax.get_title()
            leg = ax.get_legend()
            if leg is None:
                continue
            box = leg.get_window_extent(renderer)
            assert not any(box.overlaps(b) for j, b in enumerate(boxes) if j != k)
            if box.overlaps(boxes[k]):  # inside its axes: where it hides no data
                assert not plotting._hides_data(ax, box), ax.get_title()
    assert [p.name for p in paths] == [f"fig{k:02d}.pdf" for k in range(1, 19)]
    for p in paths:
        pdf = p.read_bytes()
        # mathtext included (every figure has some): no Type 3 font, and TrueType embedded
        assert b"/Subtype /Type3" not in pdf, p.name
        assert b"/FontFile2" in pdf, p.name
        # 3.5 in x 72 pt: the MediaBox's width, to the point
        box = re.search(rb"/MediaBox \[\s*0 0 ([\d.]+) ([\d.]+)\s*\]", pdf)
        assert box and abs(float(box.group(1)) - 252.0) < 0.5, p.name
        assert b"Matplotlib" not in pdf  # no version: a figure drawn twice is the same file


def test_a_png_is_written_at_300_dpi_by_default(tmp_path):
    import inspect

    from fadi_mj.cli import _parser
    from fadi_mj.studies import report

    fig, axes = plotting.subplots()
    axes[0, 0].plot([0, 1], [0, 1])
    path = plotting.save(fig, tmp_path / "f.png")
    # 300 dpi is 11811 pixels per metre, which reads back as 299.9994 dpi
    assert _png_dpi(path) == pytest.approx(300.0, abs=0.01)
    import matplotlib.image as mpimg

    assert mpimg.imread(path).shape[1] == 1050  # 3.5 in x 300 dpi, to the pixel
    # and the report's default, from the command line down
    for f in (report.figures, report.write_report):
        assert inspect.signature(f).parameters["dpi"].default == plotting.DPI
    rp = next(a for a in _parser()._actions if a.choices and "report" in a.choices)
    assert rp.choices["report"].parse_args([]).dpi == plotting.DPI


def _run(horizon: float = 0.05):
    import fadi_mj

    # the analytic arm, short: the quick run's own compiled loop (tests/conftest.py)
    return fadi_mj.run("arm_as_printed", {"horizon": horizon, "plant.kind": "analytic"})


def test_a_result_plot_draws_into_the_axes_it_is_given():
    import matplotlib.pyplot as plt

    r = _run()
    fig, axes = plt.subplots(3, 1)
    p = r.plot(ax=axes)
    assert p.figure is fig and p.axes.shape == (3, 1) and p.lines.shape == (3, 1)
    assert [a for a in p.axes.flat] == list(axes)
    out, dist, inp = (p.lines[k, 0] for k in range(3))
    assert all(ln.axes is axes[k] for k in range(3) for ln in p.lines[k, 0])
    # the lines hold the run's own arrays, unchanged
    assert np.array_equal(out[0].get_ydata(), r.x[:, 0])
    assert np.array_equal(out[1].get_ydata(), r.y_ref[:, 0])
    assert np.array_equal(dist[0].get_ydata(), r.d[:, 0])
    assert np.array_equal(inp[0].get_ydata(), r.u[:, 0])
    assert np.array_equal(inp[1].get_ydata(), r.u_applied[:, 0])
    assert np.array_equal(out[0].get_xdata(), r.time)
    assert dist[0].get_label() == "$d_{1}$ [rad/s]"  # each channel's unit
    assert fig.get_suptitle() == ""  # the caller's figure is not retitled
    assert all(isinstance(g, type(p.legend[0, 0])) for g in p.legend.flat)


def test_a_result_plot_makes_a_column_wide_figure_without_ax(tmp_path):
    r = _run()
    p = r.plot()
    assert tuple(p.figure.get_size_inches()) == (3.5, 4.8)
    assert p.axes[2, 0].get_ylabel() == "input [V]"
    # the Figure's own methods still answer (plot() returned the Figure before)
    assert p.get_axes() == list(p.axes.flat)
    path = p.savefig(tmp_path / "r.pdf")
    assert b"/Subtype /Type3" not in path.read_bytes()
    svg = p.savefig(tmp_path / "r.svg").read_text()
    assert "<text" in svg and "input [V]" in svg  # text kept as text (svg.fonttype "none")


@pytest.mark.parametrize("bad, message", [
    ("two", r"SimulationResult.plot: ax must be 3 Axes \(3 x 1\) for this figure, got 2"),
    ("text", "SimulationResult.plot: ax must be matplotlib Axes, got str"),
    ("preset", "preset: expected one of column, two-column, got 'a4'"),
])
def test_a_result_plot_refuses_axes_it_cannot_draw_into(bad, message):
    import matplotlib.pyplot as plt

    r = _run(0.001)
    _, axes = plt.subplots(2, 1)
    kw = {"two": {"ax": axes}, "text": {"ax": ["a", "b", "c"]},
          "preset": {"ax": None, "preset": "a4"}}[bad]
    with pytest.raises(ValueError, match=message):
        r.plot(**kw)


def test_a_comparison_plot_overlays_every_run_in_the_axes_given():
    import matplotlib.pyplot as plt

    import fadi_mj

    cmp = fadi_mj.compare("numerical", {"horizon": 0.01, "plant.kind": "analytic"},
                          plants=["analytic"])
    fig, axes = plt.subplots(2, 1)
    p = cmp.plot(ax=axes)
    assert p.figure is fig
    runs = list(cmp.runs.values())
    top, bottom = p.lines[0, 0], p.lines[1, 0]
    assert len(top) == len(runs) + 1 and len(bottom) == len(runs)  # + the reference
    for k, r in enumerate(runs):
        assert np.array_equal(top[k].get_ydata(), r.x[:, 0])
        assert np.array_equal(bottom[k].get_ydata(), r.x[:, 0] - r.y_ref[:, 0])
        assert top[k].get_label() == list(cmp.runs)[k].removeprefix("run/")
    # each run its own colour and line style
    assert len({(ln.get_color(), ln.get_linestyle()) for ln in top[:-1]}) == len(runs)
    with pytest.raises(ValueError, match=r"Comparison.plot: ax must be 2 Axes"):
        cmp.plot(ax=axes[0])


def test_a_sweep_plot_draws_into_the_axes_given_and_keeps_writing_sweep_png(tmp_path):
    import matplotlib.pyplot as plt

    from fadi_mj.studies.sweep import Sweep, SweepResult, columns, parse_grid, plot

    sw = Sweep("arm_as_printed", [parse_grid("plant.constants.M0=0.3,0.4,0.5")],
               metrics=["rms_error", "max_abs_u"])
    rows = [{"point": i, "sample": None, "plant.constants.M0": m, "status": "ok",
             "rms_error": 0.01 * (i + 1), "max_abs_u": 5.0 + i, "saturated_fraction": 0.0}
            for i, m in enumerate((0.3, 0.4, 0.5))]
    res = SweepResult(rows, columns(rows, sw.keys()), 1, 0.1, sweep=sw)
    fig, axes = plt.subplots(2, 1)
    p = res.plot(ax=axes)
    assert p.figure is fig and p.axes.shape == (2, 1)
    assert list(p.lines[0, 0][0].get_xdata()) == [0.3, 0.4, 0.5]
    assert list(p.lines[0, 0][0].get_ydata()) == [0.01, 0.02, 0.03]
    assert list(p.lines[1, 0][0].get_ydata()) == [5.0, 6.0, 7.0]
    assert axes[1].get_ylabel() == "max_abs_u [V]"
    with pytest.raises(ValueError, match=r"SweepResult.plot: ax must be 2 Axes \(2 x 1\)"):
        res.plot(ax=axes[:1])
    with pytest.raises(ValueError, match="pass sweep="):
        SweepResult(rows, res.columns, 1, 0.1).plot()
    png = plot(res, sw, tmp_path / "sweep.png")
    assert _png_dpi(png) == pytest.approx(300.0, abs=0.01)


def test_labels_become_mathtext_with_one_theta_each():
    from fadi_mj.studies.report import mathtext

    assert mathtext("rate dtheta/dt [rad/s]") == r"rate $\dot\theta$ [rad/s]"
    assert mathtext("angle theta [rad]") == r"angle $\theta$ [rad]"
    assert mathtext("raw u (FADI)") == "raw $u$ (FADI)"


def test_the_envelope_holds_every_sample_and_the_marks_say_where_data_leaves():
    import matplotlib.pyplot as plt

    t = np.linspace(0.0, 20.0, 4001)
    y = 0.5 * np.cos(35.0 * t)
    edges, lo, hi = plotting.envelope(t, y, 0.25)
    assert edges.size == lo.size + 1 == 81 and edges[-1] == t[-1]  # 80 windows of 0.25 s
    k = np.minimum(np.searchsorted(edges, t, side="right") - 1, lo.size - 1)
    assert np.all((lo[k] <= y) & (y <= hi[k]))  # no sample outside its band
    # a window of 0.25 s holds a whole period (0.18 s): the band reaches the crests, to the
    # sampling's 1 - cos(pi * 35 * 0.005) = 0.015 (relative)
    assert np.all(hi > 0.5 * 0.98) and np.all(lo < -0.5 * 0.98)
    _, ax = plt.subplots()
    x = np.linspace(0.0, 10.0, 4000)
    marks = plotting.mark_beyond(ax, x, np.where(x > 1.0, 5.0, 0.0), -1.0, 1.0, "C0")
    assert marks == "▲"
    top, = ax.get_lines()
    # one mark per sixtieth of the range that has data beyond: 54 of the 60, from t = 1 s
    assert top.get_xdata().size == plotting.MARKS * 9 // 10
    assert top.get_xdata().min() > 1.0 and np.all(top.get_ydata() == 1.0)
    assert plotting.beyond_label("raw u (FADI)", "▲▼") == "raw u (FADI; beyond the axis: ▲▼)"
