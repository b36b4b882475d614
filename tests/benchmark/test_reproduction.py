"""benchmark.reproduction: the measurement of the shipped small models, merged across processes, and its CLI."""

import json
import re

import pytest
import torch

from benchmark import reproduction
from benchmark.reproduction import (
    LABELS,
    MODELS,
    AtIterationsMethod,
    adapt_on_pairs,
    adapted_name,
    convergence_curve,
    default_models,
    load_data_set,
    main,
    merge_results,
    pooled_metrics,
    synthetic_test_set,
)
from kstereo.types import StereoSample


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
    base = _results("raft_stereo_small", 2.0)
    base["goals"] = [{"dataset": "motorcycle", "goal": "an old verdict", "reached": True}]
    merged = merge_results(base, _results("wavelet_raft_small", 1.0))
    data = merged["datasets"]["motorcycle"]
    assert [e["name"] for e in data["summary"]["methods"]] == ["sgbm", "raft_stereo_small", "wavelet_raft_small"]
    assert set(data["convergence"]) == {"raft_stereo_small", "wavelet_raft_small"}
    assert data["seconds"] == 3.0
    assert set(merged["models"]) == {"raft_stereo_small", "wavelet_raft_small"}
    assert "goals" not in merged  # verdicts are the page's (tools/make_reproduction_page.py), not the measurement's
    assert convergence_curve(merged, "motorcycle", "wavelet_raft_small", "epe_high") == [2.0, 2.0]
    again = merge_results(merged, _results("raft_stereo_small", 0.5))
    assert pooled_metrics(again, "motorcycle", "raft_stereo_small")["all"]["epe"] == 0.5
    assert pooled_metrics(merged, "motorcycle", "raft_stereo_small")["all"]["epe"] == 2.0  # not mutated
    with pytest.raises(KeyError, match="no method 'x' on 'motorcycle'"):
        pooled_metrics(merged, "motorcycle", "x")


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
    held = {"synthetic": {"frames": 200}, "motorcycle": {"frames": 1}, "aloe": {"frames": 1}}
    (tmp_path / "results.json").write_text(json.dumps({"iters": 32, "datasets": held}))
    assert main(["measure", "--out", str(tmp_path), "--add", "--iters", "8"]) == 2  # refused before measuring
    assert "holds a measurement with iters 32; this one would have iters 8" in capsys.readouterr().err
    old = {"iters": 32, "datasets": {"synthetic": {"frames": 200}, "motorcycle": {"frames": 1}}}  # before Aloe
    (tmp_path / "results.json").write_text(json.dumps(old))
    assert main(["measure", "--out", str(tmp_path), "--add"]) == 2
    err = capsys.readouterr().err
    assert (
        "datasets ['motorcycle', 'synthetic']; this one would have datasets ['aloe', 'motorcycle', 'synthetic']" in err
    )


