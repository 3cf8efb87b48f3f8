"""The dive's interactive burial map (folium): ``burial_map.html``.

The same points as the PNG map over web tiles (or a blank background); each popup holds the
object's numbers and its QA picture, embedded in the file, and a link to the object's scene.glb
(relative: it resolves while the page stays in its dive folder). The page carries Leaflet and
jQuery itself (``web_assets``) and opens without internet.
Estimates flagged ``low_confidence`` are dashed magenta rings in their own layer.
"""

from __future__ import annotations

import base64
import html
import os
from pathlib import Path

import cv2
import matplotlib
import numpy as np
import pandas as pd

from poseidon.core.io import read_image
from poseidon.survey.png_map import (
    LOW_CONFIDENCE_HTML,
    MAP_CONF,
    depth_limits,
    ok_depths,
)
from poseidon.survey.web_assets import inline_assets


def thumbnail(path: Path, width: int) -> str:
    """A picture as an embeddable JPEG data URI, ``width`` pixels wide."""
    img = read_image(path, "bgr")
    f = width / img.shape[1]
    img = cv2.resize(img, (width, round(img.shape[0] * f)), interpolation=cv2.INTER_AREA)
    ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, 85])
    return "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode()


def _fmt(value, digits=2, scale=1.0, unit="") -> str:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return "–"
    return "–" if not np.isfinite(v) else f"{scale * v:.{digits}f}{unit}"


def _relative(path, page: Path) -> str | None:
    """``path`` as seen from the folder of ``page`` (links survive moving the results)."""
    if not path:
        return None
    return Path(os.path.relpath(Path(path).resolve(), Path(page).resolve().parent)).as_posix()


def _is_low(row) -> bool:
    """Whether a table row (itertuples) is an estimate flagged low_confidence."""
    return row.status == "ok" and bool(getattr(row, "low_confidence", False))


LEGEND_HTML = (
    "<div class='poseidon-legend' style='position: fixed; bottom: 24px; left: 12px;"
    " z-index: 9999; background: white; padding: 6px 8px; border: 1px solid #888;"
    " font-size: 12px'>"
    "<b>burial depth (m)</b><br>"
    "<div style='width: 160px; height: 10px; background: linear-gradient(to right, {ramp})'>"
    "</div><div style='display: flex; justify-content: space-between; width: 160px'>"
    "<span>{vmin:.2f}</span><span>{vmid:.2f}</span><span>{vmax:.2f}</span></div>"
    "<svg width='16' height='16'><circle cx='8' cy='8' r='6' fill='#7fbf7f' stroke='black'/>"
    "</svg> burial depth estimate<br>"
    "<svg width='16' height='16'><circle cx='8' cy='8' r='6' fill='#7fbf7f' stroke='{low}'"
    " stroke-width='3' stroke-dasharray='4 3'/></svg> low confidence (do not trust)<br>"
    "<svg width='16' height='16'><circle cx='8' cy='8' r='6' fill='#777777' stroke='black'/>"
    "</svg> no estimate</div>"
)


def legend_html(colours: list[str], vmin: float, vmax: float) -> str:
    """The legend box: the depth colour ramp with its limits, and the three kinds of point."""
    return LEGEND_HTML.format(
        ramp=", ".join(colours),
        vmin=vmin,
        vmid=(vmin + vmax) / 2,
        vmax=vmax,
        low=LOW_CONFIDENCE_HTML["color"],
    )


def popup_html(row, picture: str | None, width: int, scene: str | None = None) -> str:
    """The popup of one object: its numbers, (a data URI of) its QA picture and a link to its
    3D scene (``scene``: a path relative to the page)."""
    depth = _fmt(row.burial_depth_m, 2, 1, " m")
    if np.isfinite(row.burial_depth_lo_m):
        depth += f" ({row.burial_depth_lo_m:.2f}–{row.burial_depth_hi_m:.2f})"
    if np.isfinite(row.burial_depth_std_m):
        depth += f" ± {row.burial_depth_std_m:.2f} m"
    fields = [
        ("CAD model", row.cad_model),
        ("status", row.status),
        ("burial depth", depth),
        ("burial ratio", _fmt(row.burial_ratio)),
        ("buried volume", _fmt(row.buried_volume_fraction, 0, 100, " %")),
        ("tilt", _fmt(row.tilt_deg, 0, 1, "°")),
        (
            "confidence",
            _fmt(row.confidence) + (" (low: do not trust)" if _is_low(row) else ""),
        ),
        ("predicted error", _fmt(row.predicted_error_m, 2, 1, " m")),
        ("why", getattr(row, "confidence_reasons", "") or "–"),
        ("frames used", row.frames_used),
        ("labelled depth", _fmt(row.labelled_burial_depth_m, 2, 1, " m")),
        (
            "burial rate",
            f"{_fmt(row.burial_rate_min_cm_yr)}–{_fmt(row.burial_rate_max_cm_yr)} cm/yr",
        ),
        ("region", f"{row.region} {row.region_name}".strip() or "–"),
        ("backends", row.backends),
        ("position", f"{row.lat:.6f}, {row.lon:.6f}"),
    ]
    cells = "".join(
        f"<tr><th style='text-align:left;padding-right:8px'>{k}</th>"
        f"<td>{html.escape(str(v))}</td></tr>"
        for k, v in fields
        if not (isinstance(v, float) and np.isnan(v))
    )
    img = f"<img src='{picture}' width='{width}'>" if picture else ""
    link = (
        f"<br><a href='{html.escape(scene, quote=True)}' download>3D scene (scene.glb)</a>"
        if scene
        else ""
    )
    return (
        f"<b>{html.escape(row.object_id)}</b><table style='font-size:12px'>{cells}</table>"
        f"{img}{link}"
    )


