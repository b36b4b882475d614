"""Small fake datasets in the official layouts, made of synthetic scenes.

[`write_fake_layout`][data_loaders.fake_layouts.write_fake_layout] writes a few frames of a dataset (KITTI 2012/2015,
ETH3D, MiddEval3 at F/H/Q, Middlebury 2014, Scene Flow) exactly as the official archives lay them out, in the
official file formats, from [`data_loaders.synthetic`][data_loaders.synthetic] scenes. The loaders' tests run on them,
and they let anyone try the data pipeline or the benchmark harness without downloading anything:

    >>> import tempfile
    >>> from data_loaders import get_dataset
    >>> layout = write_fake_layout("kitti2015", tempfile.mkdtemp(), num_frames=3)
    >>> ds = get_dataset(layout.dataset, layout.root, split="train")
    >>> len(ds), ds[0].meta["dataset"]
    (3, 'kitti2015')

What is written mimics each dataset's ground truth: KITTI's is sparse (about 70 % of the pixels,
16-bit PNG, so quantized to 1/256 px) with an ``obj_map`` of the scene's shapes; Middlebury's and
ETH3D's are dense PFM with about 10 % unknown (``inf``) pixels and an occlusion mask from the
scene's exact ``nonocc``; Scene Flow's is dense for both views. Images are 8-bit PNG (ETH3D:
grayscale). `FakeLayout.expected` holds, per frame, the sample a correct loader must return.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from data_loaders.formats import (
    MiddleburyCalib,
    PathLike,
    write_image,
    write_kitti_disparity,
    write_kitti_obj_map,
    write_middlebury_calib,
    write_occlusion_mask,
    write_pfm,
)
from data_loaders.middlebury import MIDDEVAL3_TEST_SCENES, MIDDEVAL3_TRAINING_SCENES, MIDDLEBURY2014_SCENES
from data_loaders.synthetic import SyntheticScene, render_scene, scene_seed
from kstereo.types import StereoSample

__all__ = ["ETH3D_TEST_SCENES", "ETH3D_TRAINING_SCENES", "FAKE_LAYOUT_KINDS", "FakeLayout", "write_fake_layout"]

#: The layouts [`write_fake_layout`][data_loaders.fake_layouts.write_fake_layout] can write.
FAKE_LAYOUT_KINDS: tuple[str, ...] = (
    "kitti2012",
    "kitti2015",
    "eth3d",
    "middlebury_F",
    "middlebury_H",
    "middlebury_Q",
    "middlebury2014",
    "sceneflow",
)
#: ETH3D two-view training scene names (the first ``num_frames`` are used).
ETH3D_TRAINING_SCENES: tuple[str, ...] = (
    "delivery_area_1l",
    "delivery_area_1s",
    "electro_1l",
    "electro_1s",
    "facade_1s",
    "forest_1s",
    "playground_1l",
    "terrace_1s",
    "terrains_1l",
)
#: ETH3D two-view test scene names.
ETH3D_TEST_SCENES: tuple[str, ...] = ("lakeside_1l", "lakeside_1s", "storage_room_1l", "tunnel_1l", "tunnel_1s")


@dataclass(frozen=True)
class FakeLayout:
    """What [`write_fake_layout`][data_loaders.fake_layouts.write_fake_layout] wrote.

    Attributes:
        kind: the layout kind.
        root: the dataset root to give the loader.
        dataset: the [`data_loaders.get_dataset`][data_loaders.registry.get_dataset] name that reads it.
        expected: ``(split, scene) -> sample`` — what the loader must return for each frame
            (``scene`` is ``meta["scene"]``), with the quantization of the file formats applied.

    Examples:
        >>> import tempfile
        >>> layout = write_fake_layout("eth3d", tempfile.mkdtemp(), num_frames=1, height=8, width=12)
        >>> layout.dataset, sorted(layout.expected)
        ('eth3d', [('test', 'lakeside_1l'), ('train', 'delivery_area_1l')])
    """

    kind: str
    root: Path
    dataset: str
    expected: dict[tuple[str, str], StereoSample] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------- helpers


def _quantized(image: torch.Tensor) -> torch.Tensor:
    """What write_image + read_image give back for an image."""
    u8 = np.clip(np.rint(image.numpy().astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
    out = u8.astype(np.float32) / 255.0
    if out.shape[0] == 1:
        out = np.repeat(out, 3, axis=0)
    return torch.from_numpy(np.ascontiguousarray(out))


def _gray(image: torch.Tensor) -> torch.Tensor:
    weights = torch.tensor([0.299, 0.587, 0.114]).view(3, 1, 1)
    return (image * weights).sum(0, keepdim=True)


def _mask(scene: SyntheticScene, keep: float, salt: int) -> np.ndarray:
    """A deterministic random subset of the pixels (a fraction ``keep``)."""
    h, w = scene.sample.left.shape[-2:]
    g = torch.Generator().manual_seed(salt)
    return (torch.rand(h, w, generator=g) < keep).numpy()


def _np(t: torch.Tensor) -> np.ndarray:
    return t[0].numpy()


def _calib(scene: SyntheticScene, ndisp: int) -> MiddleburyCalib:
    h, w = scene.sample.left.shape[-2:]
    f = 1.2 * w
    d = scene.sample.disparity
    return MiddleburyCalib(
        cam0=((f, 0.0, (w - 1) / 2), (0.0, f, (h - 1) / 2), (0.0, 0.0, 1.0)),
        cam1=((f, 0.0, (w - 1) / 2 + 2.0), (0.0, f, (h - 1) / 2), (0.0, 0.0, 1.0)),
        doffs=2.0,
        baseline=193.0,
        width=w,
        height=h,
        ndisp=ndisp,
        isint=0,
        vmin=float(math.floor(float(d.min()))),
        vmax=float(math.ceil(float(d.max()))),
        dyavg=0.0,
        dymax=0.0,
    )


def _dense_gt(
    scene: SyntheticScene, folder: Path, disp_name: str, mask_name: str | None, salt: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Write a PFM disparity with ~10 % unknown (inf) pixels and, optionally, the occlusion mask."""
    s = scene.sample
    valid = _mask(scene, 0.9, salt)
    disp = _np(s.disparity)
    write_pfm(folder / disp_name, np.where(valid, disp, np.inf))
    nonocc = _np(s.nonocc) & valid
    if mask_name is not None:
        write_occlusion_mask(folder / mask_name, nonocc, known=valid)
    return np.where(valid, disp, 0).astype(np.float32), valid, nonocc


