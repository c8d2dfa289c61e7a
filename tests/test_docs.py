"""The documentation site and the README: the site builds with warnings as errors and renders in a
real browser with its navigation; the README's test command is what CI runs; ``docs/`` holds only
the site's sources."""

from __future__ import annotations

import importlib.util
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
DOCS = ROOT / "docs"
#: The modules of the ``docs`` extra (sphinx, furo, myst-parser).
DOCS_EXTRA = ("sphinx", "furo", "myst_parser")
#: Pages the sidebar of every page links to (paths relative to the site's root).
MAIN_PAGES = (
    "installation.html",
    "environment.html",
    "scenarios.html",
    "controllers/index.html",
    "evaluation.html",
    "safety.html",
    "rl.html",
    "ecosystem.html",
    "departures.html",
    "results/index.html",
    "benchmarks.html",
    "tutorials/index.html",
    "api/index.html",
)
#: What a build writes under docs/ (ignored by git).
BUILD_OUTPUTS = ("_build", "api/generated")
#: Folders of Sphinx sources that are not pages (templates, static files of the theme).
SOURCE_FOLDERS = ("_templates", "_static")


def _missing_docs_extra() -> list[str]:
    return [name for name in DOCS_EXTRA if importlib.util.find_spec(name) is None]


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser")


@pytest.fixture(scope="module")
def site(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The site built from scratch with ``-W --keep-going``, as CI builds it."""
    missing = _missing_docs_extra()
    if missing:
        pytest.skip(f"the docs extra is not installed (no {', '.join(missing)}): pip install -e '.[docs]'")
    out = tmp_path_factory.mktemp("site")
    command = [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-E", "-q", "-d", str(out / ".doctrees")]
    env = {**os.environ, "MPLBACKEND": "Agg"}
    result = subprocess.run([*command, str(DOCS), str(out)], capture_output=True, text=True, env=env, timeout=600)
    assert result.returncode == 0, f"sphinx-build failed:\n{result.stdout}\n{result.stderr}"
    return out


def _rendered(page: Path) -> str:
    """The DOM of ``page`` after headless Chromium has loaded it (scripts run)."""
    browser = _chromium()
    if browser is None:
        pytest.skip("no chromium binary (Debian package chromium) to render the site")
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--dump-dom"]
    result = subprocess.run([browser, *flags, page.as_uri()], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, f"chromium failed on {page}:\n{result.stderr[-2000:]}"
    return result.stdout


#: Elements without an end tag, which must not count as open ones.
VOID = frozenset("area base br col embed hr img input link meta source track wbr".split())


class _Page(HTMLParser):
    """The links inside furo's sidebar tree, and the text of each table's cells."""

    def __init__(self) -> None:
        super().__init__()
        self.sidebar_links: list[str] = []
        self.tables: list[list[str]] = []
        self._depth = 0  # open elements inside the sidebar tree, 0 outside it
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        attributes = dict(attrs)
        if self._depth:
            self._depth += tag not in VOID
            if tag == "a" and attributes.get("href"):
                self.sidebar_links.append(attributes["href"] or "")
        elif "sidebar-tree" in (attributes.get("class") or "").split():
            self._depth = 1
        if tag == "table":
            self.tables.append([])
        if tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if self._depth:
            self._depth -= 1
        if tag in ("td", "th") and self._cell is not None and self.tables:
            self.tables[-1].append(" ".join("".join(self._cell).split()))
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def _parse(dom: str) -> _Page:
    page = _Page()
    page.feed(dom)
    return page


def test_the_site_builds_without_warnings(site: Path) -> None:
    for page in ("index.html", *MAIN_PAGES):
        assert (site / page).is_file(), f"{page} was not built"
    # Every Markdown file under docs/ is a page of the site: none is left out of the build.
    sources = [p.relative_to(DOCS) for p in DOCS.rglob("*.md") if not p.relative_to(DOCS).as_posix().startswith("_")]
    unbuilt = [str(p) for p in sources if not (site / p.with_suffix(".html")).is_file()]
    assert not unbuilt, f"Markdown under docs/ that is not a page of the site: {unbuilt}"


def test_the_index_renders_with_the_navigation(site: Path) -> None:
    page = _parse(_rendered(site / "index.html"))
    links = {link.split("#")[0] for link in page.sidebar_links}
    missing = [p for p in MAIN_PAGES if p not in links]
    assert not missing, f"the sidebar of index.html lacks {missing}; it has {sorted(links)}"


def test_the_environment_page_renders_the_docstring_tables(site: Path) -> None:
    dom = _rendered(site / "environment.html")
    page = _parse(dom)
    links = {link.split("#")[0] for link in page.sidebar_links}
    assert {"installation.html", "scenarios.html", "results/index.html"} <= links, sorted(links)
    observation = [t for t in page.tables if t[:3] == ["index", "meaning", "range"] and "0" in t]
    assert observation, "no observation table (index / meaning / range) on environment.html"
    rows = observation[0]
    assert rows[3:6] == ["0", rows[4], "[-1, 1]"] and rows[4].startswith("cos(theta)"), rows[:9]
    assert "5 + 4j" in rows and "8 + D + 4k" in rows
    assert any("progress" in t and "default weight" in t for t in page.tables), "no reward table on environment.html"
    assert "ParkingEnv" in dom and "Episode end" in dom


def _readme_test_command() -> list[str]:
    """The steps of the README's test command (the line that installs the test extra)."""
    text = (ROOT / "README.md").read_text()
    lines = [line for line in text.splitlines() if line.startswith("python3 -m venv") and "[test" in line]
    assert len(lines) == 1, f"expected one test command in README.md, found {len(lines)}"
    return lines[0].split(" && ")


def test_ci_runs_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    steps = [line.strip() for line in ci if re.match(r"\s*(python3 -m venv|\.venv/bin/)", line)]
    assert steps == _readme_test_command()


def test_the_readme_fits_on_a_page() -> None:
    assert len((ROOT / "README.md").read_text().splitlines()) <= 200


def test_docs_holds_only_the_site_sources() -> None:
    others = []
    for path in DOCS.rglob("*"):
        relative = path.relative_to(DOCS).as_posix()
        top = relative.split("/")[0]
        if path.is_dir() or "__pycache__" in relative or any(relative.startswith(b + "/") for b in BUILD_OUTPUTS):
            continue
        if relative != "conf.py" and path.suffix != ".md" and top not in SOURCE_FOLDERS:
            others.append(relative)
    assert not others, f"docs/ holds files that are not documentation sources: {sorted(others)}"
