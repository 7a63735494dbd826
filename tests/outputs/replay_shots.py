"""Screenshots of a ``replay.html`` in headless Chromium (Debian's ``chromium``), for the replay
tests and for the pictures in docs/: the page is copied with a script that waits until Meshcat has
loaded the recording, pauses it at a given time and optionally hides scene paths, then
Chromium renders it (SwiftShader's WebGL, no GPU) and saves a PNG."""

from __future__ import annotations

import json
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np

#: The robot and the part (with the gripper and sensor it holds) in Drake's Meshcat tree.
ROBOT_AND_PART = (["drake", "visualizer", "crx25ia"], ["drake", "visualizer", "cowl_lip"],
                  ["drake", "visualizer", "gripper"], ["drake", "visualizer", "ft300"])
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--enable-unsafe-swiftshader", "--use-angle=swiftshader", "--hide-scrollbars")


def chromium() -> str:
    """Debian's chromium; missing is a failure (``.ci/run`` installs it), not a skip."""
    found = shutil.which("chromium") or shutil.which("chromium-browser")
    assert found, "chromium is not installed: apt-get install -y chromium (.ci/run does)"
    return found


def _render(html: Path, output: list[str], *, at_s: float, hide=(), size=(800, 600),
            budget_ms: int = 20000) -> str:
    hiding = "".join(f"viewer.set_property({json.dumps(p)}, 'visible', false);" for p in hide)
    script = f"""<script>
(function wait() {{
  if (!(window.viewer && viewer.animator && viewer.animator.actions.length)) {{
    setTimeout(wait, 50); return; }}
  viewer.animator.pause(); viewer.animator.seek({at_s}); {hiding}
  var o = document.querySelector(".dg.main"); if (o) o.style.display = "none";
  viewer.set_dirty(); document.title = "ready";
}})();
</script></body>"""
    text = html.read_text(encoding="utf-8")
    at = text.rfind("</body>")
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "page.html"
        page.write_text(text[:at] + script + text[at + len("</body>"):], encoding="utf-8")
        done = subprocess.run([chromium(), *FLAGS, f"--user-data-dir={tmp}/profile",
                               f"--window-size={size[0]},{size[1]}",
                               f"--virtual-time-budget={budget_ms}", *output, page.as_uri()],
                              capture_output=True, text=True, timeout=180, check=True)
    return done.stdout


def screenshot(html: Path, png: Path, *, at_s: float, hide=(), size=(800, 600)) -> np.ndarray:
    """Render ``html`` paused at ``at_s`` s with the scene paths ``hide`` hidden into ``png``;
    returns the image as an H×W×3 uint8 array."""
    from PIL import Image

    _render(html, [f"--screenshot={png}"], at_s=at_s, hide=hide, size=size)
    return np.asarray(Image.open(png).convert("RGB"))


def dom(html: Path, *, at_s: float) -> str:
    """The page's DOM (``--dump-dom``) once it is paused at ``at_s`` s."""
    return _render(html, ["--dump-dom"], at_s=at_s)


def coverage(shown: np.ndarray, hidden: np.ndarray, threshold: int = 24) -> tuple[float, tuple]:
    """Share of pixels that change when the robot and part are hidden, and their bounding box
    (row0, row1, col0, col1) as fractions of the image."""
    diff = np.abs(shown.astype(int) - hidden.astype(int)).max(axis=2) > threshold
    share = float(diff.mean())
    if not diff.any():
        return share, (0.0, 0.0, 0.0, 0.0)
    rows, cols = np.flatnonzero(diff.any(axis=1)), np.flatnonzero(diff.any(axis=0))
    h, w = diff.shape
    return share, (rows[0] / h, (rows[-1] + 1) / h, cols[0] / w, (cols[-1] + 1) / w)
