"""Smoke tests of the speed scripts (tiny sizes; they never time anything that matters here)."""

import json

import pytest
import torch

from benchmark.speed import official_vs_kstereo, scaling


def test_official_vs_kstereo_without_official_repo(tmp_path, capsys):
    out = tmp_path / "result.json"
    args = ["--height", "64", "--width", "96", "--iters", "1", "--wavelet-iters", "1", "--runs", "1", "--warmup", "0"]
    rc = official_vs_kstereo.main([*args, "--threads", "1", "--json", str(out)])
    assert rc == 0
    result = json.loads(out.read_text())
    assert set(result["models"]) == {"kstereo RAFT-Stereo", "kstereo Wavelet-RAFT (1 it)"}
    for m in result["models"].values():
        assert m["best_s"] > 0 and m["peak_rss_mb"] >= m["baseline_rss_mb"] > 0
    assert "parity" not in result and "kstereo RAFT-Stereo" in capsys.readouterr().out


def test_official_vs_kstereo_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="expected a RAFT-Stereo checkout with core/raft_stereo.py"):
        official_vs_kstereo.build_official(tmp_path, 0)
    with pytest.raises(SystemExit):
        official_vs_kstereo.main(["--threads", "2", "--clock", "cpu"])


def test_load_images_size_and_range():
    left, right = official_vs_kstereo.load_images(40, 56)
    assert left.shape == right.shape == (1, 3, 40, 56)
    assert float(left.min()) >= 0 and float(left.max()) <= 1 and not torch.equal(left, right)


def test_scaling_child_model_terms():
    r = scaling.child(64, 64, "light", steps=2, threads=1, verify_iters=2, clock_name="cpu")
    assert r["implementation"] == "light" and len(r["t_steps_s"]) == 2
    assert r["t_enc_s"] > 0 and r["t_it_s"] > 0 and r["peak_rss_mb"] >= r["baseline_rss_mb"]
    assert r["model_s"] == pytest.approx(r["t_enc_s"] + 2 * r["t_it_s"] + r["t_up_s"])
    with pytest.raises(SystemExit):
        scaling.main(["--threads", "2", "--clock", "cpu"])
    with pytest.raises(SystemExit):
        scaling.main(["--sizes", "12xab"])


def test_winograd_probe_is_a_convolution_and_runs(capsys):
    from benchmark.speed import winograd_probe

    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 5, 6, 8, dtype=torch.float64, generator=g)
    w = torch.randn(7, 5, 3, 3, dtype=torch.float64, generator=g)
    b = torch.randn(7, dtype=torch.float64, generator=g)
    y = winograd_probe.winograd_conv3x3(x, winograd_probe.winograd_filter(w), b)
    torch.testing.assert_close(y, torch.nn.functional.conv2d(x, w, b, padding=1), rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="expected an even height and width, got 5x8"):
        winograd_probe.winograd_conv3x3(x[:, :, :5], winograd_probe.winograd_filter(w))
    assert winograd_probe.main(["--shape", "1x8x8x12", "--out-channels", "4", "--threads", "1", "--runs", "1"]) == 0
    out = capsys.readouterr().out
    assert "Winograd F(2x2,3x3), eager" in out and "max relative error" in out
    with pytest.raises(SystemExit):
        winograd_probe.main(["--shape", "1x8x7x12"])


@pytest.mark.slow  # compiles with inductor (a C++ toolchain, ~8 s)
def test_bench_wavelets_compile_rows():
    from benchmark.speed import bench_wavelets

    report = bench_wavelets.run([(1, 1, 16, 16)], rounds=1, warmup=0, pywt=False, compile=True)
    assert report.count("kstereo, torch.compile") == 2  # forward and inverse
