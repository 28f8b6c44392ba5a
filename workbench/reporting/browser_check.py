"""Render a report or the built docs in headless Chromium and list what a reader would see broken.

``python -m workbench.reporting.browser_check report/index.html [--screenshot out.png]``
loads a report in Debian's ``chromium`` (``apt-get install chromium``),
lets it run its load handler (which counts images that failed to decode into
``<body data-broken-images>``) and collects the console's errors.

``python -m workbench.reporting.browser_check --docs docs/_build/html`` checks
the API reference and gallery: no page needs the network or misses a local
file (:func:`offline_problems`), and every page with mathematics shows it
typeset by the bundled MathJax, with no console message (:func:`docs_problems`).

Pages are rendered with every host name unresolvable, so anything that would
come from the network fails to load here (a formula stays untypeset) instead of
depending on the reader's connection.  Exit status 0 when nothing is broken, 1 otherwise,
2 when no Chromium is installed (``--skip-without-chromium``: 0, after the
checks that need no browser).
"""

from __future__ import annotations

import argparse
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from urllib.parse import unquote, urlsplit

__all__ = ["find_chromium", "browser_problems", "offline_problems", "docs_problems", "main"]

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
    # No host resolves: a page that fetches anything from the network shows a failed load.
    "--host-resolver-rules=MAP * ~NOTFOUND",
    f"--virtual-time-budget={VIRTUAL_TIME_BUDGET_MS}",
)
#: Chromium's log line of a console message (the report itself logs nothing, so any
#: message -- an uncaught exception, a failed load, console.error -- is a problem).
_CONSOLE = re.compile(r":CONSOLE[:(]\d+")

#: Elements that load a resource when the page is shown, and their URL attribute.  (Links
#: ``<a href>`` and navigation ``<link rel="next|index|search">`` load nothing.)
_RESOURCE = re.compile(
    r"<(?P<tag>script|img|iframe|source|video|audio|embed|link)\b(?P<attrs>[^>]*)>",
    re.IGNORECASE,
)
_ATTR = re.compile(r"""\b(src|href|rel)\s*=\s*(?:"([^"]*)"|'([^']*)')""", re.IGNORECASE)
#: ``<link rel=...>`` values that fetch what they point to.
_LOADING_RELS = {"stylesheet", "icon", "shortcut", "preload", "modulepreload", "manifest"}
#: Sphinx's markup of one piece of mathematics (inline ``\(..\)`` or display ``\[..\]``).
_MATH = re.compile(
    r'<(span|div) class="math notranslate nohighlight">(.*?)</\1>', re.DOTALL | re.IGNORECASE
)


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


def _resources(html: str) -> list[str]:
    """URLs the page loads when shown (scripts, images, stylesheets, frames, media)."""
    urls = []
    for m in _RESOURCE.finditer(html):
        attrs = {k.lower(): a if a else b for k, a, b in _ATTR.findall(m.group("attrs"))}
        if m.group("tag").lower() == "link":
            if not _LOADING_RELS & set(attrs.get("rel", "").lower().split()):
                continue
            url = attrs.get("href")
        else:
            url = attrs.get("src")
        if url:
            urls.append(url)
    return urls


def offline_problems(pages, *, root: str | Path | None = None) -> list[str]:
    """What in these pages would need the network or is missing: one line per problem.

    Parameters
    ----------
    pages : path-like or iterable of path-like
        HTML files, or a folder (every ``*.html`` under it).
    root : path-like, optional
        Shown paths are relative to it (default: the folder given, else none).

    Returns
    -------
    list of str
        ``"PAGE: needs the network: URL"`` for a resource with a host (``https://``,
        ``//``), ``"PAGE: missing file: URL"`` for a relative one that is not there;
        ``data:`` URLs are inline and fine.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> _ = (d / "a.js").write_text("")
    >>> _ = (d / "p.html").write_text('<script src="a.js"></script>'
    ...     '<script src="https://cdn.example/m.js"></script><img src="b.png">'
    ...     '<a href="https://example.org">a link loads nothing</a>')
    >>> for line in offline_problems(d):
    ...     print(line)
    p.html: needs the network: https://cdn.example/m.js
    p.html: missing file: b.png
    """
    if isinstance(pages, (str, Path)) and Path(pages).is_dir():
        root = Path(pages) if root is None else root
        files = sorted(Path(pages).rglob("*.html"))
    else:
        files = [Path(pages)] if isinstance(pages, (str, Path)) else [Path(p) for p in pages]
    problems = []
    for page in files:
        shown = page.relative_to(root) if root is not None else page
        for url in _resources(page.read_text(encoding="utf-8", errors="replace")):
            parts = urlsplit(url)
            if parts.scheme in ("http", "https") or url.startswith("//"):
                problems.append(f"{shown}: needs the network: {url}")
            elif parts.scheme in ("", "file") and parts.path:
                target = Path(unquote(parts.path))
                if not (target if target.is_absolute() else page.parent / target).exists():
                    problems.append(f"{shown}: missing file: {url}")
    return problems


