"""tools/package_weights.py: a finished training run packaged as shipped weights, its provenance in the header."""

import json
import shutil

import pytest

from kstereo.checkpoint import read_checkpoint_header
from kstereo.cli import main as kstereo_main
from kstereo.models import load_model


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
