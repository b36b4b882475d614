r"""Wavelet-RAFT: RAFT-Stereo with a wavelet context path and the high-frequency preservation update.

The wavelet framework (`kstereo.models.wavelet`) on the RAFT-Stereo host: the paper's pipeline algorithm
("Ours"), built from kstereo's components:

1. $f_L, f_R = E_f(I_L, I_R)$ and the all-pairs correlation pyramid, exactly as RAFT-Stereo;
2. $I^i_{LL}, I^i_{LH}, I^i_{HL}, I^i_{HH} = \mathrm{DWT}(I^{i-1}_{LL})$, $i = 1, 2, 3$ (Haar, orthonormal; the
   ``wavelet`` option takes any orthogonal wavelet);
3. $F_l^0 = E_l(I^1_{LL})$: RAFT-Stereo's context encoder with one stride-2 stage fewer, on the
   half-resolution low band, giving hidden-state inits (``tanh``) and context (``relu``) at 1/4, 1/8, 1/16;
4. $F_h = E_h([I^i_{LH}, I^i_{HL}, I^i_{HH}])$: the U-shaped high-frequency extractor, at 1/4, 1/8, 1/16;
5. for $k = 1..n_k$: $F_l^k, \Delta d_k = \mathrm{HPU}(F_l^{k-1}, F_h, L(C, d_{k-1}))$,
   $d_k = d_{k-1} + \Delta d_k$, then convex upsampling.

Convention:
    **Input scaling**: `kstereo.models.wavelet`'s ($E_l$ receives $I^1_{LL} / 2$, an image in $[-1, 1]$ at
    half resolution, which lets RAFT-Stereo's context weights be used as a warm start).

    **Ablations** (paper tables) are config options: ``update_operator`` ``"hp_lstm"`` (HPU) or
    ``"gru"`` (RAFT-Stereo's GRU fed with $F_h$ concatenated: "w/o HPU"); ``fh_source`` ``"unet"``
    ($E_h$), ``"two_layer_conv"`` ("w/o $F_h$") or ``"none"`` (no $F_h$: zeros in the HP-LSTM, nothing
    concatenated to the GRU); ``hf_levels`` 1..3 (HAM$_1$..HAM$_3$); ``ifa_rounds`` 0..6; iterations.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from kstereo.models._registry import register_model
from kstereo.models.raft_stereo import SMALL_WIDTHS, RAFTStereo, RAFTStereoConfig
from kstereo.models.wavelet import WaveletFramework, WaveletOptions

__all__ = ["WaveletRAFT", "WaveletRAFTConfig"]


@dataclass(frozen=True)
class WaveletRAFTConfig(WaveletOptions, RAFTStereoConfig):
    """Configuration of `WaveletRAFT`: `RAFTStereoConfig` and the wavelet framework's `WaveletOptions`.

    The shared fields mean what they mean for RAFT-Stereo; ``hidden_dims`` are also the widths of $F_h$,
    ``context_dims`` those of $E_l$'s context, ``n_downsample`` must be 2 and ``shared_backbone`` False.
    ``iters`` defaults to 32 as in the paper (8 already beats RAFT-Stereo there).
    """


class WaveletRAFT(WaveletFramework, RAFTStereo):
    """Wavelet-RAFT (see the module docstring), with every ablation of the paper as a config option.

    Args:
        config: a [`WaveletRAFTConfig`][kstereo.models.wavelet_raft.WaveletRAFTConfig].

    Attributes:
        feature_encoder: $E_f$.
        low_encoder: $E_l$ (hidden-state init and context heads per level).
        high_encoder: $E_h$ (``None`` when ``fh_source="none"``).
        context_proj: per-level projection of the context into per-gate biases (4 for the HP-LSTM,
            3 for the GRU).
        update_block: a `MultiLevelUpdate` with the IFA and the ``"hp_lstm"`` cell (the HPU) or the
            ``"gru"`` cell ("w/o HPU": the same update with RAFT-Stereo's cell, $F_h$ concatenated).

    Shape:
        - left, right: $(B, 3, H, W)$ (or 1 channel), float in ``[0, 1]``, any size
        - Output: `StereoOutput` with ``disparity`` $(B, 1, H, W)$

    Examples:
        >>> cfg = WaveletRAFTConfig(hidden_dims=(16,) * 3, context_dims=(16,) * 3, hf_widths=(8, 8, 8), feature_dim=32)
        >>> model = WaveletRAFT(cfg).eval()
        >>> out = model(torch.rand(1, 3, 32, 48), torch.rand(1, 3, 32, 48), iters=2)
        >>> out.disparity.shape, out.iterations
        (torch.Size([1, 1, 32, 48]), 2)
    """

    config: WaveletRAFTConfig
    config_class: ClassVar[type] = WaveletRAFTConfig


#: The small presets' E_h widths (every wavelet small preset: the wavelet framework at raft_stereo_small's widths).
SMALL_HF_WIDTHS: dict[str, object] = {"hf_widths": (16, 32, 48), "hf_branch_widths": (16, 24)}

register_model("wavelet_raft", WaveletRAFTConfig(), "Wavelet-RAFT: wavelet context, E_h, HPU (IFA + HP-LSTM)")(
    WaveletRAFT
)
register_model(
    "wavelet_raft_gru",
    WaveletRAFTConfig(update_operator="gru", ifa_rounds=0),
    "Wavelet-RAFT ablation 'w/o HPU': RAFT-Stereo's GRU fed with F_h concatenated",
)(WaveletRAFT)
register_model(
    "wavelet_raft_no_fh",
    WaveletRAFTConfig(fh_source="two_layer_conv"),
    "Wavelet-RAFT ablation 'w/o F_h': HPU with F_h from a two-layer conv",
)(WaveletRAFT)
register_model(
    "wavelet_raft_hpu_only",
    WaveletRAFTConfig(fh_source="none", ifa_rounds=0),
    "Wavelet-RAFT ablation 'HPU' (HAM table): no F_h at all (zeros as the HP-LSTM's cell state), no IFA",
)(WaveletRAFT)
register_model(
    "wavelet_raft_small",
    WaveletRAFTConfig(**SMALL_WIDTHS, **SMALL_HF_WIDTHS),  # type: ignore[arg-type]
    "Wavelet-RAFT narrowed for CPU training: raft_stereo_small's widths plus E_l on LL, E_h and the HPU",
    weights="wavelet_raft_small.safetensors",
)(WaveletRAFT)
register_model(
    "wavelet_raft_small_gru",
    WaveletRAFTConfig(**SMALL_WIDTHS, **SMALL_HF_WIDTHS, update_operator="gru", ifa_rounds=0),  # type: ignore[arg-type]
    "wavelet_raft_small's 'w/o HPU' ablation: RAFT-Stereo's GRU fed with F_h concatenated, no IFA",
    weights="wavelet_raft_small_gru.safetensors",
)(WaveletRAFT)
