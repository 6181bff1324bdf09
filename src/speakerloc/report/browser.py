"""The demo's report in a real browser: a headless-Chromium screenshot and the images it decoded."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from ..errors import SpeakerlocError

__all__ = ["find_chromium", "screenshot_report"]


def find_chromium() -> str | None:
    """Path of a Chromium binary (``chromium``, ``chromium-browser``, ``google-chrome``), or None."""
    for name in ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable"):
        p = shutil.which(name)
        if p:
            return p
    return None


_PROBE = """<script>
window.addEventListener('load', function () {
  var imgs = document.images, ok = 0, bad = [];
  for (var i = 0; i < imgs.length; i++) {
    if (imgs[i].complete && imgs[i].naturalWidth > 0) { ok++; } else { bad.push(imgs[i].alt); }
  }
  var p = document.createElement('pre'); p.id = 'speakerloc-probe';
  p.textContent = 'IMAGES ' + imgs.length + ' DECODED ' + ok + ' BROKEN ' + JSON.stringify(bad);
  document.body.appendChild(p);
});
</script>"""


def screenshot_report(html_path, png_path, *, width: int = 1200, height: int = 3000,
                      chromium: str | None = None, timeout_s: float = 120.0) -> dict:
    """Open a report in headless Chromium: a screenshot, and which images the browser decoded.

    The screenshot is of the page itself. The image check loads a copy of the page with a small
    script that counts, after the load event, the ``<img>`` elements the browser has decoded
    (``complete`` with a natural width), read back with ``--dump-dom``.

    Returns
    -------
    dict
        ``images``, ``decoded``, ``broken`` (alt texts), ``screenshot`` (path), pixel statistics
        of the screenshot: ``std`` (grey levels), ``non_white_share``, ``colours`` (distinct colours
        in a 64-level quantisation), ``size`` (w, h).

    Raises
    ------
    SpeakerlocError
        No Chromium, or it failed.
    """
    exe = chromium or find_chromium()
    if exe is None:
        raise SpeakerlocError("no Chromium found (install it: apt-get install -y chromium)")
    if shutil.which(exe) is None:
        raise SpeakerlocError(f"chromium {exe!r} is not an executable (install it: apt-get install -y chromium)")
    html_path = Path(html_path).resolve()
    png_path = Path(png_path).resolve()
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             "--disable-dev-shm-usage", "--hide-scrollbars", "--allow-file-access-from-files"]
    with tempfile.TemporaryDirectory(prefix="speakerloc-chromium-") as tmp:
        def run(extra, what):
            try:
                return subprocess.run([exe, *flags, f"--user-data-dir={tmp}/profile-{what}", *extra],
                                      capture_output=True, text=True, timeout=timeout_s, check=False)
            except subprocess.TimeoutExpired as exc:
                raise SpeakerlocError(f"chromium took more than {timeout_s:g} s ({what})") from exc

        r = run([f"--screenshot={png_path}", f"--window-size={width},{height}", html_path.as_uri()], "shot")
        if not png_path.exists():
            raise SpeakerlocError(f"chromium wrote no screenshot (exit {r.returncode}): {r.stderr[-500:]}")
        probe = Path(tmp) / "probe.html"
        probe.write_text(html_path.read_text(encoding="utf-8").replace("</body>", _PROBE + "</body>"),
                         encoding="utf-8")
        r = run(["--virtual-time-budget=10000", "--dump-dom", probe.as_uri()], "dom")
    mm = re.search(r"IMAGES (\d+) DECODED (\d+) BROKEN (\[.*?\])", r.stdout)
    if mm is None:
        raise SpeakerlocError(f"the page's image probe did not run (exit {r.returncode}): {r.stderr[-500:]}")
    img = np.asarray(Image.open(png_path).convert("RGB"), dtype=np.float64)
    grey = img.mean(axis=2)
    q = (img // 4).astype(np.int64)
    colours = int(np.unique(q[..., 0] * 4096 + q[..., 1] * 64 + q[..., 2]).size)
    return {"images": int(mm.group(1)), "decoded": int(mm.group(2)), "broken": json.loads(mm.group(3)),
            "screenshot": str(png_path), "std": float(grey.std()),
            "non_white_share": float(np.mean(grey < 250)), "colours": colours,
            "size": (int(img.shape[1]), int(img.shape[0]))}
