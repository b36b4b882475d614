r"""Self-supervised adaptation: the training engine on unlabeled pairs, and test-time adaptation.

Adaptation is a recipe of the training engine ([`Trainer`][kstereo.training.engine.Trainer]) with
``TrainConfig.objective = "self_supervised"``: the loss is
[`self_supervised_loss`][kstereo.losses.self_supervised.self_supervised_loss] over every iteration
(photometric SSIM + L1 reconstruction of the left view from the right one warped by the prediction,
edge-aware smoothness, and L1 to a classical matcher's confident disparities), weighted
$\gamma^{n-1-i}$ as the supervised sequence loss. Checkpoints, signals and resume are the engine's.

- [`UnlabeledPairs`][kstereo.training.adapt.UnlabeledPairs] turns any dataset of
  [`StereoSample`][kstereo.types.StereoSample] into pairs **without ground truth** (only the two
  views and the meta are kept) and adds the proxy labels: a matcher's left and right-view
  disparities, computed once per pair at full resolution, kept where they pass the left-right check
  ([`proxy_confidence_mask`][kstereo.losses.proxy.proxy_confidence_mask]).
- [`adapt_model`][kstereo.training.adapt.adapt_model] adapts a **copy** of a model on pairs (test-time
  adaptation: the evaluated pairs themselves) and returns it; the caller's model is left as it was.
- [`adapt_online`][kstereo.training.adapt.adapt_online] is MADNet's protocol for a stream: each frame
  is predicted, then the copy takes one adaptation step on that frame; `OnlineAdaptation` is the same
  as a model to call frame by frame (``kstereo bench --adapt-online``).

The matcher is passed in (``proxy_fn``): kstereo imports no benchmark, and the command line hands it
OpenCV's SGBM of ``benchmark.baselines``. Without one, the proxy term is left out.

The recipe (`ADAPT_DEFAULTS`), checked on held-out synthetic pairs and its learning rate chosen on the real
validation pair, Aloe (see the adaptation page of the documentation), never on a benchmark's evaluation
images: AdamW at a constant ``lr`` 2e-4 (a one-cycle schedule
with no warm-up and no decay), batch 1, random crops of 224x448 (the whole image when smaller), the
model's own update iterations, gradient clipping at 1, frozen batch norm; loss weights of
[`SelfSupervisedLoss`][kstereo.losses.self_supervised.SelfSupervisedLoss]'s defaults.
"""

from __future__ import annotations

import copy
import dataclasses
import random
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn

from kstereo.losses.proxy import proxy_confidence_mask
from kstereo.losses.self_supervised import self_supervised_loss
from kstereo.losses.warp import right_disparity
from kstereo.training.config import TrainConfig
from kstereo.training.step import freeze_batch_norm
from kstereo.types import StereoOutput, StereoSample, collate_samples

__all__ = [
    "ADAPT_DEFAULTS",
    "LOSS_OPTIONS",
    "OnlineAdaptation",
    "ProxyFn",
    "SelfSupervisedObjective",
    "UnlabeledPairs",
    "adapt_config",
    "adapt_model",
    "adapt_online",
    "adapted_label",
]

#: A matcher ``(left, right) -> (B, 1, H, W)`` left-view disparity; pixels it leaves without a match are
#: ``nan`` or ``<= 0`` (OpenCV's SGBM with ``fill="none"``).
ProxyFn = Callable[[Tensor, Tensor], Tensor]

#: The loss options `SelfSupervisedObjective` takes (``TrainConfig.objective_options`` keys).
LOSS_OPTIONS = (
    "smoothness_weight",
    "proxy_weight",
    "ssim_weight",
    "window_size",
    "auto_mask",
    "proxy_kind",
    "smooth_l1_beta",
)

#: The adaptation recipe (see the module notes); `adapt_config` and `adapt_model` take overrides.
ADAPT_DEFAULTS: Mapping[str, Any] = {
    "steps": 100,
    "lr": 2e-4,
    "crop_size": (224, 448),
    "batch_size": 1,
    "weight_decay": 1e-5,
    "clip": 1.0,
    "proxy_threshold": 1.0,
    "smoothness_weight": 1e-3,
    "proxy_weight": 1.0,
    "ssim_weight": 0.85,
    "auto_mask": False,
}


