"""Proximity regions, their statistics and burial rates, on hand-made tables."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from poseidon.survey.regions import (
    assign_regions,
    burial_rates,
    compass_name,
    decimal_year,
    group_by_proximity,
    haversine_m,
    region_stats,
    years_buried,
)

M_PER_DEG_LAT = 111_195.08  # great-circle meters per degree on the mean Earth radius


def offsets(lat0, lon0, east_m, north_m):
    """(lat, lon) of points ``east_m``, ``north_m`` from (lat0, lon0) (small distances)."""
    lat = lat0 + np.asarray(north_m) / M_PER_DEG_LAT
    lon = lon0 + np.asarray(east_m) / (M_PER_DEG_LAT * np.cos(np.radians(lat0)))
    return lat, lon


def test_haversine_one_degree_of_latitude():
    assert haversine_m(33.0, -118.0, 34.0, -118.0) == pytest.approx(M_PER_DEG_LAT, rel=1e-6)
    assert haversine_m(0, 0, 0, 180) == pytest.approx(np.pi * 6_371_008.8)


def test_single_linkage_chains_and_splits():
    # a chain 0-1-2 with 250 m steps is one group at 300 m though its ends are 500 m apart;
    # two points 1.5 km east are another; a lone point far north a third; one unknown position
    east = [0, 250, 500, 1500, 1600, 0, 0]
    north = [0, 0, 0, 0, 0, 3000, 0]
    lat, lon = offsets(33.61, -118.42, east, north)
    lat[6] = np.nan
    labels = group_by_proximity(lat, lon, 300.0)
    assert labels.tolist() == [0, 0, 0, 1, 1, 2, -1]
    assert len(set(group_by_proximity(lat, lon, 240.0)[:3])) == 3
    assert (group_by_proximity(lat, lon, 1e7)[:6] == 0).all()


def hand_table() -> pd.DataFrame:
    """Five objects in a centre group (one failed) and three to the east; one lone object."""
    east = [0, 60, 120, 30, 60, 1400, 1450, 1500, 700]
    north = [0, 40, 0, 80, -50, 0, 40, 0, 2500]
    lat, lon = offsets(33.61, -118.42, east, north)
    depth = [0.30, 0.40, 0.50, np.nan, 0.40, 0.20, 0.30, 0.25, 0.10]
    status = ["ok"] * 9
    status[3] = "scale: too few frames"
    labelled = [0.35, 0.45, np.nan, 0.40, 0.40, 0.30, 0.30, np.nan, np.nan]
    return pd.DataFrame(
        {
            "object_id": [f"o{i}" for i in range(9)],
            "lat": lat,
            "lon": lon,
            "status": status,
            "burial_depth_m": depth,
            "labelled_burial_depth_m": labelled,
        }
    )


def test_regions_named_by_compass_and_small_groups_left_out():
    t = assign_regions(hand_table(), 300.0, min_objects=2)
    assert t["region"].tolist() == ["R1"] * 5 + ["R2"] * 3 + [""]
    # seen from the centroid of all nine (pulled north by the lone one), the big group lies
    # south-west and the other east
    assert t["region_name"].tolist()[:8] == ["south-west"] * 5 + ["east"] * 3
    assert t["region_name"].iloc[8] == ""
    assert assign_regions(hand_table(), 300.0, min_objects=1)["region"].iloc[8] == "R3"


def test_compass_name():
    lat, lon = offsets(33.61, -118.42, [0, 500, -400, 10], [800, 500, 0, 10])
    names = [compass_name(a, b, 33.61, -118.42, 100.0) for a, b in zip(lat, lon, strict=True)]
    assert names == ["north", "north-east", "west", "centre"]


def test_region_stats_on_a_hand_made_table():
    t = assign_regions(hand_table(), 300.0, min_objects=2)
    stats = region_stats(t, "2021-07-02", [1947, 1961]).set_index("region")
    r1, r2 = stats.loc["R1"], stats.loc["R2"]
    assert (r1.n_objects, r1.n_estimated, r2.n_objects, r2.n_estimated) == (5, 4, 3, 3)
    assert r1.burial_depth_mean_m == pytest.approx(0.40)
    assert r1.burial_depth_std_m == pytest.approx(np.std([0.3, 0.4, 0.5, 0.4], ddof=1))
    assert r2.burial_depth_mean_m == pytest.approx(0.25)
    assert r2.burial_depth_std_m == pytest.approx(0.05)
    assert r1.labelled_burial_depth_mean_m == pytest.approx(0.40)
    assert r1.n_labelled == 4 and r2.n_labelled == 2
    # the farthest object of R1 from its centroid
    dist = haversine_m(r1.lat, r1.lon, t["lat"][:5], t["lon"][:5])
    assert r1.radius_m == pytest.approx(dist.max())
    # 2021-07-02 is 2021.5; dumped mid-1947 -> 74 years, mid-1961 -> 60 years
    assert r1.burial_rate_min_cm_yr == pytest.approx(40 / 74)
    assert r1.burial_rate_max_cm_yr == pytest.approx(40 / 60)
    assert r1.burial_rate_std_cm_yr == pytest.approx(100 * r1.burial_depth_std_m / 74)
    assert (r1.reference_rate_min_cm_yr, r1.reference_rate_max_cm_yr) == (0.07, 0.59)
    assert bool(r1.within_reference) and bool(r2.within_reference)
    deep = t.assign(burial_depth_m=t["burial_depth_m"] * 10)
    assert not region_stats(deep, "2021-07-02", [1947, 1961]).within_reference.any()


def test_burial_rates_per_object():
    assert decimal_year("2021-07-02") == pytest.approx(2021.5)
    assert years_buried("2021-07-02", [1961, 1947]) == pytest.approx((74.0, 60.0))
    lo, hi = burial_rates([0.74, 0.0, np.nan], "2021-07-02", [1947, 1961])
    np.testing.assert_allclose(lo, [1.0, 0.0, np.nan])
    np.testing.assert_allclose(hi, [74 / 60, 0.0, np.nan])
    # the paper's barrel: 0.17 cm/yr over 1947..2021 is 12.6 cm
    assert burial_rates(0.126, "2021-07-02", [1947, 1961])[0] == pytest.approx(0.17, abs=0.001)


def test_dump_year_after_the_survey_is_an_error():
    with pytest.raises(ValueError, match="dump_years"):
        years_buried("1960-05-01", [1947, 1961])
