"""Figures and report of `deltaftc run` (deltaftc.viz.figures, deltaftc.viz.report, deltaftc.viz.outputs).

One short closed-loop run (paper scenario cut to 2 s, two controllers; the fault at 1.5 s and
its detection stay inside) is shared by the module; every figure is checked for existence,
declared pixel size and non-blankness, and the report's numbers against metrics.json.
"""

from __future__ import annotations

import dataclasses
import json
import math
import re
import tomllib
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from deltaftc.analysis.metrics import obstacle_clearances
from deltaftc.model.robot import DeltaRobot
from deltaftc.resources import SCENARIO_DIR
from deltaftc.scenario.scenario import load_scenario, parse_scenario
from deltaftc.scenario.trajectory import Trajectory
from deltaftc.study import run_all
from deltaftc.viz import figures, report, style
from deltaftc.viz.outputs import metrics_doc, write_data, write_figures

CONTROLLERS = ["ftc_hinf", "hinf"]


@pytest.fixture(scope="module")
def robot():
    return DeltaRobot.default()


@pytest.fixture(scope="module")
def run(robot, tmp_path_factory):
    sc = dataclasses.replace(load_scenario(None, robot), duration=2.0).with_controllers(CONTROLLERS)
    t = np.arange(int(round(sc.duration / sc.dt_control))) * sc.dt_control
    ref = Trajectory(sc.traj_times, sc.traj_points).reference(robot, t)
    results = run_all(sc, robot, ref, quiet=True)
    doc = metrics_doc(sc, results)
    out = tmp_path_factory.mktemp("run")
    write_data(out, results, doc)  # metrics.json as `deltaftc run` writes it
    paths = write_figures(out, results, doc, sc, robot)
    return {"sc": sc, "results": results, "doc": doc, "out": out, "paths": paths}


def _check_png(path: Path) -> None:
    assert path.is_file() and path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", path
    img = imread(path)
    w, h = figures.FIGSIZE_PX
    assert img.shape[:2] == (h, w), f"{path.name}: {img.shape[1]}x{img.shape[0]} px, declared {w}x{h}"
    rgb = img[..., :3]
    assert float(rgb.std()) > 0.05, f"{path.name} looks blank (pixel std {rgb.std():.3f})"
    ink = np.mean(np.any(rgb < 0.9, axis=-1))  # fraction of pixels that are not (near) white
    assert ink > 0.02, f"{path.name}: only {ink:.1%} of the pixels are drawn"


def test_every_figure_written_at_declared_size(run):
    names = [p.name for p in run["paths"]]
    # the paper scenario has no sensor fault and no camera: fig14 (the sensor story) is left out
    assert names == [f"{stem}.png" for stem, _ in figures.FIGURES if stem != "fig14_sensor_faults"]
    assert len(names) == 11  # fig03..fig13
    for p in run["paths"]:
        assert p.parent == run["out"] / "figures"
        _check_png(p)


def test_report_numbers_equal_metrics_json(run):
    md = (run["out"] / "report.md").read_text()
    stored = json.loads((run["out"] / "metrics.json").read_text())["controllers"]
    table = report.parse_metrics_table(md)
    assert list(table) == CONTROLLERS
    checked = 0
    for name, metrics in stored.items():
        row = table[name]
        assert row["status"] == metrics["status"]
        for key, want in metrics.items():
            if key in ("status", "reason"):
                continue
            if key not in row:  # structured metrics (lists of dicts, long lists): their own section
                assert not (want is None or isinstance(want, (int, float))), f"number {key} missing from the table"
                assert f"### `{key}`" in md, key
                continue
            got = row[key]
            if want is None:
                assert got is None, (name, key, got)
            elif isinstance(want, list):
                assert got == pytest.approx(want, rel=report.REL_TOL), (name, key, got, want)
            elif isinstance(want, (bool, int)):
                assert got == want, (name, key, got, want)
            else:
                assert math.isclose(got, want, rel_tol=report.REL_TOL, abs_tol=0.0), (name, key, got, want)
                checked += 1
    assert checked >= 30
    assert report.REL_TOL <= 1e-4  # at least 4 significant digits


