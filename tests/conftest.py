import os

import pytest

# Keep test runs off the user's default cache and results folders.
os.environ.setdefault("DENOISEBENCH_CACHE", os.path.join(os.path.dirname(__file__), "..", ".pytest_cache", "seq"))


@pytest.fixture(scope="session")
def runtime():
    from denoisebench.denoisers.cl import Runtime

    return Runtime()
