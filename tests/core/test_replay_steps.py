"""A replay document's ``steps``: a whole number >= 0, written as JSON may write it (2565 or 2565.0)."""

from __future__ import annotations

import pytest

from sim_core.config.schema import ConfigError
from sim_core.engine.simulation import replay_steps


@pytest.mark.parametrize(("value", "want"), [(2565, 2565), (2565.0, 2565), (0, 0)])
def test_whole_numbers_are_steps(value: float, want: int) -> None:
    got = replay_steps({"steps": value})
    assert got == want and isinstance(got, int)


@pytest.mark.parametrize("value", [2.5, -1, True, "10", float("nan")])
def test_anything_else_names_steps(value: object) -> None:
    with pytest.raises(ConfigError) as err:
        replay_steps({"steps": value})
    assert err.value.key == "steps"
