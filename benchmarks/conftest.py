"""pytest-benchmark micro-benchmarks of the three operations at small sizes.

Not collected by the default test run (``testpaths`` excludes this folder). Run them with::

    python -m pytest benchmarks --benchmark-enable

``LEAP_BENCH_BACKENDS`` (comma list) narrows the backends; the default is every importable one.
"""

from __future__ import annotations

import os

import pytest

from leap.api import BackendError, get_backend, registered_backends


def _backends() -> list[str]:
    names = os.environ.get("LEAP_BENCH_BACKENDS")
    return [n.strip() for n in names.split(",")] if names else registered_backends()


@pytest.fixture(params=_backends())
def backend(request):
    try:
        return get_backend(request.param)
    except BackendError as e:
        pytest.skip(str(e))
