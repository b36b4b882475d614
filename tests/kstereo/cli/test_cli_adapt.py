"""``kstereo adapt``: a folder of pairs in, a kstereo checkpoint out that load_model takes, with its record."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

import kstereo
from data_loaders.formats import write_image
from kstereo.checkpoint import read_checkpoint_header, save_checkpoint
from kstereo.cli import main

TINY = {"hidden_dims": (16, 16, 16), "context_dims": (16, 16, 16), "feature_dim": 32, "iters": 2}


@pytest.fixture
def source(tmp_path: Path) -> tuple[Path, Path]:
    torch.manual_seed(0)
    model = kstereo.create_model("raft_stereo", **TINY)
    ckpt = tmp_path / "tiny.safetensors"
    save_checkpoint(model, ckpt, extra={"recipe": "smoke", "step": 4, "train_iters": 2})
    (tmp_path / "pairs").mkdir()
    for i in range(2):
        right = torch.rand(3, 48, 96, generator=torch.Generator().manual_seed(i))
        write_image(tmp_path / f"pairs/f{i}_left.png", torch.roll(right, 4, dims=-1))
        write_image(tmp_path / f"pairs/f{i}_right.png", right)
    return ckpt, tmp_path / "pairs"


def test_adapt_writes_a_checkpoint_that_loads(source, tmp_path: Path, capsys) -> None:
    ckpt, pairs = source
    out = tmp_path / "run"
    flags = ["--steps", "2", "--crop", "48", "96", "--out", str(out), "--no-progress"]
    code = main(["adapt", "--checkpoint", str(ckpt), "--data", f"pairs:{pairs}", *flags])
    assert code == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("kstereo adapt: recipe self_supervised: raft_stereo from ")
    assert "2 pair(s)" in lines[0]
    assert "proxy SGBM" in lines[0]
    model = kstereo.load_model(out / "model.safetensors")
    assert model.weights_info == f"trained, smoke, 4; adapted 2 self-supervised on pairs:{pairs}"
    extra = read_checkpoint_header(out / "model.safetensors")["extra"]
    assert extra["recipe"] == "smoke"
    assert extra["step"] == 4  # the source's record is kept
    assert extra["adapted"]["steps"] == 2
    assert extra["adapted"]["proxy"] == "sgbm"
    assert extra["adapted"]["data"] == f"pairs:{pairs}"
    assert extra["adapted"]["lr"] == 2e-4
    # a finished run, resumed, has nothing left to do and says so
    assert main(["adapt", "--resume", str(out), "--no-progress"]) == 0


def test_errors(source, tmp_path: Path, capsys) -> None:
    ckpt, pairs = source
    assert main(["adapt", "--checkpoint", str(ckpt)]) == 2
    assert "kstereo adapt: error: --data pairs:DIR is needed" in capsys.readouterr().err
    assert main(["adapt", "--checkpoint", str(ckpt), "--data", "pairs"]) == 2
    assert "--data: expected a dataset as NAME:ROOT" in capsys.readouterr().err
    assert main(["adapt", "--checkpoint", str(ckpt), "--data", f"pairs:{pairs}", "--steps", "0"]) == 2
    assert "--steps: expected at least 1, got 0" in capsys.readouterr().err
    assert main(["adapt", "--resume", str(tmp_path), "--steps", "3"]) == 2
    assert "--resume continues with the saved settings; drop --steps" in capsys.readouterr().err
    assert main(["adapt", "--resume", str(tmp_path)]) == 2
    assert "not a kstereo adapt run (no adapt_source.json)" in capsys.readouterr().err