def _expected(
    left: torch.Tensor,
    right: torch.Tensor,
    meta: dict[str, object],
    disparity: np.ndarray | None = None,
    valid: np.ndarray | None = None,
    nonocc: np.ndarray | None = None,
    extras: dict[str, torch.Tensor] | None = None,
) -> StereoSample:
    def m(a: np.ndarray | None) -> torch.Tensor | None:
        return None if a is None else torch.from_numpy(np.ascontiguousarray(a)).unsqueeze(0)

    return StereoSample.create(left, right, m(disparity), m(valid), m(nonocc), meta=meta, extras=extras)


def _meta(dataset: str, scene: str, ndisp: int, split: str) -> dict[str, object]:
    return {"dataset": dataset, "scene": scene, "ndisp": ndisp, "split": split}


# --------------------------------------------------------------------------------------------- writers

_Render = Callable[[int], SyntheticScene]


def _write_kitti(kind: str, root: Path, n: int, render: _Render) -> dict[tuple[str, str], StereoSample]:
    is2015 = kind == "kitti2015"
    left_dir, right_dir = ("image_2", "image_3") if is2015 else ("colored_0", "colored_1")
    occ_dir, noc_dir = ("disp_occ_0", "disp_noc_0") if is2015 else ("disp_occ", "disp_noc")
    expected = {}
    index = 0
    for split, folder in (("train", "training"), ("test", "testing")):
        base = root / folder
        dirs = [left_dir, right_dir]
        if split == "train":
            dirs += [occ_dir, noc_dir, "obj_map"] if is2015 else [occ_dir, noc_dir]
        for d in dirs:
            (base / d).mkdir(parents=True, exist_ok=True)
        for i in range(n):
            scene = render(index)
            nxt = render(index + 1000)  # the "_11" frame: the next time step, not a stereo pair with GT
            index += 1
            s = scene.sample
            name = f"{i:06d}_10"
            write_image(base / left_dir / f"{name}.png", s.left)
            write_image(base / right_dir / f"{name}.png", s.right)
            write_image(base / left_dir / f"{i:06d}_11.png", nxt.sample.left)
            write_image(base / right_dir / f"{i:06d}_11.png", nxt.sample.right)
            meta = _meta(kind, name, 0, split)
            left, right = _quantized(s.left), _quantized(s.right)
            if split == "test":
                expected[(split, name)] = _expected(left, right, meta)
                continue
            valid = _mask(scene, 0.7, index)
            disp = _np(s.disparity)
            write_kitti_disparity(base / occ_dir / f"{name}.png", disp, valid)
            noc = valid & _np(s.nonocc)
            write_kitti_disparity(base / noc_dir / f"{name}.png", disp, noc)
            raw = np.maximum(np.rint(disp.astype(np.float64) * 256), 1)
            read_back = np.where(valid, raw.astype(np.float32) / 256.0, 0).astype(np.float32)
            extras = {}
            if is2015:
                ids = np.clip(_np(scene.layers_left), 0, 255)
                write_kitti_obj_map(base / "obj_map" / f"{name}.png", ids)
                extras["obj_map"] = torch.from_numpy(ids > 0).unsqueeze(0)
            expected[(split, name)] = _expected(left, right, meta, read_back, valid, noc, extras)
    return expected


