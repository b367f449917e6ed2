import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "tests" / "data"


@pytest.fixture
def data_dir():
    """The test data in the repository (tests/data: fclib problems, scenes)."""
    return DATA
