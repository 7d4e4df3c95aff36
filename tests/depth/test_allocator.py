"""depth.estimation.allocator: the glibc malloc tuning is opt-in, a no-op elsewhere, and says why."""

from __future__ import annotations

import platform
import sys

import pytest

from depth.estimation.allocator import MALLOC_TUNING_ENV, tune_malloc, tuning_wanted

GLIBC_LINUX = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"


@pytest.mark.parametrize("value", ["", "0", "off", "No", " FALSE ", "maybe"])
def test_it_is_off_unless_the_environment_variable_turns_it_on(value):
    env = {MALLOC_TUNING_ENV: value}
    assert not tuning_wanted(env) and not tuning_wanted({})
    done = tune_malloc(environ=env)
    assert not done.applied and MALLOC_TUNING_ENV in done.reason


@pytest.mark.parametrize("value", ["1", "on", " TRUE ", "yes"])
def test_the_environment_variable_turns_it_on(value):
    assert tuning_wanted({MALLOC_TUNING_ENV: value})


def test_applied_on_glibc_linux_and_a_no_op_elsewhere():
    import json
    import subprocess

    # in a process of its own: the tuning is process-wide and stays for the life of the process
    code = ("import json; from depth.estimation.allocator import tune_malloc; "
            f"d = tune_malloc(environ={{{MALLOC_TUNING_ENV!r}: '1'}}); print(json.dumps([d.applied, d.reason]))")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True)
    applied, reason = json.loads(done.stdout.strip().splitlines()[-1])
    assert applied is GLIBC_LINUX
    if not GLIBC_LINUX:
        assert reason


@pytest.mark.skipif(not GLIBC_LINUX, reason="mallopt is glibc's")
@pytest.mark.parametrize("libc, why", [(type("Refusing", (), {"mallopt": staticmethod(lambda p, v: 0)}), "refused"),
                                       (None, "unavailable")])
def test_a_refusing_or_missing_mallopt_is_reported_not_raised(monkeypatch, libc, why):
    import ctypes

    def cdll(name):
        if libc is None:
            raise OSError(f"{name}: cannot open shared object file")
        return libc()

    monkeypatch.setattr(ctypes, "CDLL", cdll)
    done = tune_malloc(environ={MALLOC_TUNING_ENV: "1"})
    assert not done.applied and why in done.reason
