"""User presets live in ``IWIP_DATA_DIR/presets``: listed and loaded after the paper's, able to
extend the paper's bases, never shadowing a paper's preset."""

from __future__ import annotations

from pathlib import Path

import pytest

from sim_core.config.presets import is_builtin_preset, list_presets, load_preset, presets_dir, user_presets_dir


def _write(folder: Path, name: str, text: str) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / f"{name}.toml").write_text(text, encoding="utf-8")


def test_a_user_preset_extends_a_paper_base_and_is_listed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path))
    assert user_presets_dir() == tmp_path / "presets"
    _write(
        user_presets_dir(),
        "mine",
        'title = "Mine"\nextends = "_sim-astw"\n[set]\n"controller.astw.omega1" = 77.0\n'
        '[source]\n"controller.astw.omega1" = "assumption: a test"\n',
    )
    assert "mine" in list_presets() and "sim-s2" in list_presets()
    mine = load_preset("mine")
    assert mine.overrides["controller.astw.omega1"] == 77.0
    # the base's keys come through the paper's folder
    assert mine.overrides["controller.astw.k1_0"] == 50.0
    assert mine.sources["controller.astw.k1_0"] == load_preset("sim-s2").sources["controller.astw.k1_0"]
    assert not is_builtin_preset("mine") and is_builtin_preset("sim-s2")


def test_a_paper_preset_wins_over_a_user_file_of_the_same_name(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("IWIP_DATA_DIR", str(tmp_path))
    _write(user_presets_dir(), "sim-s2", 'title = "impostor"\n')
    assert load_preset("sim-s2").title != "impostor"
    assert list_presets().count("sim-s2") == 1
    assert not (presets_dir() / "mine.toml").exists()
