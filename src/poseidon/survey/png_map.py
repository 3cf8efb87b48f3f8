"""The dive's burial map as a picture (paper Figure 14): ``burial_map.png``.

It needs nothing but the table: positions in longitude and latitude at true aspect, points
coloured by burial depth on one colour scale shared by the labelled and predicted panels, the
error on a scale centred at zero, regions circled in red with their mean and standard
deviation, a scale bar and a north arrow; with dump years, the implied burial rates beside the
basin's sediment-core rates. Estimates flagged ``low_confidence`` are magenta-edged triangles.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from matplotlib.colors import Normalize, TwoSlopeNorm  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.patches import Ellipse  # noqa: E402
from matplotlib.ticker import MaxNLocator  # noqa: E402

from poseidon.survey.dive_table import trusted  # noqa: E402
from poseidon.survey.regions import EARTH_RADIUS_M, REFERENCE_RATES_CM_YR  # noqa: E402

MAP_CONF = {
    "depth_limits_m": None,
    "colormap": "viridis",
    "label_objects": 30,
    "tiles": "OpenStreetMap",
    "thumbnail_px": 420,
}
M_PER_DEG = np.pi * EARTH_RADIUS_M / 180
NO_ESTIMATE = {"marker": "x", "color": "0.4", "s": 30, "zorder": 3}
NOT_LABELLED = {"marker": "o", "facecolors": "none", "edgecolors": "0.4", "s": 30, "zorder": 3}
LOW_CONFIDENCE = {"marker": "^", "edgecolors": "#d0008f", "linewidths": 1.6, "s": 70, "zorder": 4}
"""Estimates flagged low_confidence: triangles with a magenta edge, filled like the others."""
LOW_CONFIDENCE_HTML = {"color": "#d0008f", "weight": 3, "dash_array": "4 3"}
REGION_MARGIN_M = 30.0
"""Circles are drawn this far outside a region's outermost object."""


def ok_depths(table: pd.DataFrame) -> pd.Series:
    """Estimated burial depths of the objects whose status is ok (NaN elsewhere)."""
    return table["burial_depth_m"].where(table["status"] == "ok")


def depth_limits(table: pd.DataFrame, limits=None) -> tuple[float, float]:
    """The colour scale of burial depth: ``limits`` or 0 to the deepest estimate or label."""
    if limits:
        return float(limits[0]), float(limits[1])
    values = pd.concat([ok_depths(table), table["labelled_burial_depth_m"]]).dropna()
    top = float(values.max()) if len(values) else 1.0
    return 0.0, max(top, 0.05)


def nice_length(m: float) -> float:
    """The largest 1, 2 or 5 times a power of ten not above ``m``."""
    power = 10 ** np.floor(np.log10(m))
    return max(k * power for k in (1, 2, 5) if k * power <= m)


def map_extent(table: pd.DataFrame, regions: pd.DataFrame, min_extent_m: float = 200.0):
    """(lon0, lon1, lat0, lat1) around the objects and region circles, with a margin, at least
    ``min_extent_m`` wide and no flatter than 4:3 either way."""
    lat = pd.concat([table["lat"], regions.get("lat", pd.Series(dtype=float))]).dropna()
    lon = pd.concat([table["lon"], regions.get("lon", pd.Series(dtype=float))]).dropna()
    lat_c, lon_c = (lat.min() + lat.max()) / 2, (lon.min() + lon.max()) / 2
    cos0 = np.cos(np.radians(lat_c))
    reach = float(regions["radius_m"].max()) + REGION_MARGIN_M if len(regions) else 0.0
    north = (lat.max() - lat.min()) * M_PER_DEG / 2 + reach
    east = (lon.max() - lon.min()) * M_PER_DEG * cos0 / 2 + reach
    north, east = max(north, min_extent_m / 2), max(east, min_extent_m / 2)
    north, east = max(north, 0.75 * east), max(east, 0.75 * north)
    north, east = 1.2 * north + reach * 0.3, 1.15 * east
    dlat, dlon = north / M_PER_DEG, east / (M_PER_DEG * cos0)
    return lon_c - dlon, lon_c + dlon, lat_c - dlat, lat_c + dlat


