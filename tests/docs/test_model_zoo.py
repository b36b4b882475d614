"""The Model zoo page (docs/results/model_zoo.md) and its generator, tools/make_model_zoo.py."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import pytest

import kstereo
from kstereo.checkpoint import read_checkpoint_header
from kstereo.models import list_models, weights_path
from kstereo.models.cost import count_forward_flops, format_gflops

REPO = Path(__file__).resolve().parents[2]
ZOO = runpy.run_path(str(REPO / "tools" / "make_model_zoo.py"))
PAGE = REPO / "docs" / "results" / "model_zoo.md"


def _rows(text: str, header: str) -> dict[str, list[str]]:
    """``{model: [cells after the name]}`` of the first table after ``header``."""
    lines = text.split(header, 1)[1].splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("| model |"))
    rows = {}
    for line in lines[start + 2 :]:
        if not line.startswith("|"):
            break
        cells = [c.strip() for c in line.split("|")[1:-1]]
        rows[cells[0].strip("`")] = cells[1:]
    return rows


def test_every_parity_test_named_on_the_page_reads_its_fixture_at_the_stated_tolerance():
    # the folder is named in the test, or in the conftest fixture the test takes (official_fixture_dir)
    conftest = (REPO / "tests" / "conftest.py").read_text()
    for fixture, (test, _) in ZOO["EXACTNESS"].items():
        source, folder = (REPO / test).read_text(), fixture.split("/")[0]
        named = folder in source or ("official_fixture_dir" in source and f'"{folder}"' in conftest)
        assert named, (fixture, test)
        for bound in ZOO["TOLERANCE"].split(" and "):  # one assert per bound
            assert f"assert {bound}" in source, (test, bound)


def test_each_fixture_resolves_to_the_model_it_is_listed_for(shared_dir):
    found = ZOO["official_models"](shared_dir / "fixtures")
    assert {name: [f for f, _, _ in rows] for name, rows in found.items()} == {
        "raft_stereo": ["raft_stereo_official/raftstereo-default-random.pth"],
        "raft_stereo_realtime": ["raft_stereo_official/raftstereo-realtime-random.pth"],
        "igev_stereo": ["igev_stereo_official/igev-sceneflow-config-random.pth"],
        "selective_raft": ["selective_raft_official/selective-raft-random.pth"],
    }


def test_a_missing_fixture_is_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="missing the official fixture .*raftstereo-default-random.pth"):
        ZOO["official_models"](tmp_path)


def test_render_a_row_per_model_the_run_and_a_card_for_shipped_weights():
    names = ["raft_stereo_small", "selective_raft_small"]
    results = {name: ZOO["measure"](name, (32, 64)) for name in names}
    run = {
        "date": "2000-01-01",
        "machine": "test machine",
        "threads": 2,
        "size": [32, 64],
        "rounds": 3,
        "load_average": [1.0, 2.5],
        "seconds": {"raft_stereo_small": [3.0, 1.0, 2.0]},
    }
    official = {"raft_stereo": [("raft_stereo_official/raftstereo-default-random.pth", "RAFT-Stereo", [])]}
    text = ZOO["render"](results, [run], official)
    cost = _rows(text, "## Cost")
    assert list(cost) == names
    flops = results["raft_stereo_small"]["flops"]
    assert cost["raft_stereo_small"][2] == format_gflops(flops.total)
    assert cost["raft_stereo_small"][-1] == "2.0 s (1.0-3.0, A)"
    assert cost["selective_raft_small"][-1] == "not timed"
    assert "Not timed here: `selective_raft_small`" in text
    assert "**A** (2000-01-01): `raft_stereo_small`; 2 threads, 3 round(s)" in text
    assert "load average 1.0-2.5" in text
    provenance = _rows(text, "## Weights, exactness, paper")
    steps = read_checkpoint_header(weights_path("raft_stereo_small"))["extra"]["step"]
    assert provenance["raft_stereo_small"][0].startswith(
        f"shipped ([card](#raft_stereo_small)): trained, small, {steps}"
    )
    assert provenance["raft_stereo_small"][1] == "no fixture at these widths; same code as `raft_stereo`"
    assert provenance["selective_raft_small"][:2] == ["none", "no fixture"]
    card = text.split("## raft_stereo_small", 1)[1]
    epe = read_checkpoint_header(weights_path("raft_stereo_small"))["extra"]["evaluation"]["motorcycle"]["all"]["epe"]
    assert f"| motorcycle | all | {epe:.3f} |" in card
    assert f"GMACs: {flops.total / 2e9:.1f} at 32x64" in card
    assert "## selective_raft_small" not in text


def test_a_card_lists_each_stage_of_fine_tuned_weights():
    stages = [
        {"steps": 1200, "seed": 0, "commit": "a" * 40, "data": "synthetic: A", "trained_on": "CPU one"},
        {"steps": 800, "seed": 1, "commit": "b" * 40, "data": "synthetic: B", "trained_on": "CPU two", "lr": 2e-4}
        | {"init": "w.safetensors sha256 " + "c" * 64},
    ]
    assert ZOO["_stage_lines"](stages) == [
        "- Stage 1, steps 1-1200, seed 0, commit `aaaaaaaaaa`: synthetic: A; machine: CPU one",
        "- Stage 2, steps 1201-2000, from `w.safetensors`, peak lr 0.0002, seed 1, commit `bbbbbbbbbb`: synthetic: B; "
        "machine: CPU two",
    ]


def test_a_card_of_single_stage_weights_names_their_data_and_machine():
    extra = {"recipe": "small", "step": 1200, "batch_size": 4, "train_iters": 8, "seed": 0, "commit": "a" * 40}
    assert ZOO["_training_lines"]({**extra, "data": "synthetic: A", "trained_on": "CPU one"}) == [
        "- Recipe `small`: 1200 steps, batch 4, 8 iterations, seed 0, commit `aaaaaaaaaa`",
        "- Data: synthetic: A",
        "- Machine: CPU one",
    ]
    staged = ZOO["_training_lines"]({**extra, "step": 2000, "stages": [{"steps": 1200}, {"steps": 800}]})
    assert staged[0] == "- Recipe `small`: 2000 steps in 2 stages, batch 4, 8 iterations"
    assert [line.split(",")[0] for line in staged[1:]] == ["- Stage 1", "- Stage 2"]


def test_the_page_has_a_row_per_registered_model_with_its_parameters():
    text = PAGE.read_text()
    cost = _rows(text, "## Cost")
    assert list(cost) == list_models()
    assert list(_rows(text, "## Weights, exactness, paper")) == list_models()
    for name, cells in cost.items():
        assert cells[0] == f"{sum(p.numel() for p in kstereo.create_model(name).parameters()) / 1e6:.2f} M", name
    small = count_forward_flops(kstereo.create_model("raft_stereo_small"), (384, 1248))
    assert cost["raft_stereo_small"][1:3] == [str(small.iters), format_gflops(small.total)]


def test_the_recorded_timings_are_runs_of_registered_models():
    path = REPO / "docs" / "results" / "model_zoo_timings.json"
    for run in json.loads(path.read_text()) if path.is_file() else []:
        assert set(run["seconds"]) <= set(list_models())
        assert run["threads"] == 2
        assert all(len(s) == run["rounds"] for s in run["seconds"].values())