class SelfSupervisedObjective:
    """The engine's loss for ``objective="self_supervised"``: the self-supervised sequence loss of a batch.

    The proxy labels come from the batch's ``extras["proxy"]`` and ``extras["proxy_valid"]`` (as
    [`UnlabeledPairs`][kstereo.training.adapt.UnlabeledPairs] puts them there); without them the proxy
    term is left out. Ground truth (``batch.disparity``) is never read.

    Args:
        gamma: the sequence decay (the config's ``gamma``).
        **options: `LOSS_OPTIONS` of
            [`self_supervised_loss`][kstereo.losses.self_supervised.self_supervised_loss].

    Raises:
        ValueError: for an option that is not one of `LOSS_OPTIONS`, or out of range.

    Examples:
        >>> objective = SelfSupervisedObjective(gamma=0.9, smoothness_weight=0.0)
        >>> image = torch.rand(1, 3, 8, 16)
        >>> objective([torch.zeros(1, 1, 8, 16)], StereoSample.create(image, image))
        tensor(0.)
    """

    def __init__(self, gamma: float = 0.9, **options: Any) -> None:
        unknown = sorted(set(options) - set(LOSS_OPTIONS))
        if unknown:
            raise ValueError(
                f"SelfSupervisedObjective: unknown option(s) {', '.join(unknown)}; expected some of "
                f"{', '.join(LOSS_OPTIONS)}"
            )
        self.gamma = gamma
        self.options = dict(options)
        image = torch.zeros(1, 3, 2, 2)
        self_supervised_loss([image[:, :1]], image, image, gamma=gamma, **self.options)  # checks the options

    def __call__(self, sequence: Sequence[Tensor], batch: StereoSample) -> Tensor:
        """The loss of the predictions ``sequence`` on ``batch``'s views (and proxy, where present)."""
        proxy = batch.extras.get("proxy")
        proxy_valid = batch.extras.get("proxy_valid") if proxy is not None else None
        total, _ = self_supervised_loss(
            sequence, batch.left, batch.right, proxy, proxy_valid, gamma=self.gamma, **self.options
        )
        return total


@torch.no_grad()
def _proxy_labels(proxy_fn: ProxyFn, left: Tensor, right: Tensor, threshold: float) -> tuple[Tensor, Tensor]:
    """A matcher's left-view disparity (0 where not confident) and its confident pixels, batched."""
    if left.shape[1] == 1:
        left, right = left.expand(-1, 3, -1, -1), right.expand(-1, 3, -1, -1)
    d_left = proxy_fn(left, right).float()
    d_right = right_disparity(proxy_fn, left, right).float()
    confident = proxy_confidence_mask(d_left, d_right, threshold)
    return torch.where(confident, d_left, torch.zeros_like(d_left)), confident


def _strip(sample: StereoSample) -> StereoSample:
    """The two views and the meta of ``sample``; its ground truth, masks and extras are dropped."""
    return StereoSample.create(sample.left, sample.right, meta=dict(sample.meta))


