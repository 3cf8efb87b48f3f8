"""A dive's burial table: one row per object of objects.csv, as ``burial.csv`` and as EPSG:4326
points in ``burial.gpkg``, with its regions and burial rates (paper section 5).

Objects that failed, at a stage or in the input checks, keep their row: their ``status``
says why, their numbers are empty. ``results/summary.csv`` joins the tables of all dives.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

import geopandas as gpd
import numpy as np
import pandas as pd

from poseidon.aggregate.confidence import reasons_text
from poseidon.core.io import read_json
from poseidon.survey.regions import (
    REFERENCE_RATES_CM_YR,
    assign_regions,
    burial_rates,
    region_stats,
)

SURVEY_CONF = {
    "region_distance_m": 300.0,
    "min_region_objects": 2,
    "reference_rates_cm_yr": list(REFERENCE_RATES_CM_YR),
}
COLUMNS = [
    "dive",
    "object_id",
    "lat",
    "lon",
    "water_depth_m",
    "cad_model",
    "status",
    "burial_depth_m",
    "burial_depth_lo_m",
    "burial_depth_hi_m",
    "burial_depth_std_m",
    "burial_ratio",
    "buried_volume_fraction",
    "oriented_height_m",
    "tilt_deg",
    "confidence",
    "low_confidence",
    "predicted_error_m",
    "confidence_reasons",
    "frames_used",
    "backends",
    "labelled_burial_depth_m",
    "burial_depth_error_m",
    "region",
    "region_name",
    "burial_rate_min_cm_yr",
    "burial_rate_max_cm_yr",
    "burial_rate_std_cm_yr",
]
"""Columns of burial.csv; lengths in meters, tilt (axis from the floor normal) in degrees.
``burial_depth_lo_m``/``_hi_m``: the interval of burial.json; ``low_confidence``: true where
the object's predicted error exceeds the calibrated threshold, and for every row without an
estimate (nothing in it to trust); ``confidence_reasons``: what makes up the predicted error,
largest first, in words and centimeters (empty without an estimate: ``status`` says why)."""
FLOAT_FORMAT = "%.10g"
"""CSV numbers: ten significant digits (0.1 mm at 1 km, 1e-7 degrees of latitude)."""
REGION_COLUMNS = ["region", "region_name", "n_objects", "n_estimated", "lat", "lon", "radius_m"]
"""The first columns of regions.csv (see :func:`poseidon.survey.regions.region_stats`)."""
MEASURES = ("burial_depth_m", "burial_ratio", "buried_volume_fraction", "oriented_height_m")


def trusted(values: pd.Series) -> pd.Series:
    """Rows of a ``low_confidence`` column that are not flagged: false there (as written or
    read back, ``False``/``"False"``/0); an empty cell counts as flagged."""

    def ok(v) -> bool:
        return str(v).strip().lower() in ("false", "0", "0.0")

    return values.map(ok).astype(bool)


def _float(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")


def backends(masks: Mapping | None, hypotheses: Mapping | None, cameras: Mapping | None) -> str:
    """Which backend made the masks, the monocular poses and the reconstruction."""
    parts = []
    if masks is not None:
        used = {f.get("backend") for f in masks.get("frames", {}).values()} - {None}
        parts.append(f"segment: {'+'.join(sorted(used)) or masks.get('backend', '?')}")
    if hypotheses is not None:
        parts.append(f"pose: {hypotheses.get('backend', '?')}")
    if cameras is not None:
        parts.append(f"sfm: {cameras.get('backend', 'colmap')}")
    return "; ".join(parts)


def object_row(
    object_id: str,
    source: Mapping,
    burial: Mapping,
    masks: Mapping | None = None,
    hypotheses: Mapping | None = None,
    cameras: Mapping | None = None,
    uncertainty: Mapping | None = None,
    gt: Mapping | None = None,
) -> dict:
    """The table row of one object from its files (``source``: its row of objects.csv)."""
    ok = burial.get("status") == "ok"
    if ok and burial.get("low_confidence") is None:
        raise ValueError(
            f"{object_id}: burial.json has status ok but no low_confidence (written by an older "
            "version of the burial stage: rerun it)"
        )
    row = {
        "object_id": object_id,
        "lat": _float(source.get("lat")),
        "lon": _float(source.get("lon")),
        "water_depth_m": _float(source.get("depth_m")),
        "cad_model": burial.get("cad_model") or source.get("cad_model"),
        "status": burial.get("status", "burial: no status"),
        "confidence": _float(burial.get("confidence")) if ok else float("nan"),
        "low_confidence": bool(burial.get("low_confidence")) if ok else True,
        "predicted_error_m": _float(burial.get("predicted_error_m")) if ok else float("nan"),
        "confidence_reasons": reasons_text(burial.get("confidence_reasons")) if ok else "",
        "frames_used": burial.get("frames_registered"),
        "backends": backends(masks, hypotheses, cameras),
    }
    for key in MEASURES:
        row[key] = _float(burial.get(key)) if ok else float("nan")
    row["tilt_deg"] = _float(burial.get("tilt_deg")) if ok else float("nan")
    lo, hi = burial.get("burial_depth_interval_m") or (None, None)
    row["burial_depth_lo_m"] = _float(lo) if ok else float("nan")
    row["burial_depth_hi_m"] = _float(hi) if ok else float("nan")
    if uncertainty is not None:
        row["burial_depth_std_m"] = _float(uncertainty.get("burial_depth_std_m"))
    if gt is not None and gt.get("burial_depth_m") is not None:
        row["labelled_burial_depth_m"] = float(gt["burial_depth_m"])
        row["burial_depth_error_m"] = row["burial_depth_m"] - row["labelled_burial_depth_m"]
    return row


def skipped_row(object_id: str, source: Mapping, reason: str) -> dict:
    """The row of an object the input checks refused."""
    return {
        "object_id": object_id,
        "lat": _float(source.get("lat")),
        "lon": _float(source.get("lon")),
        "water_depth_m": _float(source.get("depth_m")),
        "cad_model": source.get("cad_model"),
        "status": f"input: {reason}",
        "confidence_reasons": "",
    }


def _read(path) -> dict | None:
    return read_json(path) if path else None


def dive_table(report: Mapping, files: Mapping[str, Mapping[str, str]], conf=None) -> pd.DataFrame:
    """The burial table of a dive.

    ``report`` is the dive's input_report.json (settings, objects.csv rows, skipped objects);
    ``files[object_id]`` names its ``burial`` json and, where present, ``masks``,
    ``hypotheses``, ``cameras``, ``uncertainty`` and ``gt``. Rows follow objects.csv.
    """
    conf = {**SURVEY_CONF, **(conf or {})}
    sources = {str(r.get("object_id")): r for r in report.get("rows", [])}
    order = [o for o in sources if o in files or o in report.get("skipped", {})]
    order += sorted(set(files) - set(order)) + sorted(set(report.get("skipped", {})) - set(order))
    rows = []
    for oid in order:
        source = sources.get(oid, {})
        if oid in files:
            f = files[oid]
            docs = {k: _read(f.get(k)) for k in ("masks", "hypotheses", "cameras")}
            docs.update(uncertainty=_read(f.get("uncertainty")), gt=_read(f.get("gt")))
            rows.append(object_row(oid, source, read_json(f["burial"]), **docs))
        else:
            rows.append(skipped_row(oid, source, report["skipped"][oid]))
    table = pd.DataFrame(rows).reindex(columns=COLUMNS)
    table["dive"] = report.get("dive")
    table["backends"] = table["backends"].fillna("")
    table["frames_used"] = table["frames_used"].astype("Int64")
    table["low_confidence"] = ~trusted(table["low_confidence"])
    table = assign_regions(table, conf["region_distance_m"], conf["min_region_objects"])
    settings = report.get("settings", {})
    if settings.get("dump_years"):
        lo, hi = burial_rates(table["burial_depth_m"], settings["date"], settings["dump_years"])
        std, _ = burial_rates(table["burial_depth_std_m"], settings["date"], settings["dump_years"])
        table["burial_rate_min_cm_yr"], table["burial_rate_max_cm_yr"] = lo, hi
        table["burial_rate_std_cm_yr"] = std
    return table[COLUMNS]


def dive_regions(table: pd.DataFrame, report: Mapping, conf=None) -> pd.DataFrame:
    """Regional statistics of a dive's table (see :func:`poseidon.survey.regions.region_stats`)."""
    conf = {**SURVEY_CONF, **(conf or {})}
    settings = report.get("settings", {})
    stats = region_stats(
        table, settings.get("date"), settings.get("dump_years"), conf["reference_rates_cm_yr"]
    )
    if stats.empty:
        stats = pd.DataFrame(columns=REGION_COLUMNS)
    stats.insert(0, "dive", report.get("dive"))
    return stats


