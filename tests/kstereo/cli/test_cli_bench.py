"""``kstereo bench`` end to end (the embedded Motorcycle pair, fake KITTI layouts)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from benchmark.predictions import write_prediction
from data_loaders import get_dataset, write_fake_layout
from kstereo.checkpoint import read_checkpoint_header
from kstereo.cli import main
from kstereo.models import weights_path


@pytest.fixture(scope="module")
def kitti_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    # 96 px wide: SGBM with 64 disparities needs at least 69 columns
    return write_fake_layout("kitti2015", tmp_path_factory.mktemp("k15"), num_frames=2, width=96).root


def test_default_run_prints_the_motorcycle_table(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("**motorcycle** (1 frame), protocol `motorcycle`")
    row = next(line for line in out.splitlines() if line.startswith("| sgbm |"))
    # EPE 1.555, bad-1 12.02, bad-2 9.85, bad-3 8.94 (the performance notes' SGBM figures)
    assert row.startswith("| sgbm | classical | 1.555 | 12.02 | 9.85 | 8.94 |")
    # and every model whose trained weights ship (the two compared and the "w/o HPU" ablation),
    # labelled with its recipe and the steps its header counts (every stage)
    for name in ("raft_stereo_small", "wavelet_raft_small", "wavelet_raft_small_gru"):
        steps = read_checkpoint_header(weights_path(name))["extra"]["step"]
        assert steps >= 1200, steps
        assert f"| {name} | trained, small, {steps} |" in out, out


def test_models_predictions_and_reports(kitti_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["bench", "--dataset", "kitti2015", "--root", str(kitti_root), "--methods", "sgbm", "raft_stereo"]
    assert main([*argv, "--iters", "2", "--out", str(out), "--png", "--no-progress"]) == 0
    captured = capsys.readouterr()
    assert "'raft_stereo' has random weights" in captured.err
    assert f"reports written to {out}" in captured.err
    assert "| raft_stereo | random |" in captured.out
    assert "D1 all_fg (pooled)" in captured.out
    summary = json.loads((out / "summary.json").read_text())
    assert [m["name"] for m in summary["methods"]] == ["sgbm", "raft_stereo"]
    assert summary["methods"][1]["iters"] == 2
    assert len(list((out / "png").rglob("*.png"))) == 8

    preds = tmp_path / "preds"
    preds.mkdir()
    ds = get_dataset("kitti2015", kitti_root)
    for s in ds:
        write_prediction(preds / f"{s.meta['scene']}.png", s.disparity)  # perfect, KITTI PNG with holes
    assert main(["bench", "--dataset", "kitti2015", "--root", str(kitti_root), "--predictions", str(preds)]) == 0
    row = next(line for line in capsys.readouterr().out.splitlines() if line.startswith("| preds |"))
    assert row.startswith("| preds | files ")
    assert "| 0.00 | 0.00 | 0.00 | 0.00 | 0.000 |" in row


def test_precision_and_tolerance_reach_the_models(kitti_root: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["bench", "--dataset", "kitti2015", "--root", str(kitti_root), "--methods", "sgbm", "raft_stereo"]
    argv += ["--iters", "3", "--precision", "bf16", "--tolerance", "1e9", "--max-frames", "1", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    sgbm, raft = json.loads((out / "summary.json").read_text())["methods"]
    assert "precision" not in sgbm  # classical: not a learned model's option
    assert raft["precision"] == "bf16"
    assert raft["tolerance"] == 1e9
    assert raft["mean_iterations"] == 1.0


def test_official_checkpoint_convergence(
    kitti_root: Path, tmp_path: Path, official_fixture_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ckpt = official_fixture_dir / "raftstereo-realtime-random.pth"
    out = tmp_path / "conv"
    argv = ["bench", "--dataset", "kitti2015", "--root", str(kitti_root), "--checkpoint", str(ckpt)]
    assert main([*argv, "--iters", "3", "--convergence", "--out", str(out), "--max-frames", "1"]) == 0
    assert "| raftstereo-realtime-random | official " in capsys.readouterr().out
    conv = json.loads((out / "convergence.json").read_text())
    assert conv["raftstereo-realtime-random"]["iterations"] == [1, 2, 3]
    assert (out / "convergence.png").is_file()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["dataset"]["frames"] == 1
    assert "high" in summary["protocol"]["regions"]


def test_any_registered_dataset_with_the_generic_protocol(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    root = write_fake_layout("middlebury2014", tmp_path / "mb", num_frames=1, height=24, width=96).root
    argv = ["bench", "--dataset", "middlebury2014", "--root", str(root), "--split", "all", "--no-progress"]
    assert main([*argv, "--out", str(tmp_path / "out")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("**middlebury2014** (2 frames), protocol `middlebury2014`")
    assert "| sgbm | classical |" in out
    assert "D1 all (pooled)" in out
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["protocol"]["regions"] == ["all", "noc"]
    assert summary["dataset"]["split"] == summary["protocol"]["split"] == "all"  # --split is what the reports name


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--convergence"], "--png and --convergence write files: give --out DIR"),
        (["--iters", "0"], "--iters must be at least 1, got 0"),
        (["--tolerance", "-1"], "--tolerance must be a positive number of pixels, got -1.0"),
        (["--methods", "sgm"], "unknown method 'sgm': expected 'sgbm', a model name"),
        (["--dataset", "kitti"], "unknown protocol 'kitti'; available protocols: kitti2015"),
        (["--dataset", "kitti2015"], "dataset 'kitti2015' needs root=<the dataset folder>"),
        (["--methods", "sgbm", "sgbm"], r"two methods share a name: \['sgbm', 'sgbm'\]"),
        (["--methods", "sgbm", "--convergence", "--out", "x"], "--convergence needs a learned model"),
        (["--predictions", "no/such/dir"], "predictions folder no/such/dir does not exist"),
    ],
)
def test_user_errors(argv: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--no-progress", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("kstereo bench: error: ")
    import re

    assert re.search(message, err), err


def test_missing_dataset_root_shows_the_expected_layout(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "kitti"
    assert main(["bench", "--no-progress", "--dataset", "kitti2015", "--root", str(missing)]) == 2
    first, *details = capsys.readouterr().err.splitlines()
    assert first == (
        f"kstereo bench: error: Kitti2015Dataset: the dataset root {missing} does not exist or is not a folder; "
        "expected the layout"
    )
    assert details
    assert all(line.startswith("    ") for line in details)
    assert any("disp_occ_0/" in line for line in details)
    assert any("image_3/" in line for line in details)


def test_confidence_columns_and_reports(kitti_root: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    argv = ["bench", "--dataset", "kitti2015", "--root", str(kitti_root), "--methods", "sgbm", "raft_stereo"]
    assert main([*argv, "--iters", "2", "--max-frames", "1", "--confidence", "--out", str(out), "--no-progress"]) == 0
    lines = capsys.readouterr().out.splitlines()
    header = next(line for line in lines if line.startswith("| method |")).split(" | ")
    assert header[-3:] == ["conf AUC bad-2 (%)", "optimal AUC (%)", "AUC / optimal |"]
    summary = json.loads((out / "summary.json").read_text())
    for m in summary["methods"]:
        conf = m["confidence"]
        assert conf["frames"] == 1
        assert conf["auc"] >= conf["auc_optimal"] - 1e-9
        row = next(line for line in lines if line.startswith(f"| {m['name']} |")).split(" | ")
        assert row[-3:] == [f"{conf['auc']:.2f}", f"{conf['auc_optimal']:.2f}", f"{conf['ratio']:.3f} |"]
    assert "conf AUC bad-2 (%)" in (out / "comparison.md").read_text()
    assert main([*argv, "--confidence", "--submit", str(tmp_path / "up")]) == 2
    assert "drop --out, --png, --convergence and --confidence" in capsys.readouterr().err


_LIMITED = """
import resource, sys
from kstereo.cli import main
vm = next(int(line.split()[1]) * 1024 for line in open("/proc/self/status") if line.startswith("VmSize:"))
limit = vm + int(float(sys.argv[1]) * 2**30)
resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
sys.exit(main(sys.argv[2:]))
"""


@pytest.mark.skipif(not Path("/proc/self/status").is_file(), reason="reads VmSize from /proc")
def test_a_frame_too_large_for_the_memory_limit_is_refused_before_the_model_runs(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    # the full RAFT-Stereo's forward on a 192x640 (padded) frame needs about 460 MiB; the process may grow by 0.5 GiB
    root = write_fake_layout("kitti2015", tmp_path / "k15", num_frames=1, height=192, width=624, max_disparity=64)
    argv = ["bench", "--dataset", "kitti2015", "--root", str(root.root), "--methods", "raft_stereo", "--no-progress"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "KSTEREO_DEBUG": ""}
    proc = subprocess.run(
        [sys.executable, "-c", _LIMITED, "0.5", *argv], env=env, capture_output=True, text=True, timeout=120
    )
    lines = [line for line in proc.stderr.strip().splitlines() if "note:" not in line]
    assert proc.returncode == 2, proc.stderr
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith("kstereo bench: error: predicting a 640x192 pair with raft_stereo needs about "), lines
    assert "before anything was allocated" in lines[0], lines
    assert "--corr light" in lines[0], lines
    assert "fits" in lines[0], lines
