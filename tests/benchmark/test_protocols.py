"""Protocols on hand-built samples: which pixels count, padding, designed errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmark.protocols import (
    REGIONS,
    Protocol,
    ProtocolEvaluator,
    get_protocol,
    kitti2015,
    list_protocols,
    middlebury,
    predict_padded,
    region_masks,
    sceneflow,
)
from data_loaders import get_dataset, write_fake_layout
from kstereo.metrics import canny_edge_mask
from kstereo.types import StereoSample, collate_samples


def _sample(gt: torch.Tensor, **kw: object) -> StereoSample:
    h, w = gt.shape[-2:]
    s = StereoSample.create(torch.rand(3, h, w), torch.rand(3, h, w), gt, **kw)  # type: ignore[arg-type]
    return collate_samples([s])


class TestRegions:
    def test_kitti2015_regions(self) -> None:
        gt = torch.tensor([[[10.0, 20.0, 0.0, 300.0]]])
        valid = torch.tensor([[[True, True, False, True]]])
        nonocc = torch.tensor([[[True, False, True, True]]])
        obj = torch.tensor([[[1, 0, 1, 1]]], dtype=torch.uint8)
        s = _sample(gt, valid=valid, nonocc=nonocc, extras={"obj_map": obj})
        m = {k: v.flatten().tolist() for k, v in region_masks(kitti2015(), s).items()}
        assert m["all"] == [True, True, False, True]  # no disparity limit (official)
        assert m["noc"] == [True, False, False, True]
        assert m["all_fg"] == [True, False, False, True]
        assert m["all_bg"] == [False, True, False, False]
        assert m["noc_fg"] == [True, False, False, True]
        assert m["noc_bg"] == [False, False, False, False]

    def test_kitti2015_needs_obj_map(self) -> None:
        with pytest.raises(ValueError, match=r"need extras\['obj_map'\].*but the sample has extras \[\]"):
            region_masks(kitti2015(), _sample(torch.ones(1, 2, 2)))

    def test_sceneflow_max_disparity(self) -> None:
        gt = torch.tensor([[[191.9, 192.0, -195.0, float("nan"), 5.0]]])
        m = region_masks(sceneflow(), _sample(gt))
        assert m["all"].flatten().tolist() == [True, False, False, False, True]
        assert set(m) == {"all", "high", "low"}
        assert torch.equal(m["high"] | m["low"], m["all"])

    def test_frequency_edges_come_from_the_whole_ground_truth(self) -> None:
        # A smooth ramp that crosses 192 px has no Canny edge; the |d| < 192 limit must not create one
        # where it cuts the ramp (the paper's mask is Canny of the ground-truth map).
        gt = torch.linspace(150.0, 250.0, 64).expand(1, 16, 64).clone()
        m = region_masks(sceneflow(), _sample(gt))
        assert not canny_edge_mask(gt[None]).any()
        assert not m["high"].any()
        assert torch.equal(m["low"], m["all"])
        assert 0 < int(m["all"].sum()) < gt.numel()
        # a real step inside the counted range is still found
        step = gt.clone()
        step[..., 40:] = 100.0
        high = region_masks(sceneflow(), _sample(step))["high"]
        assert torch.equal(high, canny_edge_mask(step[None]) & region_masks(sceneflow(), _sample(step))["all"])
        assert high.any()

    def test_middlebury_ndisp(self) -> None:
        gt = torch.tensor([[[10.0, 63.9, 64.0, 80.0, float("inf")]]])
        s = _sample(gt, meta={"ndisp": 64})
        assert region_masks(middlebury("Q"), s)["all"].flatten().tolist() == [True, True, False, False, False]
        unknown = _sample(gt, meta={"ndisp": 0})  # 0 = unknown: no limit
        assert region_masks(middlebury("Q"), unknown)["all"].flatten().tolist() == [True, True, True, True, False]

    def test_ndisp_per_image_in_a_batch(self) -> None:
        a = StereoSample.create(torch.rand(3, 1, 3), torch.rand(3, 1, 3), torch.tensor([[[5.0, 15.0, 25.0]]]))
        b = a._replace(meta={**a.meta, "ndisp": 10})
        a = a._replace(meta={**a.meta, "ndisp": 20})
        batch = collate_samples([a, b])
        m = region_masks(middlebury("H"), batch)["all"]
        assert m[:, 0, 0].tolist() == [[True, True, False], [True, False, False]]


class TestPadding:
    @pytest.mark.parametrize(("h", "w"), [(30, 50), (32, 64), (375, 1242), (1, 33)])
    def test_exact_unpad(self, h: int, w: int) -> None:
        left = torch.arange(h * w, dtype=torch.float32).view(1, 1, h, w).expand(1, 3, h, w)
        seen = {}

        def fn(pl: torch.Tensor, pr: torch.Tensor) -> torch.Tensor:
            seen["shape"] = pl.shape
            return pl[:, :1]

        out = predict_padded(fn, left, left, 32)
        assert seen["shape"][-2] % 32 == 0
        assert seen["shape"][-1] % 32 == 0
        assert seen["shape"][-2] - h < 32
        assert seen["shape"][-1] - w < 32
        assert torch.equal(out, left[:, :1])  # the crop returns exactly the original pixels

    def test_split_like_raft_input_padder(self) -> None:
        # 30x50 -> 32x64: 1 row above, 1 below; 7 columns left, 7 right; replicated edges
        left = torch.arange(30 * 50, dtype=torch.float32).view(1, 1, 30, 50).expand(1, 3, 30, 50)
        got = {}
        predict_padded(lambda pl, pr: got.setdefault("x", pl)[:, :1], left, left)
        x = got["x"]
        assert torch.equal(x[0, 0, 0, 7:57], left[0, 0, 0])
        assert torch.equal(x[0, 0, 1, 7:57], left[0, 0, 0])
        assert x[0, 0, 5, 0] == left[0, 0, 4, 0]

    def test_wrong_output_size(self) -> None:
        with pytest.raises(ValueError, match=r"returned size \(16, 32\) for a padded input of \(32, 64\)"):
            predict_padded(lambda pl, pr: pl[:, :1, :16, :32], torch.rand(1, 3, 30, 50), torch.rand(1, 3, 30, 50))


class TestEvaluatorDesignedErrors:
    def test_kitti2015_d1_pooled_and_per_image(self) -> None:
        # frame A: 4 valid px at gt 100 with errors 0, 4 (inlier: 4 % of 100), 6 (outlier), 10 (outlier);
        # one is a car. frame B: 2 valid px at gt 10 with errors 4 (outlier), 1.
        gt_a = torch.full((1, 1, 4), 100.0)
        err_a = torch.tensor([[[0.0, 4.0, 6.0, 10.0]]])
        obj_a = torch.tensor([[[0, 0, 0, 1]]], dtype=torch.uint8)
        nonocc_a = torch.tensor([[[True, True, True, False]]])
        a = _sample(gt_a, nonocc=nonocc_a, extras={"obj_map": obj_a})
        gt_b = torch.full((1, 1, 4), 10.0)
        err_b = torch.tensor([[[4.0, 1.0, 0.0, 0.0]]])
        b = _sample(gt_b, valid=torch.tensor([[[True, True, False, False]]]), extras={"obj_map": torch.zeros(1, 1, 4)})
        ev = ProtocolEvaluator(kitti2015())
        rows_a = ev.update(a, (gt_a + err_a)[None])
        rows_b = ev.update(b, (gt_b + err_b)[None])
        assert rows_a[0]["all"]["d1"] == 50.0
        assert rows_a[0]["noc"]["d1"] == pytest.approx(100 / 3)
        assert rows_a[0]["all_fg"]["d1"] == 100.0
        assert rows_a[0]["all_bg"]["d1"] == pytest.approx(100 / 3)
        assert rows_b[0]["all"]["d1"] == 50.0
        assert math.isnan(rows_b[0]["all_fg"]["d1"])
        s = ev.summary()
        assert s["pooled"]["all"]["d1"] == pytest.approx(100 * 3 / 6)
        assert s["pooled"]["all"]["bad3"] == pytest.approx(100 * 4 / 6)  # what RAFT-Stereo calls D1
        assert s["pooled"]["all"]["epe"] == pytest.approx(25 / 6)
        assert s["image_mean"]["all"]["epe"] == pytest.approx((20 / 4 + 5 / 2) / 2)
        assert s["pooled"]["all_fg"]["n"] == 1.0
        assert s["image_mean"]["all_fg"]["images"] == 1.0

    def test_headline_entries_exist(self) -> None:
        for name in list_protocols():
            p = get_protocol(name)
            ev = ProtocolEvaluator(p)
            for region, metric, reduction in p.headline:
                assert region in p.regions, (name, region)
                assert metric in ev.metric_names, (name, metric)
                assert reduction in ("pooled", "image_mean")


class TestRegistry:
    def test_names(self) -> None:
        assert list_protocols() == [
            "kitti2015",
            "kitti2012",
            "eth3d",
            "middlebury_f",
            "middlebury_h",
            "middlebury_q",
            "sceneflow",
            "motorcycle",
            "aloe",
        ]
        assert get_protocol("KITTI2015").name == "kitti2015"
        assert get_protocol("middlebury").name == "middlebury_h"
        assert get_protocol("middlebury-F").main_threshold == 2.0

    def test_thresholds_per_benchmark(self) -> None:
        assert get_protocol("eth3d").main_threshold == 1.0
        assert get_protocol("kitti2012").main_threshold == 3.0
        assert get_protocol("kitti2012").thresholds[-1] == 5.0
        assert get_protocol("sceneflow").max_disparity == 192.0
        assert get_protocol("middlebury_q").use_ndisp

    def test_unknown(self) -> None:
        with pytest.raises(ValueError, match="unknown protocol 'kitti'; available protocols: kitti2015, kitti2012"):
            get_protocol("kitti")
        with pytest.raises(ValueError, match="resolution must be 'F', 'H' or 'Q', got 'X'"):
            middlebury("X")

    def test_validation(self) -> None:
        with pytest.raises(ValueError, match=r"unknown region\(s\) \['edges'\]"):
            Protocol("x", "x", "test", (1.0,), 1.0, ("all", "edges"))
        with pytest.raises(ValueError, match=r"main_threshold 2.0 not in \(1.0,\)"):
            Protocol("x", "x", "test", (1.0,), 2.0, ("all",))

    def test_with_regions_keeps_order(self) -> None:
        p = get_protocol("eth3d").with_regions("low", "high")
        assert p.regions == ("all", "noc", "high", "low")
        assert p.frequency
        assert all(r in REGIONS for r in p.regions)


# ------------------------------------------------------------------ fake official layouts, end to end

# protocol -> (fake layout kind, write_fake_layout options); motorcycle is the real embedded pair
_LAYOUTS = {
    "kitti2012": ("kitti2012", {"max_disparity": 100.0}),
    "kitti2015": ("kitti2015", {"max_disparity": 100.0}),
    "eth3d": ("eth3d", {}),
    "middlebury_q": ("middlebury_Q", {}),
    "middlebury_h": ("middlebury_H", {}),
    "middlebury_f": ("middlebury_F", {}),
    "sceneflow": ("sceneflow", {"max_disparity": 250.0}),
    "motorcycle": (None, {}),
    "middlebury2014": ("middlebury2014", {}),  # no protocol of its own: the generic one
}


def _designed_error(gt: torch.Tensor, index: int) -> torch.Tensor:
    """Frame 0: 0.25 px on even columns, 4.5 px on odd ones; frame 1: 2.5 px; plus 20 px on the first row.

    No error sits on a threshold (0.5, 1, 2, 3, 4, 5), where float32 rounding of ``gt + err`` would decide.
    """
    err = torch.full_like(gt, 2.5)
    if index == 0:
        err[..., 0::2] = 0.25
        err[..., 1::2] = 4.5
    err[..., 0, :] = 20.0
    return err


def _reference(gt: np.ndarray, err: np.ndarray, mask: np.ndarray, thresholds: tuple[float, ...]) -> dict:
    """Metrics of one mask computed directly with numpy (the definitions, not the library)."""
    e, d = err[mask], gt[mask]
    n = e.size
    out = {"n": float(n), "epe": e.mean() if n else math.nan, "rmse": math.sqrt((e**2).mean()) if n else math.nan}
    for k in thresholds:
        out[f"bad{k:g}"] = 100.0 * (e > k).mean() if n else math.nan
    out["d1"] = 100.0 * ((e > 3) & (e > 0.05 * np.abs(d))).mean() if n else math.nan
    return out


def _masks(name: str, s: StereoSample) -> dict[str, np.ndarray]:
    """Each protocol's counted pixels as its docstring states them, with numpy."""
    gt = s.disparity[0].numpy()
    base = s.valid[0].numpy() & np.isfinite(gt)
    if name == "sceneflow":
        base &= np.abs(gt) < 192
    if name.startswith("middlebury_"):
        base &= gt < s.meta["ndisp"]
    masks = {"all": base, "noc": base & s.nonocc[0].numpy()}
    if name == "kitti2015":
        fg = s.extras["obj_map"][0].numpy() > 0
        masks.update(all_fg=base & fg, all_bg=base & ~fg, noc_fg=masks["noc"] & fg, noc_bg=masks["noc"] & ~fg)
    return masks