def test_measure_refuses_a_checkpoint_for_a_model_it_leaves_out(tmp_path, capsys):
    args = ["measure", "--out", str(tmp_path), "--models", "raft_stereo_small", "--gru", "gru.safetensors"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "a checkpoint is given for wavelet_raft_small_gru, but --models raft_stereo_small leaves it out" in err
    assert not (tmp_path / "results.json").exists()


def test_the_page_and_packaging_are_not_commands_of_the_package(capsys):
    for command in ("page", "package"):
        with pytest.raises(SystemExit) as exit_info:
            main([command, "x"])
        assert exit_info.value.code == 2
        assert f"invalid choice: '{command}'" in capsys.readouterr().err


def test_default_models_are_the_two_compared_and_the_shipped_ablation(monkeypatch):
    assert default_models() == ["raft_stereo_small", "wavelet_raft_small", "wavelet_raft_small_gru"]
    monkeypatch.setattr("kstereo.models.list_pretrained", lambda: ["raft_stereo_small", "wavelet_raft_small"])
    assert default_models() == ["raft_stereo_small", "wavelet_raft_small"]  # an ablation without weights: left out
    assert [name for name, _ in MODELS] == ["raft_stereo_small", "wavelet_raft_small"]
    assert set(LABELS) >= set(default_models())


def test_synthetic_test_set_is_drawn_like_the_recipes_training_scenes():
    from benchmark.training_data import build_training_data
    from kstereo.training.recipes import get_recipe

    train = build_training_data(get_recipe("small").config())[0][0]
    test = synthetic_test_set(2)
    assert len(test) == 2
    assert (test.height, test.width, test.seed) == (train.height, train.width, train.seed)
    assert test.settings == train.settings
    assert not bool((test[0].left == train[0].left).all())  # another seed stream: not a training scene


# ------------------------------------------------------------------ default iterations, adaptation, Aloe


def _tiny(name: str, iters: int = 2) -> torch.nn.Module:
    """A random-weight model of the registry name ``name`` with ``iters`` default iterations."""
    import kstereo

    return kstereo.create_model(name, iters=iters).eval()


@pytest.mark.parametrize("name", ["raft_stereo_small", "wavelet_raft_small"])
def test_at_iterations_scores_the_prediction_of_a_run_of_that_many_iterations(name):
    from benchmark.methods import ModelMethod

    torch.manual_seed(0)
    model = _tiny(name, iters=8)
    right = torch.rand(1, 3, 40, 72)
    sample = StereoSample.create(torch.roll(right, 3, dims=-1), right)
    method = AtIterationsMethod(model, name, "random", iters=3, curve_iters=6)
    pred = method.predict(sample, 0, return_sequence=True)
    three = ModelMethod(model, name, "random", iters=3).predict(sample, 0)
    six = ModelMethod(model, name, "random", iters=6).predict(sample, 0, return_sequence=True)
    assert torch.equal(pred.disparity, three.disparity)  # exact: the first 3 of 6 iterations are a 3-iteration run
    assert len(pred.sequence) == 6
    assert all(torch.equal(a, b) for a, b in zip(pred.sequence, six.sequence, strict=True))
    assert not torch.equal(pred.disparity, pred.sequence[-1])  # not the curves' last iteration
    assert method.predict(sample, 0).sequence == []
    info = method.describe()
    assert (info["iters"], info["curve_iters"]) == (3, 6)


def test_at_iterations_refuses_iterations_beyond_the_curves():
    with pytest.raises(ValueError, match=re.escape("m: its tables' iterations (8) must lie within the curves' 1..4")):
        AtIterationsMethod(_tiny("raft_stereo_small"), "m", "random", iters=8, curve_iters=4)


def test_adapted_predictions_are_the_same_without_ground_truth():
    import kstereo

    torch.manual_seed(0)
    model = kstereo.create_model("raft_stereo", hidden_dims=(16,) * 3, context_dims=(16,) * 3, iters=2).eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    right = torch.rand(3, 48, 96)
    left = torch.roll(right, 4, dims=-1)
    labelled = StereoSample.create(left, right, torch.full((1, 48, 96), 4.0))
    bare = StereoSample.create(left, right)
    assert bool(labelled.valid.any()) and not bool(bare.valid.any())
    with_gt = adapt_on_pairs(model, [labelled], 2)
    without_gt = adapt_on_pairs(model, [bare], 2)
    assert with_gt.weights_info == "random; adapted 2 self-supervised on the test pairs"
    assert with_gt.adaptation["proxy"] is True  # the SGBM proxy, as kstereo bench --adapt
    with torch.inference_mode():
        a = with_gt(left[None], right[None]).disparity
        b = without_gt(left[None], right[None]).disparity
        c = model(left[None], right[None]).disparity
    assert torch.equal(a, b)
    assert not torch.equal(a, c)  # it did adapt
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())  # the caller's model is untouched


