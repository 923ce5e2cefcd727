"""The tuning wizard in the browser (issue 5, sections 1 and 3): walking steps 1 to 8 locks
what each step should, the readout appears and judges the running simulation, the state
survives a reload, the preset exports; "tune for me" shows progress and a result while
the live run goes on."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import expect

from sim_core.tuning import steps as T

from .conftest import LabServer, new_session, open_tool, session_info

PRESET = "exp2-astw"
TIMEOUT = 60_000  # ms: waits for events, generous on a loaded machine

LOCKS_JS = """() => Object.fromEntries([...document.querySelectorAll('#params .param')].map((row) => [
  row.dataset.key,
  {locked: row.classList.contains('wizard-locked'), lit: row.classList.contains('wizard-unlocked'),
   disabled: [...row.querySelectorAll('input, select, button')].every((i) => i.disabled),
   number: row.querySelector('.param-number')?.disabled ?? null}])) """


def page_url(lab: LabServer, sid: str) -> str:
    return f"{lab.base}/?session={sid}&view3d=0"


def wait_step(page: Any, n: int) -> None:
    expect(page.locator(f"[data-testid=wizard-step][data-step='{n}']")).to_be_visible(timeout=TIMEOUT)
    expect(page.locator(f"[data-testid=wizard-readout][data-step='{n}']")).to_be_visible(timeout=TIMEOUT)


def check_locks(page: Any, n: int) -> None:
    """Every parameter row but the step's is locked (disabled, marked); the step's are lit."""
    unlocked = set(T.step(n).unlocks)
    page.wait_for_function(
        """(keys) => { const rows = [...document.querySelectorAll('#params .param')];
          return rows.length > 0 && rows.every((r) => keys.includes(r.dataset.key)
            ? r.classList.contains('wizard-unlocked') && !r.classList.contains('wizard-locked')
            : r.classList.contains('wizard-locked')); }""",
        arg=sorted(unlocked),
        timeout=TIMEOUT,
    )
    rows = page.evaluate(LOCKS_JS)
    assert unlocked <= set(rows), f"step {n}: rows {sorted(rows)}"
    for key, row in rows.items():
        if key in unlocked:
            assert row["lit"] and not row["locked"] and row["number"] in (False, None), (n, key, row)
        else:
            assert row["locked"] and not row["lit"] and row["disabled"] is True, (n, key, row)


def met(page: Any, value: bool) -> None:
    expect(page.get_by_test_id("wizard-met")).to_have_attribute(
        "data-met", "true" if value else "false", timeout=TIMEOUT
    )


def go_next(page: Any, n: int) -> bool:
    """Next from step ``n``; an unmet step asks to confirm first (confirmed here). True if it asked."""
    page.get_by_test_id("wizard-next").click()
    page.wait_for_function(
        """(n) => document.querySelector("[data-testid=wizard-step]").dataset.step === String(n + 1)
          || !document.querySelector("[data-testid=wizard-confirm]").hidden""",
        arg=n,
        timeout=TIMEOUT,
    )
    if page.get_by_test_id("wizard-confirm").is_hidden():
        return False
    expect(page.get_by_test_id("wizard-confirm-text")).to_contain_text(f"Step {n} is not met")
    page.get_by_test_id("wizard-confirm-next").click()
    wait_step(page, n + 1)
    return True


def start_walk(lab: LabServer, open_page: Any) -> tuple[str, Any, Any]:
    """A running session of :data:`PRESET`, its page with the wizard started: (id, page, console)."""
    sid = new_session(lab, preset=PRESET, start=True, speed=5.0)
    page, console = open_page(page_url(lab, sid))
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    page.get_by_test_id("wizard-start").click()
    return sid, page, console


def test_walk_the_wizard_from_step_1_to_step_8(lab: LabServer, open_page: Any) -> None:
    sid, page, console = start_walk(lab, open_page)
    for n in range(1, 9):
        wait_step(page, n)
        expect(page.get_by_test_id("wizard-instruction")).to_have_text(T.step(n).instruction)
        expect(page.locator(f"[data-testid=wizard-step-list] li[data-step='{n}']")).to_have_class("current")
        check_locks(page, n)
        assert page.get_by_test_id("wizard-met").inner_text() in ("✓ met", "✗ not met")
        expect(page.get_by_test_id("wizard-explanation")).not_to_be_empty(timeout=TIMEOUT)
        if n <= 3:
            expect(page.get_by_test_id("wizard-prescribed")).to_be_visible()
            if n == 1:
                met(page, False)  # the preset's Theta = 0.795 is not Lemma 1's
            page.get_by_test_id("wizard-prescribed").click()
            met(page, True)
        else:
            expect(page.get_by_test_id("wizard-prescribed")).to_be_hidden()
        if n == 4:
            # the run from t = 0 with Lemma 1's small Theta: the pendulum does not come up
            page.get_by_test_id("run-reset").click()
            met(page, False)
            expect(page.get_by_test_id("wizard-explanation")).to_contain_text("increase Theta", timeout=TIMEOUT)
            page.get_by_test_id("param-Theta-value").fill("0.3")
            page.get_by_test_id("param-Theta-value").press("Enter")
            page.wait_for_function("() => window.iwipLab.config['controller.astw.Theta'] === 0.3", timeout=TIMEOUT)
            page.get_by_test_id("run-reset").click()
            met(page, True)
            expect(page.get_by_test_id("wizard-explanation")).to_contain_text("moves from", timeout=TIMEOUT)
        if n >= 4:
            page.wait_for_function("() => window.iwipLab.status && window.iwipLab.status.t > 0.5", timeout=TIMEOUT)
            page.get_by_test_id("wizard-evaluate").click()
            expect(page.get_by_test_id("wizard-try")).to_have_count(1, timeout=TIMEOUT)
        if n == 8:
            expect(page.get_by_test_id("wizard-readout")).to_contain_text("chattering", timeout=TIMEOUT)
            expect(page.get_by_test_id("wizard-next")).to_be_disabled()
        else:
            go_next(page, n)
    # back and next, the choices recorded; the state survives a reload
    page.get_by_test_id("wizard-back").click()
    wait_step(page, 7)
    check_locks(page, 7)
    go_next(page, 7)
    wait_step(page, 8)
    page.reload()
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    wait_step(page, 8)
    check_locks(page, 8)
    with lab.client() as client:
        wizard = client.get(f"/api/sessions/{sid}/wizard").json()
    chosen = wizard["chosen"]
    for n in range(1, 8):  # green only where the step was met when the walk left it
        cls = "done" if wizard["verdicts"][str(n)]["met"] else "unmet"
        expect(page.locator(f"[data-testid=wizard-step-list] li[data-step='{n}']")).to_have_class(cls)
    assert all(wizard["verdicts"][str(n)]["met"] for n in (1, 2, 3, 4))  # met before Next above
    assert chosen["4"] == {"controller.astw.Theta": 0.3}
    assert chosen["2"]["controller.astw.km"] == 1.0
    # export the walk as a preset
    page.get_by_test_id("wizard-save-name").fill("walked")
    with page.expect_download() as dl:
        page.get_by_test_id("wizard-export").click()
    download = dl.value
    assert download.suggested_filename == "walked.toml"
    text = open(download.path(), encoding="utf-8").read()
    assert "[set]" in text and '"controller.astw.Theta" = 0.3' in text
    assert not [e for e in console.errors if "wizard" in e or "pageerror" in e], console.errors


def test_tune_for_me_shows_progress_and_a_result_while_the_run_goes_on(lab: LabServer, open_page: Any) -> None:
    sid = new_session(lab, preset=PRESET, start=True)
    page, _console = open_page(page_url(lab, sid))
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    t0 = session_info(lab, sid)["t"]
    page.get_by_test_id("tune-button").click()
    expect(page.get_by_test_id("tune-progress")).to_be_visible(timeout=TIMEOUT)
    expect(page.get_by_test_id("tune-button")).to_be_disabled(timeout=TIMEOUT)
    page.wait_for_function(
        "() => { const b = document.querySelector('[data-testid=tune-progress-bar]'); return b.value > 0 && b.value < 1; }",
        timeout=30_000,
    )
    expect(page.get_by_test_id("tune-verdict")).to_have_attribute("data-satisfactory", "true", timeout=30_000)
    expect(page.get_by_test_id("tune-message")).to_have_text("done")
    expect(page.get_by_test_id("tune-result")).to_contain_text("omega1")
    with lab.client() as client:
        job = client.get(f"/api/sessions/{sid}/tune").json()
    assert job["state"] == "done" and job["updates"] > 8
    wall = float(job["finished"]) - float(job["started"])
    assert session_info(lab, sid)["t"] - t0 > 0.5 * wall  # the live run kept going meanwhile
    page.get_by_test_id("tune-apply").click()
    page.wait_for_function(
        f"() => window.iwipLab.config['controller.astw.omega1'] === {job['result']['tuned']['controller.astw.omega1']}",
        timeout=TIMEOUT,
    )


def test_an_unmet_step_asks_to_confirm_stays_unmet_and_save_goes_to_the_data_folder(
    lab: LabServer, open_page: Any
) -> None:
    sid = new_session(lab, preset=PRESET, start=True)
    page, _console = open_page(page_url(lab, sid))
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    page.get_by_test_id("wizard-start").click()
    wait_step(page, 1)
    met(page, False)  # the preset's Theta = 0.795 is not Lemma 1's
    page.get_by_test_id("wizard-next").click()
    expect(page.get_by_test_id("wizard-confirm")).to_be_visible(timeout=TIMEOUT)
    expect(page.get_by_test_id("wizard-confirm-text")).to_contain_text("Step 1 is not met")
    page.get_by_test_id("wizard-confirm-stay").click()
    expect(page.get_by_test_id("wizard-confirm")).to_be_hidden()
    wait_step(page, 1)
    assert go_next(page, 1)
    first = page.locator("[data-testid=wizard-step-list] li[data-step='1']")
    expect(first).to_have_class("unmet")
    expect(first).to_have_attribute("data-state", "unmet")
    with lab.client() as client:
        assert client.get(f"/api/sessions/{sid}/wizard").json()["verdicts"]["1"]["met"] is False

    # Save: into the user's data folder, never the repository; a second save needs "replace"
    repo_presets = Path(__file__).resolve().parents[2] / "presets"
    page.get_by_test_id("wizard-save-name").fill("unmet-walk")
    page.get_by_test_id("wizard-save").click()
    expect(page.get_by_test_id("wizard-message")).to_contain_text("saved preset unmet-walk in", timeout=TIMEOUT)
    path = Path(page.get_by_test_id("wizard-message").inner_text().split(" in ", 1)[1].split(" (")[0])
    assert path.name == "unmet-walk.toml" and path.is_file() and repo_presets not in path.parents
    assert path.parent == Path(os.environ["IWIP_DATA_DIR"]) / "presets"  # the test run's data folder
    assert not (repo_presets / "unmet-walk.toml").exists()
    page.get_by_test_id("wizard-save").click()
    expect(page.get_by_test_id("wizard-message")).to_contain_text("overwrite", timeout=TIMEOUT)
    page.get_by_test_id("wizard-save-overwrite").check()
    page.get_by_test_id("wizard-save").click()
    expect(page.get_by_test_id("wizard-message")).to_contain_text("saved preset unmet-walk", timeout=TIMEOUT)
    path.unlink()


def run_search(page: Any, n: int) -> None:
    """Step ``n``'s "for me" button: the wizard runs the step's trials; wait until they are done."""
    page.get_by_test_id("wizard-search").click()
    page.wait_for_function(
        """(n) => { const r = document.querySelector("[data-testid=wizard-readout]");
          return !document.querySelector("#wizard").dataset.running && r.dataset.step === String(n)
            && r.dataset.trial === "1"; }""",
        arg=n,
        timeout=240_000,
    )


def tries_table(page: Any) -> list[list[str]]:
    return list(
        page.evaluate(
            """() => [...document.querySelectorAll("[data-testid=wizard-try]")]
              .map((tr) => [...tr.querySelectorAll("td")].map((td) => td.textContent))"""
        )
    )


def test_the_wizard_completes_all_8_steps_on_exp2_astw_with_the_trials_it_runs_itself(
    lab: LabServer, open_page: Any
) -> None:
    """From the paper's values at steps 1-3 (with which the live run falls), every step's tries
    run by the wizard from the step's start: steps 1-7 met, none asks to go on unmet, each try
    labelled with the values it ran with; step 8 met on its own trials."""
    sid, page, console = start_walk(lab, open_page)
    for n in range(1, 9):
        wait_step(page, n)
        if n <= 3:
            expect(page.get_by_test_id("wizard-search")).to_be_hidden()
            page.get_by_test_id("wizard-prescribed").click()
        else:
            run_search(page, n)
            rows = tries_table(page)
            assert rows, n
            key = T.step(n).unlocks[0].removeprefix(T.A)
            with lab.client() as client:
                tries = client.get(f"/api/sessions/{sid}/wizard").json()["tries"]
            assert [r[1] for r in rows] == [t["label"] for t in tries]  # the table shows each try's label
            for t in tries:  # ... which names the values it ran with
                assert f"{key} = {t['values'][T.A + key]:.4g}" in t["label"] or key not in t["label"], t
            expect(page.get_by_test_id("wizard-readout")).to_contain_text(f"Trial ({tries[-1]['label']})")
        met(page, True)  # step 8 too: km = 2 is satisfactory (tests/server/test_wizard_walk.py)
        if n < 8:
            assert not go_next(page, n), f"step {n} asked to go on unmet"
    info = session_info(lab, sid)
    assert info["state"] == "paused" and info["t"] == pytest.approx(float(info["config"]["sim.duration"]))
    with lab.client() as client:
        wizard = client.get(f"/api/sessions/{sid}/wizard").json()
    assert all(wizard["verdicts"][str(n)]["met"] for n in range(1, 8))
    assert wizard["chosen"]["4"][T.K_THETA] > wizard["chosen"]["1"][T.K_THETA]  # increased until it moved
    assert wizard["readout"]["met"], wizard["readout"]["explanation"]  # step 8 met on its own trials
    assert not [e for e in console.errors if "wizard" in e or "pageerror" in e], console.errors


# each figure's unit as the page writes it (web/js/params.js prettyUnit): ISE = int theta1^2 dt,
# IAE = int |theta1| dt, chattering the torque's total variation per second, km the paper's gain
# on sqrt(|sigma|) (an acceleration per sqrt(rad)); a share of the run ("1") is written bare
CHECK_TEXT_UNITS = {"balanced": "rad", "settling_time": "s", "ise": "rad² s", "iae": "rad s", "chattering": "N m/s"}


def test_step_8_s_criteria_and_tries_are_shown_with_their_units(lab: LabServer, open_page: Any) -> None:
    """Step 8's checks give value and limit in the criterion's unit, km its gain's, and the tries'
    columns name theirs (issue 30: the wizard's criteria table showed bare numbers)."""
    sid = new_session(lab, preset=PRESET)
    with lab.client() as client:
        for action, body in [("", None), *[("choose", {"prescribed": True}), ("next", None)] * 3]:
            method = "PUT" if not action else "POST"
            path = f"/api/sessions/{sid}/wizard" + (f"/{action}" if action else "")
            assert client.request(method, path, json=body if action else {}).status_code == 200
        for _ in range(4):
            assert client.post(f"/api/sessions/{sid}/wizard/next").status_code == 200
        ran = client.post(f"/api/sessions/{sid}/wizard/trial", json={})
        assert ran.status_code == 200 and ran.json()["current"] == 8, ran.text
    checks = ran.json()["readout"]["values"]["checks"]
    page, console = open_page(page_url(lab, sid))
    open_tool(page, "wizard")
    page.wait_for_selector("#wizard[data-ready='1']", timeout=TIMEOUT)
    wait_step(page, 8)
    rows = dict(
        page.evaluate(
            """() => [...document.querySelectorAll("[data-testid=wizard-readout] .wizard-values > div")]
              .map((row) => [row.querySelector("dt").textContent, row.querySelector("dd").textContent])"""
        )
    )
    for key, unit in CHECK_TEXT_UNITS.items():
        if key not in checks or checks[key]["value"] is None:
            continue
        text = rows[key]
        assert text.count(f" {unit} ") + text.count(f" {unit})") == 2, (key, text)  # the value's and the limit's
    assert rows["km"].endswith(" 1/s² per √rad"), rows["km"]
    head = page.evaluate(
        "() => [...document.querySelectorAll('[data-testid=wizard-tries] th')].map((th) => th.textContent)"
    )
    for column in ("km (1/s² per √rad)", "settling (s)", "ISE (rad² s)", "IAE (rad s)", "chatter (N m/s)"):
        assert column in head, head
    assert not [e for e in console.errors if "wizard" in e or "pageerror" in e], console.errors