def read_table(path: Path) -> pd.DataFrame:
    """A burial.csv or summary.csv as written, text columns as text ("" where empty; a table
    written before ``confidence_reasons`` existed reads with it empty)."""
    text = ("dive", "object_id", "cad_model", "status", "backends", "region", "region_name")
    text += ("confidence_reasons",)
    table = pd.read_csv(path, dtype=dict.fromkeys(text, str))
    if "confidence_reasons" not in table:
        table["confidence_reasons"] = ""
    for col in text:
        table[col] = table[col].fillna("")
    table["frames_used"] = table["frames_used"].astype("Int64")
    table["low_confidence"] = ~trusted(table["low_confidence"])
    return table


def read_regions(path: Path) -> pd.DataFrame:
    """A regions.csv as written."""
    return pd.read_csv(path, dtype={"dive": str, "region": str, "region_name": str})


def to_geodataframe(table: pd.DataFrame) -> gpd.GeoDataFrame:
    """The table as points in EPSG:4326 (longitude, latitude); no geometry where unknown."""
    geometry = gpd.points_from_xy(table["lon"], table["lat"])
    missing = ~(np.isfinite(table["lon"]) & np.isfinite(table["lat"]))
    geometry[missing.to_numpy()] = None
    return gpd.GeoDataFrame(table.copy(), geometry=geometry, crs="EPSG:4326")


