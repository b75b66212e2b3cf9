"""Fixtures of the conformance suite: every registered backend × every input kind it accepts.

* ``backend_name`` / ``backend`` — each name of ``leap.api.registered_backends()``, narrowed by
  ``LEAP_CONFORMANCE_BACKENDS`` (comma list). A backend that is registered (or asked for) but does
  not import FAILS its tests; it is never skipped.
* ``device`` — 'numpy' always; 'torch-cpu' and, when ``torch.cuda.is_available()``, 'cuda' for
  backends with ``accepts_torch = True``.
* ``reference`` — the NumPy reference backend.

The session seed (``LEAP_CONFORMANCE_SEED`` or random) is printed in the header and attached to
every failure report. CUDA cases run first: Taichi picks its arch once per process, from the
first inputs it sees, and a CUDA tensor after a CPU start would be refused.
"""

from __future__ import annotations

import os

import pytest

import leap
from conformance import harness
from leap.api import BackendError, registered_backends


def selected_backends() -> list[str]:
    """Backends under test: ``$LEAP_CONFORMANCE_BACKENDS`` if set, else every registered one."""
    text = os.environ.get(harness.BACKENDS_ENV, "").strip()
    if text:
        return [name.strip() for name in text.split(",") if name.strip()]
    return registered_backends()


def devices_for(name: str) -> list[str]:
    """Input kinds to test ``name`` with. A backend that fails to import gets 'numpy' (and fails there)."""
    try:
        backend = leap.get_backend(name)
    except BackendError:
        return ["numpy"]
    if not backend.accepts_torch:
        return ["numpy"]
    return [d for d in harness.DEVICES if d != "cuda" or harness.cuda_available()]


def pytest_report_header(config: pytest.Config) -> list[str]:
    return [f"leap conformance: backends {', '.join(selected_backends())}; {harness.replay_hint()}"]


def pytest_generate_tests(metafunc: pytest.Metafunc) -> None:
    if "backend_name" not in metafunc.fixturenames:
        return
    names = selected_backends()
    if "device" in metafunc.fixturenames:
        pairs = [(name, device) for name in names for device in devices_for(name)]
        metafunc.parametrize(("backend_name", "device"), pairs, ids=[f"{n}-{d}" for n, d in pairs])
    else:
        metafunc.parametrize("backend_name", names)


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Run the CUDA cases of this suite first (stable order otherwise); see the module docstring."""

    def is_cuda(item: pytest.Item) -> bool:
        spec = getattr(item, "callspec", None)
        return spec is not None and spec.params.get("device") == "cuda" and "backend_name" in spec.params

    items.sort(key=lambda item: not is_cuda(item))


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item: pytest.Item, call: pytest.CallInfo):
    outcome = yield
    report = outcome.get_result()
    if report.failed and "backend_name" in getattr(getattr(item, "callspec", None), "params", {}):
        report.sections.append(
            (
                "leap conformance",
                f"seed {harness.SEED}; replay this test with: "
                f"{harness.SEED_ENV}={harness.SEED} pytest '{item.nodeid}'",
            )
        )


def pytest_terminal_summary(terminalreporter, exitstatus, config) -> None:
    if terminalreporter.stats.get("failed"):
        terminalreporter.write_line(f"leap conformance: {harness.replay_hint()}")


@pytest.fixture
def backend(backend_name: str) -> leap.Backend:
    """The candidate backend; an import failure is a test failure (CI must show every backend ran)."""
    try:
        return leap.get_backend(backend_name)
    except BackendError as e:
        pytest.fail(f"backend {backend_name!r} cannot be used: {e}", pytrace=False)


@pytest.fixture
def reference() -> leap.Backend:
    """The NumPy reference backend."""
    return leap.get_backend(harness.REFERENCE)
