"""The plane-wise channel reductions give NumPy's own results bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from depth.estimation.channels import channel_max, channel_mean


@pytest.mark.parametrize("shape", [(5, 7, 3), (2, 3, 16, 20, 3), (10, 4), (6, 1), (40, 9), (12, 16)])
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.float16])
def test_channel_reductions_match_numpy(shape, dtype) -> None:
    image = (np.random.default_rng(3).random(shape) * 3).astype(dtype)
    image[0, ..., 0] = np.nan if image.ndim > 2 else image[0, 0]  # NaN propagates as in NumPy
    assert np.array_equal(channel_max(image), image.max(axis=-1), equal_nan=True)
    mean = channel_mean(image)
    assert mean.dtype == image.mean(axis=-1).dtype
    assert np.array_equal(mean, image.mean(axis=-1), equal_nan=True)


def test_channel_reductions_leave_the_input_alone() -> None:
    image = np.random.default_rng(4).random((4, 4, 3)).astype(np.float32)
    before = image.copy()
    channel_max(image)
    channel_mean(image)
    assert np.array_equal(image, before)