def test_report_embeds_every_figure_and_html_references_them(run):
    out = run["out"]
    md = (out / "report.md").read_text()
    html = (out / "report.html").read_text()
    assert html.startswith("<!DOCTYPE html>") and html.rstrip().endswith("</html>")
    for p in run["paths"]:
        rel = f"figures/{p.name}"
        assert f"]({rel})" in md, rel
        assert f'src="{rel}"' in html, rel
        assert (out / rel).is_file()
    # scenario parameters: the fault, the observer, the detection, each controller's gains
    for text in ("20*q1**2 + 15*qd1 + 14*cos(q1)", "f_plus", "hold_time", "omega_u", "ramp_time"):
        assert text in md, text
    assert html.count("<table>") >= 5 and "<pre><code" in html
    if run["sc"].trajectory_info.get("mode") == "obstacles":
        assert "### Obstacle clearance" in md
    assert "<strong>" in html and "**" not in re.sub(r"<pre>.*?</pre>|<code>.*?</code>", "", html, flags=re.S)


def test_controller_colours_fixed_and_distinct():
    a = style.controller_colors(["ftc_hinf", "hinf", "smc", "fl"])
    b = style.controller_colors(["fl", "mine", "ftc_hinf", "other"])
    assert a["ftc_hinf"] == b["ftc_hinf"] and a["fl"] == b["fl"]
    assert len(set(a.values())) == 4 and len(set(b.values())) == 4


@pytest.mark.slow
def test_diverged_episode_is_drawn_as_far_as_it_got(run, robot, tmp_path):
    """A truncated record ending in non-finite samples (what a diverged episode leaves)."""
    r = run["results"]["hinf"]
    k = int(1.6 / r.dt)
    series = {key: v[:k].copy() for key, v in r.series.items()}
    series["tau_cmd"][-1] = np.inf
    series["q"][-1] = np.nan
    series["p"][-20:] *= 5.0  # blown up before the stop
    bad = dataclasses.replace(
        r, t=r.t[:k], series=series, qpos=r.qpos[:k], status="diverged", reason="t=1.600 s: synthetic"
    )
    results = {"ftc_hinf": run["results"]["ftc_hinf"], "hinf": bad}
    doc = json.loads(json.dumps(run["doc"]))
    doc["controllers"]["hinf"].update(status="diverged", reason=bad.reason)
    only = ["fig03_actuator_motion", "fig07_paths", "fig08_forces", "fig09_criteria", "fig11_residuals"]
    only.append("fig13_fault_transient")
    paths = write_figures(tmp_path, results, doc, run["sc"], robot, only=only)
    assert [p.stem for p in paths] == only
    for p in paths:
        _check_png(p)
    md = (tmp_path / "report.md").read_text()
    assert "hinf diverged" in md and "synthetic" in md


POINTS_TRAJECTORY = {
    "mode": "points",
    "z0": -0.42,
    "times": [0.0, 0.3, 1.0, 1.7, 2.4],
    "points": [[-0.10, -0.08], [-0.09, -0.07], [-0.05, 0.02], [0.02, 0.06], [0.07, 0.03]],
}


@pytest.mark.parametrize("mode", ["obstacles", "points"])
def test_paths_figure_in_both_trajectory_modes(run, robot, tmp_path, mode):
    """Obstacles mode draws through planning.plot_plan (obstacles, margins, clearance in the
    legend); points mode draws the desired path and the accuracy points."""
    data = tomllib.loads((SCENARIO_DIR / "paper.toml").read_text())
    if mode == "obstacles":
        data["trajectory"] = tomllib.loads((SCENARIO_DIR / "plan_example.toml").read_text())["trajectory"]
    else:
        data["trajectory"] = POINTS_TRAJECTORY
    sc = parse_scenario(data, f"{mode}-test", robot)
    assert sc.trajectory_info["mode"] == mode
    ctx = figures.make_context(run["results"], run["doc"], sc, robot)
    fig = figures.fig07_paths(ctx)
    labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    if mode == "obstacles":
        assert "obstacle" in labels and any(lab.startswith("safety margin") for lab in labels), labels
        assert all(any(lab.startswith(f"{n}: clearance") for lab in labels) for n in CONTROLLERS), labels
        assert set(obstacle_clearances(run["results"], sc)) == set(CONTROLLERS)
    else:
        assert "accuracy points" in labels and "desired path" in labels, labels
        assert all(n in labels for n in CONTROLLERS), labels
        assert obstacle_clearances(run["results"], sc) == {}
    fig.savefig(tmp_path / "fig07.png", dpi=figures.DPI)
    _check_png(tmp_path / "fig07.png")


