"""The built-in protocols, one factory per benchmark, and the lookup by name (`get_protocol`).

Each factory (`kitti2015`, `kitti2012`, `eth3d`, `middlebury`, `sceneflow`, `motorcycle`, `aloe`, `generic`)
documents the benchmark's rules and where they differ from RAFT-Stereo's and IGEV-Stereo's
``evaluate_stereo.py``. `get_protocol` finds a protocol by name, applies its ``+`` options
(`benchmark.protocols.PROTOCOL_OPTIONS`) and falls back to `generic` for any other registered dataset.
"""

from __future__ import annotations

from collections.abc import Callable

from benchmark.protocols.protocol import Protocol

__all__ = [
    "aloe",
    "eth3d",
    "generic",
    "get_protocol",
    "kitti2012",
    "kitti2015",
    "list_protocols",
    "middlebury",
    "motorcycle",
    "sceneflow",
]


def kitti2015() -> Protocol:
    """KITTI 2015 (training split, 200 frames): D1-bg/fg/all on ``all`` (``disp_occ_0``) and ``noc`` (``disp_noc_0``).

    As the official devkit: D1 = error > 3 px and > 5 % of the ground truth; pixel-pooled over the
    dataset (the devkit sums outlier and pixel counts over all images); no disparity limit; the
    foreground is ``obj_map > 0``. Also reported: EPE, bad-1/2/3 and quantiles. Methods with a
    search range (SGBM) search 192 disparities (``search_max``). Options: ``+max192`` keeps
    ``|d| < 192`` as the Wavelet-Stereo paper (``D = 192`` for training and evaluation) and
    IGEV-Stereo do; ``+pad16`` pads to 16 (kstereo models' divisor) instead of 32 (RAFT-Stereo's).

    Differences from the reference scripts:
        - RAFT-Stereo's ``validate_kitti`` evaluates ``disp_occ_0`` only, reports plain **bad-3**
          (no relative criterion) as "D1", pixel-pooled, and EPE as a mean of per-image EPEs; no
          ``noc``, no foreground/background split.
        - IGEV-Stereo's ``validate_kitti`` does the same and also drops pixels with ``|d| >= 192``.
          Here no limit is applied, as in the official evaluation.
    """
    return Protocol(
        name="kitti2015",
        dataset="kitti2015",
        split="train",
        thresholds=(1.0, 2.0, 3.0),
        main_threshold=3.0,
        regions=("all", "noc", "all_fg", "all_bg", "noc_fg", "noc_bg"),
        d1=True,
        headline=(
            ("all", "d1", "pooled"),
            ("all_bg", "d1", "pooled"),
            ("all_fg", "d1", "pooled"),
            ("noc", "d1", "pooled"),
            ("all", "epe", "pooled"),
        ),
        search_max=192,
    )


def kitti2012() -> Protocol:
    """KITTI 2012 (training split, 194 frames): Out-Noc / Out-All at 2-5 px and Avg-Noc / Avg-All (EPE).

    As the official devkit: an outlier is an error above the threshold (absolute only: KITTI 2012
    has no relative criterion), ``noc`` from ``disp_noc``, ``all`` from ``disp_occ``, pixel-pooled.
    KITTI 2015's D1 is reported as well for comparison. SGBM searches 192 disparities; the options
    ``+max192`` and ``+pad16`` are those of `kitti2015`.

    Differences from the reference scripts: RAFT-Stereo has no KITTI 2012 evaluation; IGEV-Stereo's
    ``validate_kitti`` mixes KITTI 2012 and 2015 frames in one list, uses ``disp_occ`` only, drops
    ``|d| >= 192`` and prints bad-3 as "D1".
    """
    return Protocol(
        name="kitti2012",
        dataset="kitti2012",
        split="train",
        thresholds=(1.0, 2.0, 3.0, 4.0, 5.0),
        main_threshold=3.0,
        regions=("all", "noc"),
        d1=True,
        headline=(
            ("noc", "bad2", "pooled"),
            ("noc", "bad3", "pooled"),
            ("all", "bad3", "pooled"),
            ("noc", "epe", "pooled"),
            ("all", "epe", "pooled"),
        ),
        search_max=192,
    )


