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
import pytest  # noqa: E402
from hypothesis import HealthCheck, settings  # noqa: E402

jax.config.update("jax_numpy_rank_promotion", "raise")

settings.register_profile(
    "jiwoa", deadline=None, max_examples=25, derandomize=True,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
settings.load_profile("jiwoa")


# ----------------------------------------------------------------------------------------------
# Memory mappings. XLA's CPU backend maps every kernel of a compiled program on pages of its own
# (code, constants, data: about 240 mappings for one IWOA program), and frees them only with the
# executable. A pytest worker keeps every program it compiled (JAX's jit caches, jiwoa.pipeline)
# and runs half the suite, so it passed Linux's limit on mappings per process
# (/proc/sys/vm/max_map_count, 65,530 by default): the next mmap failed and XLA's compiler
# crashed the worker with a segmentation fault, in whichever test came next. Between test files,
# once the worker holds more than 40% of the limit, its compiled programs are released (a file's
# own tests still share theirs; a later file compiles again what it needs).

@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs_between_files():
    yield
    from jiwoa import compilation, pipeline
    held = compilation.memory_mappings()   # None where not Linux: no such limit to watch
    if held is not None and held[0] > 0.4 * held[1]:
        pipeline.release_programs()
