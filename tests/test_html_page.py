"""The self-contained HTML page: inlined figures, escaped tables, rendered by a real browser."""

import re

import numpy as np
import pandas as pd

from browser import assert_renders_cleanly
from snnmap.training.html import page, write_page


def _png(path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    figure = Figure(figsize=(2, 1.5))
    FigureCanvasAgg(figure)
    figure.add_subplot().plot([0, 1], [1, 0])
    figure.savefig(path, format="png")
    return path


def test_page_is_self_contained_and_escaped(tmp_path):
    table = pd.DataFrame({"target": ["<b>x</b>", "generic-core"], "energy": [1234567.0, np.nan], "n": [3, 4]})
    text = page("t & <title>", [("Tables", "a note", table)], {"fig_one": _png(tmp_path / "a.png")})
    assert "<b>x</b>" not in text and "&lt;b&gt;x&lt;/b&gt;" in text and "t &amp; &lt;title&gt;" in text
    assert "1,234,567" in text and "nan" not in text.lower().replace("nanosecond", "")
    assert re.findall(r'src="([^"]+)"', text) and all(s.startswith("data:image/png;base64,") for s in re.findall(r'src="([^"]+)"', text))
    assert not re.search(r"(href|src)=\"(https?:|//|file:)|url\(|@import|<script|<link", text)


def test_page_renders_in_a_headless_browser(tmp_path):
    figures = {"first": _png(tmp_path / "a.png"), "second": _png(tmp_path / "b.png")}
    path = write_page(tmp_path / "page.html", "page", [("one", "", pd.DataFrame({"a": [1.5]})), ("two", "", pd.DataFrame())], figures)
    seen = assert_renders_cleanly(path, images=2, tables=1)
    assert seen["title"] == "page"


def test_the_browser_check_sees_a_broken_image_and_a_network_load(tmp_path):
    import pytest

    from browser import render

    path = tmp_path / "bad.html"
    path.write_text('<!DOCTYPE html><html><head><title>bad</title></head><body><img src="data:image/png;base64,AAAA">'
                    '<img src="http://example.invalid/x.png"></body></html>')
    seen, _ = render(path)
    assert seen["images"] == 2 and seen["broken"] == 2
    with pytest.raises(AssertionError):
        assert_renders_cleanly(path, images=2, tables=0)
