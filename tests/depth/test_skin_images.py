"""The training-pair generator: determinism, disjoint splits, balanced conditions, real-pair folders."""

import cv2
import numpy as np
import pytest

from depth.synthetic.skin_images import (CONDITIONS, SPLIT_SEEDS, PairFolderError, load_pair_folder, make_pair, split_seeds)


def test_pairs_are_deterministic_and_in_range():
    a, b = make_pair(5, (48, 48)), make_pair(5, (48, 48))
    assert np.array_equal(a.input, b.input) and np.array_equal(a.target, b.target)
    for img in (a.input, a.target):
        assert img.shape == (48, 48, 3) and img.dtype == np.float32
        assert 0.0 <= img.min() and img.max() <= 1.0
    # 8-bit camera: inputs lie on 8-bit levels.
    assert np.allclose(a.input * 255, np.round(a.input * 255), atol=1e-4)


def test_target_does_not_depend_on_the_lighting():
    # The target is a function of the skin only: pairs of the same seed but different lighting
    # are not available directly, so check that the target ignores brightness of the input.
    dim, bright = make_pair(0, (48, 48)), make_pair(2, (48, 48))  # conditions (dim, low), (bright, low)
    assert dim.condition == ("dim", "low") and bright.condition == ("bright", "low")
    assert abs(float(dim.target.mean()) - float(bright.target.mean())) < 0.1
    assert float(dim.input.mean()) < float(dim.target.mean())


def test_split_seeds_are_disjoint_and_conditions_balanced():
    ranges = sorted(SPLIT_SEEDS.values())
    assert all(r1[1] <= r2[0] for r1, r2 in zip(ranges, ranges[1:]))
    seeds = split_seeds("test", 8)
    assert seeds[0] == SPLIT_SEEDS["test"][0]
    conds = [make_pair(s, (16, 16)).condition for s in seeds[:4]]
    assert conds == list(CONDITIONS)
    with pytest.raises(ValueError, match="split"):
        split_seeds("holdout", 3)


def test_real_pair_folder_is_read_with_matching_names(tmp_path):
    (tmp_path / "input").mkdir()
    (tmp_path / "reference").mkdir()
    img = (np.arange(20 * 30 * 3).reshape(20, 30, 3) % 255).astype(np.uint8)
    cv2.imwrite(str(tmp_path / "input" / "a.png"), img)
    cv2.imwrite(str(tmp_path / "reference" / "a.tif"), (img.astype(np.uint16) * 257))
    pairs = load_pair_folder(tmp_path)
    assert len(pairs) == 1 and pairs[0].name == "a"
    assert np.allclose(pairs[0].input, pairs[0].target, atol=1e-6)  # 8- and 16-bit agree


