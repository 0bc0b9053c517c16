"""Settings every test shares: none may depend on the machine's speed.

Hypothesis' default 200 ms deadline per example fails tests on a loaded machine (a property
that takes 250 ms under two CPU hogs is not wrong): no deadline, anywhere.
"""

from __future__ import annotations

from hypothesis import settings

settings.register_profile("mhev-hil", deadline=None)
settings.load_profile("mhev-hil")