def burial_map_html(
    table: pd.DataFrame,
    regions: pd.DataFrame,
    pictures: dict,
    out: Path,
    conf=None,
    scenes: dict | None = None,
) -> Path:
    """Write the interactive map; ``pictures[object_id]`` is its QA picture (PNG) if any,
    ``scenes[object_id]`` its scene.glb, linked from the popup."""
    import folium

    conf = {**MAP_CONF, **(conf or {})}
    table = table.assign(burial_depth_m=ok_depths(table))
    located = table[table["lat"].notna() & table["lon"].notna()]
    if located.empty:
        raise ValueError("no object of the dive has a readable position (lat, lon)")
    vmin, vmax = depth_limits(located, conf["depth_limits_m"])
    cmap = matplotlib.colormaps[conf["colormap"]]
    colours = [matplotlib.colors.to_hex(cmap(x)) for x in np.linspace(0, 1, 9)]

    def scale(depth: float) -> str:
        return matplotlib.colors.to_hex(cmap((depth - vmin) / max(vmax - vmin, 1e-9)))

    m = folium.Map(
        location=[located["lat"].mean(), located["lon"].mean()],
        tiles=conf["tiles"],
        control_scale=True,
        zoom_start=16,
    )
    inline_assets(m)
    predicted = folium.FeatureGroup(name="predicted burial depth").add_to(m)
    flagged_group = folium.FeatureGroup(name="predicted, low confidence").add_to(m)
    labels = folium.FeatureGroup(name="labelled burial depth", show=False).add_to(m)
    circles = folium.FeatureGroup(name="regions").add_to(m)
    width = conf["thumbnail_px"]
    for row in located.itertuples():
        picture = pictures.get(row.object_id)
        uri = thumbnail(picture, width) if picture and Path(picture).is_file() else None
        ok = np.isfinite(row.burial_depth_m)
        low = _is_low(row)
        colour = scale(np.clip(row.burial_depth_m, vmin, vmax)) if ok else "#777777"
        tip = f"{row.object_id}: " + (f"{row.burial_depth_m:.2f} m" if ok else row.status)
        edge = LOW_CONFIDENCE_HTML if low else {"color": "black", "weight": 1}
        folium.CircleMarker(
            [row.lat, row.lon],
            radius=8,
            fill=True,
            fill_color=colour,
            fill_opacity=0.9,
            tooltip=tip + (" (low confidence)" if low else ""),
            popup=folium.Popup(
                popup_html(row, uri, width, _relative((scenes or {}).get(row.object_id), out)),
                max_width=width + 40,
            ),
            **edge,
        ).add_to(flagged_group if low else predicted)
        if np.isfinite(row.labelled_burial_depth_m):
            folium.CircleMarker(
                [row.lat, row.lon],
                radius=5,
                color="white",
                weight=1,
                fill=True,
                fill_color=scale(np.clip(row.labelled_burial_depth_m, vmin, vmax)),
                fill_opacity=1.0,
                tooltip=f"{row.object_id}: labelled {row.labelled_burial_depth_m:.2f} m",
            ).add_to(labels)
    for r in regions.itertuples():
        text = (
            f"region {r.region} ({r.region_name}): n = {r.n_objects}, burial depth "
            f"{_fmt(r.burial_depth_mean_m)} ± {_fmt(r.burial_depth_std_m)} m"
        )
        if np.isfinite(getattr(r, "burial_rate_min_cm_yr", np.nan)):
            text += (
                f"; burial rate {r.burial_rate_min_cm_yr:.2f}–{r.burial_rate_max_cm_yr:.2f}"
                f" cm/yr (cores {r.reference_rate_min_cm_yr:.2f}–"
                f"{r.reference_rate_max_cm_yr:.2f})"
            )
        folium.Circle(
            [r.lat, r.lon], radius=r.radius_m + 30.0, color="red", fill=False, tooltip=text
        ).add_to(circles)
    m.get_root().html.add_child(folium.Element(legend_html(colours, vmin, vmax)))
    folium.LayerControl(collapsed=False).add_to(m)
    m.fit_bounds(
        [
            [located["lat"].min(), located["lon"].min()],
            [located["lat"].max(), located["lon"].max()],
        ],
        padding=(30, 30),
    )
    m.save(str(out))
    return Path(out)