@pytest.mark.slow
def test_fault_free_scenario_draws_without_fault_marks(run, robot, tmp_path):
    from deltaftc.sim.faults import FaultSet

    sc = dataclasses.replace(run["sc"], faults=FaultSet())
    assert sc.fault_time is None
    ctx = figures.make_context(run["results"], run["doc"], sc, robot)
    for draw in (figures.fig04_joint_errors, figures.fig07_paths, figures.fig13_fault_transient):
        fig = draw(ctx)
        labels = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
        assert not any(lab.startswith("fault onset") for lab in labels), labels
        fig.savefig(tmp_path / f"{draw.__name__}.png", dpi=figures.DPI)
        _check_png(tmp_path / f"{draw.__name__}.png")


def test_markdown_converter_constructs():
    md = "\n".join(
        [
            "# Title <x>",
            "",
            "A paragraph with `a|b` and **bold** & more.",
            "",
            "| k | v |",
            "| :--- | ---: |",
            "| `ITAE` | **1.5** |",
            "| a \\| b | 2 |",
            "",
            "![cap](figures/f.png)",
            "",
            "- one",
            "- two",
            "",
            "```toml",
            "x = '<y>'",
            "```",
        ]
    )
    h = report.markdown_to_html(md)
    assert "<h1>Title &lt;x&gt;</h1>" in h
    assert "<p>A paragraph with <code>a|b</code> and <strong>bold</strong> &amp; more.</p>" in h
    assert '<td class="r"><strong>1.5</strong></td>' in h and '<td class="l">a | b</td>' in h
    assert '<img src="figures/f.png" alt="cap">' in h
    assert "<li>one</li>" in h and "<li>two</li>" in h
    assert '<pre><code class="language-toml">x = &#x27;&lt;y&gt;&#x27;</code></pre>' in h


def test_number_format_round_trips():
    for v in (0.0030499408085447304, 1.6337376749460843e-06, 2567.2413027943207, 0.029000000000000137, 12.0):
        assert math.isclose(report.parse_number(report.fmt_number(v)), v, rel_tol=report.REL_TOL)
    assert report.parse_number(report.fmt_number(None)) is None
    assert report.parse_number(report.fmt_number([2, 3])) == [2, 3]
    assert report.parse_number("**0.5**") == 0.5


@pytest.mark.slow
def test_sensor_fault_figure_only_where_there_is_a_sensor_story(robot, tmp_path):
    sc = dataclasses.replace(load_scenario(SCENARIO_DIR / "sensor_faults.toml", robot), duration=2.2)
    sc = sc.with_controllers(["ftc_hinf"])
    t = np.arange(int(round(sc.duration / sc.dt_control))) * sc.dt_control
    ref = Trajectory(sc.traj_times, sc.traj_points).reference(robot, t)
    results = run_all(sc, robot, ref, quiet=True)
    doc = metrics_doc(sc, results)
    paths = figures.write_all(results, doc, sc, tmp_path, robot)
    assert not (tmp_path / "report.md").exists()  # the figures alone
    assert [p.name for p in paths][-1] == "fig14_sensor_faults.png"
    _check_png(paths[-1])
    # the encoder-2 bias at 2 s is in the reading, and the reconstruction removes it
    r = results["ftc_hinf"]
    late = r.t > 2.1
    assert np.max(np.abs((r["q_meas"] - r["q"])[late, 1])) > 4e-3
    assert np.max(np.abs((r["q_used"] - r["q"])[late, 1])) < 1e-3


def _lines_data(fig) -> list[list[tuple[str, np.ndarray, np.ndarray]]]:
    """Per axes, every drawn line: (colour, x, y) -- what a figure shows, not its pixels."""
    from matplotlib.colors import to_hex

    return [
        [
            (to_hex(ln.get_color()), np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float))
            for ln in ax.lines
        ]
        for ax in fig.axes
    ]