def _write_eth3d(root: Path, n: int, render: _Render, gt_beside: bool) -> dict[tuple[str, str], StereoSample]:
    expected = {}
    index = 0
    for split, folder, names in (
        ("train", "two_view_training", ETH3D_TRAINING_SCENES),
        ("test", "two_view_test", ETH3D_TEST_SCENES),
    ):
        for name in names[: max(0, n)]:
            scene = render(index)
            index += 1
            s = scene.sample
            d = root / folder / name
            d.mkdir(parents=True, exist_ok=True)
            gray_l, gray_r = _gray(s.left), _gray(s.right)
            write_image(d / "im0.png", gray_l)
            write_image(d / "im1.png", gray_r)
            ndisp = math.ceil(float(s.disparity.max())) + 4
            write_middlebury_calib(d / "calib.txt", _calib(scene, ndisp))
            meta = _meta("eth3d", name, ndisp, split)
            left, right = _quantized(gray_l), _quantized(gray_r)
            if split == "test":
                expected[(split, name)] = _expected(left, right, meta)
                continue
            gt = d if gt_beside else root / "two_view_training_gt" / name
            gt.mkdir(parents=True, exist_ok=True)
            disp, valid, nonocc = _dense_gt(scene, gt, "disp0GT.pfm", "mask0nocc.png", index)
            expected[(split, name)] = _expected(left, right, meta, disp, valid, nonocc)
    return expected


def _write_middeval3(root: Path, resolution: str, n: int, render: _Render) -> dict[tuple[str, str], StereoSample]:
    expected = {}
    index = 0
    for split, folder, names in (
        ("train", f"training{resolution}", MIDDEVAL3_TRAINING_SCENES),
        ("test", f"test{resolution}", MIDDEVAL3_TEST_SCENES),
    ):
        for name in names[: max(0, n)]:
            scene = render(index)
            index += 1
            s = scene.sample
            d = root / folder / name
            d.mkdir(parents=True, exist_ok=True)
            write_image(d / "im0.png", s.left)
            write_image(d / "im1.png", s.right)
            ndisp = math.ceil(float(s.disparity.max())) + 4
            write_middlebury_calib(d / "calib.txt", _calib(scene, ndisp))
            meta = _meta(f"middlebury_{resolution}", name, ndisp, split)
            left, right = _quantized(s.left), _quantized(s.right)
            if split == "test":
                expected[(split, name)] = _expected(left, right, meta)
                continue
            disp, valid, nonocc = _dense_gt(scene, d, "disp0GT.pfm", "mask0nocc.png", index)
            expected[(split, name)] = _expected(left, right, meta, disp, valid, nonocc)
    return expected


