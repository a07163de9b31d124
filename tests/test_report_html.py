"""report.html is the Markdown rendered as a page: no Markdown left in it, every section of the
Markdown in the same order, and, in a real browser (headless Chromium, where installed), every
figure loads and the page draws."""

import os
import re
import shutil
import subprocess
from html.parser import HTMLParser

import pytest

from test_report_tables import run_dir  # noqa: F401  (the fixture)
from toolchain.report.render import write_report


def _chromium() -> str | None:
    return os.environ.get("SNN_DEPLOY_CHROMIUM") or shutil.which("chromium") or shutil.which("chromium-browser")


class _Text(HTMLParser):
    def __init__(self):
        super().__init__()
        self.text, self.headings, self.images, self._in = [], [], [], None

    def handle_starttag(self, tag, attrs):
        if tag in ("h1", "h2", "h3"):
            self._in = []
        if tag == "img":
            self.images.append(dict(attrs)["src"])

    def handle_endtag(self, tag):
        if tag in ("h1", "h2", "h3") and self._in is not None:
            self.headings.append("".join(self._in).strip())
            self._in = None

    def handle_data(self, data):
        self.text.append(data)
        if self._in is not None:
            self._in.append(data)


def test_html_is_the_markdown_rendered(run_dir):  # noqa: F811
    report = write_report(run_dir, run_dir / "report")
    md, page = report.read_text(), (report.parent / "report.html").read_text()
    parsed = _Text()
    parsed.feed(page)
    text = "".join(parsed.text)
    assert "**" not in text and "`" not in text and "![" not in text      # no Markdown shown literally
    md_headings = [re.sub(r"^#+ ", "", line).replace("`", "") for line in md.splitlines() if line.startswith("#")]
    assert parsed.headings == md_headings                                   # every section, in order
    assert "<table>" in page and "<strong>did not learn</strong>" in page
    assert parsed.images and all((report.parent / src).is_file() for src in parsed.images)


@pytest.mark.skipif(_chromium() is None, reason="no chromium installed (make browser installs Debian's)")
def test_report_renders_in_headless_chromium(run_dir, tmp_path):  # noqa: F811
    report = write_report(run_dir, run_dir / "report")
    page = report.parent / "report.html"
    # A copy of the page that, once loaded, writes how many of its images decoded into the DOM.
    probe = report.parent / "probe.html"
    probe.write_text(page.read_text().replace("</body>", (
        "<script>addEventListener('load', () => { const i = [...document.images]; document.body.dataset.images ="
        " i.filter(x => x.complete && x.naturalWidth > 0).length + '/' + i.length; });</script></body>")))
    browser = [_chromium(), "--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
               "--allow-file-access-from-files", "--virtual-time-budget=10000"]
    dom = subprocess.run([*browser, "--dump-dom", probe.as_uri()], capture_output=True, text=True, timeout=120).stdout
    loaded = re.search(r'data-images="(\d+)/(\d+)"', dom)
    assert loaded and loaded.group(1) == loaded.group(2) and int(loaded.group(2)) >= 5, dom[-500:]
    assert "Summary: model x platform" in dom
    shot = tmp_path / "report.png"
    subprocess.run([*browser, "--window-size=1400,2000", f"--screenshot={shot}", page.as_uri()],
                   capture_output=True, timeout=120)
    data = shot.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000           # a page was drawn, not a blank
