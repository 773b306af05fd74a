"""The report in a real browser: headless Chromium renders it and shows the
verdict and the tables (DOM dumped by the browser, not the file we wrote)."""
import shutil
import subprocess
from pathlib import Path

import pytest
from typer.testing import CliRunner

from tolerance.cli import app

ROOT = Path(__file__).resolve().parents[2]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--no-first-run", "--disable-component-update", "--disable-sync"]


@pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")
def test_chromium_renders_the_report(tmp_path):
    html = tmp_path / "report.html"
    r = CliRunner().invoke(app, ["analyse", str(ROOT / "examples/ur5.yaml"), "--samples", "300",
                                 "--html", str(html), "--quiet"])
    assert r.exit_code in (0, 1), r.output
    profile = tmp_path / "profile"
    dom = subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "--dump-dom",
                          html.as_uri()], capture_output=True, text=True, timeout=120).stdout
    assert 'id="verdict"' in dom and ("Spec met" in dom or "Spec not met" in dom)
    assert dom.count("<table") >= 2 and "<svg" in dom
    shot = tmp_path / "shot.png"
    subprocess.run([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", f"--screenshot={shot}",
                    "--window-size=1200,1600", html.as_uri()], capture_output=True, timeout=120)
    assert shot.exists() and shot.stat().st_size > 10_000      # something was drawn