def eth3d() -> Protocol:
    """ETH3D two-view (training split, 27 frames): bad-1 on ``noc`` (``mask0nocc == 255``) and ``all``.

    All pixels with finite ground truth count (ETH3D marks unknown disparity as ``inf``); no
    disparity limit. The ETH3D leaderboard averages per-image values; both reductions are reported.
    SGBM searches each scene's ``calib.txt`` ``ndisp`` (rounded up to a multiple of 16).

    Differences from ETH3D's own evaluation program: it leaves the pixels a method did not estimate
    (non-finite, or beyond the image width) out of every metric and reports their share as
    ``1 - coverage``; here a prediction file's holes are filled (KITTI background interpolation)
    and scored, and their share is the ``unfilled`` column. Its quantiles, bad-0.5/1/2/4, EPE
    (``avgerr``) and RMSE are computed as here.

    Differences from the reference scripts:
        - RAFT-Stereo's ``validate_eth3d`` evaluates ``all`` only (``valid >= 0.5``, i.e. finite
          ground truth) and reports the **mean of per-image** bad-1 and EPE.
        - IGEV-Stereo's ``validate_eth3d`` evaluates ``noc`` only (``mask0nocc == 255``), also as a
          mean of per-image values.
    """
    return Protocol(
        name="eth3d",
        dataset="eth3d",
        split="train",
        thresholds=(0.5, 1.0, 2.0, 4.0),
        main_threshold=1.0,
        regions=("all", "noc"),
        headline=(
            ("noc", "bad1", "image_mean"),
            ("all", "bad1", "image_mean"),
            ("noc", "epe", "image_mean"),
            ("all", "epe", "image_mean"),
        ),
        search_from_ndisp=True,
    )


def middlebury(resolution: str = "H") -> Protocol:
    """Middlebury 2014 / MiddEval3 training set at full (F), half (H) or quarter (Q) resolution: bad-2.

    ``noc`` is ``mask0nocc == 255``, ``all`` every pixel with finite ground truth; pixels with
    ``d >= ndisp`` (the scene's ``calib.txt`` bound, at the evaluated resolution) are dropped. Also
    reported: bad-0.5/1/4, EPE, RMSE and A50-A99 (the MiddEval3 table's columns), per image and
    pooled; the official weighted average over scenes is not applied. SGBM searches each scene's
    ``ndisp`` (rounded up to a multiple of 16). Every scene folder of ``training<res>`` is
    evaluated (the 15 MiddEval3 training scenes); ``+official_train`` (or ``--scenes``) restricts
    it to `MIDDLEBURY_OFFICIAL_TRAIN`, the 10 scenes RAFT-Stereo's published numbers use.

    Differences from MiddEval3's own ``evaldisp`` (its SDK): there a prediction is clipped to
    ``[0, ndisp]`` and, given the full-resolution ground truth, an H or Q result is upsampled to
    it (disparities scaled by 2 or 4), so the thresholds are full-resolution pixels; here nothing is
    clipped and the thresholds are in pixels of the evaluated resolution. Its holes (``inf``) count
    as bad and are left out of its average error; here a prediction file's holes are filled (KITTI
    background interpolation) and scored. Its ``all`` and ``noc`` (every finite ground-truth
    pixel; those with ``mask0nocc == 255``) are the same as here.

    Differences from the reference scripts:
        - RAFT-Stereo's ``validate_middlebury`` counts **every** pixel with finite ground truth (its
          test ``valid >= -0.5`` is always true, so the loaded ``nocc`` mask is ignored): that is
          ``all`` here, as a mean of per-image bad-2. Its scenes are the ``trainingF/*`` folders
          named in ``official_train.txt`` (10 of the 15; option ``+official_train``).
        - IGEV-Stereo's ``validate_middlebury`` counts ``noc`` pixels with ``d < 192`` at every
          resolution (a 192 px limit removes valid pixels at full resolution); here the limit is ``ndisp``.
    """
    res = resolution.upper()
    if res not in ("F", "H", "Q"):
        raise ValueError(f"middlebury: resolution must be 'F', 'H' or 'Q', got {resolution!r}")
    return Protocol(
        name=f"middlebury_{res.lower()}",
        dataset=f"middlebury_{res}",
        split="train",
        thresholds=(0.5, 1.0, 2.0, 4.0),
        main_threshold=2.0,
        regions=("all", "noc"),
        use_ndisp=True,
        headline=(
            ("noc", "bad2", "image_mean"),
            ("all", "bad2", "image_mean"),
            ("noc", "epe", "image_mean"),
            ("all", "epe", "image_mean"),
        ),
        search_from_ndisp=True,
    )


