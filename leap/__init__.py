"""leap — an open implementation of LEAP (Learning Emergent Active Perception for quadruped navigation).

``import leap`` is cheap: it imports NumPy only. Accelerated backends (Taichi, Warp) are imported
and initialised on first use through :func:`leap.get_backend`.
"""

from leap.api import Backend, BackendError, BeliefState, EikonalResult, Scene, available_backends, get_backend

__version__ = "0.1.0"

__all__ = [
    "Backend",
    "BackendError",
    "BeliefState",
    "EikonalResult",
    "Scene",
    "__version__",
    "available_backends",
    "get_backend",
]
