"""Leaflet and jQuery inlined into the HTML map, so that it opens offline (at sea, no internet).

folium links its scripts and styles from CDNs; a page opened without internet is then blank.
The same versions folium links come from the XStatic packages on PyPI (XStatic-Leaflet 1.9.3,
XStatic-jQuery 3.7.1) and are written into the page itself; Leaflet's CSS images become data
URIs. Bootstrap, Font Awesome and the awesome-markers plugin, which the map does not use, are
dropped. Web tiles stay an option: offline they fail to load and the points lie on a blank
background.
"""

from __future__ import annotations

import base64
import re
from pathlib import Path

from branca.element import Element

IMAGE_URL = re.compile(r"url\((['\"]?)images/([\w.-]+\.png)\1\)")
EXTERNAL = re.compile(r"<(?:script|link)\b[^>]*?(?:src|href)=['\"]?(https?:)?//[^>]*>", re.I)


class Raw(Element):
    """Text put into the page as it is (no template: Leaflet's code has braces of its own)."""

    def __init__(self, text: str):
        super().__init__()
        self.text = text

    def render(self, **kwargs) -> str:
        return self.text


def leaflet_dir() -> Path:
    """The folder of Leaflet's dist files (leaflet.js, leaflet.css, images/)."""
    import xstatic.pkg.leaflet

    return Path(xstatic.pkg.leaflet.BASE_DIR)


def jquery_file() -> Path:
    """jQuery, which folium's popups use to build their content."""
    import xstatic.pkg.jquery

    return Path(xstatic.pkg.jquery.BASE_DIR) / "jquery.min.js"


def _data_uri(match: re.Match, images: Path) -> str:
    data = base64.b64encode((images / match.group(2)).read_bytes()).decode()
    return f"url(data:image/png;base64,{data})"


def leaflet_css() -> str:
    """Leaflet's style sheet with its images (layer control, markers) as data URIs."""
    folder = leaflet_dir()
    css = (folder / "leaflet.css").read_text(encoding="utf-8")
    return IMAGE_URL.sub(lambda m: _data_uri(m, folder / "images"), css)


def _script(path: Path) -> str:
    text = path.read_text(encoding="utf-8")
    if "</script" in text.lower():
        raise ValueError(f"{path}: cannot be inlined (it contains a closing script tag)")
    return f"<script>{text}</script>"


def inline_assets(m) -> None:
    """Replace the CDN links of folium map ``m`` by jQuery and Leaflet written into its page."""
    m.default_js = []
    m.default_css = []
    header = m.get_root().header
    header.add_child(Raw(_script(jquery_file())), name="jquery")
    header.add_child(Raw(_script(leaflet_dir() / "leaflet.js")), name="leaflet")
    header.add_child(Raw(f"<style>{leaflet_css()}</style>"), name="leaflet_css")


def external_links(page: str) -> list[str]:
    """The ``<script src>`` and ``<link href>`` tags of ``page`` that point off the machine."""
    return [m.group(0) for m in EXTERNAL.finditer(page)]
