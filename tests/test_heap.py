"""leap._heap: the evaluation CLIs fix glibc's mmap threshold; elsewhere it is a no-op."""

from __future__ import annotations

import platform
import sys

import pytest

from leap import _heap


@pytest.mark.skipif(
    not sys.platform.startswith("linux") or platform.libc_ver()[0] != "glibc", reason="needs glibc"
)
def test_sets_the_threshold_on_glibc():
    assert _heap.bound_heap_fragmentation() is True


def test_is_a_no_op_off_linux(monkeypatch):
    monkeypatch.setattr(_heap.sys, "platform", "darwin")
    assert _heap.bound_heap_fragmentation() is False


def test_leap_eval_sets_it_before_parsing(monkeypatch):
    """leap-eval's main calls it first (a usage error still exits 2 afterwards)."""
    from leap.learn.evaluate import cli

    seen = []
    monkeypatch.setattr(_heap, "bound_heap_fragmentation", lambda: seen.append(True) or True)
    with pytest.raises(SystemExit):
        cli.main(["--no-such-flag"])
    assert seen == [True]
