"""tools/package_weights.py: a finished training run packaged as shipped weights, its provenance in the header."""

import hashlib
import json
import shutil

import pytest

from kstereo.checkpoint import read_checkpoint_header, save_checkpoint
from kstereo.cli import main as kstereo_main
from kstereo.models import create_model, load_model
from kstereo.training.recipes import get_recipe


@pytest.fixture(scope="module")
def package(load_tool):
    return load_tool("package_weights")


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    """A finished 2-step smoke run (the smoke recipe, synthetic scenes), and one stopped before its end."""
    root = tmp_path_factory.mktemp("runs")
    done, unfinished = root / "done", root / "unfinished"
    common = ["train", "--recipe", "smoke", "--no-progress", "--no-tensorboard", "--save-every", "1"]
    assert kstereo_main([*common, "--steps", "2", "--out", str(done)]) == 0
    shutil.copytree(done, unfinished)
    config = json.loads((unfinished / "config.json").read_text())
    config["steps"] = 3  # as if it had stopped at step 2 of 3
    (unfinished / "config.json").write_text(json.dumps(config))
    return done, unfinished


def test_package_records_the_provenance(package, smoke_run, tmp_path):
    done, _ = smoke_run
    metrics = {"all": {"epe": 3.5, "bad2": 40.0, "n": 9}}
    results = {
        "datasets": {"motorcycle": {"summary": {"methods": [{"name": "wavelet_raft", "metrics": {"pooled": metrics}}]}}}
    }
    out = tmp_path / "w.safetensors"
    assert package.package_run(done, out, results, commit="a" * 40, trained_on="this CPU") == out
    extra = read_checkpoint_header(out)["extra"]
    assert (extra["recipe"], extra["step"], extra["steps"], extra["seed"]) == ("smoke", 2, 2, 0)
    assert (extra["commit"], extra["trained_on"]) == ("a" * 40, "this CPU")
    assert extra["data"].startswith("synthetic: 10000 scenes of 48x80, seed 0"), extra["data"]
    assert extra["evaluation"] == {"motorcycle": {"all": {"epe": 3.5, "bad2": 40.0}}}  # no pixel count
    assert "evaluation_iters" not in extra, "results without iterations record none"
    results = {**results, "iters": 32, "models": {"wavelet_raft": {"iters": 8}}}
    assert (
        package.package_run(done, tmp_path / "w8.safetensors", results, commit="a" * 40) == tmp_path / "w8.safetensors"
    )
    assert read_checkpoint_header(tmp_path / "w8.safetensors")["extra"]["evaluation_iters"] == 8  # the model's own
    model = load_model(out)
    assert model.model_name == "wavelet_raft"
    assert not model.training
    with pytest.raises(FileExistsError, match="exists; pass overwrite=True"):
        package.package_run(done, out)


def test_a_fine_tune_counts_every_stage(package, smoke_run, tmp_path):
    done, _ = smoke_run
    first = package.package_run(done, tmp_path / "first.safetensors", commit="a" * 40, trained_on="CPU one")
    common = ["train", "--recipe", "smoke", "--no-progress", "--no-tensorboard", "--save-every", "1"]
    tune = tmp_path / "tune"
    assert (
        kstereo_main([*common, "--init", str(first), "--steps", "1", "--seed", "1", "--lr", "1e-5", "--out", str(tune)])
        == 0
    )
    second = package.package_run(tune, tmp_path / "second.safetensors", commit="b" * 40, trained_on="CPU two")
    extra = read_checkpoint_header(second)["extra"]
    assert (extra["step"], extra["steps"]) == (3, 3), "2 steps of the smoke run + 1 of the fine-tune"
    assert [s["steps"] for s in extra["stages"]] == [2, 1]
    assert [s["seed"] for s in extra["stages"]] == [0, 1]
    assert [s["commit"] for s in extra["stages"]] == ["a" * 40, "b" * 40]
    assert [s["trained_on"] for s in extra["stages"]] == ["CPU one", "CPU two"]
    assert extra["stages"][1]["lr"] == 1e-5
    digest = hashlib.sha256(first.read_bytes()).hexdigest()
    assert extra["stages"][1]["init"] == f"first.safetensors sha256 {digest}", "the file, not a path of the machine"
    # packaged again after its weights replaced the file it fine-tuned: the same record, not a stage twice
    shutil.copyfile(second, first)
    again_header = read_checkpoint_header(package.package_run(tune, tmp_path / "again.safetensors"))["extra"]
    assert [s["steps"] for s in again_header["stages"]] == [2, 1]
    assert again_header["stages"][1]["init"] == f"first.safetensors sha256 {digest}"
    # a fine-tune of the fine-tune extends the list
    again = tmp_path / "again"
    assert kstereo_main([*common, "--init", str(second), "--steps", "1", "--out", str(again)]) == 0
    third = read_checkpoint_header(package.package_run(again, tmp_path / "third.safetensors"))["extra"]
    assert (third["step"], [s["steps"] for s in third["stages"]]) == (4, [2, 1, 1])
    # weights without a training record (random) start no stage list
    random_init = tmp_path / "random.safetensors"
    save_checkpoint(create_model("wavelet_raft", **get_recipe("smoke").config().model_options), random_init)
    fresh = tmp_path / "fresh"
    assert kstereo_main([*common, "--init", str(random_init), "--steps", "1", "--out", str(fresh)]) == 0
    plain = read_checkpoint_header(package.package_run(fresh, tmp_path / "plain.safetensors"))["extra"]
    assert ("stages" not in plain, plain["step"]) == (True, 1)


def test_the_default_target_is_the_packages_weights_folder(package):
    assert package.WEIGHTS.parent.name == "models"
    assert package.WEIGHTS.parent.parent.name == "kstereo"
    assert (package.WEIGHTS / "raft_stereo_small.safetensors").is_file()


def test_package_refuses_an_unfinished_run(package, smoke_run, tmp_path, capsys):
    _, unfinished = smoke_run
    out = tmp_path / "w.safetensors"
    with pytest.raises(ValueError, match="the newest checkpoint is step 2 of 3; finish the run first"):
        package.package_run(unfinished, out)
    assert package.main([str(unfinished), "--out", str(out)]) == 2
    assert "finish the run first" in capsys.readouterr().err
    assert not out.exists()


def test_cli_names_a_bad_results_file(package, smoke_run, tmp_path, capsys):
    done, _ = smoke_run
    out = tmp_path / "w.safetensors"
    assert package.main([str(done), "--out", str(out), "--results", str(tmp_path / "missing.json")]) == 2
    err = capsys.readouterr().err
    assert f"error: --results {tmp_path / 'missing.json'}: expected the JSON that measure writes" in err
    assert not out.exists()
    assert package.main([str(done), "--out", str(out), "--commit", "b" * 40]) == 0
    assert "wrote " in capsys.readouterr().out
    assert read_checkpoint_header(out)["extra"]["commit"] == "b" * 40
