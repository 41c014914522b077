"""Shared test fixtures."""

from pathlib import Path

import pytest

SHARED = Path(__file__).resolve().parents[1].parent / "shared"


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """``../shared`` next to the repository (reference data); skip if it is absent."""
    if not SHARED.is_dir():
        pytest.skip(f"shared reference data not found at {SHARED}")
    return SHARED


@pytest.fixture(scope="session")
def sim_cache(tmp_path_factory) -> Path:
    """One temporary cache of mcadas's simulated tables for the whole session (the first use
    simulates them, ~10-20 s; every test that needs them shares this one)."""
    return tmp_path_factory.mktemp("mcadas-sim-cache")
