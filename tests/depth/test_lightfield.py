import numpy as np
import pytest

from depth.lightfield.model import LightField, LightFieldError, load_lightfield_npz, save_lightfield_npz


def test_uint8_uint16_grey_are_normalised(rng):
    views8 = rng.integers(0, 256, (3, 3, 8, 9, 3), dtype=np.uint8)
    lf = LightField(views8)
    assert lf.views.dtype == np.float32 and lf.views.max() <= 1.0
    np.testing.assert_allclose(lf.views, views8 / 255.0, atol=1e-7)
    lf16 = LightField(rng.integers(0, 65536, (3, 5, 8, 8), dtype=np.uint16))
    assert lf16.views.shape == (3, 5, 8, 8, 3)
    assert lf16.centre_index == (1, 2)


@pytest.mark.parametrize("shape, message", [
    ((3, 3, 8, 8, 3, 1), "shape"),
    ((1, 1, 8, 8, 3), "more than one view"),
    ((4, 4, 8, 8, 3), "odd"),
    ((3, 3, 8, 8, 2), "colour channels"),
    ((3, 3, 4, 4, 3), "too small"),
])
def test_bad_shapes_are_refused(shape, message):
    with pytest.raises(LightFieldError, match=message):
        LightField(np.zeros(shape, np.float32))


def test_nan_and_out_of_range_floats_are_refused():
    views = np.zeros((3, 3, 8, 8, 3), np.float32)
    views[0, 0, 0, 0, 0] = np.nan
    with pytest.raises(LightFieldError, match="NaN"):
        LightField(views)
    with pytest.raises(LightFieldError, match=r"expected \[0, 1\]"):
        LightField(np.full((3, 3, 8, 8, 3), 200.0, np.float32))


def test_too_large_is_refused_before_allocating():
    huge = np.lib.stride_tricks.as_strided(np.zeros(1, np.uint8), shape=(15, 15, 4000, 4000, 3),
                                           strides=(0,) * 5)
    with pytest.raises(LightFieldError, match="GiB"):
        LightField(huge)


def test_npz_roundtrip(tmp_path, rng):
    lf = LightField(rng.random((3, 3, 8, 8, 3), dtype=np.float32), metadata={"disp_min": -1.0},
                    ground_truth=rng.random((8, 8)))
    save_lightfield_npz(lf, tmp_path / "lf.npz", dtype="uint16")
    back = load_lightfield_npz(tmp_path / "lf.npz")
    np.testing.assert_allclose(back.views, lf.views, atol=1 / 65535)
    assert back.metadata["disp_min"] == -1.0
    np.testing.assert_array_equal(back.ground_truth, lf.ground_truth)
    np.savez(tmp_path / "noviews.npz", other=np.zeros(3))
    with pytest.raises(LightFieldError, match="no 'views'"):
        load_lightfield_npz(tmp_path / "noviews.npz")


def test_bad_validity_weights_are_refused():
    views = np.zeros((3, 3, 8, 8, 3), np.float32)
    bad = np.ones((3, 3, 8, 8), np.float32)
    bad[0, 0, 0, 0] = np.nan
    with pytest.raises(LightFieldError, match="validity"):
        LightField(views, validity=bad)
    with pytest.raises(LightFieldError, match="validity"):
        LightField(views, validity=np.full((3, 3, 8, 8), 2.0))


def test_float_views_in_range_are_kept_and_small_excursions_clipped(rng):
    """In-range float32 views are taken as they are (no clip, no copy: the decoder's output);
    excursions within 1e-3 are still clipped, and infinities are refused like NaN."""
    views = rng.random((3, 3, 8, 8, 3), dtype=np.float32)
    lf = LightField(views)
    assert lf.views is views
    near = views.copy()
    near[0, 0, 0, 0, 0], near[1, 1, 1, 1, 1] = -5e-4, 1.0 + 5e-4
    clipped = LightField(near).views
    assert clipped is not near and clipped.min() == 0.0 and clipped.max() == 1.0
    np.testing.assert_array_equal(clipped[2], views[2])
    near[0, 0, 0, 0, 0] = np.inf
    with pytest.raises(LightFieldError, match="NaN or infinite"):
        LightField(near)
