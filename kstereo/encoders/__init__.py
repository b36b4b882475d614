"""Convolutional encoders.

Residual blocks, RAFT-Stereo's feature and context encoders, Wavelet-RAFT's low- and
high-frequency extractors, and the MobileNetV2 backbone of IGEV-Stereo's features.
"""

from kstereo.encoders.context import ContextEncoder
from kstereo.encoders.feature import DEFAULT_TRUNK_WIDTHS, FeatureEncoder, stem_strides
from kstereo.encoders.high_frequency import HighFrequencyExtractor, TwoLayerConvExtractor, concat_high_bands
from kstereo.encoders.mobilenet import MobileNetV2Features
from kstereo.encoders.residual import (
    NORMS,
    InstanceNorm2d,
    ResidualBlock,
    conv_norm_relu,
    init_encoder_weights,
    instance_norm2d,
    make_norm,
)

__all__ = [
    "DEFAULT_TRUNK_WIDTHS",
    "NORMS",
    "ContextEncoder",
    "FeatureEncoder",
    "HighFrequencyExtractor",
    "InstanceNorm2d",
    "MobileNetV2Features",
    "ResidualBlock",
    "TwoLayerConvExtractor",
    "concat_high_bands",
    "conv_norm_relu",
    "init_encoder_weights",
    "instance_norm2d",
    "make_norm",
    "stem_strides",
]