class UnlabeledPairs(torch.utils.data.Dataset[StereoSample]):
    """Pairs without ground truth, with a matcher's confident disparities as proxy labels.

    Each sample of ``pairs`` is reduced to its two views and meta (whatever ground truth it held is
    dropped before anything else sees it). With a ``proxy_fn``, the pair's proxy is computed once, at
    full resolution, and cached: ``extras["proxy"]`` the left-view disparity (0 where not confident),
    ``extras["proxy_valid"]`` the pixels that pass
    [`proxy_confidence_mask`][kstereo.losses.proxy.proxy_confidence_mask] against the matcher's
    right-view disparity ([`right_disparity`][kstereo.losses.warp.right_disparity]: the mirrored pair).

    Args:
        pairs: a map-style dataset (or list) of [`StereoSample`][kstereo.types.StereoSample].
        proxy_fn: the matcher, or ``None`` for no proxy.
        threshold: the left-right tolerance of the proxy in pixels.

    Raises:
        ValueError: for an empty ``pairs``.

    Examples:
        >>> right = torch.rand(3, 8, 24)
        >>> left = torch.roll(right, 2, dims=-1)
        >>> pairs = UnlabeledPairs([StereoSample.create(left, right, torch.ones(1, 8, 24))],
        ...                        proxy_fn=lambda l, r: torch.full_like(l[:, :1], 2.0))
        >>> s = pairs[0]
        >>> bool(s.valid.any()), s.extras["proxy_valid"][0, 0].tolist()[:4]  # no ground truth; x < 2 out of view
        (False, [False, False, True, True])
        >>> round(pairs.confident_fraction(0), 4)  # 22 of 24 columns
        0.9167
    """

    def __init__(self, pairs: Sequence[StereoSample] | Any, proxy_fn: ProxyFn | None = None, threshold: float = 1.0):
        if len(pairs) == 0:
            raise ValueError("UnlabeledPairs: expected at least one stereo pair, got an empty dataset")
        self.pairs = pairs
        self.proxy_fn = proxy_fn
        self.threshold = float(threshold)
        self._proxies: dict[int, tuple[Tensor, Tensor]] = {}

    def __len__(self) -> int:
        return len(self.pairs)

    def proxy(self, index: int) -> tuple[Tensor, Tensor] | None:
        """``(disparity, confident)`` of pair ``index``, ``(1, H, W)`` each (cached); ``None`` without a matcher."""
        if self.proxy_fn is None:
            return None
        if index not in self._proxies:
            sample = _strip(self.pairs[index])
            self._proxies[index] = self._compute(sample)
        return self._proxies[index]

    def _compute(self, sample: StereoSample) -> tuple[Tensor, Tensor]:
        assert self.proxy_fn is not None
        d, ok = _proxy_labels(self.proxy_fn, sample.left[None], sample.right[None], self.threshold)
        return d[0].cpu(), ok[0].cpu()

    def confident_fraction(self, index: int) -> float:
        """The fraction of pair ``index``'s pixels with a confident proxy (0 without ``proxy_fn``)."""
        found = self.proxy(index)
        return 0.0 if found is None else float(found[1].float().mean())

    def __getitem__(self, index: int) -> StereoSample:
        sample = _strip(self.pairs[index])
        found = self.proxy(index)
        if found is None:
            return sample
        d, ok = found
        return sample._replace(extras={"proxy": d.to(sample.left.device), "proxy_valid": ok.to(sample.left.device)})


class _RandomPairCrop:
    """The same random window of both views, the proxy and the masks; no vertical jitter (the pair stays rectified).

    The window is drawn with ``torch``'s global generator, which the engine seeds per sample.
    """

    def __init__(self, size: Sequence[int]) -> None:
        self.size = (int(size[0]), int(size[1]))

    def __call__(self, sample: StereoSample) -> StereoSample:
        height, width = sample.left.shape[-2:]
        ch, cw = min(self.size[0], height), min(self.size[1], width)
        y0 = int(torch.randint(0, height - ch + 1, ()).item())
        x0 = int(torch.randint(0, width - cw + 1, ()).item())

        def crop(t: Tensor) -> Tensor:
            return t[..., y0 : y0 + ch, x0 : x0 + cw]

        return sample._replace(
            left=crop(sample.left),
            right=crop(sample.right),
            disparity=crop(sample.disparity),
            valid=crop(sample.valid),
            nonocc=crop(sample.nonocc),
            extras={k: crop(v) for k, v in sample.extras.items()},
        )


def _crop_for(pairs: Any, crop_size: Sequence[int]) -> tuple[int, int]:
    """``crop_size`` limited to the smallest image of ``pairs`` (a batch needs one size)."""
    height, width = int(crop_size[0]), int(crop_size[1])
    for i in range(len(pairs)):
        h, w = pairs[i].left.shape[-2:]
        height, width = min(height, int(h)), min(width, int(w))
    return height, width


def _model_iters(model: nn.Module, iters: int | None) -> int:
    if iters is not None:
        return int(iters)
    config = getattr(model, "config", None)
    for name in ("iters", "train_iters"):
        value = getattr(config, name, None)
        if isinstance(value, int) and value >= 1:
            return value
    return 8


