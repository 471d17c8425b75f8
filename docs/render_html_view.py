"""Screenshot of the interactive 3D view for the docs: ``docs/html_view.png``.

Run from the repository root (needs Debian's ``chromium``)::

    .venv/bin/python docs/render_html_view.py

It flies ``scenarios/extra/hall_stop.toml`` (an avoidance plan and a re-plan), writes the view
with ``jaxavoid run ... --html`` into a temporary directory and photographs it with headless
Chromium at 1200 x 800 px.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> int:
    browser = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome")
                    if shutil.which(b)), None)
    if browser is None:
        print("no chromium on the PATH (apt-get install chromium)", file=sys.stderr)
        return 1
    sys.path.insert(0, str(ROOT))
    from jaxavoid.cli import main as jaxavoid

    with tempfile.TemporaryDirectory() as tmp:
        view = Path(tmp) / "view.html"
        code = jaxavoid(["run", str(ROOT / "scenarios" / "extra" / "hall_stop.toml"), "--out",
                         str(Path(tmp) / "out"), "--html", str(view)])
        if code != 0:
            return code
        shot = ROOT / "docs" / "html_view.png"
        subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                        "--enable-unsafe-swiftshader", "--no-first-run",
                        f"--user-data-dir={Path(tmp) / 'profile'}", "--window-size=1200,800",
                        "--virtual-time-budget=15000", f"--screenshot={shot}", view.as_uri()],
                       check=True, capture_output=True, timeout=180)
    print(f"wrote {shot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