def test_bad_pair_folders_get_clear_errors(tmp_path):
    with pytest.raises(PairFolderError, match="input/"):
        load_pair_folder(tmp_path)
    (tmp_path / "input").mkdir()
    (tmp_path / "reference").mkdir()
    with pytest.raises(PairFolderError, match="no images"):
        load_pair_folder(tmp_path)
    cv2.imwrite(str(tmp_path / "input" / "a.png"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(tmp_path / "reference" / "b.png"), np.zeros((8, 8, 3), np.uint8))
    with pytest.raises(PairFolderError, match="without a partner"):
        load_pair_folder(tmp_path)
    cv2.imwrite(str(tmp_path / "reference" / "a.png"), np.zeros((9, 8, 3), np.uint8))
    (tmp_path / "reference" / "b.png").unlink()
    with pytest.raises(PairFolderError, match="differ in size"):
        load_pair_folder(tmp_path)


def test_training_renderer_is_domain_randomised_and_the_held_out_variant_differs():
    from depth.synthetic.skin_images import LIGHT_KINDS, VARIANTS, sample_lighting, skin_for_seed

    train = [sample_lighting(s) for s in range(200)]
    assert {lt.kind for lt in train} == set(LIGHT_KINDS)
    assert {lt.tone for lt in train} == {"gamma", "linear"}  # linear like the light-field views
    assert min(lt.blur_px for lt in train) < 0.5 < 1.3 < max(lt.blur_px for lt in train)
    grazing = [lt for lt in train if lt.kind == "grazing"]
    assert all(np.degrees(lt.elevation_rad) < 12.5 and lt.condition[1] == "low" for lt in grazing)
    assert all(lt.fill == 0 and lt.blur_kind == "gaussian" and lt.noise_corr_px == 0 for lt in train)
    held = [sample_lighting(s, "heldout") for s in range(50)]
    assert all(lt.fill > 0 and lt.blur_kind == "disk" and lt.noise_corr_px > 0 for lt in held)
    assert {lt.tone for lt in held} == {"srgb", "linear"}
    assert [lt.condition for lt in held[:4]] == list(CONDITIONS)  # the Table 1 split holds in both
    spacings = [skin_for_seed(s, (8, 8)).spacing_m[0] for s in range(60)]
    assert min(spacings) < 30e-6 < max(spacings)  # the light field's 30 um/px is inside the range
    a, b = make_pair(7, (32, 32)), make_pair(7, (32, 32), variant="heldout")
    assert not np.array_equal(a.input, b.input)
    with pytest.raises(ValueError, match="variant"):
        make_pair(7, (32, 32), variant="other")


def test_neighbour_view_is_the_input_warped_by_its_flow():
    from scipy import ndimage

    from depth.synthetic.skin_images import _warp

    p = make_pair(6, (64, 64), with_neighbour=True)
    assert p.neighbour.shape == p.input.shape and p.flow.shape == (64, 64, 2)
    assert 0.05 < np.abs(p.flow).max() < 4.0

    def err(a):  # noise-suppressed comparison over the interior
        d = ndimage.gaussian_filter(a - p.neighbour, (1.5, 1.5, 0))[8:-8, 8:-8]
        return float(np.abs(d).mean())

    assert err(_warp(p.input, p.flow)) < 0.8 * err(p.input)
    assert err(_warp(p.input, p.flow)) < err(_warp(p.input, -p.flow))


def test_views_go_through_the_light_field_camera_model():
    """The CGAN renderer's camera is depth.synthetic.camera's: per-view vignetting of a 9x9 light field,
    saturation at full scale, 8-bit levels; the pipeline's views are linear, so are half the inputs."""
    from dataclasses import replace

    from depth.synthetic.camera import CameraModel, view_vignetting
    from depth.synthetic.skin_images import camera, camera_model, sample_lighting

    light = replace(sample_lighting(3), tone="linear", blur_px=0.3, noise_gain=0.0, read_noise=0.0, vignetting=0.25)
    flat = np.full((32, 32, 3), 0.5)
    centre = camera(flat, replace(light, view_offset=(0, 0)), 3)
    corner = camera(flat, replace(light, view_offset=(4, 4)), 3)
    cam = camera_model(light)
    assert isinstance(cam, CameraModel) and cam.field_falloff == 0.25
    expect = 0.5 * cam.exposure * view_vignetting(cam, 9, (32, 32), 4, 4)
    assert np.abs(corner[..., 0] - expect).max() <= 0.5 / 255 + 1e-6  # the light field's vignetting, 8 bits
    assert corner.mean() < 0.6 * centre.mean()  # a corner view is about half as bright
    assert np.all(np.round(centre * 255) == centre * 255)
    assert camera(np.full((8, 8, 3), 3.0), light, 3).max() == 1.0  # saturates at full scale


def test_held_out_light_field_has_parallax_truth_and_forced_light_kinds():
    from depth.synthetic.skin_images import render_lightfield, sample_lighting

    assert sample_lighting(5, "heldout", kind="grazing").kind == "grazing"
    assert np.degrees(sample_lighting(5, "heldout", kind="flash").elevation_rad) > 75
    assert sample_lighting(5, "heldout", kind=None) == sample_lighting(5, "heldout")
    with pytest.raises(ValueError, match="kind"):
        sample_lighting(5, kind="sun")
    lf = render_lightfield(2, (24, 24), kind="grazing", n_views=3, supersample=1)
    again = render_lightfield(2, (24, 24), kind="grazing", n_views=3, supersample=1)
    assert lf.views.shape == (3, 3, 24, 24, 3) and np.array_equal(lf.views, again.views)
    assert lf.ground_truth.shape == (24, 24) and np.ptp(lf.ground_truth) > 0.01
    assert "disp_min" not in lf.metadata and lf.metadata["renderer_variant"] == "heldout"
    assert not np.array_equal(lf.views[0, 0], lf.views[2, 2])