def frame_map(ax, extent) -> float:
    """Axes of a map over ``extent`` at true aspect; returns the central latitude."""
    lon0, lon1, lat0, lat1 = extent
    lat_c = (lat0 + lat1) / 2
    ax.set_xlim(lon0, lon1)
    ax.set_ylim(lat0, lat1)
    ax.set_aspect(1 / np.cos(np.radians(lat_c)))
    ax.ticklabel_format(useOffset=False, style="plain")
    ax.tick_params(labelsize=7)
    ax.tick_params(axis="x", labelrotation=30)
    ax.xaxis.set_major_locator(MaxNLocator(4))
    ax.set_xlabel("longitude (°E)", fontsize=8)
    ax.set_ylabel("latitude (°N)", fontsize=8)
    ax.grid(color="0.85", lw=0.5)
    ax.set_facecolor("#f4f7fa")
    return lat_c


def scale_bar_and_north(ax, lat0: float) -> None:
    """A scale bar (lower left) and a north arrow (upper right) in axes coordinates."""
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    width_m = (x1 - x0) * M_PER_DEG * np.cos(np.radians(lat0))
    length = nice_length(width_m / 4)
    dx = length / (M_PER_DEG * np.cos(np.radians(lat0)))
    bx, by = x0 + 0.05 * (x1 - x0), y0 + 0.06 * (y1 - y0)
    ax.plot([bx, bx + dx], [by, by], color="k", lw=3, solid_capstyle="butt")
    label = f"{length / 1000:g} km" if length >= 1000 else f"{length:g} m"
    ax.text(bx + dx / 2, by + 0.015 * (y1 - y0), label, ha="center", va="bottom", fontsize=7)
    ax.annotate(
        "N",
        xy=(0.93, 0.95),
        xytext=(0.93, 0.81),
        xycoords="axes fraction",
        ha="center",
        va="center",
        fontsize=9,
        fontweight="bold",
        arrowprops={"facecolor": "k", "width": 3, "headwidth": 9, "headlength": 8},
    )


def circle_regions(ax, table: pd.DataFrame, regions: pd.DataFrame, column: str, unit="m") -> None:
    """Red circles around the regions, labelled with n and the mean and std of ``column``."""
    for r in regions.itertuples():
        sel = table["region"] == r.region
        values = table.loc[sel, column].dropna()
        radius = r.radius_m + REGION_MARGIN_M
        cos0 = np.cos(np.radians(r.lat))
        ax.add_patch(
            Ellipse(
                (r.lon, r.lat),
                2 * radius / (M_PER_DEG * cos0),
                2 * radius / M_PER_DEG,
                fill=False,
                edgecolor="red",
                lw=1.2,
            )
        )
        text = f"{r.region_name} (n={sel.sum()})"
        if len(values):
            spread = f" ± {values.std(ddof=1):.2f}" if len(values) > 1 else ""
            text += f"\n{values.mean():.2f}{spread} {unit}"
        ax.text(
            r.lon,
            r.lat + radius / M_PER_DEG,
            text,
            color="red",
            fontsize=7,
            ha="center",
            va="bottom",
            bbox={"facecolor": "white", "alpha": 0.7, "edgecolor": "none", "pad": 1},
            clip_on=True,
        )


def label_objects(ax, table: pd.DataFrame) -> None:
    """Object ids beside their points, leaving out those that would overlap a placed one."""
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    placed: list[tuple[float, float]] = []
    for r in table.itertuples():
        fx, fy = (r.lon - x0) / (x1 - x0), (r.lat - y0) / (y1 - y0)
        if any(abs(fx - px) < 0.22 and abs(fy - py) < 0.05 for px, py in placed):
            continue
        placed.append((fx, fy))
        ax.annotate(
            r.object_id,
            (r.lon, r.lat),
            xytext=(4, 3),
            textcoords="offset points",
            fontsize=6,
            color="0.25",
        )


def flagged(table: pd.DataFrame) -> pd.Series:
    """Objects with an estimate that is flagged low_confidence."""
    if "low_confidence" not in table:
        return pd.Series(False, index=table.index)
    return (table["status"] == "ok") & ~trusted(table["low_confidence"])


