# How a Run, a Study and a Diagram show themselves in Jupyter: _repr_html_ (the metrics table and
# a small plot) and _repr_svg_ (the diagram), from real runs.
import re
import shutil
import xml.etree.ElementTree as ET

import pytest

import blockflow
from conftest import PAPER, ROOT


def svgs(text: str) -> list:
    """Every <svg> of the HTML, parsed (a broken one raises)."""
    return [ET.fromstring(m) for m in re.findall(r"<svg.*?</svg>", text, re.S)]


def test_a_run_shows_its_metrics_table_and_a_plot_of_its_sink():
    r = blockflow.run(PAPER)
    page = r._repr_html_()
    assert page.startswith("<p><b>blockflow run</b>: completed, 160000 steps of rk4 to t = 20")
    assert "<th>rmse</th>" in page
    for e in r.metrics["metrics"]["elements"]:
        assert f"<td>{e['estimate']}</td>" in page
        assert f"<td>{e['rmse']:.4g}</td>" in page
    (plot,) = svgs(page)
    lines = plot.findall("{http://www.w3.org/2000/svg}polyline")
    assert len(lines) == 4  # the sink's first four columns
    # Drawn as the minimum and maximum of each of 420 pixel columns: never the whole recording.
    for line in lines:
        assert len(line.get("points").split()) <= 2 * 420


def test_a_study_shows_its_summary_with_intervals_and_a_plot(tmp_path):
    s = blockflow.study(str(ROOT / "graphs/studies/noise_vs_gain.json"), out=str(tmp_path / "s"))
    page = s._repr_html_()
    assert page.startswith("<p><b>blockflow study</b>: completed, 72 runs, 0 failed")
    assert "(95% interval)</th>" in page
    assert page.count("<tr>") == 1 + len(s.summary)
    (plot,) = svgs(page)
    # A mean and its two interval lines per value of the second key (3 values of R).
    assert len(plot.findall("{http://www.w3.org/2000/svg}polyline")) == 3 * 3


@pytest.mark.skipif(shutil.which("dot") is None, reason="Graphviz's dot is not installed")
def test_a_diagram_shows_as_its_svg_picture():
    d = blockflow.diagram(PAPER)
    assert d.dot == blockflow.dot(PAPER)
    svg = ET.fromstring(d._repr_svg_())
    text = "".join(svg.itertext())
    for block in ("source", "delay", "diff", "truth", "sink", "metrics"):
        assert block in text
