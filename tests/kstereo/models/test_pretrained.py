"""The shipped trained weights: labelled with their provenance, and predicting a held-out synthetic scene."""

import pytest
import torch

import kstereo
from benchmark.reproduction import synthetic_test_set
from kstereo.checkpoint import read_checkpoint_header
from kstereo.models import list_pretrained, weights_path

#: The two compared models and the paper's "w/o HPU" ablation, trained identically.
SHIPPED = ["raft_stereo_small", "wavelet_raft_small", "wavelet_raft_small_gru"]
#: EPE bound (px) on the first held-out test scene at 8 iterations: the shipped weights' measured EPE
#: (raft_stereo_small 1.611, wavelet_raft_small 1.482, wavelet_raft_small_gru 1.181) plus about 10 %.
EPE_BOUND: dict[str, float] = {
    "raft_stereo_small": 1.78,
    "wavelet_raft_small": 1.63,
    "wavelet_raft_small_gru": 1.30,
}


def test_the_small_models_and_the_ablation_ship_weights():
    assert list_pretrained() == sorted(SHIPPED)
    total = sum(weights_path(n).stat().st_size for n in SHIPPED)
    assert total <= 30 * 2**20, f"shipped weights take {total / 2**20:.1f} MiB, the budget is 30 MiB"


@pytest.mark.parametrize("name", SHIPPED)
def test_header_records_the_provenance(name):
    extra = read_checkpoint_header(weights_path(name))["extra"]
    assert extra["recipe"] == "small"
    # the first 1200 steps of the small recipe (seed 0), then any fine-tunes of them, each a stage
    stages = extra.get("stages", [extra])
    assert (stages[0]["recipe"], stages[0]["steps"], stages[0]["seed"]) == ("small", 1200, 0)
    assert extra["step"] == extra["steps"] == sum(stage["steps"] for stage in stages)
    for stage in stages:
        assert len(stage["commit"]) == 40
        assert stage["data"].startswith("synthetic: ")
    for stage in stages[1:]:
        assert stage["init"].startswith(f"{name}.safetensors sha256 "), "a fine-tune of the shipped file"
    assert {"synthetic", "motorcycle"} <= set(extra["evaluation"]), extra["evaluation"].keys()
    # packaged since the reproduction measurement added Aloe and scores at the model's default iterations
    assert set(extra["evaluation"]) <= {"synthetic", "motorcycle", "aloe"}, extra["evaluation"].keys()
    model = kstereo.create_model(name, pretrained=True)
    assert model.weights_info == f"trained, small, {extra['step']}"
    assert not model.training


@pytest.mark.parametrize("name", SHIPPED)
def test_pretrained_predicts_a_held_out_synthetic_scene(name):
    """A test-split scene (a seed stream training never draws from), drawn like the training scenes."""
    scene = synthetic_test_set(1)[0]
    model = kstereo.create_model(name, pretrained=True)
    random = kstereo.create_model(name).eval()
    with torch.inference_mode():
        epe = (model(scene.left[None], scene.right[None], iters=8).disparity[0] - scene.disparity).abs()
        noise = (random(scene.left[None], scene.right[None], iters=8).disparity[0] - scene.disparity).abs()
    learned, untrained = epe[scene.valid].mean().item(), noise[scene.valid].mean().item()
    assert learned < EPE_BOUND[name], learned
    assert learned < 0.5 * untrained, (learned, untrained)  # learned, not a lucky constant
