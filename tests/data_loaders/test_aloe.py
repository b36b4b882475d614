"""The embedded Middlebury 2006 Aloe pair: files, scales, the block rule of the ground truth, registry, protocol."""

from __future__ import annotations

import fnmatch
import hashlib
import re
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F
from PIL import Image

from benchmark.protocols import get_protocol, motorcycle
from data_loaders import AloeDataset, get_dataset, load_aloe
from data_loaders.aloe import ALOE_DIR, _downsample_disparity

REPO = Path(__file__).resolve().parents[2]
FILES = ("aloeL.jpg", "aloeR.jpg", "aloeGT.png")
SIZES = {1.0: (1110, 1282), 0.5: (555, 641), 1 / 3: (370, 427)}
NDISP = {1.0: 212, 0.5: 106, 1 / 3: 71}


def _pil_rgb(name: str) -> np.ndarray:
    """An embedded image decoded by Pillow (not OpenCV, which the loader uses), float in [0, 1], (H, W, 3)."""
    with Image.open(ALOE_DIR / name) as im:
        return np.asarray(im.convert("RGB"), dtype=np.float32) / 255.0


def _pil_gt() -> np.ndarray:
    with Image.open(ALOE_DIR / "aloeGT.png") as im:
        assert im.mode == "L", f"aloeGT.png should be 8-bit grayscale, got mode {im.mode}"
        return np.asarray(im)


@pytest.mark.parametrize("scale", list(SIZES), ids=["full", "half", "third"])
def test_shapes_dtypes_and_meta(scale: float) -> None:
    s = load_aloe(scale)
    h, w = SIZES[scale]
    assert s.left.shape == s.right.shape == (3, h, w)
    assert s.left.dtype == s.right.dtype == torch.float32
    assert s.disparity.shape == s.valid.shape == s.nonocc.shape == (1, h, w)
    assert s.disparity.dtype == torch.float32
    assert s.valid.dtype == s.nonocc.dtype == torch.bool
    assert float(s.left.min()) >= 0.0 and float(s.left.max()) <= 1.0, (float(s.left.min()), float(s.left.max()))
    assert bool(s.nonocc.all()), "no occlusion mask ships: nonocc should be all true"
    assert bool((s.disparity[~s.valid] == 0).all()), "unknown disparities should be 0"
    assert float(s.disparity[s.valid].min()) > 0
    assert float(s.disparity[s.valid].max()) < s.meta["ndisp"]
    assert s.meta == {"dataset": "middlebury2006", "scene": "Aloe", "ndisp": NDISP[scale], "split": "train"}
    assert s.extras == {}


def test_full_size_is_the_files_as_decoded_by_pillow() -> None:
    s = load_aloe(1.0)
    for view, name in ((s.left, "aloeL.jpg"), (s.right, "aloeR.jpg")):
        ref = torch.from_numpy(_pil_rgb(name)).permute(2, 0, 1)
        # two JPEG decoders may round a few pixels differently; the channel order must be RGB
        torch.testing.assert_close(view, ref, rtol=0, atol=2 / 255)
        swapped = float((view - ref.flip(0)).abs().mean())
        assert swapped > 10 / 255, f"{name}: BGR and RGB barely differ ({swapped}); the order check is void"
    gt = _pil_gt()
    assert gt.shape == (1110, 1282)
    np.testing.assert_array_equal(s.disparity[0].numpy(), gt.astype(np.float32))
    np.testing.assert_array_equal(s.valid[0].numpy(), gt > 0)
    assert float(s.valid.float().mean()) == pytest.approx(1 - 0.0345, abs=5e-4)
    assert int(gt.max()) == 211


@pytest.mark.parametrize(("scale", "k"), [(0.5, 2), (1 / 3, 3)], ids=["half", "third"])
def test_reduced_images_are_the_block_means_of_the_full_size(scale: float, k: int) -> None:
    full, small = load_aloe(1.0), load_aloe(scale)
    h, w = SIZES[scale]
    expected = F.avg_pool2d(full.left[None, :, : h * k, : w * k], k)[0]
    torch.testing.assert_close(small.left, expected, rtol=0, atol=1e-5)
    expected = F.avg_pool2d(full.right[None, :, : h * k, : w * k], k)[0]
    torch.testing.assert_close(small.right, expected, rtol=0, atol=1e-5)