def sceneflow() -> Protocol:
    """Scene Flow test set (FlyingThings3D ``TEST``, final pass as RAFT-Stereo): EPE and bad-1 with ``|d| < 192``.

    Also reports EPE_high/EPE_low (the Wavelet-Stereo paper's Table 5, Canny on the ground truth).
    Every ``TEST`` frame by default (option ``+full``); ``+raft400`` evaluates RAFT-Stereo's
    400-frame validation subset instead. Only the left ground truth is read (the right-view
    disparities are not needed). SGBM searches 192 disparities.

    Differences from the reference scripts:
        - RAFT-Stereo's ``validate_things`` (final pass, ``things_test=True``) evaluates, since its
          commit b8a182c ("Updating FlyingThings3D validation", 23 Sep 2021), 400 TEST frames:
          ``core/stereo_datasets.py`` sorts ``glob(FlyingThings3D/frames_finalpass/TEST/*/*/left/*.png)``,
          seeds ``np.random.seed(1000)`` and keeps the positions in
          ``np.random.permutation(len(list))[:400]``, in list order (option ``+raft400``; exact
          on the complete 4370-frame split). Its initial release read a list
          ``datasets/flyingthings_validation.txt`` instead, which the repository never shipped. It
          keeps ``|d| < 192`` as here and reports EPE as a **mean of per-image** EPEs and bad-1
          (its "D1") **pixel-pooled**; both reductions are given here.
        - IGEV-Stereo's ``validate_sceneflow`` uses every TEST frame, keeps ``|d| < 192``, reports
          **bad-3** as "D1", and silently skips frames whose EPE is ``nan`` (no valid pixel); here
          such frames count as images without pixels (left out of the image mean, no pixels in the
          pool).
    """
    return Protocol(
        name="sceneflow",
        dataset="sceneflow",
        split="test",
        dataset_kwargs={"pass_name": "final", "load_right": False},
        thresholds=(1.0, 2.0, 3.0),
        main_threshold=1.0,
        regions=("all", "high", "low"),
        max_disparity=192.0,
        headline=(
            ("all", "epe", "image_mean"),
            ("all", "epe", "pooled"),
            ("all", "bad1", "pooled"),
            ("high", "epe", "pooled"),
            ("low", "epe", "pooled"),
        ),
        search_max=192,
    )


def _embedded_pair(name: str, split: str) -> Protocol:
    """An embedded real pair's protocol: every known pixel, bad-1/2/3 (bad-2 the main), all/high/low regions."""
    return Protocol(
        name=name,
        dataset=name,
        split=split,
        thresholds=(1.0, 2.0, 3.0),
        main_threshold=2.0,
        regions=("all", "high", "low"),
        headline=(
            ("all", "epe", "pooled"),
            ("all", "bad1", "pooled"),
            ("all", "bad2", "pooled"),
            ("all", "bad3", "pooled"),
            ("high", "epe", "pooled"),
            ("low", "epe", "pooled"),
        ),
    )


def motorcycle() -> Protocol:
    """The embedded Middlebury 2014 "Motorcycle" pair (quarter size, 500x741, shipped by scikit-image).

    Every pixel with finite ground truth counts (``nan`` marks unknown); there is no occlusion mask,
    so ``noc`` equals ``all``. Reports EPE, bad-1/2/3, RMSE, A50-A99 and EPE_high/EPE_low. Neither
    reference script evaluates this pair. SGBM keeps its default 64 disparities here (the
    performance notes' reference figures; the pair's quarter-size ``ndisp`` is 68, so
    ``--sgbm num_disparities=80`` covers it).
    """
    return _embedded_pair("motorcycle", "test")


def aloe() -> Protocol:
    """The embedded Middlebury 2006 "Aloe" pair at half size (641x555): the validation pair.

    Settings may be chosen on Aloe; Motorcycle (`motorcycle`) stays the evaluation pair, out of every
    tuning loop. Scored like `motorcycle`: every pixel with known ground truth counts (a reduced pixel
    is unknown where its block is not wholly known or spans a depth edge; see ``data_loaders.aloe``);
    there is no occlusion mask, so ``noc`` equals ``all``. Reports EPE, bad-1/2/3, RMSE, A50-A99 and
    EPE_high/EPE_low. Neither reference script evaluates this pair. The half-size disparities reach
    105.5 px (4 % of the known pixels lie beyond 64), which SGBM's default 64 disparities do not cover:
    ``--sgbm num_disparities=112`` does.

    Examples:
        >>> p = aloe()
        >>> p.dataset, p.split, p.main_threshold, p.regions
        ('aloe', 'train', 2.0, ('all', 'high', 'low'))
    """
    return _embedded_pair("aloe", "train")


