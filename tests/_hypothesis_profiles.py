"""Hypothesis settings profiles of the property tests (imported by tests/test_reliability.py).

``default``
    What ``python -m pytest`` runs: derandomized (a fixed seed, the same examples on
    every run and machine), at most 30 examples per property, no deadline (CI machines
    differ in speed), no example database written.
``thorough``
    1000 examples per property, still derandomized, for a deeper check before a release.

Choose one with the ``HYPOTHESIS_PROFILE`` environment variable::

    HYPOTHESIS_PROFILE=thorough python -m pytest tests/test_reliability.py

or with hypothesis's own pytest option, which needs the profiles registered before
pytest configures itself (``-p`` loads this module as a plugin first)::

    python -m pytest -p tests._hypothesis_profiles --hypothesis-profile=thorough \\
        tests/test_reliability.py

The property tests themselves carry no ``max_examples`` and so follow the profile.
"""

import os

from hypothesis import HealthCheck, settings

_COMMON = dict(derandomize=True, deadline=None, database=None, print_blob=True,
               suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

settings.register_profile("default", max_examples=30, **_COMMON)
settings.register_profile("thorough", max_examples=1000, **_COMMON)

#: The profile chosen by ``HYPOTHESIS_PROFILE`` (default ``"default"``).
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "default")

if settings.get_current_profile_name() in ("default", None) or PROFILE != "default":
    # keep a profile loaded by --hypothesis-profile; else apply the environment's choice
    settings.load_profile(PROFILE)
