"""Self-supervised adaptation: unlabeled pairs with proxies, the engine's objective, test-time and online adaptation."""

from __future__ import annotations

import dataclasses
import random
from pathlib import Path

import numpy as np
import pytest
import torch

import kstereo
from kstereo.losses import self_supervised_loss
from kstereo.training import TrainConfig, Trainer, freeze_batch_norm
from kstereo.training.adapt import (
    OnlineAdaptation,
    SelfSupervisedObjective,
    UnlabeledPairs,
    adapt_config,
    adapt_model,
    adapt_online,
    adapted_label,
)
from kstereo.types import StereoSample

TINY = {"hidden_dims": (16, 16, 16), "context_dims": (16, 16, 16), "feature_dim": 32, "iters": 2}


def _model() -> torch.nn.Module:
    torch.manual_seed(0)
    model = kstereo.create_model("raft_stereo", **TINY)
    model.weights_info = "trained, smoke, 4"
    return model.eval()


def _shifted(seed: int, shift: int = 3, size: tuple[int, int] = (32, 64)) -> StereoSample:
    right = torch.rand(3, *size, generator=torch.Generator().manual_seed(seed))
    left = torch.roll(right, shift, dims=-1)
    return StereoSample.create(left, right, torch.full((1, *size), float(shift)))


def _shift_matcher(shift: float):
    return lambda left, right: torch.full_like(left[:, :1], shift)


class TestUnlabeledPairs:
    def test_ground_truth_is_dropped(self):
        sample = _shifted(0)
        sample = sample._replace(extras={"disparity_right": sample.disparity.clone()})
        out = UnlabeledPairs([sample])[0]
        assert not out.valid.any()
        assert not out.disparity.any()
        assert out.extras == {}
        assert torch.equal(out.left, sample.left)
        assert torch.equal(out.right, sample.right)

    def test_proxy_hand_computed(self):
        # a matcher that answers 3 px everywhere: the left check fails only where x - 3 leaves the image
        pairs = UnlabeledPairs([_shifted(0)], _shift_matcher(3.0), threshold=1.0)
        s = pairs[0]
        ok, d = s.extras["proxy_valid"], s.extras["proxy"]
        assert ok.dtype == torch.bool
        assert ok.shape == (1, 32, 64)
        assert not ok[..., :3].any()
        assert ok[..., 3:].all()
        assert torch.equal(d, torch.where(ok, torch.tensor(3.0), torch.tensor(0.0)))
        assert pairs.confident_fraction(0) == pytest.approx(61 / 64)

    def test_proxy_is_computed_once_per_pair(self):
        calls = []

        def matcher(left, right):
            calls.append(1)
            return torch.full_like(left[:, :1], 2.0)

        pairs = UnlabeledPairs([_shifted(0)], matcher)
        pairs[0], pairs[0]
        assert len(calls) == 2  # the left view and the mirrored pair, once

    def test_empty(self):
        with pytest.raises(ValueError, match="expected at least one stereo pair, got an empty dataset"):
            UnlabeledPairs([])


class TestObjective:
    def test_matches_the_loss_with_the_batch_proxy(self):
        pairs = UnlabeledPairs([_shifted(1)], _shift_matcher(3.0))
        batch = kstereo.types.collate_samples([pairs[0]])
        seq = [torch.full((1, 1, 32, 64), v) for v in (2.0, 2.5, 3.5)]
        objective = SelfSupervisedObjective(gamma=0.8, smoothness_weight=0.1)
        expected, _ = self_supervised_loss(
            seq,
            batch.left,
            batch.right,
            batch.extras["proxy"],
            batch.extras["proxy_valid"],
            gamma=0.8,
            smoothness_weight=0.1,
        )
        assert torch.equal(objective(seq, batch), expected)

    def test_errors(self):
        with pytest.raises(ValueError, match="unknown option.s. lr; expected some of smoothness_weight"):
            SelfSupervisedObjective(lr=1.0)
        with pytest.raises(ValueError, match="expected a finite proxy_weight >= 0, got -1"):
            SelfSupervisedObjective(proxy_weight=-1)

    def test_config_fields(self):
        with pytest.raises(ValueError, match=r"TrainConfig.objective: expected one of \('supervised', 'self_sup"):
            TrainConfig(objective="unsupervised")
        with pytest.raises(ValueError, match="objective_options: expected a dict of options .empty for the supervised"):
            TrainConfig(objective_options={"proxy_weight": 1.0})
        cfg = adapt_config(_model(), steps=3)
        assert TrainConfig.from_dict(cfg.to_dict()) == cfg
        assert cfg.lr == 2e-4  # chosen on the validation pair (tools/adaptation_study.py)
        assert cfg.train_iters == 2
        assert cfg.recipe == "self_supervised"


