"""The figures say what they show: run plots whose labels and cars do not hide each other, a
crash star in the legend only when a run crashed, captions that tell exact model values from
sampled rates, and box plots that cite the paper rather than SPEC.md."""

import numpy as np
import pytest

pytest.importorskip("matplotlib", reason="figures need matplotlib (the plot extra)")

from matplotlib.patches import Rectangle  # noqa: E402
from matplotlib.text import Annotation, Text  # noqa: E402

from mcadas.adas import Scenario  # noqa: E402
from mcadas.adas.plots import _EGO, _LEAD, plot_runs  # noqa: E402

SC = Scenario("average", 25, 15, 50)


def crash_run():
    return {"t": np.array([0, 1, 2, 3]), "x": np.array([0, 25, 50, 77]),
            "lane": np.array([1, 1, 1, 1]), "crashed": np.array([False, False, False, True]),
            "lC": np.array([False, False, True, False])}


def safe_run():
    """Lane change from t = 1 to t = 7 and back by t = 13, then right lane to x = 500."""
    t = np.array([0, 1, 7, 13, 14, 15, 16, 17, 18, 19, 20])
    x = np.array([0, 23, 188, 322, 350, 378, 406, 434, 462, 490, 500])
    lane = np.array([1, 1, 2, 1, 1, 1, 1, 1, 1, 1, 1])
    return {"t": t, "x": x, "lane": lane, "crashed": np.zeros(t.size, bool),
            "lC": np.zeros(t.size, bool)}


def _legend_labels(fig):
    return [t.get_text() for leg in fig.legends for t in leg.get_texts()]


def _extent(artist, renderer):
    return artist.get_window_extent(renderer)


def test_crash_star_in_the_legend_only_when_a_run_crashed():
    fig = plot_runs([("safe", safe_run())], SC)
    assert not any("crash" in lab for lab in _legend_labels(fig))
    fig = plot_runs([("crash", crash_run()), ("safe", safe_run())], SC)
    assert "crash" in _legend_labels(fig)


def test_crash_text_clear_of_its_star():
    fig = plot_runs([("crash", crash_run())], SC)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    ann = [a for a in ax.texts if isinstance(a, Annotation) and a.get_text().startswith("crash")]
    assert len(ann) == 1
    star = [ln for ln in ax.lines if ln.get_marker() == "*"]
    assert len(star) == 1
    sx, sy = ax.transData.transform((star[0].get_xdata()[0], star[0].get_ydata()[0]))
    half = star[0].get_markersize() * fig.dpi / 72 / 2
    box = Text.get_window_extent(ann[0], r)        # the text itself, not its leader line
    overlaps_x = box.x0 < sx + half and box.x1 > sx - half
    overlaps_y = box.y0 < sy + half and box.y1 > sy - half
    assert not (overlaps_x and overlaps_y), (box, sx, sy, half)


def _boxes(ax, color):
    from matplotlib.colors import to_rgb

    return [p for p in ax.patches if isinstance(p, Rectangle)
            and to_rgb(p.get_facecolor()) == pytest.approx(to_rgb(color))]


def test_lead_car_never_hides_the_ego_car_and_carries_times():
    fig = plot_runs([("safe", safe_run())], SC)
    ax = fig.axes[0]
    ego, lead = _boxes(ax, _EGO), _boxes(ax, _LEAD)
    assert len(ego) == safe_run()["t"].size and len(lead) == 21   # the lead car at t = 0..20
    ego_right = [p for p in ego if p.get_y() < 3.7]
    lead_top = max(p.get_y() + p.get_height() for p in lead)
    assert min(p.get_y() for p in ego_right) >= lead_top     # separate bands of the lane
    lead_labels = [t for t in ax.texts if t.get_color() == "#555555"]
    assert lead_labels, "the lead car's positions carry no times"
    for t in lead_labels:     # each label sits at the lead car's position at that time
        time = int(t.get_text())
        assert t.get_position()[0] == pytest.approx(SC.lead_position(time) - 4.5 / 2)


def test_time_labels_do_not_overlap():
    fig = plot_runs([("safe", safe_run())], SC)
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    ax = fig.axes[0]
    for color in (_EGO, "#555555"):
        labels = sorted((t for t in ax.texts if t.get_color() == color
                         and t.get_text().isdigit()), key=lambda t: t.get_position()[0])
        assert len(labels) >= 5
        boxes = [_extent(t, r) for t in labels]
        for a, b in zip(boxes, boxes[1:]):
            assert a.x1 <= b.x0, (color, a, b)
    ego_texts = [t.get_text() for t in ax.texts if t.get_color() == _EGO]
    assert ego_texts[-1] == "20"          # the last position (the end of the road) is labelled


def test_case_study_captions_tell_exact_from_sampled():
    from mcadas.adas.synthesis import case_study_1

    from adas_util import constant_tables

    t = constant_tables(gains=3, crash=0.3, dx=150, vf=30, dt=6, acc=0, p1=0.5, p2=0.5)
    cs = case_study_1(t, runs=40, seed=1)
    (c1, _), (c2, _) = cs.example_runs()
    assert f"exact P(F crash) = {cs.human_value:.3f}" in c1
    assert f"exact Pmin(F crash) = {cs.adas_value:.3f}" in c2
    rate = cs.human_runs.crashed.mean()
    assert f"sampled: {rate:.0%} ± " in c1 and "of 40 runs crashed" in c1


def test_simulate_plot_caption_capitalisation(tmp_path, capsys, monkeypatch):
    from mcadas.adas import plots
    from mcadas.adas.tablegen import save_tables
    from mcadas.cli import main

    from adas_util import constant_tables

    tdir = save_tables(constant_tables(gains=3, crash=0.3, dx=150, vf=30, dt=6, acc=0,
                                       p1=0.5, p2=0.5), tmp_path / "t")
    seen = {}
    real = plots.plot_runs

    def spy(panels, scenario, **kw):
        seen["captions"] = [c for c, _ in panels]
        return real(panels, scenario, **kw)

    monkeypatch.setattr(plots, "plot_runs", spy)
    assert main(["adas", "simulate", "--tables", str(tdir), "--runs", "5", "--v0", "30",
                 "--v1", "20", "--x1", "40", "--plot", str(tmp_path / "run.png")]) == 0
    human, adas = seen["captions"]
    assert human.startswith("Human alone: exact P(F crash) = ")
    assert adas.startswith("Human + ADAS: exact Pmin(F crash) = ")
    assert "sampled: " in adas and (tmp_path / "run.png").is_file()


def test_box_plot_cites_the_paper_not_spec():
    from mcadas.adas.figures import plot_boxes

    rows = [{"driver": 2, "v0": 25, "v1": 15, "x1": 50, "system": s, "property": p,
             "value": v, "error": ""}
            for s, p, v in (("human", "P=? [F crash]", 0.5), ("adas", "Pmin=? [F crash]", 0.2))]
    fig = plot_boxes(rows)
    texts = " ".join(t.get_text() for t in fig.texts)
    assert "SPEC" not in texts and "Fig. 5(b), (c)" in texts and "exact" in texts
