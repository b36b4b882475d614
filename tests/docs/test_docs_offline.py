"""The built docs render anywhere: opened from disk (``file://``), with no network at all.

The site is built once per session with ``mkdocs build --strict`` into a temporary folder (about
25 s on a 2-core machine), or taken from ``$KSTEREO_DOCS_SITE``, where ``./dev test`` passes the
site it has just built with the same command. The checks without a browser read every page's HTML;
the browser checks open pages from disk in a headless Chromium (``headless_chromium.Browser``),
record every request, console message and exception, and look at what the page shows: the formulas
typeset by the bundled MathJax, without a TeX error and without raw ``\\(``; links that open the
page they name; the search, which answers from disk.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote, urlsplit

import pytest
from headless_chromium import Browser

REPO = Path(__file__).resolve().parents[2]

#: A page with formulas has elements of this class (pymdownx.arithmatex).
MATH_PAGE_MARK = 'class="arithmatex"'
#: The pages whose formulas the default run checks in the browser (each takes a few seconds to open
#: on a busy 2-core machine; ``-m slow`` checks every page): the HP-LSTM equations (``aligned`` in a
#: docstring), the Wavelet-RAFT tables (``|`` in a formula), the losses and the training docstrings
#: (once reST ``:math:`` roles), and the page with the most formulas.
MATH_PAGES = ("api/hp_lstm.html", "api/wavelet_raft.html", "api/losses.html", "api/training.html", "api/attention.html")


@pytest.fixture(scope="session")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    given = os.environ.get("KSTEREO_DOCS_SITE")
    if given:
        path = Path(given)
        assert (path / "index.html").is_file(), f"KSTEREO_DOCS_SITE={given} holds no built site"
        return path
    if os.environ.get("CI", "").lower() != "true":  # under CI the docs extras must be there
        pytest.importorskip("mkdocs", reason='the docs extras are not installed (pip install -e ".[docs]")')
    path = tmp_path_factory.mktemp("site")
    build = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(path)],
        cwd=REPO,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
        capture_output=True,
        text=True,
        timeout=600,
    )
    warnings = [line for line in build.stderr.splitlines() if not line.startswith("INFO")]
    assert build.returncode == 0, "\n".join(warnings)
    return path


def _pages(site: Path) -> list[Path]:
    return sorted(site.rglob("*.html"))


class _Links(HTMLParser):
    """The URLs of a page's ``href`` and ``src`` attributes, by tag."""

    def __init__(self) -> None:
        super().__init__()
        self.urls: list[tuple[str, str]] = []

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        for name, value in attrs:
            if name in ("href", "src") and value is not None:
                self.urls.append((tag, value))


def _links(page: Path) -> list[tuple[str, str]]:
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    return parser.urls


def _local_target(page: Path, url: str) -> Path | None:
    """The file a relative URL of ``page`` names (``None`` for another scheme, an absolute URL or an anchor)."""
    parts = urlsplit(url)
    if parts.scheme or parts.netloc or url.startswith(("#", "/")) or not parts.path:
        return None
    return (page.parent / unquote(parts.path)).resolve()


# ------------------------------------------------------------------------------------ the files


def test_the_math_renderer_is_in_the_site(site: Path) -> None:
    mathjax = site / "assets" / "mathjax"
    assert (mathjax / "tex-mml-chtml.js").stat().st_size > 500_000
    assert (mathjax / "LICENSE").is_file()
    assert list((mathjax / "output" / "chtml" / "fonts" / "woff-v2").glob("*.woff"))
    assert (mathjax / "input" / "tex" / "extensions").is_dir()  # what the autoloader brings in
    assert (site / "search" / "search_index.js").is_file()  # the offline plugin's index for file://


def test_no_page_loads_anything_from_the_network(site: Path) -> None:
    remote = []
    for page in _pages(site):
        for tag, url in _links(page):
            if tag != "a" and (urlsplit(url).scheme in ("http", "https") or url.startswith("//")):
                remote.append(f"{page.relative_to(site)}: <{tag}> {url}")
    assert remote == []


def test_every_relative_link_names_a_file(site: Path) -> None:
    broken, checked = [], 0
    for page in _pages(site):
        for tag, url in _links(page):
            target = _local_target(page, url)
            if target is None:
                continue
            checked += 1
            if not target.is_file():  # a folder would open as a listing from disk
                broken.append(f"{page.relative_to(site)}: <{tag}> {url}")
    assert broken == []
    assert checked > 1000  # every page links the whole navigation


class _ProseText(HTMLParser):
    """The text of a page's article outside code, scripts and formulas (what arithmatex left as prose)."""

    SKIP = frozenset({"pre", "code", "script", "style"})
    VOID = frozenset({"area", "base", "br", "col", "embed", "hr", "img", "input", "link", "meta", "source", "wbr"})

    def __init__(self) -> None:
        super().__init__()
        self.text: list[str] = []
        self._stack: list[bool] = []  # per open element: whether its content is skipped
        self._in_article = 0

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag in self.VOID:
            return
        classes = (dict(attrs).get("class") or "").split()
        skipped = tag in self.SKIP or "arithmatex" in classes
        self._stack.append(skipped or (bool(self._stack) and self._stack[-1]))
        self._in_article += tag == "article"

    def handle_endtag(self, tag: str) -> None:
        if tag not in self.VOID and self._stack:
            self._stack.pop()

    def handle_data(self, data: str) -> None:
        if self._in_article and not (self._stack and self._stack[-1]):
            self.text.append(data)