def test_aloe_is_measured_at_a_third_with_sgbm_covering_its_disparities():
    dataset, protocol = load_data_set("aloe")
    sample = dataset[0]
    assert tuple(sample.left.shape) == (3, 370, 427)
    largest = float(sample.disparity[sample.valid].max())
    assert 65 < largest <= protocol.search_max, (largest, protocol.search_max)
    assert protocol.search_max % 16 == 0
    with pytest.raises(ValueError, match="unknown data set 'kitti': expected one of synthetic, motorcycle, aloe"):
        load_data_set("kitti")


def _stand_in_sets(monkeypatch):
    """Tiny data sets for ``measure``: 2 synthetic scenes and two small labelled pairs under the real protocols."""
    from benchmark.protocols import generic, get_protocol
    from data_loaders.synthetic import SyntheticStereoDataset

    def pair(seed):
        return SyntheticStereoDataset(1, 64, 128, seed=seed, split="test", max_disparity=16)

    sets = {
        "synthetic": (SyntheticStereoDataset(2, 64, 128, seed=1, split="test", max_disparity=16), None),
        "motorcycle": (pair(2), get_protocol("motorcycle")),
        "aloe": (pair(3), load_data_set("aloe")[1]),
    }
    sets["synthetic"] = (sets["synthetic"][0], generic("synthetic", "test").with_regions("high", "low"))
    calls = []

    def fake(key, num_scenes=200):
        calls.append((key, num_scenes))
        return sets[key]

    monkeypatch.setattr(reproduction, "load_data_set", fake)
    monkeypatch.setattr(reproduction, "_load", lambda name, checkpoint: _tiny(name, iters=2))
    return calls


def _page_tool():
    """``tools/make_reproduction_page.py`` as a module (as ``tests/tools``' ``load_tool`` loads it)."""
    import importlib.util
    import sys
    from pathlib import Path

    key = "tools_make_reproduction_page"
    if key not in sys.modules:
        path = Path(__file__).resolve().parents[2] / "tools" / "make_reproduction_page.py"
        spec = importlib.util.spec_from_file_location(key, path)
        assert spec is not None and spec.loader is not None, path
        module = importlib.util.module_from_spec(spec)
        sys.modules[key] = module
        spec.loader.exec_module(module)
    return sys.modules[key]


def test_measure_writes_the_plain_and_adapted_methods(tmp_path, monkeypatch):
    calls = _stand_in_sets(monkeypatch)
    args = ["measure", "--out", str(tmp_path), "--scenes", "2", "--iters", "4", "--adapt", "2"]
    assert main([*args, "--models", "raft_stereo_small", "wavelet_raft_small"]) == 0
    assert calls == [("synthetic", 2), ("motorcycle", 2), ("aloe", 2)]
    results = json.loads((tmp_path / "results.json").read_text())
    assert results["iters"] == 4
    assert {n: info["iters"] for n, info in results["models"].items()} == {
        "raft_stereo_small": 2,
        "wavelet_raft_small": 2,
    }
    for key in ("synthetic", "motorcycle", "aloe"):
        data = results["datasets"][key]
        names = [e["name"] for e in data["summary"]["methods"]]
        adapted = [adapted_name(n) for n in ("raft_stereo_small", "wavelet_raft_small")]
        plain = ["sgbm", "raft_stereo_small", "wavelet_raft_small"]
        assert names == (plain if key == "synthetic" else plain + adapted), (key, names)
        assert sorted(data["adapted"]) == ([] if key == "synthetic" else sorted(adapted))
        assert data["role"] == {"synthetic": "test split", "motorcycle": "evaluation", "aloe": "validation"}[key]
        for entry in data["summary"]["methods"][1:]:
            assert (entry["iters"], entry["curve_iters"]) == (2, 4), entry["name"]
            curve = convergence_curve(results, key, entry["name"])
            assert len(curve) == 4
            # the table's figure is iteration 2's, the curve's second point, not its last
            assert pooled_metrics(results, key, entry["name"])["all"]["epe"] == pytest.approx(curve[1], rel=1e-5)
    info = results["datasets"]["motorcycle"]["adapted"]["wavelet_raft_small+adapted"]
    assert info["model"] == "wavelet_raft_small"
    assert info["label"] == "Wavelet-RAFT-small, adapted 2 steps on the test pair"
    assert info["steps"] == 2 and info["seconds"] > 0
    assert info["weights"].endswith("; adapted 2 self-supervised on the test pairs")
    assert info["adaptation"]["train_iters"] == 2  # at the model's default iterations
    plain_epe = pooled_metrics(results, "motorcycle", "wavelet_raft_small")["all"]["epe"]
    assert pooled_metrics(results, "motorcycle", "wavelet_raft_small+adapted")["all"]["epe"] != plain_epe
    assert sorted(p.name for p in tmp_path.glob("*.png")) == [
        "convergence_aloe.png",
        "convergence_motorcycle.png",
        "convergence_synthetic.png",
    ]
    page = _page_tool()  # the page renders from what measure wrote
    text = page.render_page(page.read_results(tmp_path / "results.json"))
    assert "| Wavelet-RAFT-small, adapted 2 steps on the test pair | 2 |" in text


