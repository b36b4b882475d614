"""Warm start: Wavelet-RAFT's parts shared with RAFT-Stereo, initialised from a RAFT-Stereo.

Examples:
    >>> import kstereo
    >>> tiny = dict(hidden_dims=(16,) * 3, context_dims=(16,) * 3, feature_dim=32)
    >>> raft = kstereo.create_model("raft_stereo", **tiny)
    >>> wavelet = kstereo.create_model("wavelet_raft", hf_widths=(8, 8, 8), **tiny)
    >>> report = warm_start_from_raft_stereo(wavelet, raft)
    >>> "feature_encoder: " in report.summary(), len(report.loaded) > 0
    (True, True)
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass

from torch import Tensor, nn

from kstereo.models._factory import load_model
from kstereo.models.wavelet_raft import WaveletRAFT

__all__ = ["WarmStartReport", "warm_start_from_raft_stereo"]


@dataclass(frozen=True)
class WarmStartReport:
    """What `warm_start_from_raft_stereo` loaded and what starts fresh.

    Attributes:
        loaded: kstereo keys filled from the source, sorted.
        fresh: kstereo keys left at their initialisation (absent from the source or of another shape).
        mismatched: keys present in both with different shapes (a subset of ``fresh``).
    """

    loaded: tuple[str, ...]
    fresh: tuple[str, ...]
    mismatched: tuple[str, ...]

    def summary(self) -> str:
        """One line per top-level module: how many tensors were loaded and how many start fresh."""
        groups: dict[str, list[int]] = {}
        for key in self.loaded:
            groups.setdefault(key.split(".")[0], [0, 0])[0] += 1
        for key in self.fresh:
            groups.setdefault(key.split(".")[0], [0, 0])[1] += 1
        return "\n".join(f"{name}: {a} loaded, {b} fresh" for name, (a, b) in sorted(groups.items()))


_SHARED_PREFIXES = {
    "feature_encoder.": "feature_encoder.",
    "low_encoder.": "context_encoder.",
    "context_proj.": "context_proj.",
    "update_block.motion_encoder.": "update_block.motion_encoder.",
    "update_block.disparity_head.": "update_block.disparity_head.",
    "update_block.mask_head.": "update_block.mask_head.",
    "update_block.cells.": "update_block.cells.",
}


def warm_start_from_raft_stereo(
    model: WaveletRAFT, source: nn.Module | Mapping[str, Tensor] | str | os.PathLike[str]
) -> WarmStartReport:
    """Initialise the parts Wavelet-RAFT shares with RAFT-Stereo from a RAFT-Stereo model or checkpoint.

    Loaded where the shapes match: $E_f$ (identical), $E_l$ from the context encoder (identical layers;
    only the stem strides differ, which weights do not show), the motion encoder and the heads; for the
    ``gru`` ablation also the context projections and GRU cells when their widths match. $E_h$, the IFA
    and the HP-LSTM cells (and any mismatched tensor) start fresh.

    Args:
        model: the Wavelet-RAFT to fill (changed in place).
        source: a kstereo RAFT-Stereo model, its state dict, a kstereo checkpoint (``.safetensors``) or an
            official RAFT-Stereo checkpoint (``.pth``).

    Returns:
        A [`WarmStartReport`][kstereo.models.warm_start.WarmStartReport].

    Raises:
        ValueError: if the source is not a RAFT-Stereo (nothing to load).
    """
    if isinstance(source, nn.Module):
        sd = source.state_dict()
    elif isinstance(source, Mapping):
        sd = dict(source)
    else:
        sd = load_model(source).state_dict()
    target = model.state_dict()
    loaded, mismatched = [], []
    new = {}
    for key, value in target.items():
        for ours, theirs in _SHARED_PREFIXES.items():
            if key.startswith(ours):
                src = theirs + key[len(ours) :]
                if src in sd:
                    if sd[src].shape == value.shape:
                        new[key] = sd[src]
                        loaded.append(key)
                    else:
                        mismatched.append(key)
                break
    if not loaded:
        raise ValueError("warm start: the source shares no tensor with Wavelet-RAFT (is it a RAFT-Stereo?)")
    model.load_state_dict(new, strict=False)
    fresh = sorted(set(target) - set(loaded))
    return WarmStartReport(tuple(sorted(loaded)), tuple(fresh), tuple(sorted(mismatched)))
