"""tools/short_runs.py: the studies, the errors, the tables and one short training step."""

import doctest
import json

import pytest


@pytest.fixture(scope="module")
def short_runs(load_tool):
    return load_tool("short_runs")


def test_studies_differ_from_their_reference_in_one_thing(short_runs):
    for study, variants in short_runs.STUDIES.items():
        ref = variants[0]
        assert len({v.name for v in variants}) == len(variants), (study, [v.name for v in variants])
        for v in variants[1:]:
            changed = [
                k
                for k in ("model", "model_options", "scene_options", "augmentation", "seed", "data", "init")
                if getattr(v, k) != getattr(ref, k)
            ]
            assert 1 <= len(changed) <= 2, (study, v.name, changed)
            assert v.model == ref.model, (study, v.name)


def test_cli_errors(short_runs, tmp_path, capsys):
    assert short_runs.main(["train", "--study", "lsa", "--variants", "nope", "--out", str(tmp_path)]) == 2
    assert "study 'lsa' has no variant 'nope'; expected one of paper, cbam" in capsys.readouterr().err
    assert short_runs.main(["train", "--study", "lsa", "--steps", "0", "--out", str(tmp_path)]) == 2
    assert "--steps must be at least 1, got 0" in capsys.readouterr().err
    assert short_runs.main(["table", "--out", str(tmp_path)]) == 2
    assert f"no study results under {tmp_path}" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_table_from_result_files(short_runs, tmp_path, capsys):
    m = {"epe": 5.0, "bad2": 50.0, "epe_high": 6.0, "epe_low": 4.9}
    record = {"description": "d", "steps": 3, "loss": 9.0, "seconds": 120.0, "motorcycle": m, "synthetic": m}
    (tmp_path / "lsa").mkdir()
    for name in ("cbam", "paper"):
        (tmp_path / "lsa" / f"{name}.json").write_text(json.dumps(record))
    assert short_runs.main(["table", "--out", str(tmp_path)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if line.startswith(("| paper", "| cbam"))]
    assert [r.split(" | ")[0] for r in rows] == ["| paper", "| cbam"]  # the study's order, reference first
    assert short_runs.render_tables({"lsa": {"paper": record}}).count("| 2.0 |") == 1  # minutes


def test_one_training_step_writes_a_checkpoint(short_runs, tmp_path):
    variant = short_runs._variant("generator", "many_objects")
    checkpoint = short_runs.train_variant(variant, tmp_path / "run", steps=1)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert checkpoint.name == "step_00000001"
    assert (checkpoint / "model.safetensors").is_file()
    assert (config["steps"], config["crop_size"], config["model"]) == (1, [96, 192], "raft_stereo_small")


def test_fine_tuning_variant_starts_from_the_shipped_weights_on_its_data(short_runs, tmp_path):
    variant = short_runs._variant("transfer", "mix_seed1")
    checkpoint = short_runs.train_variant(variant, tmp_path / "run", steps=1)
    config = json.loads((tmp_path / "run" / "config.json").read_text())
    assert checkpoint.name == "step_00000001"
    assert config["data"] == list(variant.data), config["data"]
    assert len(config["data"]) == 2, "mix trains on the default world and on v2"
    assert config["init_weights"].endswith("wavelet_raft_small.safetensors"), config["init_weights"]
    assert (config["lr"], config["seed"]) == (2e-4, 1)


def test_transfer_table_means_and_spreads(short_runs):
    def result(aloe_bad2):
        m = {"epe": 2.0, "bad2": 20.0, "epe_high": 6.0, "epe_low": 1.9}
        return {"steps": 150, **{k: m for k, _ in short_runs.TRANSFER_SETS}, "aloe": {**m, "bad2": aloe_bad2}}

    rows = {"v1_seed0": result(10.0), "v1_seed1": result(14.0), "v1_seed2": result(12.0), "shipped": result(30.0)}
    lines = short_runs.render_tables({"transfer": rows}).splitlines()
    v1 = next(line for line in lines if line.startswith("| v1 |"))
    assert v1.split(" | ")[1:4] == ["3", "2.00 ± 0.00", "12.0 ± 4.0"], v1  # 3 runs, mean 12 and spread 4
    shipped = next(line for line in lines if line.startswith("| shipped |"))
    assert shipped.split(" | ")[1:4] == ["1", "2.00 ± 0.00", "30.0 ± 0.0"], shipped
    assert sum(line.startswith("| v1_seed") for line in lines) == 3, "every run has its own row"


def test_unknown_study(short_runs):
    with pytest.raises(ValueError, match="unknown study 'x'; expected one of generator, lsa, transfer"):
        short_runs._variant("x", "default")


def test_doctests(short_runs):
    result = doctest.testmod(short_runs, optionflags=doctest.ELLIPSIS)
    assert result.attempted > 0
    assert result.failed == 0, result
