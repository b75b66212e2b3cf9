"""The Warp kernels compile for CUDA (sm_90, the H100) on a machine without a GPU, through Warp's NVRTC.

This catches CUDA-only code-generation errors before the code meets a GPU. It needs a Warp build
that ships NVRTC (the PyPI wheels do); about 2 s per module on a 2-core CPU.
"""

from __future__ import annotations

import importlib

import pytest

wp = pytest.importorskip("warp")


@pytest.mark.parametrize("module", ["raycast", "eikonal", "belief"])
def test_module_compiles_for_sm90(module, tmp_path):
    """Each kernel module compiles ahead of time to an sm_90 cubin."""
    from leap.backends.warp import runtime as rt

    rt.ensure_init()
    if 90 not in wp._src.context.runtime.nvrtc_supported_archs:
        pytest.skip("this Warp build has no NVRTC for sm_90")
    mod = importlib.import_module(f"leap.backends.warp.{module}")
    paths = wp.compile_aot_module(mod, arch=90, module_dir=str(tmp_path), use_ptx=False)
    assert paths and all(p.stat().st_size > 0 for p in paths)
