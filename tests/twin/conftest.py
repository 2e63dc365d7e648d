"""Fixtures for the physics tests (subjects without anatomy come from twin.contact.bare_subject)."""

import pytest

from twin.body import skin_pose  # noqa: F401  (re-exported for the tests)
from twin.contact import bare_subject  # noqa: F401


@pytest.fixture(scope="module")
def world():
    from twin.world import ScannerWorld

    w = ScannerWorld()
    yield w
    w.close()
