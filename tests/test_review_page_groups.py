"""The review page on a study of several experiments over two days, in a real headless Chromium:
the queue grouped by day and experiment (collapsed until opened), the flagged / pending / decided
filters, and accepting or rejecting a whole experiment from the page, read back from the warehouse."""

from __future__ import annotations

import pytest
from review_cli_support import build_review_study
from test_review_page import chromium, open_page, screenshot, shown  # noqa: F401  (the browser fixture)
from test_review_page_support import REVIEWER, query, running_server


@pytest.fixture(scope="module")
def study(tmp_path_factory):
    return build_review_study(tmp_path_factory.mktemp("review_groups"))


def visible_experiments(page) -> list[str]:
    return page.eval_on_selector_all(
        "#queue details.exp", "els => els.filter(e => !e.hidden && !e.closest('details.day').hidden)"
                              ".map(e => e.dataset.experimentId)")


def visible_jumps(page) -> list[str]:
    return page.eval_on_selector_all(
        "#queue li", "els => els.filter(e => e.offsetParent !== null).map(e => e.dataset.jumpId)")


def test_grouped_queue_filters_and_whole_experiment_decisions(chromium, study):  # noqa: F811
    full, counted, uncounted = study.experiments
    errors: list[str] = []
    with running_server(study.path) as server:
        context, page = open_page(chromium, errors)
        page.goto(server.url)
        shown(page, f"{full}/1")
        days = page.eval_on_selector_all("#queue details.day", "els => els.map(e => e.dataset.day)")
        assert [d.split(" ·")[0] for d in days] == ["day 1", "day 2"]
        assert page.locator("#queue details.exp").count() == 3
        # Only the open experiment's jumps are in the page; the others are made when opened.
        assert page.locator("#queue li").count() == 5
        assert page.locator(f'#queue details.exp[data-experiment-id="{full}"][open]').count() == 1
        assert "5 jumps · 5 pending · ⚑ 1" in page.inner_text(f'details.exp[data-experiment-id="{full}"] summary')

        page.click('#filters button[data-filter="flagged"]')
        assert visible_experiments(page) == [full, uncounted]
        assert visible_jumps(page) == [study.dropped_jump_id]
        assert page.locator("#queue details.day").nth(1).get_attribute("open") is None  # day 2 is collapsed
        page.click("#queue details.day:nth-child(2) > summary")
        page.click(f'details.exp[data-experiment-id="{uncounted}"] summary .ename')
        # the jump items are made on the "toggle" event, which the browser fires after the click returns
        page.wait_for_selector(f'#queue li[data-jump-id="{uncounted}/4"]', state="visible")
        assert visible_jumps(page) == [study.dropped_jump_id] + [f"{uncounted}/{i}" for i in range(1, 5)]
        screenshot(page, "review_groups_flagged.png")

        page.click(f'details.exp[data-experiment-id="{uncounted}"] button.exp-accept')
        page.wait_for_selector(f'body[data-experiment-decided="{uncounted}:accepted"]')
        assert query(study.path, "SELECT decision, decided_by, decision_method, count(*) FROM jumps"
                                 " WHERE experiment_id = ? GROUP BY ALL", [uncounted]) == [
            ("accepted", REVIEWER, "page", 4)]
        assert "0 pending" in page.inner_text(f'details.exp[data-experiment-id="{uncounted}"] summary')
        assert page.inner_text("#progress") == "4 / 13 decided"

        page.click('#filters button[data-filter="all"]')
        page.click(f'details.exp[data-experiment-id="{counted}"] button.exp-reject')
        assert page.is_visible("#reject-form")
        assert f"{counted} (all 4 jumps)" in page.inner_text("#reject-form")
        page.keyboard.type("rail was not vertical")
        page.keyboard.press("Enter")
        page.wait_for_selector(f'body[data-experiment-decided="{counted}:rejected"]')
        assert query(study.path, "SELECT decision, reason, count(*) FROM jumps WHERE experiment_id = ?"
                                 " GROUP BY ALL", [counted]) == [("rejected", "rail was not vertical", 4)]
        assert page.inner_text("#progress") == "8 / 13 decided"

        page.click('#filters button[data-filter="pending"]')
        assert visible_experiments(page) == [full]
        page.click('#filters button[data-filter="decided"]')
        assert visible_experiments(page) == [counted, uncounted]
        screenshot(page, "review_groups_decided.png")

        page.reload()
        shown(page, f"{full}/1")
        assert page.inner_text("#progress") == "8 / 13 decided"
        context.close()
    assert errors == []
