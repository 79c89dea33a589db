"""Shared fixtures: the default plant and a headless matplotlib."""

import os

import pytest

os.environ.setdefault("MPLBACKEND", "Agg")


@pytest.fixture(scope="session")
def plant():
    from capri_gym.model import PlantParams

    return PlantParams.default()
