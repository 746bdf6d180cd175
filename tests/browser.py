"""A real headless browser (Debian's chromium) loading a page: the DOM after its scripts ran, a
screenshot, and the console's errors. ``.ci/run`` installs chromium where it can."""

from __future__ import annotations

import re
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import pytest

_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--enable-logging=stderr", "--v=0",
          "--no-first-run", "--disable-extensions")
#: A console message as chromium logs it: ...:INFO:CONSOLE:12] "Uncaught Error: x", source: file:///... (12)
#: (older builds: CONSOLE(12)).
_CONSOLE = re.compile(r':(?:INFO|WARNING|ERROR):CONSOLE[:(]\d+\)?\] "(.*)", source: ')


@dataclass(frozen=True)
class PageLoad:
    dom: str
    screenshot: Path
    console: list[str]

    @property
    def console_errors(self) -> list[str]:
        return [m for m in self.console if m.startswith("Uncaught") or "Error" in m]


def chromium() -> str:
    found = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if found is None:
        pytest.skip("no chromium on this machine (Debian: apt-get install chromium; .ci/run installs it)")
    return found


def load(page: Path, screenshot: Path, size: str = "1200,2400") -> PageLoad:
    browser = chromium()
    url = page.resolve().as_uri()
    dom = subprocess.run([browser, *_FLAGS, "--dump-dom", url], capture_output=True, text=True, timeout=120)
    shot = subprocess.run([browser, *_FLAGS, f"--screenshot={screenshot}", f"--window-size={size}", url],
                          capture_output=True, text=True, timeout=120)
    console = _CONSOLE.findall(dom.stderr) + _CONSOLE.findall(shot.stderr)
    return PageLoad(dom=dom.stdout, screenshot=screenshot, console=console)