def _write_middlebury2014(root: Path, n: int, render: _Render) -> dict[tuple[str, str], StereoSample]:
    expected = {}
    names = [(n_, "train") for n_ in MIDDLEBURY2014_SCENES["train"][: max(0, n)]]
    names += [(MIDDLEBURY2014_SCENES["additional"][0], "additional")]
    for index, (name, split) in enumerate(names):
        scene = render(index)
        s = scene.sample
        ndisp = math.ceil(float(s.disparity.max())) + 4
        exposure = (s.right * 0.6).clamp(0, 1)  # im1E: another exposure
        lighting = s.right.clamp(0, 1) ** 0.6  # im1L: another lighting
        for calibration in ("perfect", "imperfect"):
            folder = f"{name}-{calibration}"
            d = root / folder
            d.mkdir(parents=True, exist_ok=True)
            write_image(d / "im0.png", s.left)
            write_image(d / "im1.png", s.right)
            write_image(d / "im1E.png", exposure)
            write_image(d / "im1L.png", lighting)
            calib = _calib(scene, ndisp)
            if calibration == "imperfect":
                (f, z, cx), (z2, fy, cy), last = calib.cam1
                calib = replace(calib, cam1=((f, z, cx), (z2, fy, cy + 0.5), last), dyavg=0.2)
            write_middlebury_calib(d / "calib.txt", calib)
            disp, valid, _ = _dense_gt(scene, d, "disp0.pfm", None, 7 * index + 1)
            valid_r = _mask(scene, 0.9, 7 * index + 2)
            disp_r = _np(s.extras["disparity_right"])
            write_pfm(d / "disp1.pfm", np.where(valid_r, disp_r, np.inf))
            extras = {
                "disparity_right": torch.from_numpy(np.where(valid_r, disp_r, 0).astype(np.float32)).unsqueeze(0),
                "valid_right": torch.from_numpy(valid_r).unsqueeze(0),
            }
            for right_name, right in (("im1", s.right), ("im1E", exposure), ("im1L", lighting)):
                key = folder if right_name == "im1" else f"{folder}/{right_name}"
                meta = _meta("middlebury2014", key, ndisp, split)
                expected[(split, key)] = _expected(
                    _quantized(s.left), _quantized(right), meta, disp, valid, None, extras
                )
    return expected


def _final_pass(x: torch.Tensor) -> torch.Tensor:
    """The fake final pass: the clean image with a horizontal blur and a gamma (same geometry)."""
    padded = torch.nn.functional.pad(x[None], (1, 1, 0, 0), mode="replicate")[0]
    blurred = 0.25 * padded[:, :, :-2] + 0.5 * padded[:, :, 1:-1] + 0.25 * padded[:, :, 2:]
    return blurred.clamp(0, 1) ** 0.8


def _write_sceneflow(root: Path, n: int, render: _Render) -> dict[tuple[str, str], StereoSample]:
    expected = {}
    sequences = [
        ("FlyingThings3D", "train", "TRAIN/A/0000", 6),
        ("FlyingThings3D", "train", "TRAIN/B/0001", 6),
        ("FlyingThings3D", "train", "TRAIN/C/0002", 6),
        ("FlyingThings3D", "test", "TEST/A/0000", 6),
        ("Monkaa", "train", "a_rain_of_stones_x2", 0),
        ("Driving", "train", "15mm_focallength/scene_forwards/fast", 1),
    ]
    index = 0
    for subset, split, seq, first in sequences:
        base = root / subset
        for sub in ("frames_cleanpass", "frames_finalpass", "disparity"):
            for view in ("left", "right"):
                (base / sub / seq / view).mkdir(parents=True, exist_ok=True)
        for frame in range(first, first + n):
            scene = render(index)
            index += 1
            s = scene.sample
            stem = f"{frame:04d}"
            write_pfm(base / "disparity" / seq / "left" / f"{stem}.pfm", _np(s.disparity))
            write_pfm(base / "disparity" / seq / "right" / f"{stem}.pfm", _np(s.extras["disparity_right"]))
            for pass_dir in ("frames_cleanpass", "frames_finalpass"):
                final = pass_dir == "frames_finalpass"
                left, right = (_final_pass(s.left), _final_pass(s.right)) if final else (s.left, s.right)
                write_image(base / pass_dir / seq / "left" / f"{stem}.png", left)
                write_image(base / pass_dir / seq / "right" / f"{stem}.png", right)
                name = f"{subset}/{pass_dir}/{seq}/{stem}"
                expected[(split, name)] = _expected(
                    _quantized(left),
                    _quantized(right),
                    _meta("sceneflow", name, 0, split),
                    _np(s.disparity),
                    np.ones(s.disparity.shape[-2:], dtype=bool),
                    None,
                    dict(s.extras),
                )
    return expected


# --------------------------------------------------------------------------------------------- entry


