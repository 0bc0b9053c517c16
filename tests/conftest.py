"""Settings every test shares: none may depend on the machine's speed.

Hypothesis' default 200 ms deadline per example fails tests on a loaded machine (a property
that takes 250 ms under two CPU hogs is not wrong): no deadline, anywhere. Slow tests get a
hang guard of 30 minutes, not the default tier's 5.
"""

from __future__ import annotations

import pytest
from hypothesis import settings

settings.register_profile("mhev-hil", deadline=None)
settings.load_profile("mhev-hil")

#: the hang guard of a slow test without its own: generous, so a loaded machine never fails
#: one (pyproject's 300 s is the default tier's)
SLOW_TIMEOUT_S = 1800


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Slow tests get :data:`SLOW_TIMEOUT_S` unless they set their own timeout; a test
    without an ``xdist_group`` joins its file's (``--dist loadgroup`` then keeps a file's
    tests on one worker, as ``loadfile`` did, and a group spans files where tests share runs)."""
    xdist = config.pluginmanager.hasplugin("xdist")  # not loaded in the VM tier
    for item in items:
        if item.get_closest_marker("slow") and not item.get_closest_marker("timeout"):
            item.add_marker(pytest.mark.timeout(SLOW_TIMEOUT_S))
        if xdist and not item.get_closest_marker("xdist_group"):
            item.add_marker(pytest.mark.xdist_group(item.path.name))
