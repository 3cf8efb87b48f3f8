"""Burial maps: the PNG's panels and scales, and an HTML map whose popups carry their pictures."""

from __future__ import annotations

import re

import cv2
import numpy as np
import pandas as pd

from poseidon.survey.dive_table import COLUMNS, dive_regions, read_table
from poseidon.survey.html_map import burial_map_html, popup_html
from poseidon.survey.maps import run as run_maps
from poseidon.survey.png_map import burial_map_png, depth_limits, map_extent, nice_length
from poseidon.survey.regions import haversine_m
from test_regions import offsets

REPORT = {
    "dive": "d1",
    "settings": {"name": "d1", "date": "2021-07-02", "dump_years": [1947, 1961]},
}


def map_table(labelled: bool = True) -> pd.DataFrame:
    """Six objects of a dive table: a centre group, an eastern pair, one failed."""
    lat, lon = offsets(33.61, -118.42, [0, 80, 40, 1500, 1560, 700], [0, 30, -60, 0, 40, 300])
    depth = [0.40, 0.35, 0.45, 0.20, 0.25, np.nan]
    t = pd.DataFrame({c: np.nan for c in COLUMNS}, index=range(6))
    t = t.assign(
        dive="d1",
        object_id=[f"barrel_{i:02d}" for i in range(6)],
        lat=lat,
        lon=lon,
        cad_model="barrel",
        status=["ok"] * 5 + ["scale: too few frames"],
        burial_depth_m=depth,
        burial_ratio=[0.4] * 5 + [np.nan],
        frames_used=[30] * 6,
        backends="segment: provided; pose: foundpose; sfm: colmap",
        region=["R1"] * 3 + ["R2"] * 2 + [""],
        region_name=["west"] * 3 + ["east"] * 2 + [""],
        burial_rate_min_cm_yr=100 * np.array(depth) / 74,
        burial_rate_max_cm_yr=100 * np.array(depth) / 60,
    )
    if labelled:
        t["labelled_burial_depth_m"] = [0.42, 0.40, 0.50, 0.25, np.nan, 0.30]
        t["burial_depth_error_m"] = t["burial_depth_m"] - t["labelled_burial_depth_m"]
    return t


def test_nice_scale_bar_lengths():
    assert [nice_length(x) for x in (0.9, 3.3, 70, 260, 1400)] == [0.5, 2, 50, 200, 1000]


def test_colour_scale_is_shared_and_configurable():
    t = map_table()
    assert depth_limits(t) == (0.0, 0.50)  # the deepest label, beyond the deepest estimate
    assert depth_limits(t, [0.1, 0.6]) == (0.1, 0.6)


def test_extent_holds_every_object_and_region_at_a_sane_aspect():
    t = map_table()
    regions = dive_regions(t, REPORT)
    lon0, lon1, lat0, lat1 = map_extent(t, regions)
    assert (t["lon"].between(lon0, lon1) & t["lat"].between(lat0, lat1)).all()
    width = haversine_m(lat0, lon0, lat0, lon1)
    height = haversine_m(lat0, lon0, lat1, lon0)
    assert 0.7 < height / width < 1.4


def test_png_map_with_labels_has_three_panels(tmp_path):
    t, regions = map_table(), dive_regions(map_table(), REPORT)
    out = burial_map_png(t, regions, tmp_path / "map.png", title="d1")
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] > 1.5 * img.shape[0] * 0.8
    # a dive without labels gets the predicted panel alone: a narrower picture
    single = cv2.imread(str(burial_map_png(map_table(False), regions, tmp_path / "one.png")))
    assert single.shape[1] < 0.6 * img.shape[1]


def test_html_map_popups_embed_numbers_and_pictures(tmp_path):
    t, regions = map_table(), dive_regions(map_table(), REPORT)
    picture = tmp_path / "qa.png"
    cv2.imwrite(str(picture), np.full((120, 200, 3), 90, np.uint8))
    out = burial_map_html(t, regions, {"barrel_00": picture}, tmp_path / "map.html")
    text = out.read_text()
    assert text.count("data:image/jpeg;base64,") == 1
    for oid in t["object_id"]:
        assert oid in text
    assert "scale: too few frames" in text and "burial depth (m)" in text
    assert (
        len(re.findall(r"L\.circleMarker\(", text))
        == len(t) + t["labelled_burial_depth_m"].notna().sum()
    )
    assert len(re.findall(r"L\.circle\(", text)) == len(regions)
    blank = burial_map_html(t, regions, {}, tmp_path / "blank.html", {"tiles": None}).read_text()
    assert "tile.openstreetmap.org" not in blank and "tile.openstreetmap.org" in text


def test_popup_lists_the_objects_numbers():
    row = next(map_table().itertuples())
    html = popup_html(row, None, 300)
    assert "0.40 m" in html and "0.42 m" in html and "R1 west" in html
    assert "0.54–0.67 cm/yr" in html


def test_maps_from_written_tables(tmp_path):
    t = map_table()
    t.to_csv(tmp_path / "burial.csv", index=False)
    dive_regions(t, REPORT).to_csv(tmp_path / "regions.csv", index=False)
    assert read_table(tmp_path / "burial.csv")["region"].tolist()[-1] == ""
    png, html = run_maps(
        table=tmp_path / "burial.csv",
        regions=tmp_path / "regions.csv",
        png=tmp_path / "m.png",
        html=tmp_path / "m.html",
        objects=list(t["object_id"]),
    )
    assert png.stat().st_size > 10_000 and html.stat().st_size > 5_000


def test_maps_without_regions_or_rates(tmp_path):
    t = map_table().assign(region="", region_name="", burial_rate_min_cm_yr=np.nan)
    regions = dive_regions(t, {"dive": "d1", "settings": {}})
    assert len(regions) == 0
    assert cv2.imread(str(burial_map_png(t, regions, tmp_path / "m.png"))) is not None
    assert "barrel_05" in burial_map_html(t, regions, {}, tmp_path / "m.html").read_text()


def _magenta_pixels(path) -> int:
    """Pixels of the low-confidence edge colour (#d0008f) in a PNG."""
    img = cv2.imread(str(path)).astype(int)
    return int((np.abs(img - [0x8F, 0x00, 0xD0]).sum(axis=2) < 60).sum())


def test_low_confidence_objects_are_drawn_apart_on_the_png(tmp_path):
    t = map_table().assign(low_confidence=False)
    regions = dive_regions(t, REPORT)
    none = _magenta_pixels(burial_map_png(t, regions, tmp_path / "none.png"))
    t.loc[[0, 3], "low_confidence"] = True
    two = _magenta_pixels(burial_map_png(t, regions, tmp_path / "two.png"))
    # the legend's triangle is there either way; two flagged objects on the predicted and
    # error panels add four more
    assert none > 0 and two > 2 * none


def test_low_confidence_objects_have_their_own_layer_and_legend_in_html(tmp_path):
    t = map_table().assign(low_confidence=[True, False, False, True, False, True])
    text = burial_map_html(t, dive_regions(t, REPORT), {}, tmp_path / "m.html").read_text()
    assert "predicted, low confidence" in text and "low confidence (do not trust)" in text
    # barrel_00 and barrel_03 are flagged; barrel_05 failed and is drawn as no estimate
    assert len(re.findall(r'"dashArray": "4 3"', text)) == 2
    assert "barrel_00: 0.40 m (low confidence)" in text
    assert "barrel_05: scale: too few frames" in text
    assert "barrel_05: scale: too few frames (low confidence)" not in text