def _panel(ax, table, column, norm, cmap, regions, title, extent, labels: bool) -> object:
    """One map: points coloured by ``column``, triangles where the estimate is flagged low
    confidence; crosses where there is no estimate, rings where the object is not labelled."""
    lat0 = frame_map(ax, extent)
    has = table[column].notna()
    low = flagged(table) & (column != "labelled_burial_depth_m")
    sc = ax.scatter(
        table.loc[has & ~low, "lon"],
        table.loc[has & ~low, "lat"],
        c=table.loc[has & ~low, column],
        cmap=cmap,
        norm=norm,
        s=45,
        edgecolors="k",
        linewidths=0.5,
        zorder=3,
    )
    ax.scatter(
        table.loc[has & low, "lon"],
        table.loc[has & low, "lat"],
        c=table.loc[has & low, column],
        cmap=cmap,
        norm=norm,
        **LOW_CONFIDENCE,
    )
    failed = ~has & (table["status"] != "ok")
    if column == "labelled_burial_depth_m":
        failed = pd.Series(False, index=table.index)
    unlabelled = ~has & ~failed
    ax.scatter(table.loc[failed, "lon"], table.loc[failed, "lat"], **NO_ESTIMATE)
    ax.scatter(table.loc[unlabelled, "lon"], table.loc[unlabelled, "lat"], **NOT_LABELLED)
    if labels:
        label_objects(ax, table)
    circle_regions(ax, table, regions, column)
    scale_bar_and_north(ax, lat0)
    ax.set_title(title, fontsize=9)
    return sc


def rate_rows(table: pd.DataFrame, regions: pd.DataFrame, max_objects: int = 40) -> pd.DataFrame:
    """Rows of the rate panel: each object with a rate (unless there are more than
    ``max_objects``), then each region's mean; label, min, max, std and kind."""
    rows = table[table["burial_rate_min_cm_yr"].notna()].sort_values(["region", "object_id"])
    if len(rows) > max_objects:
        rows = rows.iloc[:0]
    objects = pd.DataFrame(
        {
            "label": [
                o + (f" ({r})" if r else "")
                for o, r in zip(rows.object_id, rows.region, strict=True)
            ],
            "lo": rows["burial_rate_min_cm_yr"],
            "hi": rows["burial_rate_max_cm_yr"],
            "std": rows["burial_rate_std_cm_yr"],
            "kind": "object",
        }
    )
    if "burial_rate_min_cm_yr" in regions:
        regions = regions[regions["burial_rate_min_cm_yr"].notna()]
        means = pd.DataFrame(
            {
                "label": [
                    f"region {r.region} {r.region_name} (mean)" for r in regions.itertuples()
                ],
                "lo": regions["burial_rate_min_cm_yr"],
                "hi": regions["burial_rate_max_cm_yr"],
                "std": regions["burial_rate_std_cm_yr"],
                "kind": "region",
            }
        )
        objects = pd.concat([objects, means], ignore_index=True)
    return objects.reset_index(drop=True)


def _rates_panel(ax, rows: pd.DataFrame, reference) -> None:
    """Implied burial rate ranges (first to last dump year) beside the core rates."""
    ax.axvspan(min(reference), max(reference), color="0.88", lw=0, label="sediment cores: range")
    for k, x in enumerate(sorted(set(reference))):
        ax.axvline(
            x, color="0.5", lw=0.8, ls=":", label="sediment cores: rates" if k == 0 else None
        )
    styles = {
        "object": ("C0", "object: dumped in first to last year"),
        "region": ("red", "region mean"),
    }
    for kind, (colour, label) in styles.items():
        sel = rows[rows["kind"] == kind]
        if sel.empty:
            continue
        ax.hlines(sel.index, sel["lo"], sel["hi"], color=colour, lw=3, label=label)
        ax.errorbar(
            sel["lo"], sel.index, xerr=sel["std"].fillna(0), fmt="o", color=colour, ms=4, capsize=2
        )
    ax.set_yticks(rows.index, rows["label"], fontsize=7)
    ax.invert_yaxis()
    ax.set_xlabel("implied burial rate (cm/yr)", fontsize=8)
    ax.tick_params(axis="x", labelsize=7)
    ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.3), ncol=4, frameon=False)
    ax.set_title(
        "Burial rate since dumping (dot ± std: dumped in the first year, the paper's assumption) "
        "vs. San Pedro Basin cores (Alexander and Lee 2009)",
        fontsize=9,
    )