@pytest.mark.parametrize("name", list(_LAYOUTS))
def test_designed_errors_on_fake_layouts(name: str, tmp_path: Path) -> None:
    from benchmark.methods import PredictionsMethod
    from benchmark.predictions import flat_name, frame_name, write_prediction
    from benchmark.runner import run_benchmark

    protocol = get_protocol(name)
    kind, options = _LAYOUTS[name]
    kwargs = dict(protocol.dataset_kwargs)
    root = None
    if kind is not None:
        root = write_fake_layout(kind, tmp_path / "data", num_frames=2, **options).root
    if name.startswith("middlebury_"):  # an ndisp below the largest disparity, so that the limit matters
        kwargs["transform"] = lambda s: s._replace(meta={**s.meta, "ndisp": 9})
    dataset = get_dataset(protocol.dataset, root, split=protocol.split, **kwargs)
    preds = tmp_path / "preds"
    preds.mkdir()
    expected_frames = []
    for i in range(len(dataset)):
        s = dataset[i]
        err = _designed_error(s.disparity, i)
        write_prediction(preds / f"{flat_name(frame_name(s.meta, i))}.pfm", s.disparity + err)
        gt, e = s.disparity[0].numpy().astype(np.float64), err[0].numpy().astype(np.float64)
        expected_frames.append({r: (gt, e, m) for r, m in _masks(name, s).items()})
    result = run_benchmark(dataset, [PredictionsMethod(preds, "designed")], protocol, progress=False)
    summary = result.summary["methods"][0]["metrics"]
    names = ("epe", "rmse", *(f"bad{k:g}" for k in protocol.thresholds), *(("d1",) if protocol.d1 else ()))
    checked = 0
    for region in (r for r in protocol.regions if r not in ("high", "low")):
        per_image = [_reference(*f[region], protocol.thresholds) for f in expected_frames]
        pooled = _reference(
            np.concatenate([f[region][0][f[region][2]] for f in expected_frames]),
            np.concatenate([f[region][1][f[region][2]] for f in expected_frames]),
            np.ones(sum(int(f[region][2].sum()) for f in expected_frames), dtype=bool),
            protocol.thresholds,
        )
        assert summary["pooled"][region]["n"] == pooled["n"], region
        for metric in names:
            assert summary["pooled"][region][metric] == pytest.approx(pooled[metric], rel=1e-5, nan_ok=True), (
                region,
                metric,
            )
            means = [p[metric] for p in per_image if p["n"] > 0]
            mean = sum(means) / len(means) if means else math.nan
            assert summary["image_mean"][region][metric] == pytest.approx(mean, rel=1e-5, nan_ok=True), (region, metric)
            checked += 1
        for f, rec in zip(per_image, (r for r in result.frames), strict=True):
            assert rec["metrics"][region]["epe"] == pytest.approx(f["epe"], rel=1e-5, nan_ok=True)
    assert checked >= len(names)
    # the limits of the protocol really removed pixels where they apply
    total_valid = sum(int(dataset[i].valid.sum()) for i in range(len(dataset)))
    counted = summary["pooled"]["all"]["n"]
    if name in ("sceneflow",) or name.startswith("middlebury_"):
        assert 0 < counted < total_valid
    else:
        assert counted == total_valid
    if "noc" in protocol.regions and name not in ("motorcycle", "middlebury2014"):  # no occlusion masks
        assert summary["pooled"]["noc"]["n"] < counted


def test_generic_protocol_for_datasets_without_one() -> None:
    from benchmark.protocols import generic

    p = get_protocol("middlebury2014")
    assert p == generic("middlebury2014")
    assert p.dataset == "middlebury2014"
    assert p.split == "train"
    assert p.regions == ("all", "noc")
    assert p.max_disparity is None
    assert not p.use_ndisp
    assert p.d1
    assert get_protocol("things").dataset == "things"
    message = r"unknown protocol 'kitti'; available protocols: .*generic protocol: .*things"
    with pytest.raises(ValueError, match=message):
        get_protocol("kitti")