def test_fixed_layout_keeps_every_trace_and_every_label_inside_the_figure(run, robot):
    """The fixed layout (common.arrange, no layout engine) draws the same data as a constrained
    layout would: each controller's series is the drawn line, point for point; every axes, its
    labels and the legend lie inside the figure, the legend below the lowest axes."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    from deltaftc.viz.figures import common

    ctx = figures.make_context(run["results"], run["doc"], run["sc"], robot)
    fig = figures.fig04_joint_errors(ctx)
    common.arrange(fig)
    for i, lines in enumerate(_lines_data(fig)):
        for name, r in run["results"].items():
            e = (r["q"][:, i] - r["q_d"][:, i]) * 1e3
            mine = [ln for ln in lines if ln[0] == style.controller_colors(CONTROLLERS)[name]]
            assert len(mine) == 1 and np.array_equal(mine[0][1], r.t) and np.allclose(mine[0][2], e, equal_nan=True)
    for stem, _ in figures.FIGURES[:-1]:
        fig = figures.BY_STEM[stem].draw(ctx)
        common.arrange(fig)
        FigureCanvasAgg(fig).draw()
        renderer = fig.canvas.get_renderer()
        w, h = figures.FIGSIZE_PX
        low = min(ax.get_position().y0 for ax in fig.axes) * h
        for ax in fig.axes:
            bb = ax.get_tightbbox(renderer)
            assert bb.x0 >= -1 and bb.x1 <= w + 1 and bb.y0 >= -1 and bb.y1 <= h + 1, (stem, bb)
        if fig.legends:
            leg = fig.legends[0].get_window_extent(renderer)
            assert leg.y0 >= 0 and leg.y1 <= low, (stem, leg, low)


def test_outputs_written_by_helper_processes_equal_those_written_here(run, robot, tmp_path):
    """deltaftc.viz.views: the same files (PNG, CSV and npz bytes) from this process and a forked
    helper sharing the items as from this process alone; SVG on request."""
    from deltaftc.engine.progress import Progress
    from deltaftc.viz import views

    one, two, svg = tmp_path / "one", tmp_path / "two", tmp_path / "svg"
    args = (run["sc"], run["results"], run["doc"], robot)
    views.write_run(one, *args, recording=False, workers=1)
    shown = Progress(quiet=True)
    assert views.write_run(two, *args, recording=False, workers=2, progress=shown) == [
        "figures/",
        "report.md",
        "report.html",
    ]
    pngs = sorted(p.name for p in (one / "figures").iterdir())
    assert pngs == [p.name for p in run["paths"]]
    for sub in ("figures", "timeseries", "episodes"):
        names = sorted(p.name for p in (one / sub).iterdir())
        assert names and names == sorted(p.name for p in (two / sub).iterdir()), sub
        for name in names:
            assert (one / sub / name).read_bytes() == (two / sub / name).read_bytes(), (sub, name)
    assert (one / "report.md").read_text() == (two / "report.md").read_text()
    assert (two / "metrics.json").read_text() == (run["out"] / "metrics.json").read_text()
    assert sorted(ln.split(":")[1].strip() for ln in shown.lines) == ["data", "figures", "report"]
    assert any("11 png figures in 2 processes" in ln for ln in shown.lines)
    views.write_run(svg, *args, data=False, recording=False, fmt="svg", workers=2)
    files = sorted(p.name for p in (svg / "figures").iterdir())
    assert files == [p.stem + ".svg" for p in run["paths"]]
    assert (svg / "figures" / files[0]).read_text().lstrip().startswith("<?xml")
    assert not (svg / "timeseries").exists()


def test_work_items_cover_every_output_once_largest_first(run):
    from deltaftc.viz.views import work_items

    stems = [s for s, _ in figures.FIGURES]
    items = work_items(run["results"], stems)
    assert sorted(it.name for it in items if it.kind == "figure") == sorted(stems)
    assert [it.name for it in items if it.kind == "data"] == list(run["results"])
    assert [it.cost for it in items] == sorted((it.cost for it in items), reverse=True)


def test_a_helper_that_cannot_be_forked_leaves_no_process_behind(run, robot, tmp_path, monkeypatch):
    """deltaftc.viz.views: the second helper's fork fails (EAGAIN); the first is ended, the error raised."""
    import errno
    import multiprocessing
    from multiprocessing.context import ForkProcess

    from deltaftc.viz import views

    real, calls = ForkProcess.start, []

    def start(self):
        calls.append(1)
        if len(calls) == 2:
            raise OSError(errno.EAGAIN, "Resource temporarily unavailable")
        return real(self)

    monkeypatch.setattr(ForkProcess, "start", start)
    with pytest.raises(OSError, match="Resource temporarily unavailable"):
        views.write_run(tmp_path / "out", run["sc"], run["results"], run["doc"], robot, recording=False, workers=3)
    assert len(calls) == 2 and multiprocessing.active_children() == []
