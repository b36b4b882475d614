"""Both models can learn: a short overfit on one synthetic pair with exact disparity halves the EPE."""

import pytest
import torch

import kstereo
from data_loaders.synthetic import make_scene
from kstereo.losses import sequence_loss
from kstereo.training import freeze_batch_norm


def _epe(model, sample, iters):
    model.eval()
    with torch.no_grad():
        out = model(sample.left[None], sample.right[None], iters=iters)
    model.train()
    freeze_batch_norm(model)
    return (out.disparity - sample.disparity[None]).abs()[sample.valid[None]].mean().item()


@pytest.mark.parametrize("name", ["raft_stereo", "wavelet_raft"])
def test_short_overfit_halves_the_epe(name):
    torch.manual_seed(0)
    sample = make_scene(32, 64, max_disparity=12, seed=3)
    model = kstereo.create_model(name).train()
    freeze_batch_norm(model)  # the paper's recipe: batch norm frozen, so eval == train behaviour
    optimizer = torch.optim.AdamW(model.parameters(), lr=5e-4)
    before = _epe(model, sample, iters=4)
    # 80 steps: at 60 the halving depended on the thread count (chaotic trajectories); measured over
    # seeds 0-3 and 1 or 2 threads, after 80 steps the EPE is 0.15-0.35 of the start.
    for _ in range(80):
        out = model(sample.left[None], sample.right[None], iters=4)
        loss = sequence_loss(out.sequence, sample.disparity[None], sample.valid[None])
        optimizer.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        optimizer.step()
    after = _epe(model, sample, iters=4)
    assert after < 0.5 * before, (before, after)
