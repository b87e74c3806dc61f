"""The built documentation site in a real browser (headless Chromium from Debian's packages).

Three pages (the home page, a task page, an API page) are opened through a local HTTP
server: each must render its main content, link to no missing page or anchor, and log
no console error. The screenshots are kept as build artifacts in
``docs/_build/screenshots/`` (or ``$COOPNAV_DOCS_SCREENSHOTS``).

The site is ``docs/_build/html`` (or ``$COOPNAV_DOCS_SITE``), built by
``python -m sphinx -W -n -b html docs docs/_build/html``; ``.ci/run`` builds it and runs
this file with ``COOPNAV_DOCS_REQUIRED=1``, which turns every skip below into a failure.
Elsewhere the test is skipped when Chromium and its driver are not installed (``apt-get
install chromium chromium-driver``), when selenium is not (``pip install ".[docs]"``) or
when the site has not been built.
"""

from __future__ import annotations

import functools
import html
import http.server
import os
import re
import shutil
import threading
import time
import urllib.parse
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SITE = Path(os.environ.get("COOPNAV_DOCS_SITE", ROOT / "docs" / "_build" / "html"))
SHOTS = Path(os.environ.get("COOPNAV_DOCS_SCREENSHOTS", ROOT / "docs" / "_build" / "screenshots"))
REQUIRED = os.environ.get("COOPNAV_DOCS_REQUIRED") == "1"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
DRIVER = shutil.which("chromedriver") or "/usr/bin/chromedriver"

#: page -> text its main content must show
PAGES = {
    "index.html": "cooperative localization",
    "tasks/paper-v1.html": "Observation space",
    "api/coopnav_env.observation.html": "ObservationSpec",
}


def _unavailable() -> str | None:
    if not (Path(CHROMIUM).exists() and Path(DRIVER).exists()):
        return ("Chromium or chromedriver is not installed "
                "(apt-get install chromium chromium-driver)")
    try:
        import selenium  # noqa: F401
    except ImportError:
        return "selenium is not installed (pip install '.[docs]')"
    if not (SITE / "index.html").is_file():
        return (f"the docs site is not built in {SITE} "
                "(python -m sphinx -W -n -b html docs docs/_build/html)")
    return None


@pytest.fixture(scope="module")
def site_url():
    why = _unavailable()
    if why is not None:
        if REQUIRED:
            pytest.fail(why)
        pytest.skip(why)
    handler = functools.partial(_QuietHandler, directory=str(SITE))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_address[1]}/"
    server.shutdown()
    server.server_close()


class _QuietHandler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, format, *args):  # noqa: A002 (the base class's signature)
        pass


@pytest.fixture(scope="module")
def browser(site_url, tmp_path_factory):  # site_url first: its checks skip
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--window-size=1280,1000",
                 f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(executable_path=DRIVER), options=opts)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


def _fetch(url: str) -> tuple[int, str]:
    try:
        with urllib.request.urlopen(url, timeout=30) as r:
            return r.status, r.read().decode("utf-8", "replace")
    except urllib.error.HTTPError as e:
        return e.code, ""


def _ids(page: str) -> set[str]:
    return {html.unescape(m) for m in re.findall(r'\bid="([^"]+)"', page)}


@pytest.mark.parametrize("page", list(PAGES))
def test_page_renders_without_broken_links_or_console_errors(browser, site_url, page):
    from selenium.webdriver.common.by import By

    url = site_url + page
    browser.get(url)
    for _ in range(100):
        if browser.execute_script("return document.readyState") == "complete":
            break
        time.sleep(0.1)
    main = browser.find_element(By.CSS_SELECTOR, "article[role=main]")
    text = main.text
    assert len(text) > 300, f"{page}: the main content is nearly empty ({len(text)} chars)"
    assert PAGES[page].lower() in text.lower(), f"{page}: {PAGES[page]!r} not shown"
    assert browser.title and "coopnav" in browser.title

    SHOTS.mkdir(parents=True, exist_ok=True)
    shot = SHOTS / (page.replace("/", "_").removesuffix(".html") + ".png")
    assert browser.save_screenshot(str(shot)) and shot.stat().st_size > 10_000

    errors = [e for e in browser.get_log("browser") if e.get("level") == "SEVERE"]
    assert not errors, f"{page}: console errors {errors}"

    # every internal link: the page exists and, with a fragment, has that anchor
    hrefs = {a.get_attribute("href") for a in browser.find_elements(By.CSS_SELECTOR, "a[href]")}
    internal = sorted(h for h in hrefs if h and h.startswith(site_url))
    assert len(internal) > 10, f"{page}: only {len(internal)} internal links"
    pages: dict[str, tuple[int, str]] = {}
    broken = []
    for h in internal:
        target, _, frag = h.partition("#")
        if target not in pages:
            pages[target] = _fetch(target)
        status, body = pages[target]
        if status != 200:
            broken.append(f"{h} ({status})")
        elif frag and urllib.parse.unquote(frag) not in _ids(body):
            broken.append(f"{h} (no anchor #{frag})")
    assert not broken, f"{page}: broken internal links: {broken}"
