"""Help in the page (issue 30, point 8): a first visit opens "Try this first" (the four
everyday tasks), the glossary explains the page's symbols (in the Help panel and as tooltips
beside them), the ``default`` session says it is shared, and the user guide is a link away."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .conftest import LabServer, new_session

ROOT = Path(__file__).resolve().parents[2]
# what the issue names: the page's symbols and words a student meets first
TERMS = ("σ", "θ1d", "ISE", "IAE", "chattering", "RTF", "reading", "at reset")


def test_a_first_visit_opens_try_this_first_once(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, console = open_page(f"{lab.base}/?session={sid}", first_visit=True)
    page.wait_for_selector("#drawer[data-tool='help']:not([hidden])")
    tasks = page.get_by_test_id("help-try-first").locator("li").all_text_contents()
    assert len(tasks) == 4, tasks
    for word, task in zip(("private session", "slider", "Push", "CSV"), tasks, strict=True):
        assert word.lower() in task.lower(), (word, task)
    page.get_by_test_id("help-done").click()
    page.wait_for_selector("#drawer", state="hidden")
    page.reload()
    page.wait_for_selector("body[data-ready='1']")
    assert page.locator("#drawer").is_hidden()  # the second visit: not again
    page.get_by_test_id("tool-help").click()  # and always a click away
    page.wait_for_selector("#drawer[data-tool='help']:not([hidden])")
    assert console.errors == []


def test_the_glossary_explains_the_symbols_in_the_panel_and_beside_them(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset="sim-s1-case1")
    page, _ = open_page(f"{lab.base}/?session={sid}")
    assert page.locator("#drawer").is_hidden()  # a returning visitor
    page.get_by_test_id("tool-help").click()
    terms = page.get_by_test_id("help-glossary").locator("dt").all_text_contents()
    meanings = page.get_by_test_id("help-glossary").locator("dd").all_text_contents()
    for term in TERMS:
        assert any(term.lower() in t.lower() for t in terms), (term, terms)
    assert all(len(m) > 20 for m in meanings)
    # beside the symbols: the metrics and the status line carry the same words on hover
    ise = page.locator("[data-term=ise]").get_attribute("title") or ""
    assert "squared error" in ise, ise
    assert "simulated seconds per wall second" in (page.locator("span[data-term=rtf]").get_attribute("title") or "")
    assert "σ" in (page.get_by_test_id("plot-sigma").locator(".plot-title").get_attribute("title") or "")
    # the user guide: a link to the copy the lab serves, rendered
    link = page.get_by_test_id("help-guide")
    assert link.get_attribute("href") == "/guide"
    guide = page.context.new_page()
    guide.goto(f"{lab.base}/guide")
    guide.wait_for_selector("[data-testid=guide][data-ready='1']")
    first = (ROOT / "docs" / "user-guide.md").read_text(encoding="utf-8").splitlines()[0].lstrip("# ").strip()
    assert guide.locator("h1").first.text_content() == first
    sections = [
        line[3:].strip()
        for line in (ROOT / "docs" / "user-guide.md").read_text(encoding="utf-8").splitlines()
        if line.startswith("## ")
    ]
    assert guide.locator("h2").all_text_contents() == sections
    guide.close()


def test_the_default_session_says_it_is_shared_and_a_private_one_does_not(lab: LabServer, open_page: Any) -> None:
    page, _ = open_page(f"{lab.base}/")
    notice = page.get_by_test_id("shared-notice")
    assert notice.is_visible() and "shared with everybody" in notice.text_content()
    sid = new_session(lab, preset="sim-s1-case1")
    private, _ = open_page(f"{lab.base}/?session={sid}")
    assert private.get_by_test_id("shared-notice").is_hidden()
