"""Issue 30's "Done when": the wizard completes all 8 steps on exp2-astw from the paper's values
(steps 1-3 prescribed) with the trials it runs itself (Search for me at steps 4-8), and at step 8
a try that is not satisfactory names the criterion, its figure and what to try."""

from __future__ import annotations

import itertools
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi.testclient import TestClient

from sim_core import Simulation
from sim_core.config.values import resolve
from sim_core.engine import layout as Lo
from sim_core.tuning import steps as T

from .test_wizard_api import session, walk_to_4, wiz

IAE_LIMIT = 0.1 * 2.0  # rad s: |theta1(0)| = 0.1 rad (exp2's initial angle) times the reference decay's 2 s
CHATTERING_LIMIT = 50.0  # N m/s: between this lab's STW (34) and SMC (159) on experiment 1


@pytest.fixture(autouse=True)
def _data(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path / "data"))


def _kept_run(view: dict[str, Any], reading: str, upto: int, **values: Any) -> np.ndarray:
    """The headless run of the walk's values kept at steps 1..``upto`` with ``values`` on top."""
    base = T.WizardState.for_preset(view["preset"], reading=reading).base
    sim = Simulation(resolve(base, *(view["chosen"][str(n)] for n in range(1, upto + 1)), values))
    sim.run()
    assert not sim.diverged
    return np.asarray(sim.log)


def _iae(log: np.ndarray) -> float:
    """IAE = integral of |theta1| dt (rad s), by the trapezoid rule."""
    return float(np.trapezoid(np.abs(log[:, Lo.L_TH1]), log[:, Lo.L_T]))


def _chattering(log: np.ndarray) -> float:
    """Total variation of the applied torque per second (N m/s)."""
    t = log[:, Lo.L_T]
    return float(np.sum(np.abs(np.diff(log[:, Lo.L_TAU]))) / (t[-1] - t[0]))


@pytest.mark.timeout(300)  # five searches of 30 s scenarios on a loaded machine
def test_the_wizard_completes_all_8_steps_on_exp2_astw_from_the_papers_values(client: TestClient) -> None:
    sid = session(client)
    reading = client.get(f"/api/sessions/{sid}").json()["reading"]
    view = walk_to_4(client, sid)
    for n in range(4, 9):
        view = wiz(client, sid, "search")
        assert view["current"] == n and view["readout"]["met"], (n, view["readout"]["explanation"])
        view = wiz(client, sid, "next")
    assert view["current"] == 8  # next stays at 8, recording its verdict
    assert all(view["verdicts"][str(n)]["met"] for n in range(1, 9)), view["verdicts"]
    tries8 = [t for t in view["tries"] if t["step"] == 8]
    kms = [t["values"][T.K_KM] for t in tries8]
    assert kms[0] == view["chosen"]["2"][T.K_KM] == 1.0  # increased from step 2's km = 1 ...
    assert all(b == pytest.approx(2 * a) for a, b in itertools.pairwise(kms))
    assert [t["readout"]["met"] for t in tries8] == [False] * (len(kms) - 1) + [True]  # ... until satisfactory
    km = view["chosen"]["8"][T.K_KM]
    assert km == kms[-1] and view["chosen"]["8"][T.K_K1_0] > km  # (20)'s k1(0) > km
    kept = _kept_run(view, reading, 8)  # the kept gains, run again headless: within the limits
    assert _iae(kept) <= IAE_LIMIT and _chattering(kept) <= CHATTERING_LIMIT
    assert np.max(np.abs(kept[kept[:, Lo.L_T] >= kept[-1, Lo.L_T] - 3.0, Lo.L_TH1])) < 0.05  # balanced at the end

    # a km that chatters: the readout names the criterion with its figure and unit, and says to lower km
    high = 2 * kms[-1]
    log = _kept_run(view, reading, 7, **{T.K_KM: high, T.K_K1_0: high + 1.0})
    assert _chattering(log) > CHATTERING_LIMIT
    text = wiz(client, sid, "trial", values={T.K_KM: high})["readout"]["explanation"]
    shown = re.search(r"chattering ([0-9.]+) N m/s > 50 N m/s", text)
    assert shown and float(shown.group(1)) == pytest.approx(_chattering(log), rel=0.01), text
    assert "Increase km" not in text and f"between {kms[0]:.4g}" in text, text
    # the km before the kept one was too little: IAE named in rad s, raise km
    log = _kept_run(view, reading, 7, **{T.K_KM: kms[0], T.K_K1_0: view["chosen"]["2"][T.K_K1_0]})
    assert _iae(log) > IAE_LIMIT
    text = wiz(client, sid, "trial", values={T.K_KM: kms[0]})["readout"]["explanation"]
    shown = re.search(r"IAE ([0-9.]+) rad s > 0.2 rad s", text)
    assert shown and float(shown.group(1)) == pytest.approx(_iae(log), rel=0.01), text
    assert "Try a km between" in text, text
    check_the_documented_figures(view, reading, tries8)


