"""The labelling page says what is so: a pair shown on a tab that was closed is said to be held elsewhere, with
when it frees, and "the agent is training" only when no session waits for this person."""
from label_helpers import published


def test_a_closed_tabs_pair_is_said_to_be_held_and_training_only_when_no_session_waits(tmp_path, episode):
    from playwright import sync_api

    from drq_pref.human.browser import launch

    svc, db = published(tmp_path, episode, "[]", 4, 16)
    key = db.add_annotator("ana")
    link = svc.url.split("?")[0] + f"?key={key}"
    try:
        with sync_api.sync_playwright() as pw:
            browser = launch(pw)
            first = browser.new_page()
            first.goto(link)
            first.wait_for_selector("#status:has-text('pair 1 of session 1')", timeout=30_000)
            first.close()  # mid-pair: its hold stays for its lease
            third = browser.new_page()  # ana's new tab: the other pair, then the closed tab's is said to be held
            third.goto(link)
            third.wait_for_selector("#status:has-text('pair 2 of session 1')", timeout=30_000)
            third.keyboard.press("ArrowLeft")
            waiting = third.locator("#waiting")
            waiting.wait_for(state="visible", timeout=30_000)
            third.wait_for_function("() => document.querySelector('#waiting').textContent.includes('frees within')",
                                    timeout=30_000)
            text = waiting.text_content()
            assert "shown on other pages" in text and "agent is training" not in text
            assert "the first frees within 1" in text  # the closed tab's two minutes, counted down
            for pair, _ in db.open_pairs():  # answered elsewhere: no pair waits for ana any more
                db.submit(pair.id, "left", "ben")
            third.wait_for_function("() => document.querySelector('#waiting').textContent.includes("
                                    "'the agent is training')", timeout=30_000)
            browser.close()
    finally:
        svc.stop()
