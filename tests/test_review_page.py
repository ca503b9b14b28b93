"""The review page in a real headless Chromium: the queue, keys, a reject reason, a reload, and the
warehouse changing under each action (read back with DuckDB directly)."""

from __future__ import annotations

import os
from pathlib import Path
from urllib.parse import quote

import pytest
from chromium_support import launch_chromium, require_chromium
from test_review_page_support import (
    REVIEWER,
    build_review_warehouse,
    copy_review_warehouse,
    decision_of,
    decisions_by_state,
    query,
    running_server,
    warehouse_held_by_another_process,
)

SCREENS = Path(os.environ.get("HOPSTUDY_SCREENS", "/tmp/hs/screens"))


@pytest.fixture(scope="module")
def chromium():
    path = require_chromium()
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        browser = launch_chromium(pw, path)
        try:
            yield browser
        finally:
            browser.close()


@pytest.fixture(scope="module")
def built_wh(tmp_path_factory):
    return build_review_warehouse(tmp_path_factory.mktemp("review_page"))


@pytest.fixture
def review_wh(built_wh, tmp_path):
    return copy_review_warehouse(built_wh, tmp_path)


def open_page(browser, errors: list):
    context = browser.new_context(viewport={"width": 1280, "height": 860})
    page = context.new_page()
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.on("console", lambda msg: errors.append(msg.text) if msg.type == "error" else None)
    page.set_default_timeout(8000)
    return context, page


def shown(page, jump_id: str) -> None:
    """Wait until the page shows `jump_id` with its trace drawn."""
    page.wait_for_selector(f'body[data-loaded="{jump_id}"]')


def current(page) -> str:
    page.wait_for_selector("body[data-loaded]:not([data-loaded=''])")
    return page.get_attribute("body", "data-loaded")


def screenshot(page, name: str) -> None:
    SCREENS.mkdir(parents=True, exist_ok=True)
    page.screenshot(path=str(SCREENS / name), full_page=True)


def test_review_in_browser_accept_reject_reload_and_warehouse(chromium, review_wh):
    errors: list[str] = []
    ids = review_wh.jump_ids
    flagged = review_wh.flagged_jump_id
    with running_server(review_wh.path) as server:
        context, page = open_page(chromium, errors)
        page.goto(server.url)
        first = current(page)
        assert first == ids[0]
        assert page.evaluate("decodeURIComponent(location.hash.slice(1))") == first
        assert page.inner_text("#progress") == f"0 / {len(ids)} decided"
        assert page.inner_text("#reviewer") == REVIEWER
        assert page.locator("#queue li").count() == len(ids)
        assert page.locator("#queue li.flagged").count() >= 1
        assert page.locator("#trace-full polyline.trace").count() >= 1
        for label in ("release", "touchdown", "liftoff", "apex"):
            assert page.locator(f"#trace-full text.ev-label:text-is('{label}')").count() == 1
        assert page.locator("#trace-apex circle.apex-point").count() == 1

        page.click(f'#queue li[data-jump-id="{flagged}"]')
        shown(page, flagged)
        assert "dropped_packets" in page.inner_text("#flags")
        assert page.locator("#trace-full rect.gap").count() >= 1
        screenshot(page, "review_queue_flagged_jump.png")

        page.keyboard.press("p")
        shown(page, ids[ids.index(flagged) - 1])
        page.keyboard.press("n")
        shown(page, flagged)

        page.keyboard.press("a")
        after_accept = ids[ids.index(flagged) + 1]
        shown(page, after_accept)
        decision, by, at = decision_of(review_wh.path, flagged)
        assert (decision, by) == ("accepted", REVIEWER) and at is not None
        assert page.inner_text("#progress") == f"1 / {len(ids)} decided"
        assert decisions_by_state(review_wh.path) == {"accepted": 1, "pending": len(ids) - 1}

        page.keyboard.press("r")
        assert page.is_visible("#reject-form")
        assert page.evaluate("document.activeElement.id") == "reason"
        page.keyboard.press("Enter")
        assert page.is_visible("#reason-error")
        assert decision_of(review_wh.path, after_accept)[0] == "pending"
        page.keyboard.type("hand touched the robot in flight")
        screenshot(page, "review_reject_reason.png")
        page.keyboard.press("Enter")
        after_reject = ids[ids.index(after_accept) + 1]
        shown(page, after_reject)
        assert page.is_hidden("#reject-form")
        decision, by, _ = decision_of(review_wh.path, after_accept)
        assert (decision, by) == ("rejected", REVIEWER)
        assert reason_of(review_wh.path, after_accept) == "hand touched the robot in flight"
        assert decisions_by_state(review_wh.path) == {"accepted": 1, "rejected": 1, "pending": len(ids) - 2}

        page.reload()
        shown(page, after_reject)
        assert page.evaluate("location.hash") == "#" + quote(after_reject, safe="")
        assert page.inner_text("#progress") == f"2 / {len(ids)} decided"
        assert page.locator("#queue li.q-accepted").count() == 1
        assert page.locator("#queue li.q-rejected").count() == 1
        page.goto(server.url + "#" + quote(after_accept, safe=""))
        page.reload()
        shown(page, after_accept)
        assert page.inner_text("#jump-decision").lower() == "rejected"
        assert REVIEWER in page.inner_text("#decided-note")
        context.close()
    assert errors == []


def test_busy_warehouse_is_shown_and_nothing_is_written(chromium, review_wh):
    errors: list[str] = []
    with running_server(review_wh.path) as server:
        context, page = open_page(chromium, errors)
        page.goto(server.url)
        first = current(page)
        with warehouse_held_by_another_process(review_wh.path):
            page.keyboard.press("a")
            page.wait_for_selector("#banner.busy", timeout=8000)
            assert "busy" in page.inner_text("#banner").lower()
            screenshot(page, "review_warehouse_busy.png")
            assert current(page) == first
        assert decision_of(review_wh.path, first)[0] == "pending"
        page.keyboard.press("a")
        page.wait_for_selector("#banner", state="hidden")
        assert decision_of(review_wh.path, first)[0] == "accepted"
        context.close()
    assert [e for e in errors if "503" not in e] == []


def reason_of(path: Path, jump_id: str) -> str | None:
    rows = query(path, "SELECT reason FROM review_decisions WHERE jump_id = ? ORDER BY decided_at DESC LIMIT 1",
                 [jump_id])
    return rows[0][0] if rows else None