def check_the_documented_figures(view: dict[str, Any], reading: str, tries8: list[dict[str, Any]]) -> None:
    """docs/api.md's figures of this walk and of step 8's window, each computed again here."""
    doc = " ".join((Path(__file__).resolve().parents[2] / "docs" / "api.md").read_text().split())
    chosen = {k.removeprefix(T.A): v for n in range(4, 8) for k, v in view["chosen"][str(n)].items()}
    kept = ", ".join(f"{k} {chosen[k]:.4g}" for k in ("Theta", "omega1", "gamma1", "eps", "eta"))
    assert (
        f"all 8 steps are met: {kept}, then km = 1 fails on IAE alone ({tries8[0]['metrics']['iae']:.3g} rad s)" in doc
    )
    m = tries8[-1]["metrics"]
    assert (
        f"km = {kms_text(tries8[-1])} is satisfactory (IAE {m['iae']:.3g} rad s, chattering {m['chattering']:.3g} N m/s, "
        f"settling {m['settling_time']:.3g} s, recovery {m['recovery_time']:.3g} s, never saturated)" in doc
    ) and m["saturated_fraction"] == 0.0

    def run(km: float, seed: int | None = None) -> np.ndarray:
        extra = {} if seed is None else {"sim.seed": seed}
        return _kept_run(view, reading, 7, **{T.K_KM: km, T.K_K1_0: km + 1.0}, **extra)

    low = run(1.5)
    assert _iae(low) <= IAE_LIMIT and _chattering(low) <= CHATTERING_LIMIT and "(km = 1.5 is satisfactory)" in doc
    assert f"(km = 2.6: {_chattering(run(2.6)):.3g} N m/s; km = 4: {_chattering(run(4.0)):.3g} N m/s)" in doc
    high = run(8.0)
    saturated = 100 * float(np.mean(high[:, Lo.L_SAT] != 0.0))
    assert (
        f"from km = 8 on the 12 V motor saturates ({saturated:.2g} % of the run, {_chattering(high):.3g} N m/s)" in doc
    )
    for seed in range(10):  # km = 1 too little, 2 satisfactory, 3 and 4 too much, on every seed
        logs = [run(km, seed) for km in (1.0, 2.0, 3.0, 4.0)]
        assert _iae(logs[0]) > IAE_LIMIT and _chattering(logs[0]) <= CHATTERING_LIMIT, seed
        assert _iae(logs[1]) <= IAE_LIMIT and _chattering(logs[1]) <= CHATTERING_LIMIT, seed
        assert all(_chattering(log) > CHATTERING_LIMIT for log in logs[2:]), seed


def kms_text(try8: dict[str, Any]) -> str:
    """``2 (k1(0) = 3)``: a step-8 try's km and k1(0) as the docs write them."""
    return f"{try8['values'][T.K_KM]:.4g} (k1(0) = {try8['values'][T.K_K1_0]:.4g})"