def _formula_count(html: str) -> int:
    """How many formulas Sphinx wrote into a page (each ``\\(..\\)`` / ``\\[..\\]``)."""
    return sum(len(re.findall(r"\\\(|\\\[", m.group(2))) for m in _MATH.finditer(html))


def docs_problems(
    pages, *, root: str | Path | None = None, chromium: str | None = None
) -> list[str]:
    """What is broken in built HTML docs: one line per problem (empty: none).

    Every page is checked for resources that need the network or are missing
    (:func:`offline_problems`); every page that contains mathematics is
    rendered in headless Chromium with the network cut off, and must show each
    formula typeset by MathJax (as many ``mjx-container`` elements as Sphinx
    wrote formulas, none of them a MathJax error) with no console message.
    ``make docs`` runs this on the pages it built (``docs/conf.py``).

    Parameters
    ----------
    pages : path-like or iterable of path-like
        The HTML output folder (``docs/_build/html``: every page under it), or pages.
    root : path-like, optional
        Shown paths are relative to it (default: the folder given).
    chromium : str, optional
        The browser executable (default: :func:`find_chromium`).

    Raises
    ------
    FileNotFoundError
        No such folder or page, or no Chromium installed.
    """
    if isinstance(pages, (str, Path)):
        if not Path(pages).exists():
            raise FileNotFoundError(f"no built docs at {pages} (run `make docs`)")
        if Path(pages).is_dir():
            root = Path(pages) if root is None else root
            pages = sorted(Path(pages).rglob("*.html"))
        else:
            pages = [Path(pages)]
    pages = [Path(p).resolve() for p in pages]
    root = Path(root).resolve() if root is not None else None
    chromium = chromium or find_chromium()
    if chromium is None:
        raise FileNotFoundError("no Chromium found (install Debian's: apt-get install chromium)")
    problems = offline_problems(pages, root=root)
    for page in pages:
        formulas = _formula_count(page.read_text(encoding="utf-8", errors="replace"))
        if not formulas:
            continue
        shown = page.relative_to(root) if root is not None else page
        proc = _run(chromium, page.as_uri(), "--dump-dom")
        typeset = proc.stdout.count("<mjx-container")
        if typeset != formulas:
            problems.append(f"{shown}: {typeset} of {formulas} formula(s) typeset")
        if "<mjx-merror" in proc.stdout:
            problems.append(f"{shown}: MathJax reports an error in a formula")
        problems += [
            f"{shown}: console: {line.strip()}"
            for line in proc.stderr.splitlines()
            if _CONSOLE.search(line)
        ]
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m workbench.reporting.browser_check",
        description="Render a report (INDEX_HTML) or the built docs (--docs DIR) in headless "
        "Chromium, with the network cut off, and list what is broken.",
    )
    parser.add_argument("index_html", nargs="?", help="a report's index.html")
    parser.add_argument("--screenshot", metavar="OUT.png", help="also save a PNG of the report")
    parser.add_argument("--docs", metavar="DIR", help="check built HTML docs instead")
    parser.add_argument(
        "--skip-without-chromium",
        action="store_true",
        help="no Chromium: run only the checks that need no browser, exit 0",
    )
    args = parser.parse_args(argv)
    if (args.index_html is None) == (args.docs is None):
        parser.print_usage(sys.stderr)
        print("error: give either INDEX_HTML or --docs DIR", file=sys.stderr)
        return 2
    target = args.docs or args.index_html
    if find_chromium() is None and args.skip_without_chromium:
        problems = offline_problems(target)
        for p in problems:
            print(p)
        print(
            "browser check: no Chromium, rendering skipped (apt-get install chromium); "
            + ("no page needs the network" if not problems else f"{len(problems)} problem(s)")
        )
        return 1 if problems else 0
    try:
        if args.docs:
            problems = docs_problems(args.docs)
        else:
            problems = browser_problems(args.index_html, screenshot=args.screenshot)
    except FileNotFoundError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for p in problems:
        print(p)
    print("browser check: " + ("ok" if not problems else f"{len(problems)} problem(s)"))
    return 1 if problems else 0


if __name__ == "__main__":
    raise SystemExit(main())
