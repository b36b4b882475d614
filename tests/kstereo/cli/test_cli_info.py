"""``kstereo info``: the registry listing (shipped weights marked); a model's GFLOPs per stage, memory and time."""

from __future__ import annotations

import time

import pytest

from kstereo.cli import main
from kstereo.models import list_models, list_pretrained


def _rows(out: str) -> dict[str, str]:
    rows = {}
    for line in out.splitlines()[1:]:
        parts = line.split()
        if parts and parts[0] in list_models():
            rows[parts[0]] = parts[1]
    return rows


def test_info_without_a_model_lists_every_model_and_marks_the_shipped_weights(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    rows = _rows(out)
    assert set(rows) == set(list_models())
    marked = {name for name, mark in rows.items() if mark == "shipped"}
    # the two compared small models and the "w/o HPU" ablation trained identically, and only them
    assert marked == {"raft_stereo_small", "wavelet_raft_small", "wavelet_raft_small_gru"}, marked
    assert marked == set(list_pretrained())
    assert "kstereo info NAME" in out
    assert main(["info", "--list"]) == 0
    assert _rows(capsys.readouterr().out) == rows


def _cost_rows(out: str) -> dict[str, str]:
    section = out.split("cost of one forward at", 1)[1].splitlines()[2:]
    rows = {}
    for line in section:
        label, _, value = line.strip().rpartition("  ")
        if label:
            rows[label.strip()] = value.strip()
    return rows


def test_info_prints_gflops_per_stage_memory_and_time(capsys):
    import kstereo
    from kstereo.models.cost import count_forward_flops, format_gflops
    from kstereo.training.memory import format_bytes, trace_peak_memory

    start = time.perf_counter()
    assert main(["info", "raft_stereo_small", "--size", "32", "64", "--iters", "2", "--threads", "1"]) == 0
    elapsed = time.perf_counter() - start
    out = capsys.readouterr().out
    assert "cost of one forward at 32x64, 2 iterations (batch 1, eval mode):" in out
    model = kstereo.create_model("raft_stereo_small")
    flops = count_forward_flops(model, (32, 64), iters=2)
    rows = _cost_rows(out)
    assert rows["encoders (feature + context)"] == format_gflops(flops.encoders)
    assert rows["correlation (volume build)"] == format_gflops(flops.correlation)
    assert rows["update, each iteration"] == format_gflops(flops.per_iteration[0])
    assert rows["update, all 2 iterations"] == format_gflops(2 * flops.per_iteration[0])
    assert rows["upsampling"] == format_gflops(flops.upsampling)
    assert rows["total"] == format_gflops(flops.total)
    peak = trace_peak_memory(model, batch=1, image_size=(32, 64), iters=2, training=False)
    assert rows["peak memory (tensors)"] == format_bytes(peak)
    time_row = next(line for line in out.splitlines() if "CPU time, 1 thread " in line)
    seconds = float(time_row.split()[4].rstrip("s"))
    assert 0 < seconds <= elapsed, f"one forward in {seconds} s, within a command of {elapsed:.2f} s: {time_row}"
    assert "load average" in time_row, time_row


def test_info_no_time_and_json(capsys):
    import json

    assert main(["info", "wavelet_raft_small", "--size", "32", "64", "--iters", "1", "--no-time"]) == 0
    out = capsys.readouterr().out
    assert "cost of one forward at 32x64, 1 iterations" in out
    assert "CPU time" not in out
    assert main(["info", "wavelet_raft_small", "--size", "32", "64", "--iters", "1", "--no-time", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert sorted(info) == ["config", "cost", "model", "parameters"]  # what it measures; the paper's are in the docs
    cost = info["cost"]
    g = cost["gflops"]
    assert (cost["image_size"], cost["iters"], cost["cpu_seconds"]) == ([32, 64], 1, None)
    parts = g["encoders"] + g["correlation"] + g["update"] + g["upsampling"] + g["other"]
    assert parts == pytest.approx(g["total"], abs=1e-9)
    assert g["iterations"] == [g["per_iteration"]]
    assert cost["peak_memory_bytes"] > 0
    assert set(cost["gflops_by_module"]) >= {"feature_encoder", "high_encoder"}, sorted(cost["gflops_by_module"])


def test_info_default_size_is_the_zoos(capsys):
    assert main(["info", "raft_stereo_small", "--no-time", "--iters", "1"]) == 0
    assert "cost of one forward at 384x1248, 1 iterations" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("options", "message"),
    [
        (["--size", "0", "64"], "--size: expected a positive height and width, got 0 64"),
        (["--iters", "0"], "--iters: expected at least 1, got 0"),
        (["--threads", "0"], "--threads: expected at least 1, got 0"),
    ],
)
def test_info_bad_cost_options(options, message, capsys):
    assert main(["info", "raft_stereo_small", "--no-time", *options]) == 2
    err = capsys.readouterr().err.strip()
    assert err == f"kstereo info: error: {message}"
