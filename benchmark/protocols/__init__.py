"""Evaluation protocols: which pixels count, which thresholds, what padding, per benchmark.

A `Protocol` names the dataset it reads (``data_loaders.get_dataset(dataset, root,
split=split)``), the bad-k thresholds it reports, whether KITTI's D1 applies, the ground-truth
range it keeps and the *regions* it evaluates:

- ``all``: pixels with valid, finite ground truth inside the protocol's disparity range;
- ``noc``: those of ``all`` that are visible in both views (``sample.nonocc``);
- ``all_fg`` / ``all_bg`` / ``noc_fg`` / ``noc_bg``: KITTI 2015's foreground (cars,
  ``extras["obj_map"] > 0``) and background pixels;
- ``high`` / ``low``: the Canny high- and low-frequency masks of `frequency_masks`
  on the ground truth (edges of the whole known ground-truth map, before the protocol's
  disparity limit), within ``all``.

Every region is reported pixel-pooled (``"pooled"``) and as a mean of per-image values
(``"image_mean"``), both labelled. Learned models see the images padded to a multiple of
`pad_multiple` (32) by edge replication, the padding split between both sides with
the larger half after (RAFT-Stereo's ``InputPadder``), and their output is cropped back exactly
(`predict_padded`; `benchmark.methods.ModelMethod` has a kstereo iterative model apply this
padding in its own single padding step, ``pad_to=pad_multiple``).

Each protocol's factory function (`kitti2015`, ...) documents where it differs from
RAFT-Stereo's and IGEV-Stereo's ``evaluate_stereo.py``. Two differences hold for all of them:
those scripts compute the error as a flow end-point error ``sqrt(dx^2 + dy^2)`` of the 1-channel
disparity (the same value as here), and they call their main bad-k rate "D1" whatever the dataset.

Options: a protocol name may carry options after ``+`` (`PROTOCOL_OPTIONS`):
``kitti2015+max192+pad16`` keeps ``|d| < 192`` (the Wavelet-Stereo paper's limit) and pads to 16
(kstereo models' own divisor) instead of 32 (RAFT-Stereo's); ``sceneflow+raft400`` evaluates
RAFT-Stereo's 400-frame validation subset of FlyingThings3D ``TEST`` and ``sceneflow+full``
(the default) every ``TEST`` frame; ``middlebury_h+official_train`` the 10 scenes of RAFT-Stereo's
``official_train.txt``. Every option is stated in the reports (``protocol.notes``).

Missing data: `Protocol.for_dataset` drops the regions and filters whose data a dataset could
not load (no ``noc`` without occlusion masks, no fg/bg without KITTI's ``obj_map``, no
``d < ndisp`` filter without ``calib.txt``) and says so in ``protocol.dropped`` and the reports.

The package holds one idea per module, and exports every public name of them:

- `benchmark.protocols.protocol`: the `Protocol` type, `REGIONS` and the options (`PROTOCOL_OPTIONS`);
- `benchmark.protocols.evaluation`: `region_masks`, `ProtocolEvaluator` and `predict_padded`;
- `benchmark.protocols.definitions`: the built-in protocols and the lookup by name (`get_protocol`).

Examples:
    >>> p = get_protocol("kitti2015")
    >>> p.regions[:2], p.main_threshold, p.d1
    (('all', 'noc'), 3.0, True)
    >>> q = get_protocol("kitti2015+max192+pad16")
    >>> q.name, q.max_disparity, q.pad_multiple
    ('kitti2015+max192+pad16', 192.0, 16)
    >>> sorted(list_protocols())[:3]
    ['aloe', 'eth3d', 'kitti2012']
"""

from benchmark.protocols.definitions import (
    aloe,
    eth3d,
    generic,
    get_protocol,
    kitti2012,
    kitti2015,
    list_protocols,
    middlebury,
    motorcycle,
    sceneflow,
)
from benchmark.protocols.evaluation import ProtocolEvaluator, predict_padded, region_masks
from benchmark.protocols.protocol import MIDDLEBURY_OFFICIAL_TRAIN, PROTOCOL_OPTIONS, REGIONS, Protocol

__all__ = [
    "MIDDLEBURY_OFFICIAL_TRAIN",
    "PROTOCOL_OPTIONS",
    "REGIONS",
    "Protocol",
    "ProtocolEvaluator",
    "aloe",
    "eth3d",
    "generic",
    "get_protocol",
    "kitti2012",
    "kitti2015",
    "list_protocols",
    "middlebury",
    "motorcycle",
    "predict_padded",
    "region_masks",
    "sceneflow",
]
