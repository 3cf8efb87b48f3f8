"""The maps stage: both burial maps of a dive (paper Figure 14) from its table and regions."""

from __future__ import annotations

import sys
from collections.abc import Mapping
from pathlib import Path

from poseidon.survey.dive_table import read_regions, read_table
from poseidon.survey.html_map import burial_map_html
from poseidon.survey.png_map import burial_map_png


def run(
    *,
    table: Path,
    regions: Path,
    png: Path,
    html: Path,
    objects: list[str],
    qa: list[str] = (),
    scenes: list[str] = (),
    conf: Mapping | None = None,
    title: str = "",
) -> tuple[Path, Path]:
    """``png`` (burial_map.png) and ``html`` (burial_map.html) of the dive's ``table``
    (burial.csv) and ``regions`` (regions.csv); ``qa`` are the objects' QA pictures in the
    order of ``objects``, embedded in the HTML popups; ``scenes`` their scene.glb files, linked
    from the popups by a path relative to the page."""
    rows, areas = read_table(table), read_regions(regions)
    pictures = dict(zip(objects, qa, strict=True)) if qa else {}
    burial_map_png(rows, areas, png, conf, title)
    links = dict(zip(objects, scenes, strict=True)) if scenes else {}
    burial_map_html(rows, areas, pictures, html, conf, scenes=links)
    print(f"wrote {png} and {html}", file=sys.stderr)
    return Path(png), Path(html)