def test_measure_chooses_its_data_sets_and_refuses_what_it_cannot_measure(tmp_path, monkeypatch, capsys):
    calls = _stand_in_sets(monkeypatch)
    out = tmp_path / "aloe-only"
    assert (
        main(["measure", "--out", str(out), "--iters", "4", "--datasets", "aloe", "--models", "raft_stereo_small"]) == 0
    )
    assert calls == [("aloe", 200)]
    results = json.loads((out / "results.json").read_text())
    assert list(results["datasets"]) == ["aloe"]
    assert results["datasets"]["aloe"]["adapted"] == {}  # no --adapt: no adapted methods
    assert main(["measure", "--out", str(tmp_path / "a"), "--datasets", "synthetic", "--adapt"]) == 2
    assert (
        "--adapt adapts on the real pairs (motorcycle, aloe); --datasets synthetic has none" in capsys.readouterr().err
    )
    assert main(["measure", "--out", str(tmp_path / "b"), "--adapt", "0"]) == 2
    assert "--adapt: expected at least 1 step, got 0" in capsys.readouterr().err
    assert main(["measure", "--out", str(tmp_path / "c"), "--iters", "1", "--models", "raft_stereo_small"]) == 2
    assert "raft_stereo_small runs 2 iterations by default: the curves must reach them, pass --iters 2" in (
        capsys.readouterr().err
    )
    assert not (tmp_path / "c" / "results.json").exists()
    assert main(["measure", "--out", str(out), "--add", "--iters", "4", "--models", "raft_stereo_small"]) == 2
    err = capsys.readouterr().err
    assert "holds a measurement with" in err and "['aloe']" in err, err  # all three asked, one held: refused
    assert calls == [("aloe", 200)]  # refused before measuring


def test_merge_replaces_the_adapted_copies_of_a_remeasured_model():
    base = _results("wavelet_raft_small", 2.0)
    data = base["datasets"]["motorcycle"]
    old = {"name": "wavelet_raft_small+adapted", "metrics": {"pooled": {"all": {"epe": 1.0}}}}
    data["summary"]["methods"].append(old)
    data["convergence"]["wavelet_raft_small+adapted"] = {}
    data["adapted"] = {"wavelet_raft_small+adapted": {"model": "wavelet_raft_small", "steps": 100}}
    merged = merge_results(base, _results("wavelet_raft_small", 3.0))  # re-measured without --adapt
    names = [e["name"] for e in merged["datasets"]["motorcycle"]["summary"]["methods"]]
    assert names == ["sgbm", "wavelet_raft_small"]
    assert merged["datasets"]["motorcycle"]["adapted"] == {}
    assert "wavelet_raft_small+adapted" not in merged["datasets"]["motorcycle"]["convergence"]
    other = merge_results(base, _results("raft_stereo_small", 3.0))  # another model: the adapted copy stays
    assert "wavelet_raft_small+adapted" in other["datasets"]["motorcycle"]["adapted"]
    assert pooled_metrics(other, "motorcycle", "wavelet_raft_small+adapted")["all"]["epe"] == 1.0
