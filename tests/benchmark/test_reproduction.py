"""benchmark.reproduction: packaging a finished run as shipped weights, and the Reproduction page's arithmetic."""

import json
import re
import shutil

import pytest

from benchmark.reproduction import (
    ablation_rows,
    default_models,
    goals,
    iterations_to_reach,
    main,
    merge_results,
    package_run,
    render_page,
)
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


def _results(name, epe, iters=2, frames=1):
    entry = {"name": name, "metrics": {"pooled": {"all": {"epe": epe, "bad2": 10 * epe}}}}
    sgbm = {"name": "sgbm", "metrics": {"pooled": {"all": {"epe": 1.5, "bad2": 10.0}}}}
    data = {
        "frames": frames,
        "size": [4, 4],
        "seconds": 1.5,
        "summary": {"methods": [sgbm, entry]},
        "convergence": {name: {"pooled": {"epe": [epe] * iters, "epe_high": [2 * epe] * iters}}},
    }
    return {"iters": iters, "models": {name: {"label": name}}, "datasets": {"motorcycle": data}, "machine": {}}


def test_merge_results_adds_and_replaces_models():
    merged = merge_results(_results("raft_stereo_small", 2.0), _results("wavelet_raft_small", 1.0))
    data = merged["datasets"]["motorcycle"]
    assert [e["name"] for e in data["summary"]["methods"]] == ["sgbm", "raft_stereo_small", "wavelet_raft_small"]
    assert set(data["convergence"]) == {"raft_stereo_small", "wavelet_raft_small"} and data["seconds"] == 3.0
    # both models present: the goals are computed (wavelet 1.0 px vs raft 2.0 px; SGBM 1.5 px, bad-2 10 %)
    reached = {(g["goal"], g["reached"]) for g in merged["goals"]}
    assert ("Wavelet-RAFT-small better than SGBM on Motorcycle (bad-2 and EPE)", False) in reached
    assert ("Wavelet-RAFT-small at 8 iterations no worse than RAFT-Stereo-small at 32 (EPE)", True) in reached
    assert "goals" not in _results("raft_stereo_small", 2.0)
    again = merge_results(merged, _results("raft_stereo_small", 0.5))
    (raft,) = [e for e in again["datasets"]["motorcycle"]["summary"]["methods"] if e["name"] == "raft_stereo_small"]
    assert raft["metrics"]["pooled"]["all"]["epe"] == 0.5
    assert (
        merged["datasets"]["motorcycle"]["summary"]["methods"][1]["metrics"]["pooled"]["all"]["epe"] == 2.0
    )  # not mutated


@pytest.mark.parametrize(
    ("other", "message"),
    [
        ({"iters": 3}, "cannot merge results of 2 and 3 iterations"),
        ({"frames": 2}, "motorcycle: cannot merge 1 frame(s) of [4, 4] with 2 frame(s) of [4, 4]"),
    ],
)
def test_merge_results_refuses_different_measurements(other, message):
    with pytest.raises(ValueError, match=re.escape(message)):
        merge_results(_results("raft_stereo_small", 2.0), _results("wavelet_raft_small", 1.0, **other))


def test_measure_add_needs_an_existing_results_file(tmp_path, capsys):
    assert main(["measure", "--out", str(tmp_path), "--add", "--models", "wavelet_raft_small"]) == 2
    assert "does not exist; measure without --add first" in capsys.readouterr().err
    (tmp_path / "results.json").write_text("{}")
    assert main(["measure", "--out", str(tmp_path)]) == 2
    assert "pass --overwrite to replace it or --add to merge into it" in capsys.readouterr().err
    (tmp_path / "results.json").write_text(json.dumps({"iters": 32, "datasets": {"synthetic": {"frames": 200}}}))
    assert main(["measure", "--out", str(tmp_path), "--add", "--iters", "8"]) == 2  # refused before measuring
    assert "holds a measurement with iters 32; this one would have iters 8" in capsys.readouterr().err