def test_no_formula_is_left_as_text(site: Path) -> None:
    # a formula that arithmatex did not take (a "|" inside one cuts a table cell at the "|") leaves
    # its delimiters in the prose
    found = []
    for page in _pages(site):
        parser = _ProseText()
        parser.feed(page.read_text(encoding="utf-8"))
        text = "".join(parser.text)
        for m in re.finditer(r".{0,40}(?:\$|\\\(|\\\[).{0,40}", text):
            found.append(f"{page.relative_to(site)}: {m.group(0)!r}")
    assert found == []


def test_no_rest_role_is_printed(site: Path) -> None:
    # a docstring's :class:`X` would come out as ":class:<code>X</code>"
    role = re.compile(r":(?:class|func|meth|attr|mod|data|obj|exc|math|ref):<code>")
    found = [f"{p.relative_to(site)}: {m.group(0)}" for p in _pages(site) for m in role.finditer(p.read_text())]
    assert found == []


# ------------------------------------------------------------------------------------ in Chromium


def _network_problems(browser: Browser) -> list[str]:
    """Requests for anything but a file, failed loads, console errors and warnings, exceptions."""
    found = []
    for event in browser.events:
        method, params = event.get("method"), event.get("params", {})
        if method == "Network.requestWillBeSent":
            url = params["request"]["url"]
            if not url.startswith(("file://", "data:", "about:")):
                found.append(f"request: {url}")
        elif method == "Network.loadingFailed":
            found.append(f"failed load: {params.get('errorText')}")
        elif method == "Runtime.exceptionThrown":
            found.append(f"exception: {params['exceptionDetails'].get('exception', {}).get('description')}")
        elif method == "Runtime.consoleAPICalled" and params["type"] in ("error", "warning", "assert"):
            found.append(f"console.{params['type']}: {[a.get('value') for a in params['args']]}")
        elif method == "Log.entryAdded" and params["entry"]["level"] in ("error", "warning"):
            found.append(f"log {params['entry']['level']}: {params['entry']['text']}")
    return found


#: What the page shows once MathJax is done: the formulas marked and typeset, TeX errors (MathJax
#: typesets an error such as "Misplaced &" in place of the formula), and delimiters left in the text.
_TYPESET = """MathJax.startup.promise.then(() => {
  const text = document.querySelector("article").cloneNode(true);
  text.querySelectorAll("pre, code, script, style, mjx-container").forEach(e => e.remove());
  return {
    marked: document.querySelectorAll(".arithmatex").length,
    typeset: document.querySelectorAll(".arithmatex mjx-container").length,
    errors: [...document.querySelectorAll("mjx-merror")].map(e => e.getAttribute("data-mjx-error")),
    raw: (text.textContent.match(/.{0,30}(\\$|\\\\[(\\[]).{0,30}/g) || []),
  };
})"""


def _check_formulas(site: Path, browser: Browser, pages: list[Path]) -> None:
    report = {}
    for page in pages:
        browser.open(page.as_uri())
        found = browser.js(_TYPESET)
        assert found["marked"] > 0, page
        wrong = {k: v for k, v in found.items() if k in ("errors", "raw") and v}
        if found["typeset"] != found["marked"]:
            wrong["typeset"] = f"{found['typeset']} of {found['marked']}"
        if wrong:
            report[str(page.relative_to(site))] = wrong
    assert report == {}
    assert _network_problems(browser) == []


@pytest.mark.browser
def test_formulas_render_from_disk(site: Path, browser: Browser) -> None:
    pages = [site / name for name in MATH_PAGES]
    assert all(MATH_PAGE_MARK in page.read_text() for page in pages)
    _check_formulas(site, browser, pages)


@pytest.mark.slow
@pytest.mark.browser
def test_every_formula_renders_from_disk(site: Path, browser: Browser) -> None:
    pages = [p for p in _pages(site) if MATH_PAGE_MARK in p.read_text()]
    assert len(pages) > 20
    _check_formulas(site, browser, pages)


@pytest.mark.browser
def test_a_relative_link_opens_its_page(site: Path, browser: Browser) -> None:
    page = site / "api" / "hp_lstm.html"
    browser.open(page.as_uri())
    href = browser.js('document.querySelector("article a[href=\\"attention.html\\"]").getAttribute("href")')
    target = _local_target(page, href)
    assert target == site / "api" / "attention.html" and target.is_file()
    browser.click('article a[href="attention.html"]')
    browser.wait_until(f"location.href === {target.as_uri()!r} && document.readyState === 'complete'")
    assert browser.js("document.querySelector('article h1').textContent").startswith("Attention")
    assert _network_problems(browser) == []


@pytest.mark.browser
def test_search_answers_from_disk(site: Path, browser: Browser) -> None:
    browser.open((site / "index.html").as_uri())
    # open the search (from disk, the index is loaded when it opens) and type a word
    browser.js('const t = document.getElementById("__search"); t.checked = true; t.dispatchEvent(new Event("change"))')
    browser.js('document.querySelector("input[data-md-component=search-query]").focus()')
    browser.page("Input.insertText", {"text": "wavelet"})
    browser.js('document.activeElement.dispatchEvent(new KeyboardEvent("keyup", {key: "t"}))')
    hits = browser.wait_until(
        '[...document.querySelectorAll(".md-search-result__item a")].map(a => a.getAttribute("href"))', timeout=30
    )
    files = {Path(unquote(urlsplit(href).path)) for href in hits}  # the search links with absolute file: URLs
    assert site / "api" / "wavelet_raft.html" in files, hits
    assert all(f.is_file() and f.suffix == ".html" for f in files), hits
    assert _network_problems(browser) == []