def _warp_right(right: np.ndarray, disparity: np.ndarray) -> np.ndarray:
    """Left view rebuilt from the right one: ``right(y, x - d)``, linear along each row."""
    xs = np.arange(right.shape[1], dtype=np.float64)
    return np.stack([np.interp(xs - d, xs, row) for row, d in zip(right, disparity, strict=True)])


def test_half_size_ground_truth_has_the_right_scale() -> None:
    """Warping the right view by the ground truth rebuilds the left better than by 0.9 or 1.1 times it."""
    s = load_aloe(0.5)
    left = s.left.mean(0).numpy() * 255
    right = s.right.mean(0).numpy() * 255
    d = s.disparity[0].numpy().astype(np.float64)
    xs = np.arange(d.shape[1])
    counted = s.valid[0].numpy() & (xs[None, :] - 1.1 * d >= 0)  # the same pixels for every factor
    error = {f: float(np.median(np.abs(_warp_right(right, d * f) - left)[counted])) for f in (0.9, 1.0, 1.1)}
    assert error[1.0] < 5.0, error
    assert error[0.9] > 2 * error[1.0], error
    assert error[1.1] > 2 * error[1.0], error


def test_block_rule_by_hand() -> None:
    # 5 x 7 with k = 2: 2 x 3 blocks; the last row and column do not fill a block and are dropped.
    gt = np.array(
        [
            [10, 10, 20, 20, 7, 8, 99],
            [11, 11, 20, 20, 8, 7, 99],
            [30, 31, 40, 0, 5, 50, 99],
            [30, 30, 40, 40, 5, 50, 99],
            [99, 99, 99, 99, 99, 99, 99],
        ],
        dtype=np.uint8,
    )
    d, v = _downsample_disparity(gt, 2)
    assert d.shape == v.shape == (2, 3)
    assert d.dtype == np.float32 and v.dtype == np.bool_
    assert v.tolist() == [[True, True, True], [True, False, False]]
    # (10 + 10 + 11 + 11) / 4 / 2; a flat block; spread exactly 1; 30/31 spread 1;
    # an unknown pixel (the 0 at row 2); a depth edge (5 | 50): unknown, never blended
    np.testing.assert_array_equal(d, np.array([[5.25, 10.0, 3.75], [30.25 / 2, 0.0, 0.0]], dtype=np.float32))


def test_block_rule_k3_and_spread_limit() -> None:
    gt = np.full((3, 7), 12, dtype=np.uint8)
    gt[0, 0] = 14  # spread 2 in the first block: unknown
    gt[1, 4] = 13  # spread 1 in the second block: kept
    d, v = _downsample_disparity(gt, 3)
    assert v.tolist() == [[False, True]]
    np.testing.assert_allclose(d, [[0.0, (12 * 8 + 13) / 9 / 3]], rtol=1e-6)


def test_reduced_ground_truth_follows_the_block_rule_on_the_file() -> None:
    gt = _pil_gt().astype(np.float64)
    s = load_aloe(0.5)
    blocks = gt[:1110, :1282].reshape(555, 2, 641, 2)
    expected_valid = (blocks > 0).all(axis=(1, 3)) & (np.ptp(blocks, axis=(1, 3)) <= 1)
    np.testing.assert_array_equal(s.valid[0].numpy(), expected_valid)
    np.testing.assert_allclose(
        s.disparity[0].numpy()[expected_valid], blocks.mean(axis=(1, 3))[expected_valid] / 2, rtol=0, atol=1e-5
    )


@pytest.mark.parametrize("scale", [0.25, 2, 0.3, 0.0, True])
def test_refused_scale_names_what_is_accepted(scale: object) -> None:
    message = f"Aloe: scale must be 1.0 (full size), 0.5 (half) or 1/3 (a third), got {scale!r}"
    with pytest.raises(ValueError, match=re.escape(message)):
        load_aloe(scale)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=re.escape(message)):
        AloeDataset(scale)  # type: ignore[arg-type]


