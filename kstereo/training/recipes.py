"""Named, frozen training recipes: ``paper``, ``small`` and ``smoke``.

A recipe is a set of [`TrainConfig`][kstereo.training.config.TrainConfig] defaults under a name;
``kstereo train --recipe NAME`` starts from them and every flag given explicitly overrides its field
(``--model-opt`` entries are merged into the recipe's model options, which are dropped when
``--model`` names another model than the recipe's). The run's ``config.json`` records the name
(``TrainConfig.recipe``) and ``kstereo train`` prints it, with the model, batch, crop, iterations
and steps, on its first line.

- ``paper``: the paper's recipe, `TrainConfig`'s defaults: ``wavelet_raft``, batch 8, 320x736 crops,
  22 iterations, 200k steps, AdamW (lr 2e-4 one-cycle, weight decay 1e-5, clip 1). Needs a GPU: its
  step does not fit in a 24 GiB CPU machine.
- ``small``: ``wavelet_raft_small``, batch 4, 128x256 crops, 8 iterations, 1200 steps, AdamW (lr 4e-4
  one-cycle, 5 % warm-up); on the synthetic scenes unless ``--data`` is given. The shipped small models
  started from it: their first 1200 steps are this recipe (about 3 CPU-hours per model on a 2-core CPU
  machine), then 800 more of a fine-tune (``--init`` the 1200-step weights, ``--steps 800 --lr 2e-4
  --seed 1``).
- ``smoke``: a narrowed ``wavelet_raft`` (32 channels) for 4 steps at batch 2 on 32x64 crops with 2
  iterations: a run of seconds that exercises every part of the engine.

Without ``--recipe``, ``kstereo train`` takes ``small`` on a machine without CUDA and ``paper`` where
a CUDA device is present ([`default_recipe`][kstereo.training.recipes.default_recipe]).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from kstereo.training.config import TrainConfig

__all__ = ["RECIPES", "Recipe", "default_recipe", "describe_config", "get_recipe", "list_recipes"]


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return tuple(_thaw(v) for v in value)
    return value


@dataclass(frozen=True)
class Recipe:
    """A named set of [`TrainConfig`][kstereo.training.config.TrainConfig] defaults (read-only).

    Attributes:
        name: the recipe's name.
        description: one line on what it is for.
        defaults: [`TrainConfig`][kstereo.training.config.TrainConfig] field values (a read-only mapping).

    Examples:
        >>> r = get_recipe("small")
        >>> cfg = r.config(steps=10)
        >>> cfg.model, cfg.batch_size, cfg.crop_size, cfg.train_iters, cfg.steps, cfg.recipe
        ('wavelet_raft_small', 4, (128, 256), 8, 10, 'small')
    """

    name: str
    description: str
    defaults: Mapping[str, Any]

    def __post_init__(self) -> None:
        names = {f.name for f in dataclasses.fields(TrainConfig)}
        unknown = sorted(set(self.defaults) - names)
        if unknown:
            raise ValueError(f"recipe {self.name!r}: unknown TrainConfig field(s) {', '.join(unknown)}")
        object.__setattr__(self, "defaults", _freeze(dict(self.defaults)))

    @property
    def model(self) -> str:
        """The recipe's model (the [`TrainConfig`][kstereo.training.config.TrainConfig] default when it names none)."""
        return str(self.defaults.get("model", TrainConfig.model))

    def config(self, **overrides: Any) -> TrainConfig:
        """The recipe's `TrainConfig`, with ``overrides`` on top and ``recipe`` set to its name.

        ``model_options`` given in ``overrides`` are merged into the recipe's, unless ``model``
        names another model, whose options the recipe's would not fit: then they replace them.

        Raises:
            ValueError: for a field value out of range (from [`TrainConfig`][kstereo.training.config.TrainConfig]).
        """
        values = {k: _thaw(v) for k, v in self.defaults.items()}
        options = dict(values.get("model_options", {}))
        if overrides.get("model", self.model) != self.model:
            options = {}
        options.update(overrides.pop("model_options", None) or {})
        values.update(overrides)
        values["model_options"] = options
        values.setdefault("recipe", self.name)
        return TrainConfig(**values)


