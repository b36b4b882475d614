"""benchmark.short_runs: the studies, the errors, the tables and one short training step."""

import json

import pytest

from benchmark import short_runs
from benchmark.short_runs import STUDIES, render_tables


def test_studies_differ_from_their_reference_in_one_thing():
    for study, variants in STUDIES.items():
        ref = variants[0]
        assert len({v.name for v in variants}) == len(variants)
        for v in variants[1:]:
            changed = [
                k
                for k in ("model", "model_options", "scene_options", "augmentation", "seed")
                if getattr(v, k) != getattr(ref, k)
            ]
            assert changed and len(changed) <= 2, (study, v.name, changed)
            assert {v.model} == {ref.model}


def test_cli_errors(tmp_path, capsys):
    assert short_runs.main(["train", "--study", "lsa", "--variants", "nope", "--out", str(tmp_path)]) == 2
    assert "study 'lsa' has no variant 'nope'; expected one of paper, cbam" in capsys.readouterr().err
    assert short_runs.main(["train", "--study", "lsa", "--steps", "0", "--out", str(tmp_path)]) == 2
    assert "--steps must be at least 1, got 0" in capsys.readouterr().err
    assert short_runs.main(["table", "--out", str(tmp_path)]) == 2
    assert "no study results under" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def test_table_from_result_files(tmp_path, capsys):
    m = {"epe": 5.0, "bad2": 50.0, "epe_high": 6.0, "epe_low": 4.9}
    record = {"description": "d", "steps": 3, "loss": 9.0, "seconds": 120.0, "motorcycle": m, "synthetic": m}
    (tmp_path / "lsa").mkdir()
    for name in ("cbam", "paper"):
        (tmp_path / "lsa" / f"{name}.json").write_text(json.dumps(record))
    assert short_runs.main(["table", "--out", str(tmp_path)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("| paper", "| cbam"))]
    assert [r.split(" | ")[0] for r in rows] == ["| paper", "| cbam"]  # the study's order, reference first
    assert render_tables({"lsa": {"paper": record}}).count("| 2.0 |") == 1  # minutes


def test_one_training_step_writes_a_checkpoint(tmp_path):
    variant = short_runs._variant("generator", "many_objects")
    checkpoint = short_runs.train_variant(variant, tmp_path / "run", steps=1)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert checkpoint.name == "step_00000001" and (checkpoint / "model.safetensors").is_file()
    assert config["steps"] == 1 and config["crop_size"] == [96, 192] and config["model"] == "raft_stereo_small"


def test_unknown_study():
    with pytest.raises(ValueError, match="unknown study 'x'; expected one of generator, lsa"):
        short_runs._variant("x", "default")