class TestAdaptModel:
    def test_adapts_a_copy_and_leaves_the_caller_and_the_rng(self):
        model = _model()
        before = {k: v.clone() for k, v in model.state_dict().items()}
        random.seed(5)
        np.random.seed(5)
        torch.manual_seed(5)
        expected_draw = (random.random(), np.random.rand(), torch.rand(1))
        random.seed(5)
        np.random.seed(5)
        torch.manual_seed(5)
        adapted = adapt_model(model, [_shifted(0)], 2, proxy_fn=_shift_matcher(3.0), crop_size=(32, 64), lr=1e-3)
        assert (random.random(), np.random.rand(), torch.rand(1)) == expected_draw
        assert adapted is not model
        assert not model.training
        assert not adapted.training
        assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())
        state = adapted.state_dict()
        changed = [k for k, v in state.items() if v.is_floating_point() and not torch.equal(v, before[k])]
        assert changed  # the copy was trained
        assert adapted.weights_info == "trained, smoke, 4; adapted 2 self-supervised on the given pairs"
        assert adapted.adaptation["steps"] == 2
        assert adapted.adaptation["proxy"] is True

    def test_ground_truth_never_reaches_it(self):
        # the same views with and without ground truth (and a wrong one): bit-identical adapted models
        with_gt = [_shifted(0), _shifted(1)]
        wrong_gt = [s._replace(disparity=s.disparity * 7) for s in with_gt]
        without = [StereoSample.create(s.left, s.right) for s in with_gt]
        kwargs = {"proxy_fn": _shift_matcher(3.0), "crop_size": (32, 48), "lr": 1e-3}
        results = [adapt_model(_model(), pairs, 2, **kwargs) for pairs in (with_gt, wrong_gt, without)]
        left, right = with_gt[0].left[None], with_gt[0].right[None]
        with torch.inference_mode():
            preds = [m(left, right).disparity for m in results]
        assert torch.equal(preds[0], preds[1])
        assert torch.equal(preds[0], preds[2])

    def test_lowers_the_self_supervised_loss(self):
        # a few steps at a high rate on one pair: the photometric + proxy loss goes down
        pair = _shifted(2)
        model = _model()
        kwargs = {"proxy_fn": _shift_matcher(3.0), "crop_size": (32, 64), "lr": 2e-3}
        objective = SelfSupervisedObjective()
        batch = kstereo.types.collate_samples([UnlabeledPairs([pair], _shift_matcher(3.0))[0]])

        def loss_of(m: torch.nn.Module) -> float:
            m.train()
            with torch.no_grad():
                return float(objective(m(batch.left, batch.right, iters=2).sequence, batch))

        before = loss_of(_model())
        after = loss_of(adapt_model(model, [pair], 8, **kwargs))
        assert after < 0.9 * before

    def test_crop_limited_to_the_images_and_errors(self):
        adapted = adapt_model(_model(), [_shifted(0, size=(32, 48))], 1, crop_size=(224, 448))
        assert tuple(adapted.adaptation["crop_size"]) == (32, 48)
        with pytest.raises(ValueError, match="adapt_model: expected at least 1 step, got 0"):
            adapt_model(_model(), [_shifted(0)], 0)
        with pytest.raises(ValueError, match="TrainConfig.lr: expected a positive number"):
            adapt_model(_model(), [_shifted(0)], 1, lr=-1.0)

    def test_label(self):
        assert (
            adapted_label("trained, small, 1200", 300, "the test pairs")
            == "trained, small, 1200; adapted 300 self-supervised on the test pairs"
        )


def test_engine_resumes_an_adaptation_exactly(tmp_path: Path):
    pairs = UnlabeledPairs([_shifted(0), _shifted(1)], _shift_matcher(3.0))
    from kstereo.training.adapt import _RandomPairCrop

    model = _model()
    cfg = adapt_config(model, steps=3, crop_size=(32, 48), lr=1e-3, save_every=1, keep_last=5)
    common = {"datasets": [pairs], "transforms": _RandomPairCrop((32, 48)), "progress": False, "memory_check": False}
    full = Trainer(cfg, tmp_path / "full", model=_model(), **common)
    full.fit()
    part = Trainer(dataclasses.replace(cfg), tmp_path / "part", model=_model(), **common)
    part.fit()
    import shutil

    shutil.rmtree(tmp_path / "part/checkpoints/step_00000003")  # as if stopped after step 2
    resumed = Trainer(None, tmp_path / "part", resume=True, **common)
    resumed.fit()
    assert resumed.step == 3
    a, b = full.base_model.state_dict(), resumed.base_model.state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)


class TestOnline:
    def test_predict_then_step(self):
        model = _model()
        before = {k: v.clone() for k, v in model.state_dict().items()}
        frames = [_shifted(0), _shifted(1), _shifted(2)]
        preds = list(adapt_online(model, frames, proxy_fn=_shift_matcher(3.0), lr=1e-3))
        assert len(preds) == 3
        assert all(p.shape == (1, 1, 32, 64) and not p.requires_grad for p in preds)
        # frame 0 is predicted before any step: the model's own (frozen-BN training-mode) prediction
        model.train()
        freeze_batch_norm(model)
        with torch.no_grad():
            first = model(frames[0].left[None], frames[0].right[None], iters=2).sequence[-1]
        model.eval()
        # the same weights and math; with autograd on, some kernels sum in another order: float32 rounding of
        # disparities of a few pixels through a few hundred operations
        torch.testing.assert_close(preds[0], first, rtol=0, atol=1e-5)
        assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())  # the caller's is untouched
        # later frames use the adapted weights: the same frame predicted again differs
        again = list(adapt_online(model, [frames[0], frames[0]], proxy_fn=_shift_matcher(3.0), lr=1e-3))
        assert not torch.equal(again[0], again[1])

    def test_the_module_form_is_the_same_stream_and_runs_under_inference_mode(self):
        model = _model()
        before = {k: v.clone() for k, v in model.state_dict().items()}
        frames = [_shifted(0), _shifted(1), _shifted(2)]
        expected = list(adapt_online(model, frames, proxy_fn=_shift_matcher(3.0), lr=1e-3))
        adapter = OnlineAdaptation(model, _shift_matcher(3.0), lr=1e-3)
        with torch.inference_mode():  # as the benchmark harness calls a model
            got = [adapter(f.left[None], f.right[None]) for f in frames]
        assert adapter.steps == 3
        for g, e in zip(got, expected, strict=True):
            assert torch.equal(g.disparity, e)
            assert g.sequence == []
            assert not g.disparity.requires_grad
        assert all(torch.equal(v, model.state_dict()[k]) for k, v in before.items())  # the caller's is untouched
        assert adapter.config == model.config
        assert adapter.model_name == model.model_name
