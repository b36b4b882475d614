"""``tools/adaptation_study.py``: the adaptation recipe chosen on the validation pair (Aloe)."""

from __future__ import annotations

import doctest
import json

import pytest


@pytest.fixture(scope="module")
def study(load_tool):
    return load_tool("adaptation_study")


def test_unknown_setting_names_the_known_ones(study):
    with pytest.raises(ValueError, match="unknown setting 'lr_9'; expected one of default, lr_1e-4"):
        study.run_setting("wavelet_raft_small", "lr_9")


def test_settings_change_only_recipe_values(study):
    from kstereo.training.adapt import ADAPT_DEFAULTS

    assert study.SETTINGS["default"] == {}
    for name, overrides in study.SETTINGS.items():
        unknown = set(overrides) - set(ADAPT_DEFAULTS)
        assert not unknown, (name, unknown)


def test_one_step_on_aloe_changes_the_model_and_writes_a_record(study, tmp_path, capsys):
    assert study.main(["run", "--out", str(tmp_path), "--settings", "lr_2e-4", "--steps", "1"]) == 0
    record = json.loads((tmp_path / "wavelet_raft_small" / "lr_2e-4.json").read_text())
    assert (record["steps"], record["overrides"]) == (1, {"lr": 2e-4})
    assert record["before"]["epe"] != record["after"]["epe"], "one adaptation step changes the prediction"
    assert study.main(["run", "--out", str(tmp_path), "--settings", "lr_2e-4", "--steps", "1"]) == 0
    assert "lr_2e-4: done" in capsys.readouterr().out  # a finished setting is skipped
    assert study.main(["table", "--out", str(tmp_path)]) == 0
    assert "| wavelet_raft_small | lr_2e-4 | 1 |" in capsys.readouterr().out


def test_cli_errors(study, tmp_path, capsys):
    assert study.main(["run", "--out", str(tmp_path), "--steps", "0"]) == 2
    assert "--steps must be at least 1, got 0" in capsys.readouterr().err
    assert study.main(["table", "--out", str(tmp_path)]) == 2
    assert f"no results under {tmp_path}" in capsys.readouterr().err


def test_doctests(study):
    result = doctest.testmod(study, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0, result
