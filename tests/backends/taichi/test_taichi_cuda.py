"""The Taichi backend on CUDA (skipped without a GPU): every operation against the NumPy reference."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

torch = pytest.importorskip("torch")


@pytest.mark.cuda
@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_cuda_tensors_match_reference():
    """CUDA tensors in → ti.cuda, CUDA tensors out (and out= written in place), numbers equal to the reference."""
    script = Path(__file__).with_name("cuda_checks.py")
    proc = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 and "ALL CUDA CHECKS PASSED" in proc.stdout, proc.stdout + proc.stderr
