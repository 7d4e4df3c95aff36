import numpy as np
import pytest

from depth.estimation.metrics import disparity_metrics, wrinkle_depth_recovery, wrinkle_fidelity


def test_hci_metrics_exclude_the_border_and_count_bad_pixels():
    truth = np.zeros((60, 60))
    est = truth.copy()
    est[:15] = 5.0  # inside the excluded border: ignored
    est[20, 20:30] = 0.05  # 10 pixels off by 0.05: bad at 0.03, not at 0.07
    est[25, 20:22] = 0.1
    m = disparity_metrics(est, truth)
    n = 30 * 30
    assert m["badpix_007"] == pytest.approx(2 / n)
    assert m["badpix_003"] == pytest.approx(12 / n)
    assert m["mse_x100"] == pytest.approx(100 * (10 * 0.05**2 + 2 * 0.1**2) / n)


def test_wrinkle_fidelity_sees_the_high_pass_part(rng):
    yy, xx = np.mgrid[0:64, 0:64]
    dome = 1 - ((yy - 32) ** 2 + (xx - 32) ** 2) / 2000.0
    wrinkles = 0.1 * np.sin(xx / 1.5)
    assert wrinkle_fidelity(dome + wrinkles, dome + wrinkles, border=4) == pytest.approx(1.0)
    assert wrinkle_fidelity(dome, dome + wrinkles, border=4) < 0.2  # the dome alone has no wrinkles
    assert wrinkle_fidelity(dome + wrinkles + 0.02 * rng.standard_normal(dome.shape), dome + wrinkles, border=4) > 0.8
    with pytest.raises(ValueError, match="shape"):
        disparity_metrics(np.zeros((40, 40)), np.zeros((40, 41)))


def test_wrinkle_depth_recovery_says_how_deep_where_correlation_says_where():
    y, x = np.mgrid[0:64, 0:64]
    dome = 0.3 * np.exp(-((x - 32) ** 2 + (y - 32) ** 2) / 8000.0)  # broad: little of it passes the high-pass
    wrinkles = 0.02 * np.sin(x / 1.5)
    truth = dome + wrinkles
    assert wrinkle_depth_recovery(truth, truth, border=8) == pytest.approx(1.0)
    half = dome + 0.5 * wrinkles                       # right place, half as deep
    assert wrinkle_depth_recovery(half, truth, border=8) == pytest.approx(0.5, abs=0.02)
    assert wrinkle_fidelity(half, truth, border=8, sigma_px=4.0) > 0.999  # correlation is blind to it
    assert abs(wrinkle_depth_recovery(dome, truth, border=8)) < 0.05   # no wrinkles at all
