"""Render a report in headless Chromium and list what a reader would see broken.

``python -m workbench.reporting.browser_check report/index.html [--screenshot out.png]``
loads the page in Debian's ``chromium`` (``apt-get install chromium``),
lets it run its load handler (which counts images that failed to decode into
``<body data-broken-images>``) and collects the console's errors.  Exit
status 0 when the page has no broken image and no console error, 1
otherwise, 2 when no Chromium is installed.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

__all__ = ["find_chromium", "browser_problems", "main"]

#: Executable names tried, in order.
CHROMIUM_NAMES = ("chromium", "chromium-browser", "google-chrome", "google-chrome-stable")
#: Seconds of virtual time the page gets to load and run its handlers.
VIRTUAL_TIME_BUDGET_MS = 10_000
#: Wall-clock limit of one Chromium run, s.
TIMEOUT_S = 120

_FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-dev-shm-usage",
    "--no-first-run",
    "--disable-extensions",
    "--enable-logging=stderr",
    "--v=0",
    f"--virtual-time-budget={VIRTUAL_TIME_BUDGET_MS}",
)
#: Chromium's log line of a console message (the report itself logs nothing, so any
#: message -- an uncaught exception, a failed load, console.error -- is a problem).
_CONSOLE = re.compile(r":CONSOLE[:(]\d+")


def find_chromium() -> str | None:
    """Path of a Chromium/Chrome executable, or ``None``."""
    for name in CHROMIUM_NAMES:
        path = shutil.which(name)
        if path:
            return path
    return None


def _run(chromium: str, url: str, *extra: str) -> subprocess.CompletedProcess:
    with tempfile.TemporaryDirectory() as profile:
        return subprocess.run(
            [chromium, *_FLAGS, f"--user-data-dir={profile}", *extra, url],
            capture_output=True,
            text=True,
            timeout=TIMEOUT_S,
            check=False,
        )


def browser_problems(
    index_html: str | Path,
    *,
    chromium: str | None = None,
    screenshot: str | Path | None = None,
    window: tuple[int, int] = (1280, 2400),
) -> list[str]:
    """What is broken when ``index_html`` is rendered: one line per problem (empty: none).

    Parameters
    ----------
    index_html : path-like
        The page (a report's ``index.html``).
    chromium : str, optional
        The browser executable (default: :func:`find_chromium`).
    screenshot : path-like, optional
        Also save a PNG of the top of the page here (``window`` pixels).
    window : (int, int)
        Window size of the screenshot, pixels.

    Raises
    ------
    FileNotFoundError
        No page, or no Chromium installed.
    """
    page = Path(index_html).resolve()
    if not page.is_file():
        raise FileNotFoundError(f"no page at {page}")
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError("no Chromium found (install Debian's: apt-get install chromium)")
    proc = _run(chromium, page.as_uri(), "--dump-dom")
    problems = []
    m = re.search(r'data-broken-images="(\d+)"', proc.stdout)
    if m is None:
        problems.append(
            "the page's load handler did not run (no data-broken-images on <body>); "
            f"chromium exit status {proc.returncode}"
        )
    elif int(m.group(1)):
        problems.append(f"{m.group(1)} image(s) failed to load or decode")
    problems += [
        f"console: {line.strip()}" for line in proc.stderr.splitlines() if _CONSOLE.search(line)
    ]
    if screenshot is not None:
        shot = Path(screenshot).resolve()
        _run(
            chromium,
            page.as_uri(),
            f"--screenshot={shot}",
            f"--window-size={window[0]},{window[1]}",
            "--hide-scrollbars",
        )
        if not shot.is_file():
            problems.append(f"no screenshot written to {shot}")
    return problems


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    shot = None
    if "--screenshot" in args:
        i = args.index("--screenshot")
        shot = args[i + 1] if i + 1 < len(args) else None
        del args[i : i + 2]
    if len(args) != 1 or (shot is None and "--screenshot" in (argv or [])):
        print(
            "usage: python -m workbench.reporting.browser_check INDEX_HTML [--screenshot OUT.png]",
            file=sys.stderr,
        )
        return 2
    try:
        problems = browser_problems(args[0], screenshot=shot)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in problems:
        print(p)
    print("browser check: " + ("ok" if not problems else f"{len(problems)} problem(s)"))
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