#: The named recipes (read-only).
RECIPES: Mapping[str, Recipe] = MappingProxyType(
    {
        "paper": Recipe(
            "paper",
            "the paper's recipe (Wavelet-RAFT, batch 8, 320x736, 22 iterations, 200k steps); needs a GPU",
            {
                "model": "wavelet_raft",
                "batch_size": 8,
                "crop_size": (320, 736),
                "train_iters": 22,
                "steps": 200_000,
                "lr": 2e-4,
                "weight_decay": 1e-5,
                "betas": (0.9, 0.999),
                "eps": 1e-8,
                "pct_start": 0.01,
                "div_factor": 25.0,
                "final_div_factor": 1e4,
                "clip": 1.0,
                "clip_mode": "norm",
                "freeze_bn": True,
                "gamma": 0.9,
                "max_disp": 192.0,
                "save_every": 5000,
                "log_every": 100,
            },
        ),
        "small": Recipe(
            "small",
            "for one CPU machine (batch 4, 128x256, 8 iterations, 1200 steps): the shipped small models' "
            "first 1200 steps, before their 800-step fine-tune",
            {
                "model": "wavelet_raft_small",
                "batch_size": 4,
                "crop_size": (128, 256),
                "train_iters": 8,
                "steps": 1200,
                "lr": 4e-4,
                "weight_decay": 1e-5,
                "betas": (0.9, 0.999),
                "eps": 1e-8,
                "pct_start": 0.05,
                "div_factor": 25.0,
                "final_div_factor": 1e4,
                "clip": 1.0,
                "clip_mode": "norm",
                "freeze_bn": True,
                "gamma": 0.9,
                "max_disp": 192.0,
                "save_every": 100,
                "log_every": 10,
            },
        ),
        "smoke": Recipe(
            "smoke",
            "a few steps of a narrowed Wavelet-RAFT on synthetic data: a run of seconds",
            {
                "model": "wavelet_raft",
                "model_options": {
                    "hidden_dims": (32, 32, 32),
                    "context_dims": (32, 32, 32),
                    "feature_dim": 32,
                    "hf_widths": (16, 32, 32),
                },
                "batch_size": 2,
                "crop_size": (32, 64),
                "train_iters": 2,
                "steps": 4,
                "lr": 1e-3,
                "pct_start": 0.25,
                "log_every": 1,
                "save_every": 2,
                "keep_last": 2,
                "tensorboard": False,
            },
        ),
    }
)


def list_recipes() -> list[str]:
    """The recipes' names.

    Examples:
        >>> list_recipes()
        ['paper', 'small', 'smoke']
    """
    return list(RECIPES)


def get_recipe(name: str) -> Recipe:
    """The recipe of that name.

    Raises:
        ValueError: for an unknown name, listing the known ones.

    Examples:
        >>> get_recipe("smoke").config().steps
        4
    """
    try:
        return RECIPES[name]
    except KeyError:
        raise ValueError(f"unknown recipe {name!r}; known recipes: {', '.join(RECIPES)}") from None


def default_recipe(device: str = "auto") -> tuple[str, str]:
    """The recipe to take when none is named, and why: ``paper`` with CUDA, else ``small``.

    Args:
        device: the run's ``--device``; ``"auto"`` looks for a CUDA device.

    Returns:
        ``(name, reason)``, the reason being ``"CUDA"`` or ``"CPU"``.

    Examples:
        >>> default_recipe("cpu")
        ('small', 'CPU')
    """
    kind = str(device).partition(":")[0]
    if kind == "auto":
        import torch

        kind = "cuda" if torch.cuda.is_available() else "cpu"
    return ("paper", "CUDA") if kind == "cuda" else ("small", kind.upper() if kind != "cpu" else "CPU")


def describe_config(config: TrainConfig) -> str:
    """``"wavelet_raft_small, batch 4, 128x256, 8 iterations, 1200 steps"``.

    Examples:
        >>> describe_config(get_recipe("paper").config())
        'wavelet_raft, batch 8, 320x736, 22 iterations, 200000 steps'
    """
    height, width = config.crop_size
    return (
        f"{config.model}, batch {config.batch_size}, {height}x{width}, "
        f"{config.train_iters} iterations, {config.steps} steps"
    )
