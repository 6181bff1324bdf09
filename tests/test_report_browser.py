"""The HTML report in a real headless browser (Chromium from Debian's packages).

:func:`speakerloc.report.browser.screenshot_report` takes a screenshot of the page and counts the
``<img>`` elements the browser decoded. A good page must show its figures (every image decoded,
a screenshot with content); a page with a corrupt figure or nothing on it must be caught.
Skipped, with the reason, only when Chromium is absent (install: ``apt-get install -y chromium``).
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from speakerloc.report.attention import plot_fuzzy
from speakerloc.report.browser import find_chromium, screenshot_report
from speakerloc.report.html import Headline, Section, write_report
from speakerloc.report.selfsup import plot_label_errors

needs_chromium = pytest.mark.skipif(find_chromium() is None,
                                reason="chromium is not installed (apt-get install -y chromium)")


def _report(tmp_path, *, title="browser check"):
    f1 = plot_fuzzy(tmp_path / "fuzzy.png", azimuth_ego=20.0, title="one estimate")
    rng = np.random.default_rng(0)
    truth_az = rng.uniform(-60, 60, 80)
    labels = truth_az + rng.normal(0, 3, 80)
    truth = {"azimuth_deg": truth_az, "speaker_id": np.zeros(80, int), "labelled_id": np.zeros(80, int)}
    f2 = plot_label_errors(tmp_path / "labels.png", labels, truth, title="synthetic labels")
    return write_report(
        tmp_path / "report.html", title=title,
        headlines=[Headline("stage", "metric", 1.5, "a baseline")],
        sections=[Section("figures", "two figures", [("fuzzy", f1), ("labels", f2)],
                          [("a table", ["a", "b"], [[1, 2.5]])])],
        config={"seed": 0},
    )


@needs_chromium
def test_a_good_report_shows_every_figure(tmp_path):
    page = _report(tmp_path)
    shot = screenshot_report(page, tmp_path / "shot.png", height=2500)
    assert shot["images"] == 2 and shot["decoded"] == 2 and shot["broken"] == [], shot
    assert shot["size"] == (1200, 2500)
    # a page with figures: grey levels spread, many colours, a good share of ink
    assert shot["std"] > 20, shot
    assert shot["colours"] > 200, shot
    assert shot["non_white_share"] > 0.03, shot


@needs_chromium
def test_a_corrupt_figure_and_an_empty_page_are_caught(tmp_path):
    page = _report(tmp_path)
    html = page.read_text()
    # truncate the first figure's PNG data: the browser cannot decode it
    html = re.sub(r'(src="data:image/png;base64,)([A-Za-z0-9+/=]+)', lambda m: m.group(1) + m.group(2)[:64],
                  html, count=1)
    page.write_text(html)
    shot = screenshot_report(page, tmp_path / "shot.png", height=2500)
    assert shot["images"] == 2 and shot["decoded"] == 1, shot
    assert shot["broken"] == ["fuzzy.png"], shot

    blank = tmp_path / "blank.html"
    blank.write_text("<!DOCTYPE html><html><body></body></html>")
    shot = screenshot_report(blank, tmp_path / "blank.png", height=1000)
    assert shot["images"] == 0
    assert shot["std"] < 1.0 and shot["non_white_share"] < 0.001, shot


def test_missing_browser_is_a_clear_error(tmp_path):
    from speakerloc.errors import SpeakerlocError

    page = _report(tmp_path)
    with pytest.raises(SpeakerlocError, match="chromium"):
        screenshot_report(page, tmp_path / "x.png", chromium=str(tmp_path / "no-such-chromium"))
