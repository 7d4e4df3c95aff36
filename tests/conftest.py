"""Shared fixtures: the public data folder beside the checkout, and small random generators."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis.configuration import set_hypothesis_home_dir

REPO_ROOT = Path(__file__).resolve().parents[1]
SHARED_DATA = (REPO_ROOT / ".." / "shared" / "data").resolve()

# Hypothesis keeps its files (the examples it found failing, replayed first next time; its caches)
# with pytest's own cache, not in a `.hypothesis/` folder at the top of the checkout.
set_hypothesis_home_dir(str(REPO_ROOT / ".pytest_cache" / "hypothesis"))


@pytest.fixture
def shared_data() -> Path:
    """``../shared/data``; the test is skipped, with the reason, when it is absent."""
    if not SHARED_DATA.is_dir():
        pytest.skip(f"public test data not found at {SHARED_DATA} (see ../shared/data/README.md)")
    return SHARED_DATA


@pytest.fixture
def rng() -> np.random.Generator:
    """A seeded generator, so every test is reproducible."""
    return np.random.default_rng(1234)