def object_files(
    objects: list[str],
    labelled: Mapping[str, str],
    burial: list[str],
    masks: list[str],
    hypotheses: list[str],
    cameras: list[str],
    uncertainty: list[str] = (),
) -> dict[str, dict[str, str]]:
    """Each object's stage files, from the rule's lists (in the order of ``objects``) and
    its labels (``labelled``: object id -> gt.json)."""
    files = {
        oid: {"burial": b, "masks": m, "hypotheses": h, "cameras": c}
        for oid, b, m, h, c in zip(objects, burial, masks, hypotheses, cameras, strict=True)
    }
    for oid, path in zip(objects, uncertainty, strict=False):
        files[oid]["uncertainty"] = path
    for oid, path in labelled.items():
        files[oid]["gt"] = path
    return files


def run(
    *,
    report: Path,
    burial: list[str],
    masks: list[str],
    hypotheses: list[str],
    cameras: list[str],
    table: Path,
    gpkg: Path,
    regions: Path,
    objects: list[str],
    labelled: Mapping[str, str],
    gt: list[str] = (),
    uncertainty: list[str] = (),
    conf: dict | None = None,
) -> pd.DataFrame:
    """The dive_table stage: every object's row (``report``: the dive's input_report.json;
    the stage files as lists in the order of ``objects``) into ``table`` (burial.csv),
    ``gpkg`` (burial.gpkg, layer "burial") and ``regions`` (regions.csv); returns the table.
    ``gt`` lists the labels the rule reads (``labelled`` maps them to their objects)."""
    dive = read_json(report)
    files = object_files(objects, labelled, burial, masks, hypotheses, cameras, uncertainty)
    rows = dive_table(dive, files, conf)
    rows.to_csv(table, index=False, float_format=FLOAT_FORMAT)
    Path(gpkg).unlink(missing_ok=True)
    to_geodataframe(rows).to_file(gpkg, layer="burial", driver="GPKG")
    dive_regions(rows, dive, conf).to_csv(regions, index=False, float_format=FLOAT_FORMAT)
    n_ok = int((rows["status"] == "ok").sum())
    print(f"{len(rows)} objects, {n_ok} with a burial depth", file=sys.stderr)
    return rows
