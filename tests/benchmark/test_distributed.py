"""Evaluation over several processes: the exact merge, and torchrun with gloo on the CPU against one process."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from benchmark.runner import _frame_part, _merged, _OrderFree
from data_loaders import write_fake_layout
from data_loaders.formats import write_kitti_disparity
from kstereo.metrics import MetricAccumulator


def test_merged_accumulators_equal_streaming_ones_to_the_last_digit() -> None:
    """Frames split over 3 'processes' in any pattern, rebuilt in frame order: the same floats as one accumulator."""
    gen = torch.Generator().manual_seed(0)
    frames = []
    for i in range(11):
        target = torch.rand(1, 1, 17, 23, generator=gen) * 50
        pred = target + torch.randn(1, 1, 17, 23, generator=gen) * (i + 1) ** 1.5  # errors of very different sizes
        valid = torch.rand(1, 1, 17, 23, generator=gen) > (0.3 if i != 4 else 1.0)  # frame 4: no pixel
        frames.append((pred, target, valid))

    def fresh() -> MetricAccumulator:
        return MetricAccumulator(thresholds=(0.5, 1.0, 3.0), quantiles=(0.5, 0.9, 0.99))

    stream = fresh()
    for frame in frames:
        stream.update(*frame)
    shards = [_OrderFree() for _ in range(3)]
    parts = []
    for i, frame in enumerate(frames):
        acc = fresh()
        acc.update(*frame)
        shards[(i * 7) % 3].add({"all": acc})
        parts.append(_frame_part({"all": acc}))
    merged = _merged([s.sparse() for s in shards], parts)["all"]
    assert merged.pooled() == stream.pooled()  # exact float equality, quantiles from the histogram included
    # repr: every digit of every float, and nan (frame 4) equal to nan
    assert repr(merged.image_mean()) == repr(stream.image_mean())
    assert repr(merged.per_image()) == repr(stream.per_image())
    assert np.array_equal(merged._hist, stream._hist) and merged._max == stream._max and merged._n == stream._n


def _strip(summary: dict) -> dict:
    out = dict(summary)
    out.pop("processes")
    out["methods"] = [
        {k: v for k, v in m.items() if k not in ("time_median_s", "time_mean_s", "peak_memory_mb")}
        for m in summary["methods"]
    ]
    return out


def test_two_gloo_processes_match_one_process(tmp_path: Path) -> None:
    """torchrun, 2 CPU processes (gloo), against one process: every metric equal to the last digit.

    5 frames (ranks get 0, 2, 4 and 1, 3); frame 2 has no valid ground truth. Every process runs one
    intra-op thread (torchrun's OMP_NUM_THREADS=1), and so does the single-process run: the model's
    output changes in its last bits with the thread count (3e-7 px between 1 and 2 threads).
    """
    root = write_fake_layout("kitti2015", tmp_path / "k15", num_frames=5, width=96).root
    gt = next(root.rglob("disp_occ_0/000002_10.png"))
    write_kitti_disparity(gt, np.zeros((48, 96), np.float32), valid=np.zeros((48, 96), bool))
    import kstereo
    from kstereo.checkpoint import save_checkpoint

    torch.manual_seed(0)
    checkpoints = [tmp_path / run / "model.safetensors" for run in ("A", "B")]  # two runs' checkpoints, two names
    for ckpt in checkpoints:
        ckpt.parent.mkdir()
        save_checkpoint(kstereo.create_model("raft_stereo", hidden_dims=(32,) * 3, context_dims=(32,) * 3), ckpt)
    argv = ["bench", "--dataset", "kitti2015", "--root", str(root), "--checkpoint", *map(str, checkpoints)]
    argv += ["--iters", "2", "--convergence", "--png", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2", "-m"]
    multi = subprocess.run(
        [*torchrun, "kstereo.cli", *argv, "--out", str(tmp_path / "two")],  # the form; -m kstereo is the same
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert multi.returncode == 0, multi.stdout[-3000:] + multi.stderr[-3000:]
    one = subprocess.run(
        [sys.executable, "-m", "kstereo", *argv, "--out", str(tmp_path / "one")],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert one.returncode == 0, one.stdout[-3000:] + one.stderr[-3000:]

    two_dir, one_dir = tmp_path / "two", tmp_path / "one"
    two = json.loads((two_dir / "summary.json").read_text())
    single = json.loads((one_dir / "summary.json").read_text())
    assert two["processes"] == 2 and single["processes"] == 1
    assert [m["name"] for m in two["methods"]] == ["A", "B"]  # the checkpoints are named after their run folders
    assert two["frames_without_gt"] == single["frames_without_gt"] == ["000002_10"]
    assert _strip(two) == _strip(single)  # every metric, pooled and per-image mean, to the last digit
    assert two["methods"][1]["metrics"]["image_mean"]["all"]["images"] == 4.0

    frames_two = json.loads((two_dir / "frames.json").read_text())
    frames_one = json.loads((one_dir / "frames.json").read_text())
    assert [(f["method"], f["index"]) for f in frames_two] == [(m, i) for i in range(5) for m in ("A", "B")]
    assert all(f["process"] == f["index"] % 2 for f in frames_two)  # frame i on rank i % 2, and only there
    assert all(f["process"] == 0 for f in frames_one)
    assert [f["metrics"] for f in frames_two] == [f["metrics"] for f in frames_one]
    assert (two_dir / "convergence.json").read_text() == (one_dir / "convergence.json").read_text()

    # only rank 0 wrote: the same files, the PNGs of both processes' frames byte for byte
    files_two = sorted(str(p.relative_to(two_dir)) for p in two_dir.rglob("*") if p.is_file())
    files_one = sorted(str(p.relative_to(one_dir)) for p in one_dir.rglob("*") if p.is_file())
    assert files_two == files_one and len([f for f in files_two if f.startswith("png/")]) == 2 * 2 * 5
    assert all((two_dir / f).read_bytes() == (one_dir / f).read_bytes() for f in files_two if f.startswith("png/"))
    assert sorted(p.name for p in tmp_path.iterdir()) == ["A", "B", "k15", "one", "two"]  # no staging folder left
    assert multi.stdout.count("| A | ") == 1  # the table is printed once, by rank 0
    assert multi.stderr.count("have no valid ground truth") == 1


def test_descriptions_that_depend_on_the_frames_are_merged_or_kept_per_process() -> None:
    from benchmark.methods import Method
    from benchmark.runner import _description

    class Plain(Method):
        pass

    class Counting(Method):
        def merge_descriptions(self, described: list[dict], frames: list[list[int]]) -> dict:
            return {**described[0], "seen": sum(d["seen"] for d in described), "frames": frames}

    same = [{"name": "p", "seen": 1}, {"name": "p", "seen": 1}]
    assert _description(Plain("p", "w"), same, [[0], [1]]) == {"name": "p", "seen": 1}
    differ = [{"name": "p", "seen": 2}, {"name": "p", "seen": 1}]
    assert _description(Plain("p", "w"), differ, [[0, 2], [1]]) == {"name": "p", "seen": 2, "per_process": differ}
    merged = _description(Counting("p", "w"), differ, [[0, 2], [1]])
    assert merged == {"name": "p", "seen": 3, "frames": [[0, 2], [1]]}