def adapt_config(model: nn.Module, iters: int | None = None, **overrides: Any) -> TrainConfig:
    """The `TrainConfig` of the adaptation recipe for ``model`` (`ADAPT_DEFAULTS` with ``overrides``).

    Args:
        model: the model to adapt (its ``model_name`` and ``config`` are recorded).
        iters: update iterations during adaptation (default: the model's ``config.iters``, for a
            shipped or trained checkpoint the iterations it was trained for).
        **overrides: keys of `ADAPT_DEFAULTS` (``steps``, ``lr``, ``crop_size``, the loss weights, ...)
            or other `TrainConfig` fields (``seed``, ``save_every``, ``device``, ...).

    Raises:
        ValueError: for values out of range (from `TrainConfig`).

    Examples:
        >>> import kstereo
        >>> model = kstereo.create_model("raft_stereo", iters=6)
        >>> cfg = adapt_config(model, steps=10)
        >>> cfg.objective, cfg.steps, cfg.train_iters, cfg.lr, cfg.objective_options["proxy_weight"]
        ('self_supervised', 10, 6, 0.0002, 1.0)
    """
    values = {**ADAPT_DEFAULTS, **overrides}
    loss = {k: values.pop(k) for k in LOSS_OPTIONS if k in values}
    values.pop("proxy_threshold", None)
    config = getattr(model, "config", None)
    options = dataclasses.asdict(config) if dataclasses.is_dataclass(config) and not isinstance(config, type) else {}
    values.setdefault("save_every", 0)
    values.setdefault("save_every_minutes", 0.0)
    values.setdefault("log_every", max(1, int(values["steps"]) // 10))
    return TrainConfig(
        model=str(getattr(model, "model_name", type(model).__name__)),
        model_options=options,
        train_iters=_model_iters(model, iters),
        objective="self_supervised",
        objective_options=loss,
        pct_start=0.001,  # a constant learning rate: no warm-up ...
        div_factor=1.0,
        final_div_factor=1.0,  # ... and no decay
        tensorboard=False,
        recipe="self_supervised",
        **{**values, "crop_size": tuple(values["crop_size"])},
    )


def adapted_label(weights: str, steps: int, on: str) -> str:
    """The weights column of an adapted model: ``"<weights>; adapted <steps> self-supervised on <on>"``.

    Examples:
        >>> adapted_label("trained, small, 1200", 300, "the test pairs")
        'trained, small, 1200; adapted 300 self-supervised on the test pairs'
    """
    return f"{weights}; adapted {steps} self-supervised on {on}"


class _RestoredRNG:
    """Save Python's, NumPy's and torch's global RNG states and put them back: the engine seeds them."""

    def __enter__(self) -> None:
        self.states = (random.getstate(), np.random.get_state(), torch.get_rng_state())

    def __exit__(self, *exc: object) -> None:
        random.setstate(self.states[0])
        np.random.set_state(self.states[1])
        torch.set_rng_state(self.states[2])


def _device_of(model: nn.Module) -> str:
    parameter = next(iter(model.parameters()), None)
    return "auto" if parameter is None else str(parameter.device)


def adapt_model(
    model: nn.Module,
    pairs: Sequence[StereoSample] | Any,
    steps: int | None = None,
    *,
    proxy_fn: ProxyFn | None = None,
    iters: int | None = None,
    on: str = "the given pairs",
    progress: bool = False,
    **overrides: Any,
) -> nn.Module:
    """Test-time adaptation: a copy of ``model`` adapted on ``pairs`` by the self-supervised recipe.

    The copy is trained by the engine ([`Trainer`][kstereo.training.engine.Trainer], into a temporary
    run folder that is removed afterwards) on random crops of ``pairs`` reduced to their two views
    ([`UnlabeledPairs`][kstereo.training.adapt.UnlabeledPairs]: ground truth never reaches it). The
    caller's model, and the global random states, are left as they were.

    Args:
        model: the model to adapt (not modified).
        pairs: a dataset (or list) of [`StereoSample`][kstereo.types.StereoSample]; or an
            `UnlabeledPairs` (its proxies are then reused).
        steps: optimizer steps (default: `ADAPT_DEFAULTS`).
        proxy_fn: the matcher of the proxy labels, or ``None`` for photometric and smoothness terms only.
        iters: update iterations during adaptation (default: the model's ``config.iters``).
        on: what the pairs are, for the returned model's ``weights_info``.
        progress: show the engine's progress bar.
        **overrides: recipe values (`adapt_config`), e.g. ``lr``, ``crop_size``, ``seed``.

    Returns:
        The adapted copy, in eval mode, with ``weights_info`` set by `adapted_label` and
        ``adaptation`` holding the steps, what it was adapted on and the recipe's values.

    Raises:
        ValueError: for an empty ``pairs``, ``steps < 1`` or recipe values out of range.

    Examples:
        >>> import kstereo
        >>> model = kstereo.create_model("raft_stereo", hidden_dims=(16,) * 3, context_dims=(16,) * 3, iters=2)
        >>> right = torch.rand(3, 32, 64)
        >>> pairs = [StereoSample.create(torch.roll(right, 2, dims=-1), right)]
        >>> adapted = adapt_model(model, pairs, steps=1, crop_size=(32, 64))
        >>> adapted is model, adapted.weights_info
        (False, 'random; adapted 1 self-supervised on the given pairs')
    """
    from kstereo.training.engine import Trainer

    steps = int(ADAPT_DEFAULTS["steps"] if steps is None else steps)
    if steps < 1:
        raise ValueError(f"adapt_model: expected at least 1 step, got {steps}")
    threshold = float(overrides.pop("proxy_threshold", ADAPT_DEFAULTS["proxy_threshold"]))
    data = pairs if isinstance(pairs, UnlabeledPairs) else UnlabeledPairs(pairs, proxy_fn, threshold)
    crop = _crop_for(data, overrides.pop("crop_size", ADAPT_DEFAULTS["crop_size"]))
    overrides.setdefault("device", _device_of(model))
    config = adapt_config(model, iters, steps=steps, crop_size=crop, **overrides)
    was_training = model.training
    copied = copy.deepcopy(model)
    with _RestoredRNG(), tempfile.TemporaryDirectory(prefix="kstereo-adapt-") as run:
        trainer = Trainer(
            config,
            run,
            datasets=[data],
            transforms=_RandomPairCrop(crop),
            model=copied,
            progress=progress,
            memory_check=False,
        )
        trainer.fit()
    model.train(was_training)
    adapted = trainer.base_model
    assert adapted is not None
    adapted.eval()
    weights = str(getattr(model, "weights_info", "random"))
    adapted.weights_info = adapted_label(weights, steps, on)  # type: ignore[assignment]
    adapted.adaptation = {  # type: ignore[assignment]
        "steps": steps,
        "on": on,
        "from": weights,
        "proxy": proxy_fn is not None or data.proxy_fn is not None,
        **{k: v for k, v in config.to_dict().items() if k in ("lr", "crop_size", "train_iters", "seed")},
        **config.objective_options,
    }
    return adapted


class OnlineAdaptation(nn.Module):
    """MADNet's online adaptation as a model: each call predicts a frame, then takes one step on it.

    Wraps a copy of ``model`` (the caller's is never modified). Calling it like the model,
    ``adapter(left, right, **kwargs)``, predicts the frame with the weights adapted on the frames before,
    then takes one AdamW step of the self-supervised loss on this frame (the whole frame; the proxy of
    ``proxy_fn`` where given) and returns the prediction made before the step, detached. It works the same
    inside ``torch.inference_mode()`` (the step runs with gradients regardless), so the benchmark harness
    and ``kstereo predict`` can run it in place of the model on a stream. Batch norm stays frozen; only
    the two views are read, never ground truth.

    Args:
        model: the model (not modified).
        proxy_fn: the matcher of the proxy labels, or ``None``.
        iters: update iterations (default: the model's ``config.iters``); a call's ``iters=`` overrides it.
        lr: AdamW's learning rate (constant).
        proxy_threshold: the proxy's left-right tolerance in pixels.
        clip: gradient-norm clipping, ``None`` for none.
        **loss_options: `LOSS_OPTIONS` (default: `ADAPT_DEFAULTS`' loss weights).

    Attributes:
        steps: the steps taken so far (one per frame).

    Shape:
        - left, right: $(B, 3, H, W)$, as the model takes them.
        - Output: the model's `StereoOutput`; ``disparity`` $(B, 1, H, W)$, detached.

    Examples:
        >>> import kstereo
        >>> model = kstereo.create_model("raft_stereo", hidden_dims=(16,) * 3, context_dims=(16,) * 3, iters=2)
        >>> adapter = OnlineAdaptation(model)
        >>> with torch.inference_mode():
        ...     d = [adapter(torch.rand(1, 3, 32, 64), torch.rand(1, 3, 32, 64)).disparity for _ in range(2)]
        >>> adapter.steps, d[1].shape
        (2, torch.Size([1, 1, 32, 64]))
    """

    def __init__(
        self,
        model: nn.Module,
        proxy_fn: ProxyFn | None = None,
        iters: int | None = None,
        lr: float = float(ADAPT_DEFAULTS["lr"]),
        proxy_threshold: float = float(ADAPT_DEFAULTS["proxy_threshold"]),
        clip: float | None = float(ADAPT_DEFAULTS["clip"]),
        **loss_options: Any,
    ) -> None:
        super().__init__()
        from kstereo.training.optim import build_optimizer

        options = {k: ADAPT_DEFAULTS[k] for k in LOSS_OPTIONS if k in ADAPT_DEFAULTS}
        options.update(loss_options)
        self.objective = SelfSupervisedObjective(gamma=0.9, **options)
        self.iters = _model_iters(model, iters)
        self.model = copy.deepcopy(model)
        self.proxy_fn = proxy_fn
        self.proxy_threshold = float(proxy_threshold)
        self.clip = clip
        self.optimizer = build_optimizer(self.model, lr, float(ADAPT_DEFAULTS["weight_decay"]), (0.9, 0.999), 1e-8)
        self.steps = 0
        for name in ("config", "model_name", "size_divisor"):  # what the harness reads off a model
            if hasattr(model, name):
                setattr(self, name, getattr(model, name))

    def forward(self, left: Tensor, right: Tensor, **kwargs: Any) -> Any:
        """Predict the frame with the weights adapted so far, then take one step on it (see the class)."""
        kwargs.setdefault("iters", self.iters)
        with torch.inference_mode(False), torch.enable_grad():
            left, right = left.clone(), right.clone()  # normal tensors even when called in inference mode
            batch = StereoSample.create(left, right)
            if self.proxy_fn is not None:
                d, ok = _proxy_labels(self.proxy_fn, left, right, self.proxy_threshold)
                batch = batch._replace(extras={"proxy": d, "proxy_valid": ok})
            self.model.train()
            freeze_batch_norm(self.model)
            out = self.model(left, right, **kwargs)
            loss = self.objective([p.float() for p in out.sequence], batch)
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            if self.clip is not None:
                nn.utils.clip_grad_norm_([p for p in self.model.parameters() if p.requires_grad], self.clip)
            self.optimizer.step()
        self.steps += 1
        return StereoOutput(out.disparity.detach(), [], out.iterations, out.disparity_lowres.detach())


def adapt_online(
    model: nn.Module,
    pairs: Iterable[StereoSample],
    *,
    proxy_fn: ProxyFn | None = None,
    iters: int | None = None,
    lr: float = float(ADAPT_DEFAULTS["lr"]),
    proxy_threshold: float = float(ADAPT_DEFAULTS["proxy_threshold"]),
    clip: float | None = float(ADAPT_DEFAULTS["clip"]),
    **loss_options: Any,
) -> Iterator[Tensor]:
    """MADNet's online adaptation of a stream: predict each frame, then take one step on it.

    A copy of ``model`` (the caller's is not modified) predicts frame $t$ with the weights adapted on
    frames $0, \\dots, t-1$, then takes one AdamW step of the self-supervised loss on frame $t$ (the
    whole frame, the proxy of ``proxy_fn`` where given): `OnlineAdaptation` over the frames. Ground truth
    is never read (each frame is reduced to its two views first).

    Args:
        model: the model (not modified).
        pairs: the frames, in order (`StereoSample`, unbatched or batched).
        proxy_fn: the matcher of the proxy labels, or ``None``.
        iters: update iterations (default: the model's ``config.iters``).
        lr: AdamW's learning rate (constant).
        proxy_threshold: the proxy's left-right tolerance in pixels.
        clip: gradient-norm clipping, ``None`` for none.
        **loss_options: `LOSS_OPTIONS` (default: `ADAPT_DEFAULTS`' loss weights).

    Yields:
        The disparity of each frame, ``(B, 1, H, W)``, predicted before the step on it (detached).

    Examples:
        >>> import kstereo
        >>> model = kstereo.create_model("raft_stereo", hidden_dims=(16,) * 3, context_dims=(16,) * 3, iters=2)
        >>> frames = [StereoSample.create(torch.rand(3, 32, 64), torch.rand(3, 32, 64)) for _ in range(2)]
        >>> [d.shape for d in adapt_online(model, frames)]
        [torch.Size([1, 1, 32, 64]), torch.Size([1, 1, 32, 64])]
    """
    adapter = OnlineAdaptation(model, proxy_fn, iters, lr, proxy_threshold, clip, **loss_options)
    for raw in pairs:
        batch = _strip(raw if raw.is_batched else collate_samples([raw]))
        yield adapter(batch.left, batch.right).disparity
