"""Test-suite configuration shared by every test module."""

from __future__ import annotations

from hypothesis import settings

# Property tests draw the same examples on every run and keep no example database, so a
# run (locally or in CI) is reproducible and a failure seen once is seen again.
settings.register_profile("flatlab", derandomize=True, database=None)
settings.load_profile("flatlab")
