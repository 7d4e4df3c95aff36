"""glibc malloc tuning for the cost stage's allocation pattern (opt-in, Linux/glibc only).

The batched cost stage (:mod:`depth.estimation.cost_batched`) allocates and frees multi-MiB
tensors for every (view, label) pair: spectra, shifted planes, the phase ramps (torch's CPU
allocator hands them straight to ``malloc``).  With glibc's defaults a block above the dynamic
mmap threshold is an ``mmap`` of its own, returned to the system on ``free``, and the freed top
of the heap is trimmed back at 128 KiB: every pair page-faults its memory back in.  Measured on
the Lytro-sized cost stage (81 views of 380², 25 labels, 2 threads, fresh process): 6.1 s and
1.47 M minor page faults for the first call, 4.9 s and 51 k faults for a second call in the same
process (glibc has raised its dynamic threshold by then); single-threaded 11.9 s / 4.7 M faults
against 6.9 s.  Raising the mmap threshold to 32 MiB (the upper limit of glibc's dynamic threshold on 64-bit,
``DEFAULT_MMAP_THRESHOLD_MAX``) and the trim
threshold to 1 GiB with ``mallopt`` at start-up makes the first call as fast as the second.

In the whole pipeline it does not pay (``depth.bench.performance``'s fresh-process runs): the
coarse sweep and the flat-field free large blocks before the cost stage, which raises glibc's own
thresholds already, so a fresh ``palpate depth`` gained no time beyond the runs' spread (tuned
10.5-10.7 s against untuned 10.4-11.1 s of CPU, three interleaved runs each on a loaded machine),
while the peak resident memory rose by 70-80 MiB in the benchmark's one process (one configuration
went over 1 GiB) and by 44 MiB in a fresh one.  So it
is **off by default**: ``PALPATE_MALLOC_TUNING=1`` turns it on, for a process that runs the cost
stage first, e.g. a service calling :func:`depth.estimation.cost_batched.build_cost_volumes_batched`.

This is a process-wide setting, so no library module applies it on import: the ``palpate``
commands that run the depth pipeline (``palpate depth``, ``palpate bench-depth``) and the depth
benchmarks ``depth.bench.accuracy`` and ``depth.bench.performance`` call :func:`tune_malloc` once at start-up, which applies it only when the environment
variable ``PALPATE_MALLOC_TUNING`` is ``1``, ``on``, ``yes`` or ``true``.  The price: freed memory below
1 GiB stays in the process (its resident size does not shrink after a run) until it exits.
Elsewhere than Linux with glibc (macOS, Windows, musl) it does nothing.  The tuning changes
where memory comes from, never a computed value.
"""

from __future__ import annotations

import os
import platform
import sys
from dataclasses import dataclass

__all__ = ["MALLOC_TUNING_ENV", "MMAP_THRESHOLD_BYTES", "TRIM_THRESHOLD_BYTES", "MallocTuning", "tune_malloc",
           "tuning_wanted"]

#: Environment variable: ``1`` / ``on`` / ``yes`` / ``true`` turns the tuning on (off by default).
MALLOC_TUNING_ENV = "PALPATE_MALLOC_TUNING"
#: Blocks below this come from the heap instead of an mmap of their own (glibc's dynamic limit on 64-bit).
MMAP_THRESHOLD_BYTES = 32 * 2**20
#: Free memory at the top of the heap kept, not returned to the system, up to this size.
TRIM_THRESHOLD_BYTES = 2**30
# mallopt parameter numbers (glibc's malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_ON = ("1", "on", "yes", "true")


@dataclass(frozen=True)
class MallocTuning:
    """What :func:`tune_malloc` did: ``applied``, and ``reason`` when it did not."""

    applied: bool
    reason: str = ""


def tuning_wanted(environ: dict[str, str] | None = None) -> bool:
    """True when :data:`MALLOC_TUNING_ENV` says ``1``, ``on``, ``yes`` or ``true`` (any case)."""
    value = (os.environ if environ is None else environ).get(MALLOC_TUNING_ENV, "")
    return value.strip().lower() in _ON


def tune_malloc(mmap_threshold_bytes: int = MMAP_THRESHOLD_BYTES, trim_threshold_bytes: int = TRIM_THRESHOLD_BYTES,
                environ: dict[str, str] | None = None) -> MallocTuning:
    """Set glibc's mmap and trim thresholds (bytes) with ``mallopt`` for this process.

    A no-op returning ``applied=False`` (with the reason) unless :data:`MALLOC_TUNING_ENV` turns it
    on, off Linux, with another C library than glibc, or when ``mallopt`` refuses a value.
    Call it once at start-up, before the heavy work (see the module docstring)."""
    if not tuning_wanted(environ):
        return MallocTuning(False, f"off unless {MALLOC_TUNING_ENV}=1")
    if not sys.platform.startswith("linux"):
        return MallocTuning(False, f"not Linux ({sys.platform})")
    libc_name = platform.libc_ver()[0]
    if libc_name != "glibc":
        return MallocTuning(False, f"not glibc ({libc_name or 'unknown C library'})")
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
        ok = (libc.mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
              and libc.mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes)) == 1)
    except (OSError, AttributeError) as exc:
        return MallocTuning(False, f"mallopt unavailable ({exc})")
    return MallocTuning(True) if ok else MallocTuning(False, "mallopt refused a threshold")
