import numpy as np
import pytest

from devices.base import DeviceInfo, load_profile, profile_names


@pytest.mark.parametrize("name", ["touch", "omni", "falcon", "sim"])
def test_required_profiles_are_bundled(name):
    info = load_profile(name)
    assert info.max_force_n > 0 and info.max_stiffness_n_per_m > 0
    assert np.all(np.asarray(info.workspace_max_m) > np.asarray(info.workspace_min_m))


def test_chai3d_figures_for_touch():
    info = load_profile("touch")
    assert (info.max_force_n, info.max_stiffness_n_per_m, info.damping_n_s_per_m) == (3.3, 400.0, 4.0)


def test_unknown_profile_lists_known():
    with pytest.raises(KeyError, match="touch"):
        load_profile("nonexistent")
    assert "falcon" in profile_names()


def test_bad_device_info_is_refused():
    with pytest.raises(ValueError, match="workspace"):
        DeviceInfo("x", 3, (0, 0, 0), (0, 1, 1), 1.0, 100.0, 1.0)
    with pytest.raises(ValueError, match="max_force_n"):
        DeviceInfo("x", 3, (0, 0, 0), (1, 1, 1), -1.0, 100.0, 1.0)
