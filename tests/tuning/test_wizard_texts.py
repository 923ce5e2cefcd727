"""The wizard's texts follow its numbers (issue 11 item 6): step 4's explanation never claims
what the metrics it quotes contradict, and step 3's limits are the ones it checks."""

from __future__ import annotations

import itertools
import re

from sim_core.config.presets import load_preset
from sim_core.tuning import steps as T


def _numbers(text: str) -> list[float]:
    return [float(x) for x in re.findall(r"-?\d+(?:\.\d+)?(?:e-?\d+)?", text)]


def test_step4_text_agrees_with_the_numbers_it_quotes() -> None:
    config = load_preset("exp2-astw").config()
    th0 = 0.1
    for lo, hi, moved in itertools.product((0.01, 0.08), (0.15, 0.3), (False, True)):
        if moved and not (lo <= th0 / 2 and hi <= 2 * th0):
            continue  # `moved` means exactly: down to half and never beyond twice
        m = {
            "theta1_0": th0,
            "moved": moved,
            "moved_at": 0.5 if moved else None,
            "min_abs_theta1_before_push": lo,
            "max_abs_theta1_before_push": hi,
        }
        ro = T.criterion_step4(config, m, ())
        assert ro.met is moved
        text = ro.explanation
        if "falls over" in text:
            assert hi > 2 * th0, text
        if "never gets below" in text:
            assert lo > th0 / 2, text
        if not moved and lo <= th0 / 2 and hi <= 2 * th0:  # within both bounds: it diverged
            assert "diverged" in text and "falls over" not in text, text


def test_step3_text_names_the_limits_it_checks() -> None:
    config = load_preset("sim-s1-case1").config({k: v / 2 for k, v in T.SMALL.items()})
    ro = T.criterion_step3(config, None, ())
    assert ro.met
    for key, limit in T.SMALL.items():
        name = key.removeprefix(T.A)
        assert f"0 < {name} = {limit / 2:.6g} <= {limit:g}" in ro.explanation
    assert _numbers(ro.explanation)  # numbers, not a fixed sentence


def test_a_step_without_a_way_forward_says_which_step_to_revisit() -> None:
    """Step 4 after a search's worth of Theta that never moved the pendulum: revisit steps 2-3;
    steps 5-7 whose first tries do not hold it up: back to step 4 (no step left unreachable)."""
    cfg = T.WizardState.for_preset("exp2-astw").config()
    still = {"theta1_0": 0.1, "moved": False, "min_abs_theta1_before_push": 0.09, "max_abs_theta1_before_push": 0.1}
    history = [T.TryRecord(4, {T.K_THETA: 0.001 * 2**k}, dict(still)) for k in range(T.STEP4_REVISIT_AFTER - 2)]
    assert "revisit" not in T.criterion_step4(cfg, still, history).explanation
    history.append(T.TryRecord(4, {T.K_THETA: 1.0}, dict(still)))
    assert "revisit steps 2-3" in T.criterion_step4(cfg, still, history).explanation
    fallen = {"diverged": False, "balanced": False, "tail_max_abs_theta1": 3.0}
    first = T.judge(5, cfg, fallen, [])
    assert not first.met and "go back to step 4" in first.explanation