def _legend(style: dict) -> dict:
    """Line2D keywords drawing the marker of a scatter ``style``."""
    return {
        "marker": style["marker"],
        "color": style.get("color", style.get("edgecolors")),
        "mfc": "none" if style.get("facecolors") == "none" else None,
    }


def burial_map_png(
    table: pd.DataFrame, regions: pd.DataFrame, out: Path, conf=None, title: str = ""
) -> Path:
    """Write the PNG map: labelled, predicted and error panels where labels exist (else
    predicted only), and a burial rate panel where the table has rates."""
    conf = {**MAP_CONF, **(conf or {})}
    table = table.assign(
        burial_depth_m=ok_depths(table),
        burial_depth_error_m=table["burial_depth_error_m"].where(table["status"] == "ok"),
    )
    located = table[table["lat"].notna() & table["lon"].notna()]
    if located.empty:
        raise ValueError("no object of the dive has a readable position (lat, lon)")
    labelled = located["labelled_burial_depth_m"].notna().any()
    rates = rate_rows(table, regions)
    panels = [("burial_depth_m", "predicted burial depth")]
    if labelled:
        panels.insert(0, ("labelled_burial_depth_m", "labelled burial depth"))
        panels.append(("burial_depth_error_m", "error (predicted − labelled)"))
    extent = map_extent(located, regions)
    aspect = (extent[3] - extent[2]) / ((extent[1] - extent[0]) * np.cos(np.radians(extent[2])))
    heights = [4.2 * aspect + 0.6] + ([0.9 + 0.22 * len(rates)] if len(rates) else [])
    fig = plt.figure(figsize=(4.6 * len(panels) + 1.4, sum(heights) + 0.9), layout="constrained")
    grid = fig.add_gridspec(len(heights), len(panels), height_ratios=heights)
    norm = Normalize(*depth_limits(located, conf["depth_limits_m"]))
    cmap = plt.get_cmap(conf["colormap"])
    show_labels = len(located) <= conf["label_objects"]
    axes = []
    for i, (column, name) in enumerate(panels):
        ax = fig.add_subplot(grid[0, i])
        colours = (norm, cmap)
        if column == "burial_depth_error_m":
            err = located[column].abs().max()
            lim = float(err) if np.isfinite(err) and err > 0 else 0.05
            colours = (TwoSlopeNorm(0, -lim, lim), "RdBu_r")
        sc = _panel(ax, located, column, *colours, regions, name, extent, show_labels and i == 0)
        if column == "burial_depth_error_m":
            fig.colorbar(sc, ax=ax, shrink=0.7, label="burial depth error (m)")
        axes.append(ax)
    fig.colorbar(
        plt.cm.ScalarMappable(norm, cmap),
        ax=axes[: 2 if labelled else 1],
        shrink=0.7,
        label="burial depth (m)",
    )
    n_failed = int((located["status"] != "ok").sum())
    n_low = int(flagged(located).sum())
    handles = [
        Line2D([], [], marker="o", color="0.6", mec="k", ls="", label="object"),
        Line2D(
            [],
            [],
            marker=LOW_CONFIDENCE["marker"],
            color="0.6",
            mec=LOW_CONFIDENCE["edgecolors"],
            mew=LOW_CONFIDENCE["linewidths"],
            ms=8,
            ls="",
            label=f"low confidence ({n_low})",
        ),
        Line2D([], [], ls="", label=f"no estimate ({n_failed})", **_legend(NO_ESTIMATE)),
        Line2D([], [], marker="o", color="red", mfc="none", ms=10, ls="", label="region"),
    ]
    if labelled:
        n = int(located["labelled_burial_depth_m"].isna().sum())
        handles.insert(
            2, Line2D([], [], ls="", label=f"not labelled ({n})", **_legend(NOT_LABELLED))
        )
    fig.legend(handles=handles, loc="outside lower center", ncol=5, fontsize=8, frameon=False)
    if len(rates):
        reference = conf.get("reference_rates_cm_yr", REFERENCE_RATES_CM_YR)
        _rates_panel(fig.add_subplot(grid[1, :]), rates, reference)
    fig.suptitle(title, fontsize=10)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return Path(out)