def write_fake_layout(
    kind: str,
    root: PathLike,
    *,
    num_frames: int = 2,
    height: int = 48,
    width: int = 64,
    seed: int = 0,
    max_disparity: float | None = None,
    gt_beside: bool = False,
) -> FakeLayout:
    """Write a small fake dataset in an official layout.

    Each kind writes both splits where the dataset has them (test splits without ground truth):

    - ``kitti2012`` / ``kitti2015``: ``num_frames`` training and test pairs ``000000_10.png``, ...,
      plus the ``*_11.png`` next-time-step frames the loaders must skip.
    - ``eth3d``: ``num_frames`` training scenes (GT in ``two_view_training_gt/``, or beside the
      images with ``gt_beside=True``) and ``num_frames`` test scenes; grayscale images.
    - ``middlebury_F`` / ``_H`` / ``_Q``: ``num_frames`` scenes in ``training<res>/`` and
      ``test<res>/`` (several resolutions can share one root, as in ``MiddEval3``).
    - ``middlebury2014``: ``num_frames`` scenes of the ``train`` split and one of ``additional``,
      each as ``-perfect`` and ``-imperfect``, with ``im1E``/``im1L`` and ``disp0``/``disp1``.
    - ``sceneflow``: FlyingThings3D (``TRAIN/A,B,C`` and ``TEST/A``), Monkaa and Driving,
      ``num_frames`` frames per sequence, clean and final pass, left and right disparities.

    Args:
        kind: one of `FAKE_LAYOUT_KINDS`.
        root: folder to write into (created if missing; existing files are overwritten).
        num_frames: frames (scenes) per split or sequence.
        height: image height.
        width: image width.
        seed: seed of the synthetic scenes.
        max_disparity: largest disparity (default ``width / 4``; at most 255 for KITTI).
        gt_beside: ETH3D only: put the ground truth beside the images.

    Returns:
        A [`FakeLayout`][data_loaders.fake_layouts.FakeLayout] with the root to load and the samples a loader must
        return.

    Raises:
        ValueError: for an unknown kind or a non-positive size or frame count.

    Examples:
        >>> import tempfile
        >>> layout = write_fake_layout("middlebury_H", tempfile.mkdtemp(), num_frames=1, height=24, width=32)
        >>> layout.dataset, sorted(layout.expected)
        ('middlebury_H', [('test', 'Australia'), ('train', 'Adirondack')])
        >>> sorted(p.name for p in (layout.root / "trainingH" / "Adirondack").iterdir())
        ['calib.txt', 'disp0GT.pfm', 'im0.png', 'im1.png', 'mask0nocc.png']
    """
    if kind not in FAKE_LAYOUT_KINDS:
        raise ValueError(f"write_fake_layout: unknown kind {kind!r}; expected one of {', '.join(FAKE_LAYOUT_KINDS)}")
    if not isinstance(num_frames, int) or num_frames < 1:
        raise ValueError(f"write_fake_layout: expected num_frames >= 1, got {num_frames!r}")
    if not (isinstance(height, int) and isinstance(width, int)) or height < 2 or width < 2:
        raise ValueError(f"write_fake_layout: expected integer height and width >= 2, got {height!r} and {width!r}")
    top = max(2.0, width / 4) if max_disparity is None else float(max_disparity)
    if kind.startswith("kitti") and top > 255:
        raise ValueError(f"write_fake_layout: KITTI PNGs hold disparities up to 255.99, got max_disparity={top}")
    path = Path(os.fspath(root))
    path.mkdir(parents=True, exist_ok=True)

    def render(index: int) -> SyntheticScene:
        return render_scene(
            height, width, max_disparity=top, min_disparity=0.5, seed=scene_seed(seed, index), num_shapes=4
        )

    if kind.startswith("kitti"):
        expected = _write_kitti(kind, path, num_frames, render)
    elif kind == "eth3d":
        expected = _write_eth3d(path, num_frames, render, gt_beside)
    elif kind == "middlebury2014":
        expected = _write_middlebury2014(path, num_frames, render)
    elif kind.startswith("middlebury_"):
        expected = _write_middeval3(path, kind[-1], num_frames, render)
    else:
        expected = _write_sceneflow(path, num_frames, render)
    return FakeLayout(kind=kind, root=path, dataset=kind, expected=expected)
