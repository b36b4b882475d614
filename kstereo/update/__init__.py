"""Update operators: ConvGRU, motion encoder, heads, multi-level GRU update, HP-LSTM and HPU."""

from kstereo.update.gru import ConvGRU, conv_gru
from kstereo.update.heads import DisparityHead, UpsampleMaskHead, narrow_conv2d
from kstereo.update.hp_lstm import HPLSTMCell, hp_lstm, hp_lstm_step
from kstereo.update.hpu import HighFrequencyPreservationUpdate
from kstereo.update.motion import MotionEncoder
from kstereo.update.multilevel import MultiLevelGRUUpdate, interp_to, level_input_dims, pool2x

__all__ = [
    "ConvGRU",
    "DisparityHead",
    "HPLSTMCell",
    "HighFrequencyPreservationUpdate",
    "MotionEncoder",
    "MultiLevelGRUUpdate",
    "UpsampleMaskHead",
    "conv_gru",
    "hp_lstm",
    "hp_lstm_step",
    "interp_to",
    "level_input_dims",
    "narrow_conv2d",
    "pool2x",
]