def test_third_accepts_a_rounded_one_third() -> None:
    assert AloeDataset(0.3333333).scale == 1 / 3
    assert AloeDataset(1).scale == 1.0


def test_dataset_protocol_and_repr() -> None:
    ds = AloeDataset(transform=lambda s: s._replace(left=s.left.flip(-1)))
    assert len(ds) == 1
    assert ds.dense_ground_truth is False
    torch.testing.assert_close(ds[-1].left, load_aloe().left.flip(-1))
    with pytest.raises(IndexError, match=re.escape("AloeDataset: index 1 out of range for 1 sample")):
        ds[1]
    assert repr(AloeDataset()) == "AloeDataset(scale=0.5, frames=1)"
    assert repr(AloeDataset(1 / 3)) == "AloeDataset(scale=1/3, frames=1)"
    assert repr(AloeDataset(1.0)) == "AloeDataset(scale=1.0, frames=1)"


def test_samples_do_not_share_memory_with_the_cache() -> None:
    a = load_aloe()
    reference = a.left.clone(), a.disparity.clone(), a.valid.clone()
    a.left.zero_()
    a.disparity.zero_()
    a.valid.zero_()
    b = load_aloe()
    assert torch.equal(b.left, reference[0]), "an in-place edit of a sample changed the cached images"
    assert torch.equal(b.disparity, reference[1]), "an in-place edit of a sample changed the cached disparity"
    assert torch.equal(b.valid, reference[2]), "an in-place edit of a sample changed the cached mask"


def test_registry_entry() -> None:
    ds = get_dataset("aloe")
    assert isinstance(ds, AloeDataset)
    assert ds.scale == 0.5
    assert get_dataset("ALOE", scale=1.0)[0].left.shape == (3, 1110, 1282)
    with pytest.raises(ValueError, match=re.escape("dataset 'aloe' has no split 'test'; its splits: train")):
        get_dataset("aloe", split="test")
    with pytest.raises(ValueError, match=re.escape("unknown option(s) size; valid options: scale, transform")):
        get_dataset("aloe", size=2)


def test_protocol_entry() -> None:
    p = get_protocol("aloe")
    assert (p.name, p.dataset, p.split) == ("aloe", "aloe", "train")
    m = motorcycle()
    # scored like Motorcycle: same regions, thresholds, main threshold and headline
    assert p.regions == m.regions == ("all", "high", "low")
    assert p.thresholds == m.thresholds == (1.0, 2.0, 3.0)
    assert p.main_threshold == m.main_threshold == 2.0
    assert p.headline == m.headline
    assert p.max_disparity is None
    assert p.search_disparity(load_aloe().meta) is None  # SGBM keeps its default range, as on Motorcycle


def test_files_match_the_readme_checksums() -> None:
    readme = (ALOE_DIR / "README.md").read_text(encoding="utf-8")
    listed = dict(re.findall(r"^\| `([^`]+)` \| `([0-9a-f]{64})` \|$", readme, flags=re.MULTILINE))
    assert sorted(listed) == sorted(FILES), f"the README lists checksums of {sorted(listed)}"
    for name, digest in listed.items():
        actual = hashlib.sha256((ALOE_DIR / name).read_bytes()).hexdigest()
        assert actual == digest, f"{name}: sha256 {actual}, the README says {digest}"


def test_files_are_package_data() -> None:
    tomllib = pytest.importorskip("tomllib" if sys.version_info >= (3, 11) else "tomli")
    config = tomllib.loads((REPO / "pyproject.toml").read_text(encoding="utf-8"))
    patterns = config["tool"]["setuptools"]["package-data"]["data_loaders"]
    package = REPO / "data_loaders"
    for path in sorted(ALOE_DIR.iterdir()):
        relative = path.relative_to(package).as_posix()
        assert any(fnmatch.fnmatch(relative, p) for p in patterns), f"{relative} is not in package-data {patterns}"
