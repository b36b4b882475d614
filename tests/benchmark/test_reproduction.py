"""benchmark.reproduction: packaging a finished run as shipped weights, and the Reproduction page's arithmetic."""

import json
import shutil

import pytest

from benchmark.reproduction import iterations_to_reach, main, package_run
from kstereo.checkpoint import read_checkpoint_header
from kstereo.cli import main as kstereo_main
from kstereo.models import load_model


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


def test_package_records_the_provenance(smoke_run, tmp_path):
    done, _ = smoke_run
    results = {
        "datasets": {
            "motorcycle": {
                "summary": {
                    "methods": [
                        {"name": "wavelet_raft", "metrics": {"pooled": {"all": {"epe": 3.5, "bad2": 40.0, "n": 9}}}}
                    ]
                }
            }
        }
    }
    out = tmp_path / "w.safetensors"
    assert package_run(done, out, results, commit="a" * 40, trained_on="this CPU") == out
    extra = read_checkpoint_header(out)["extra"]
    assert (extra["recipe"], extra["step"], extra["steps"], extra["seed"]) == ("smoke", 2, 2, 0)
    assert extra["commit"] == "a" * 40 and extra["trained_on"] == "this CPU"
    assert extra["data"].startswith("synthetic: 10000 scenes of 48x80, seed 0")
    assert extra["evaluation"] == {"motorcycle": {"all": {"epe": 3.5, "bad2": 40.0}}}  # no pixel count
    model = load_model(out)
    assert model.model_name == "wavelet_raft" and not model.training
    with pytest.raises(FileExistsError, match="exists; pass overwrite=True"):
        package_run(done, out)


def test_package_refuses_an_unfinished_run(smoke_run, tmp_path, capsys):
    _, unfinished = smoke_run
    out = tmp_path / "w.safetensors"
    with pytest.raises(ValueError, match="the newest checkpoint is step 2 of 3; finish the run first"):
        package_run(unfinished, out)
    assert main(["package", str(unfinished), "--out", str(out)]) == 2
    assert "finish the run first" in capsys.readouterr().err and not out.exists()


def test_iterations_to_reach():
    assert iterations_to_reach([5.0, 3.0, 2.0, 2.0], 2.0) == 3
    assert iterations_to_reach([5.0, 3.0], 2.9) is None
    assert iterations_to_reach([1.0], 1.0) == 1
