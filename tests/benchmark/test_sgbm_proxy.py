"""benchmark.baselines.sgbm_proxy and DEFAULT_TTA_STEPS: the proxy matcher of self-supervised adaptation.

Moved here from ``kstereo.cli._adapt`` so that the benchmark's own measurement
(``python -m benchmark.reproduction measure --adapt``) adapts exactly as ``kstereo bench --adapt`` does.
"""

import argparse
import dataclasses

import pytest
import torch

from benchmark.baselines import DEFAULT_TTA_STEPS, SGBMParams, sgbm_disparity, sgbm_proxy


def _pair(width: int, shift: int = 6) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(0)
    right = torch.rand(1, 3, 48, width, generator=g)
    return torch.roll(right, shifts=shift, dims=-1), right


def _sgbm(left: torch.Tensor, right: torch.Tensor, num: int) -> tuple[torch.Tensor, torch.Tensor]:
    """SGBM with the benchmark's parameters at ``num`` disparities, invalid pixels left at 0."""
    return sgbm_disparity(left, right, dataclasses.replace(SGBMParams(fill="none"), num_disparities=num))


@pytest.mark.parametrize(
    ("width", "wanted", "searched"),
    [
        (200, None, 64),  # a quarter of the width (50), rounded up to a multiple of 16
        (96, None, 32),  # 24 -> 32
        (40, None, 16),  # a quarter (10) is raised to 16, though 40 px would allow 32 (40 - 0 - blockSize 5 = 35)
        (200, 40, 48),  # an explicit range, rounded up
        (60, 100, 48),  # capped: 60 - 0 - 5 = 55 px leave room for 48
    ],
)
def test_the_proxy_searches_the_documented_range(width, wanted, searched):
    left, right = _pair(width)
    proxy = sgbm_proxy(wanted)(left, right)
    reference, invalid = _sgbm(left, right, searched)
    assert torch.equal(proxy, reference)
    for other in (searched - 16, searched + 16):
        if 16 <= other <= width - 5:
            assert not torch.equal(proxy, _sgbm(left, right, other)[0]), other  # the range shows in the output
    assert bool((proxy[invalid] == 0).all())  # no match: 0, never filled
    assert bool((proxy[~invalid] > 0).all())
    assert bool(invalid[..., :searched].all())  # SGBM's band without a match: the first `searched` columns


def test_the_proxy_finds_the_shift():
    left, right = _pair(160, shift=6)
    proxy = sgbm_proxy()(left, right)
    matched = proxy[..., 48:]
    assert float((matched == 6.0).float().mean()) > 0.9


def test_the_proxy_refuses_images_too_narrow_for_sgbm():
    left, right = _pair(20)
    with pytest.raises(
        ValueError, match=r"^the images are 20 px wide: too narrow for an SGBM proxy \(need at least 32 px\)$"
    ):
        sgbm_proxy()(left, right)


def test_the_cli_adapts_for_the_default_steps_by_default():
    from kstereo.cli._adapt import add_tta_arguments

    parser = argparse.ArgumentParser()
    add_tta_arguments(parser)
    assert DEFAULT_TTA_STEPS == 100
    assert parser.parse_args(["--adapt"]).adapt == DEFAULT_TTA_STEPS
    assert parser.parse_args(["--adapt", "7"]).adapt == 7
    assert parser.parse_args([]).adapt is None
    assert f"(default {DEFAULT_TTA_STEPS}: about 5 minutes" in parser.format_help()
