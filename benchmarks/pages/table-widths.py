"""Whether the site's tables fit a browser window: each page's tables, their width against the
width the page gives them, in headless Chromium (Debian's `chromium` package; not a project
dependency). Build the site first (`DRONEOFFLINE_DOCS_GIFS=none make docs`), then:

    python benchmarks/pages/table-widths.py > benchmarks/pages/table-widths.txt

Each line: the page, its tables, how many overflow (scroll sideways), the widest table's width
and the width it has, in CSS pixels, at a 1,300-pixel window.
"""

from __future__ import annotations

import functools
import html
import http.server
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

SITE = Path(__file__).resolve().parents[2] / "site"
WINDOW = (1300, 900)
PAGES = (
    "results",
    "notes/budget",
    "notes/advice-ablation",
    "notes/reference-table",
    "notes/speed",
    "scenarios",
    "algorithms/presets",
)
MEASURE = """<script>window.addEventListener('load', () => setTimeout(() => {
  const rows = [...document.querySelectorAll('article table')].map(t => {
    const room = (t.closest('.md-typeset__scrollwrap') || t.parentElement).clientWidth;
    return [Math.round(t.scrollWidth), Math.round(room)];
  });
  const pre = document.createElement('pre'); pre.id = 'widths'; pre.textContent = JSON.stringify(rows);
  document.body.appendChild(pre);
}, 300));</script>"""


def main() -> int:
    browser = shutil.which("chromium")
    if browser is None or not SITE.is_dir():
        print("needs Debian's chromium and a built site (make docs)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / "site"
        shutil.copytree(SITE, root)
        for page in PAGES:
            index = root / page / "index.html"
            index.write_text(index.read_text().replace("</head>", MEASURE + "</head>", 1))
        handler = functools.partial(QuietHandler, directory=str(root))
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        print(f"window {WINDOW[0]} x {WINDOW[1]} px")
        for page in PAGES:
            url = f"http://127.0.0.1:{server.server_port}/{page}/"
            dom = subprocess.run(
                [browser, "--headless", "--no-sandbox", "--disable-gpu", f"--window-size={WINDOW[0]},{WINDOW[1]}",
                 "--virtual-time-budget=5000", "--dump-dom", url],
                capture_output=True, text=True, timeout=120, check=True,
            ).stdout
            found = re.search(r'<pre id="widths">(.*?)</pre>', dom, re.S)
            rows = json.loads(html.unescape(found.group(1))) if found else []
            over = sum(1 for width, room in rows if width > room + 1)
            widest = max(rows, default=(0, 0))
            print(f"{page} tables {len(rows)} overflow {over} widest {widest[0]} room {widest[1]}")
        server.shutdown()
    return 0


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format: str, *args: object) -> None:  # noqa: A002  (the base class's name)
        pass


if __name__ == "__main__":
    sys.exit(main())