def generic(dataset: str, split: str = "train") -> Protocol:
    """Any other ``data_loaders`` dataset (``middlebury2014``, ``things``, ``synthetic``, ...): no benchmark rules.

    Every pixel with valid, finite ground truth counts (``all``) and ``noc`` is its subset with
    ``sample.nonocc`` (equal to ``all`` for a dataset without occlusion masks); no disparity limit.
    Reports EPE, RMSE, bad-1/2/3, D1 and A50-A99, pooled and per-image. `get_protocol` returns it
    for a registered dataset name that has no protocol of its own. SGBM searches ``meta["ndisp"]``
    where a frame has one (Middlebury 2014's ``calib.txt``), else its default.

    Args:
        dataset: a ``data_loaders.list_datasets()`` name.
        split: the dataset split.

    Examples:
        >>> p = generic("middlebury2014")
        >>> p.name, p.dataset, p.regions, p.max_disparity
        ('middlebury2014', 'middlebury2014', ('all', 'noc'), None)
    """
    return Protocol(
        name=dataset,
        dataset=dataset,
        split=split,
        thresholds=(1.0, 2.0, 3.0),
        main_threshold=3.0,
        regions=("all", "noc"),
        d1=True,
        headline=(
            ("all", "epe", "pooled"),
            ("all", "bad1", "pooled"),
            ("all", "bad3", "pooled"),
            ("all", "d1", "pooled"),
            ("noc", "epe", "pooled"),
            ("all", "epe", "image_mean"),
        ),
        search_from_ndisp=True,
    )


_PROTOCOLS: dict[str, Callable[[], Protocol]] = {
    "kitti2015": kitti2015,
    "kitti2012": kitti2012,
    "eth3d": eth3d,
    "middlebury_f": lambda: middlebury("F"),
    "middlebury_h": lambda: middlebury("H"),
    "middlebury_q": lambda: middlebury("Q"),
    "sceneflow": sceneflow,
    "motorcycle": motorcycle,
    "aloe": aloe,
}


def list_protocols() -> list[str]:
    """Names accepted by `get_protocol`.

    Examples:
        >>> "middlebury_h" in list_protocols()
        True
    """
    return list(_PROTOCOLS)


def get_protocol(name: str) -> Protocol:
    """The protocol called ``name`` (case-insensitive; ``middlebury`` alone means ``middlebury_h``).

    A registered ``data_loaders`` dataset without a protocol of its own (``middlebury2014``,
    ``things``, ``monkaa``, ``driving``, ``synthetic``) gets the `generic` protocol. Options from
    `PROTOCOL_OPTIONS` follow the name after ``+`` and are applied in order (`Protocol.with_option`).

    Args:
        name: a name from `list_protocols`, or a ``data_loaders.list_datasets()`` name, with
            optional ``+option`` suffixes (``kitti2015+max192+pad16``, ``sceneflow+raft400``).

    Returns:
        The protocol.

    Raises:
        ValueError: for an unknown name or option, listing the known ones.

    Examples:
        >>> get_protocol("Middlebury_Q").dataset
        'middlebury_Q'
        >>> get_protocol("middlebury2014").regions
        ('all', 'noc')
        >>> get_protocol("sceneflow+raft400").dataset_kwargs["frames"]
        'raft_stereo_400'
    """
    base, *options = name.split("+")
    protocol = _base_protocol(base)
    for option in options:
        protocol = protocol.with_option(option.lower())
    return protocol


def _base_protocol(name: str) -> Protocol:
    key = name.lower().replace("-", "_")
    if key == "middlebury":
        key = "middlebury_h"
    if key in _PROTOCOLS:
        return _PROTOCOLS[key]()
    from data_loaders import list_datasets

    if name in list_datasets():
        return generic(name)
    raise ValueError(
        f"unknown protocol {name!r}; available protocols: {', '.join(_PROTOCOLS)}; "
        f"or a dataset for the generic protocol: {', '.join(list_datasets())}"
    )
