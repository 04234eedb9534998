"""Open an HTML report in headless Chromium and report what rendered (test helper).

The report itself has no scripts; a copy gets a probe that, after the load event, lists
each image's state and the section ids into the DOM, which ``--dump-dom`` prints.
"""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

_PROBE = """<script>window.addEventListener("load", () => {
  const out = {images: [...document.images].map(i => i.complete && i.naturalWidth > 0),
               sections: [...document.querySelectorAll("section")].map(s => s.id),
               title: document.title};
  const pre = document.createElement("pre"); pre.id = "stableplace-probe";
  pre.textContent = JSON.stringify(out); document.body.appendChild(pre);
});</script>"""


def chromium() -> str:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if shutil.which(name):
            return shutil.which(name)
    pytest.skip("no Chromium on this machine (make test installs Debian's chromium)")


def render_in_chromium(report: Path, work: Path) -> dict:
    """{"images": [loaded?], "sections": [ids], "title": str} of a report as Chromium sees it."""
    probe = Path(work) / f"probe_{Path(report).name}"
    probe.write_text(Path(report).read_text().replace("</body>", _PROBE + "</body>"))
    result = subprocess.run([chromium(), "--headless", "--no-sandbox", "--disable-gpu",
                             "--dump-dom", probe.resolve().as_uri()],
                            capture_output=True, text=True, timeout=120)
    found = re.search(r'<pre id="stableplace-probe">(.*?)</pre>', result.stdout, re.S)
    assert found, f"Chromium rendered nothing: {result.stderr[-500:]}"
    return json.loads(html.unescape(found.group(1)))