def _page_results(epe_by_model, iters=8):
    """Results of both data sets for ``render_page``: every model's curve constant at its EPE."""
    metrics = {"epe": 1.0, "bad1": 1.0, "bad2": 1.0, "bad3": 1.0}

    def entry(name, epe):
        return {"name": name, "metrics": {"pooled": {r: {**metrics, "epe": epe} for r in ("all", "high", "low")}}}

    sgbm = {**entry("sgbm", 1.5), "params": {"num_disparities": 64}, "search_range": "default 64"}
    datasets = {}
    for key in ("synthetic", "motorcycle"):
        curves = {
            n: {"pooled": {"epe": [e] * iters, "epe_high": [2 * e] * iters, "epe_low": [e / 2] * iters}}
            for n, e in epe_by_model.items()
        }
        datasets[key] = {
            "frames": 1,
            "size": [4, 4],
            "seconds": 60.0,
            "summary": {"methods": [sgbm, *(entry(n, e) for n, e in epe_by_model.items())]},
            "convergence": curves,
        }
    results = {
        "iters": iters,
        "models": {n: {"parameters": 1e6, "weights": "trained"} for n in epe_by_model},
        "datasets": datasets,
        "machine": {"torch": "2", "threads": 1},
    }
    results["goals"] = goals(results)
    return results


def test_page_with_the_ablation_has_its_column_and_section():
    both = {"raft_stereo_small": 3.0, "wavelet_raft_small": 2.0}
    page = render_page(_page_results({**both, "wavelet_raft_small_gru": 2.5}))
    assert "| iterations | RAFT-Stereo-small EPE / high / low | Wavelet-RAFT-small EPE / high / low " in page
    assert "| Wavelet-RAFT-small w/o HPU EPE / high / low |" in page
    assert "## The `w/o HPU` ablation" in page and "was not trained" not in page
    # full 2.0 < w/o HPU 2.5 < baseline 3.0: the paper's order, at 8 iterations on both data sets
    assert "| synthetic | 8 | 3.000 / 6.000 | 2.500 / 5.000 | 2.000 / 4.000 | yes | yes |" in page
    assert "motorcycle: lower EPE at 8 and lower EPE-high at 8 of 8 iterations" in page
    worse = render_page(_page_results({**both, "wavelet_raft_small_gru": 1.0}))
    assert "| motorcycle | 8 | 3.000 / 6.000 | 1.000 / 2.000 | 2.000 / 4.000 | **no** | **no** |" in worse
    without = render_page(_page_results(both))
    assert "was not trained" in without and "w/o HPU EPE" not in without
    assert "`wavelet_raft_small_gru` (shipped weights: trained)" in page
    from_run = _page_results({**both, "wavelet_raft_small_gru": 2.5})
    from_run["models"]["wavelet_raft_small_gru"]["checkpoint"] = "runs/gru/checkpoints/step_00001200/model.safetensors"
    assert "weights trained, from the checkpoint `model.safetensors`" in render_page(from_run)


def test_measure_refuses_a_checkpoint_for_a_model_it_leaves_out(tmp_path, capsys):
    args = ["measure", "--out", str(tmp_path), "--models", "raft_stereo_small", "--gru", "gru.safetensors"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "a checkpoint is given for wavelet_raft_small_gru, but --models raft_stereo_small leaves it out" in err
    assert not (tmp_path / "results.json").exists()


def test_default_models_are_both_and_the_shipped_ablations():
    from kstereo.models import list_pretrained

    shipped = "wavelet_raft_small_gru" in list_pretrained()
    ablation = ["wavelet_raft_small_gru"] if shipped else []
    assert default_models() == ["raft_stereo_small", "wavelet_raft_small", *ablation]


def test_ablation_rows_check_the_paper_order():
    rows = ablation_rows(_page_results({"raft_stereo_small": 3.0, "wavelet_raft_small": 2.0, "g": 3.5}), "g", [8])
    assert [(r["dataset"], r["hpu_better"], r["paper_order"]) for r in rows] == [
        ("synthetic", True, False),  # the ablation is worse than the baseline: not the paper's order
        ("motorcycle", True, False),
    ]
