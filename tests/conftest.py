"""Test configuration: strict rank promotion (where population-vs-dimension bugs hide),
float32 by default; float64 tests opt in with ``with jax.enable_x64(True):``."""

import os
import tempfile

os.environ.setdefault("XLA_FLAGS", "")
# the CLI keeps compiled programs on disk by default: the tests (and the CLI processes they
# start) use a folder of their own, never the user's cache
os.environ["JIWOA_CACHE_DIR"] = tempfile.mkdtemp(prefix="jiwoa-test-cache-")
# no background compiler: each pytest-xdist worker already has a core of its own, and a
# program compiled ahead for one test's study would compile behind the next tests' backs
# (tests/test_pipeline.py turns it on where it is the subject)
os.environ["JIWOA_PREFETCH"] = "0"

import jax  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")

settings.register_profile(
    "jiwoa", deadline=None, max_examples=25, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.load_profile("jiwoa")
