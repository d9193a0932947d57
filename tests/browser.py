"""Render an HTML file in a real headless browser (Chromium from the system packages).

:func:`render` loads a copy of the page with a probe script appended, offline (every host
resolves nowhere), and returns what the probe saw after the load event: images, broken
images, tables, script errors, plus the browser's own log of failed loads. Tests skip with
the reason when no browser binary exists (``apt-get install chromium`` provides one).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import pytest

BROWSERS = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable", "chrome", "headless_shell")
PROBE = """<script>
window.__errors = [];
window.addEventListener('error', e => window.__errors.push(String(e.message || (e.target && e.target.src) || e)), true);
window.addEventListener('load', () => {
  const images = Array.from(document.images);
  const broken = images.filter(i => !(i.complete && i.naturalWidth > 0));
  const out = document.createElement('pre');
  out.id = '__probe';
  out.textContent = JSON.stringify({images: images.length, broken: broken.length, tables: document.querySelectorAll('table').length,
    widths: images.map(i => i.naturalWidth), errors: window.__errors, title: document.title});
  document.body.appendChild(out);
});
</script>"""


def browser() -> str:
    """The first browser binary on PATH, else skip the test saying how to get one."""
    for name in BROWSERS:
        path = shutil.which(name)
        if path:
            return path
    pytest.skip("no headless browser binary (chromium) on PATH; install one with: apt-get install -y chromium")


def render(page: Path) -> tuple[dict, str]:
    """``(probe result, browser log)`` of ``page`` rendered headless and offline."""
    import json

    binary = browser()
    with tempfile.TemporaryDirectory() as tmp:
        copy = Path(tmp) / page.name
        copy.write_text(page.read_text(encoding="utf-8").replace("</body>", PROBE + "\n</body>"), encoding="utf-8")
        command = [binary, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", f"--user-data-dir={tmp}/profile",
                   "--host-resolver-rules=MAP * ~NOTFOUND", "--enable-logging=stderr", "--v=0", "--virtual-time-budget=10000",
                   "--dump-dom", copy.as_uri()]
        done = subprocess.run(command, capture_output=True, text=True, timeout=120)
    match = re.search(r'<pre id="__probe">(.*?)</pre>', done.stdout, re.S)
    assert match, f"the browser did not render the page (exit {done.returncode}): {done.stderr[-2000:]}"
    import html

    return json.loads(html.unescape(match.group(1))), done.stderr


def assert_renders_cleanly(page: Path, images: int, tables: int) -> dict:
    """The page loads offline with ``images`` intact images, ``tables`` tables, no script error
    and no failed resource load in the browser's log."""
    seen, log = render(page)
    assert seen["errors"] == [], seen["errors"]
    assert seen["images"] == images and seen["broken"] == 0 and all(w > 0 for w in seen["widths"]), seen
    assert seen["tables"] == tables, seen
    failed = [line for line in log.splitlines() if re.search(r"Failed to load resource|net::ERR_|Uncaught|CONSOLE", line)]
    assert not failed, failed
    return seen
