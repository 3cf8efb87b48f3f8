"""Write docs/burial_map_offline.png: a dive's burial_map.html in headless Chromium, offline.

    python docs/map_screenshot.py results/<dive>/burial_map.html

Every request that would leave the machine is refused (tests/browser.py), so the picture shows
the page as it opens at sea; the first object's popup is opened, as a click would.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

import browser  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("page", type=Path)
    parser.add_argument("--out", type=Path, default=REPO / "docs" / "burial_map_offline.png")
    parser.add_argument("--size", default="1100,1000", help="window width,height in pixels")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        opened = browser.with_popups_opened(args.page, Path(tmp) / "page.html", keep_open=True)
        browser.offline(opened, f"--screenshot={args.out.resolve()}", f"--window-size={args.size}")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
