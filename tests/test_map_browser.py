"""The HTML burial map in headless Chromium with no network: markers and popups in the DOM."""

from __future__ import annotations

import csv
import re

import cv2
import numpy as np
import pytest

import browser
from poseidon.survey.dive_table import dive_regions
from poseidon.survey.html_map import burial_map_html
from poseidon.survey.web_assets import external_links
from test_maps import REPORT, map_table

needs_chromium = pytest.mark.skipif(
    browser.chromium() is None, reason="no headless Chromium (run.sh test installs it as root)"
)
MARKER = re.compile(r"<path\b[^>]*\bclass=\"leaflet-interactive\"[^>]*>")


def rendered(page, tmp_path) -> tuple[list[str], list[str]]:
    """(SVG paths Leaflet drew, text of every popup opened in turn) of ``page`` offline."""
    dom = browser.offline(browser.with_popups_opened(page, tmp_path / "opened.html"), "--dump-dom")
    popups = re.findall(r'<div class="popup-copy">(.*?)</div><!--popup-end-->', dom, re.S)
    return MARKER.findall(dom), popups


def test_the_page_links_nothing_off_the_machine(tmp_path):
    t = map_table()
    page = burial_map_html(t, dive_regions(t, REPORT), {}, tmp_path / "m.html").read_text()
    assert external_links(page) == []
    assert "cdn.jsdelivr.net" not in page and "code.jquery.com" not in page
    assert "L.map(" in page and "jQuery v3.7.1" in page and "Leaflet 1.9.3" in page


@needs_chromium
def test_every_marker_and_popup_renders_offline(tmp_path):
    t = map_table().assign(low_confidence=[True, False, False, True, False, False])
    picture = tmp_path / "qa.png"
    cv2.imwrite(str(picture), np.full((120, 200, 3), 90, np.uint8))
    regions = dive_regions(t, REPORT)
    scene = tmp_path / "barrel_02" / "scene.glb"
    page = burial_map_html(
        t, regions, {"barrel_02": picture}, tmp_path / "m.html", scenes={"barrel_02": scene}
    )
    paths, popups = rendered(page, tmp_path)
    # six objects and two region circles (the labelled layer starts hidden)
    assert len(paths) == len(t) + len(regions) == 8
    assert sum('stroke-dasharray="4 3"' in p for p in paths) == 2
    assert sum('stroke="red"' in p for p in paths) == len(regions)
    ids = sorted(re.search(r"<b>(\w+)</b>", p).group(1) for p in popups)
    assert ids == sorted(t["object_id"])
    by_id = {re.search(r"<b>(\w+)</b>", p).group(1): p for p in popups}
    assert "0.45 m" in by_id["barrel_02"] and "data:image/jpeg;base64," in by_id["barrel_02"]
    assert 'href="barrel_02/scene.glb"' in by_id["barrel_02"]
    assert "scene.glb" not in by_id["barrel_01"]
    assert "scale: too few frames" in by_id["barrel_05"]
    assert "(low: do not trust)" in by_id["barrel_03"]


@needs_chromium
@pytest.mark.slow
def test_the_integration_dive_map_renders_offline(integration, tmp_path):
    _, out = integration
    with open(out / "itest" / "burial.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    paths, popups = rendered(out / "itest" / "burial_map.html", tmp_path)
    assert len(popups) == len(rows) >= 1
    assert all(row["status"] == "ok" for row in rows)
    for row in rows:
        popup = next(p for p in popups if f"<b>{row['object_id']}</b>" in p)
        assert f"{float(row['burial_depth_m']):.2f} m" in popup
        link = re.search(r'href="([^"]+scene\.glb)"', popup)
        assert link is not None and (out / "itest" / link.group(1)).is_file()
    assert len(paths) >= len(rows)
