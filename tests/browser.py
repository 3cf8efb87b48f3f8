"""Headless Chromium (Debian's package) with every network request refused: a page seen offline.

``run.sh test`` installs ``chromium-headless-shell`` as root; the tests that need it skip
without it. The proxy and resolver rules turn any request that leaves the machine into an
error, so a page that still needs a CDN shows up as blank in the DOM.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

BINARIES = ("chromium-headless-shell", "chromium")
OFFLINE_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--proxy-server=http://127.0.0.1:9",
    "--host-resolver-rules=MAP * ~NOTFOUND",
)


def chromium() -> str | None:
    """The path of a headless Chromium on this machine, or None."""
    return next((shutil.which(b) for b in BINARIES if shutil.which(b)), None)


def offline(page: Path, *args: str, budget_ms: int = 8000) -> str:
    """Chromium's stdout for ``page`` opened offline with ``args`` (e.g. ``--dump-dom``)."""
    binary = chromium()
    if binary is None:
        raise RuntimeError(f"no headless Chromium ({', '.join(BINARIES)}) on this machine")
    with tempfile.TemporaryDirectory() as profile:
        cmd = [binary, *OFFLINE_FLAGS, f"--user-data-dir={profile}"]
        cmd += [f"--virtual-time-budget={budget_ms}", *args, page.resolve().as_uri()]
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    if proc.returncode != 0:
        raise RuntimeError(f"chromium failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return proc.stdout


OPEN_POPUPS = """
<script>
window.addEventListener("load", function () {
  var dump = document.createElement("div");
  dump.id = "popup-dump";
  document.body.appendChild(dump);
  var first = null;
  MAP.eachLayer(function (layer) {
    if (layer.getPopup && layer.getPopup()) {
      first = first || layer;
      layer.openPopup();
      var box = document.createElement("div");
      box.className = "popup-copy";
      box.innerHTML = layer.getPopup().getElement().innerHTML;
      dump.appendChild(box);
      dump.appendChild(document.createComment("popup-end"));
      layer.closePopup();
    }
  });
  if (KEEP && first) first.openPopup();
});
</script>
"""


def with_popups_opened(page: Path, out: Path, keep_open: bool = False) -> Path:
    """A copy of a folium ``page`` that opens each marker's popup, as a click would, and
    copies its content into ``#popup-dump`` (``div.popup-copy``, each followed by the comment
    ``popup-end``); with ``keep_open`` the first stays open."""
    text = page.read_text(encoding="utf-8")
    name = re.search(r"var (map_[0-9a-f]+) = L\.map\(", text).group(1)
    script = OPEN_POPUPS.replace("MAP", name).replace("KEEP", str(keep_open).lower())
    out.write_text(text.replace("</html>", script + "</html>"), encoding="utf-8")
    return out


THREE_DIR = Path("/usr/share/javascript/three")
"""three.js from Debian's libjs-three (run.sh test installs it): its GLTFLoader, the loader
browser glTF viewers are built on, reads the scenes in the test."""
GLTF_PAGE = """<!DOCTYPE html><html><head><meta charset="utf-8">
@@THREE@@</head><body><pre id="result">pending</pre>
<script>
window.onerror = function (msg) {
  document.getElementById("result").textContent = "error: " + msg;
};
var bytes = Uint8Array.from(atob("@@GLB@@"), function (c) { return c.charCodeAt(0); });
new THREE.GLTFLoader().parse(bytes.buffer, "", function (gltf) {
  var nodes = {};
  gltf.scene.updateMatrixWorld(true);
  gltf.scene.traverse(function (o) {
    if (o.geometry) {
      var box = new THREE.Box3().setFromObject(o);
      var key = o.name || (o.parent && o.parent.name);
      nodes[key] = {type: o.type, min: box.min.toArray(), max: box.max.toArray(),
                    count: o.geometry.attributes.position.count};
    }
  });
  document.getElementById("result").textContent = JSON.stringify(
    {nodes: nodes, extras: gltf.scene.userData || {}, asset: gltf.asset});
}, function (err) { document.getElementById("result").textContent = "error: " + err; });
</script></body></html>"""


def three_js() -> bool:
    """Whether three.js and its GLTFLoader are on this machine."""
    return (THREE_DIR / "examples/js/loaders/GLTFLoader.js").is_file()


def gltf_in_browser(glb: Path, work: Path) -> dict:
    """What three.js's GLTFLoader, in headless Chromium offline, reads from ``glb``: for every
    drawn node its type, world bounding box and vertex count, and the scene's extras."""
    import base64
    import html
    import json

    scripts = "".join(
        f"<script>{(THREE_DIR / f).read_text()}</script>"
        for f in ("build/three.min.js", "examples/js/loaders/GLTFLoader.js")
    )
    page = GLTF_PAGE.replace("@@GLB@@", base64.b64encode(glb.read_bytes()).decode())
    page = page.replace("@@THREE@@", scripts)
    (work / "gltf.html").write_text(page, encoding="utf-8")
    dom = offline(work / "gltf.html", "--dump-dom")
    text = html.unescape(re.search(r'<pre id="result">(.*?)</pre>', dom, re.S).group(1))
    if not text.startswith("{"):
        raise RuntimeError(f"three.js could not read {glb}: {text[:500]}")
    return json.loads(text)
