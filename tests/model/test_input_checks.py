"""The fast finiteness check against torch.isfinite, element by element."""

from __future__ import annotations

import pytest
import torch

from bevtraj.model.validate import all_finite, validate_bev

BAD = (float("nan"), float("inf"), float("-inf"))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64, torch.float16, torch.bfloat16])
def test_all_finite_agrees_with_isfinite_at_every_position(dtype: torch.dtype) -> None:
    g = torch.Generator().manual_seed(0)
    base = (torch.randn(2, 3, 4, 5, generator=g) * 100).to(dtype)
    assert all_finite(base) and bool(torch.isfinite(base).all())
    for flat in range(base.numel()):
        for value in BAD:
            bad = base.clone()
            bad.view(-1)[flat] = value
            assert all_finite(bad) == bool(torch.isfinite(bad).all()) is False


def test_all_finite_on_extremes_non_float_and_empty() -> None:
    big = torch.tensor([torch.finfo(torch.float32).max, torch.finfo(torch.float32).min])
    assert all_finite(big)  # the largest finite values are finite
    assert all_finite(torch.empty(0, 3))
    assert all_finite(torch.tensor([1, 2, 3]))
    assert all_finite(torch.tensor([True, False]))
    assert not all_finite(torch.tensor([float("inf"), float("-inf")]))  # both extremes infinite
    assert all_finite(torch.randn(3, 4).t())  # a non-contiguous view


def test_validate_bev_names_the_map() -> None:
    bev = torch.zeros(2, 4, 8, 8)
    validate_bev(bev, 2, 4)
    bev[1, 3, 7, 7] = float("nan")
    with pytest.raises(ValueError, match="bev contains NaN or inf"):
        validate_bev(bev, 2, 4)
    validate_bev(bev, 2, 4, check_finite=False)  # a map already checked is not checked again
