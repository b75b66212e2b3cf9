"""Checks every command line runs before it builds anything: the backend, the device,
the output paths and the optional dependencies.

Each check raises :class:`CLIError` with a one-line message that names the flag and the fix, e.g.
``--backend warp: the warp backend is not installed (No module named 'warp'); install leap-nav[warp]
or pass --backend taichi``. A command prints it as ``<prog>: error: <message>`` and exits with status
2 (argparse's), via :func:`fail` or :func:`report`; nothing here prints a traceback or builds a tile.
"""

from __future__ import annotations

import importlib.util
import os
import sys
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import NoReturn, TypeVar

__all__ = [
    "CLIError",
    "backend_problem",
    "check_backend",
    "check_device",
    "check_module",
    "check_output_dir",
    "check_output_file",
    "default_backend_name",
    "fail",
    "first_available_backend",
    "flag_given",
    "installed",
    "note",
    "one_line",
    "report",
]

T = TypeVar("T")

FALLBACK_ORDER = ("taichi", "numpy", "warp")
"""Backends suggested (or fallen back to) in this order when the one asked for is not installed:
taichi is the CPU preset's and the fastest on a CPU, numpy is always there."""

EXTRAS = {"warp": "warp", "taichi": "taichi", "mujoco": "mujoco", "mujoco_warp": "mujoco-warp"}
"""Optional import name → the ``leap-nav[...]`` extra that installs it."""


class CLIError(ValueError):
    """A bad invocation: the message is one line naming the flag and the fix."""


def one_line(message: object) -> str:
    """``message`` as one line (newlines and runs of spaces collapsed)."""
    return " ".join(str(message).split())


def fail(prog: str, message: object) -> NoReturn:
    """Print ``<prog>: error: <message>`` (one line) to stderr and exit with status 2."""
    print(f"{prog}: error: {one_line(message)}", file=sys.stderr, flush=True)
    raise SystemExit(2)


def note(prog: str, message: object) -> None:
    """Print ``<prog>: note: <message>`` (one line) to stderr."""
    print(f"{prog}: note: {one_line(message)}", file=sys.stderr, flush=True)


def report(prog: str, check: Callable[[], T]) -> T:
    """Run ``check()``; on :class:`CLIError` (or any ``ValueError``) :func:`fail` with its message."""
    try:
        return check()
    except ValueError as e:
        fail(prog, e)


def flag_given(argv: Sequence[str] | None, *flags: str) -> bool:
    """Whether any of ``flags`` (``--name``; ``--name=value`` and the ``_`` spelling count) is in ``argv``."""
    if argv is None:
        argv = sys.argv[1:]
    names = _spellings(flags)
    return any(a.split("=", 1)[0] in names for a in argv)


def _spellings(flags: Sequence[str]) -> set[str]:
    """``flags`` (``--some-name``) and their ``--some_name`` spellings."""
    return set(flags) | {"--" + f[2:].replace("-", "_") for f in flags}


def flag_value(argv: Sequence[str] | None, flag: str, default: str) -> tuple[str, list[str]]:
    """The value of ``flag`` in ``argv`` (``--name v`` or ``--name=v``, the ``_`` spelling too; the last one
    wins) and ``argv`` without it; ``default`` where it is absent.

    Raises:
        CLIError: the flag is last in ``argv`` with no value.
    """
    args = list(sys.argv[1:] if argv is None else argv)
    names = _spellings((flag,))
    value, rest, i = default, [], 0
    while i < len(args):
        name, eq, inline = args[i].partition("=")
        if name in names:
            if eq:
                value = inline
            elif i + 1 < len(args):
                value, i = args[i + 1], i + 1
            else:
                raise CLIError(f"{flag} needs a value")
        else:
            rest.append(args[i])
        i += 1
    return value, rest


# -- backends -------------------------------------------------------------------------------------
def default_backend_name() -> str:
    """The backend ``None`` stands for: ``$LEAP_BACKEND``, else numpy (as :func:`leap.api.get_backend`)."""
    from leap.api import DEFAULT_BACKEND

    return os.environ.get("LEAP_BACKEND", "").strip() or DEFAULT_BACKEND


def backend_problem(name: str) -> str | None:
    """``None`` if the backend ``name`` imports (via the leap.api registry), else why not (one line)."""
    from leap.api import BackendError, get_backend

    try:
        get_backend(name)
    except BackendError as e:
        return one_line(e.__cause__ or e)
    return None


def first_available_backend(exclude: Iterable[str] = ()) -> str | None:
    """The first installed backend of :data:`FALLBACK_ORDER` not in ``exclude`` (None: none is)."""
    skip = set(exclude)
    for name in FALLBACK_ORDER:
        if name not in skip and backend_problem(name) is None:
            return name
    return None


def _registered() -> list[str]:
    from leap.api import registered_backends

    return registered_backends()


def check_backend(name: str | None, *, flag: str = "--backend") -> str:
    """The backend name ``name`` stands for (``None``: the default), refusing an unknown or uninstalled one.

    Raises:
        CLIError: ``--backend foo: unknown backend; choose one of numpy, taichi, warp``, or for a backend
            whose library is missing ``... install leap-nav[warp] or pass --backend taichi``.
    """
    resolved = default_backend_name() if name is None else name
    where = f"{flag} {resolved}" if name is not None else f"$LEAP_BACKEND={resolved}"
    if not isinstance(resolved, str) or resolved not in _registered():
        raise CLIError(f"{where}: unknown backend; choose one of {', '.join(_registered())}")
    why = backend_problem(resolved)
    if why is not None:
        other = first_available_backend(exclude=[resolved])
        fix = f"install leap-nav[{resolved}]" if resolved in EXTRAS else "install it"
        if other is not None:
            fix += f" or pass {flag} {other}"
        raise CLIError(f"{where}: the {resolved} backend is not available ({why}); {fix}")
    return resolved


def check_cuda_graphs(device: str, backends: Iterable[str], *, flag: str = "--backend") -> None:
    """Refuse ``--cuda-graphs`` off CUDA or with a backend whose kernels a CUDA graph cannot capture
    (:attr:`leap.api.Backend.cuda_graph_capturable`): the flag graphs the environment step too.

    Args:
        device: The run's torch device.
        backends: Resolved backend names (:func:`check_backend`).
        flag: The option that names them, for the message (``--backend``, ``--backends``).

    Raises:
        CLIError: ``--cuda-graphs needs a CUDA --device, got 'cpu'; ...`` or ``... --backend has
            'numpy': pass --backend warp or drop --cuda-graphs``.
    """
    from leap.api import get_backend

    if str(device).split(":")[0] != "cuda":
        raise CLIError(f"--cuda-graphs needs a CUDA --device, got {device!r}; drop --cuda-graphs")
    for name in backends:
        if not get_backend(name).cuda_graph_capturable:
            raise CLIError(
                f"--cuda-graphs also graphs the environment step, which needs a backend whose kernels a "
                f"CUDA graph captures (warp); {flag} has {name!r}: pass {flag} warp or drop --cuda-graphs"
            )


# -- devices --------------------------------------------------------------------------------------
def check_device(device: str, *, flag: str = "--device", fix: str | None = None) -> str:
    """Refuse a torch device this machine does not have (``cuda`` without CUDA, ``cuda:3`` of 2 GPUs,
    a malformed name); ``fix`` replaces the default advice (``pass --device cpu``)."""
    import torch

    fix = fix or f"pass {flag} cpu"
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError, ValueError):
        raise CLIError(f"{flag} {device}: not a torch device; use cpu, cuda or cuda:N") from None
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            build = (
                "this torch build has no CUDA" if torch.version.cuda is None else "no CUDA device is visible"
            )
            raise CLIError(
                f"{flag} {device}: CUDA is not available ({build}, torch {torch.__version__}); {fix}"
            )
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise CLIError(
                f"{flag} {device}: this machine has {torch.cuda.device_count()} CUDA device(s); "
                f"pass {flag} cuda:0{f'..cuda:{torch.cuda.device_count() - 1}' if torch.cuda.device_count() > 1 else ''} or cpu"
            )
    elif dev.type == "mps":
        if not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
            raise CLIError(f"{flag} {device}: MPS is not available on this machine; {fix}")
    elif dev.type != "cpu":
        raise CLIError(f"{flag} {device}: unsupported device type {dev.type!r}; use cpu or cuda")
    return device


# -- output paths ---------------------------------------------------------------------------------
def _check_parents(path: Path, flag: str, what: str) -> None:
    """The first existing ancestor of ``path`` must be a writable directory (no regular file above it)."""
    for parent in path.parents:
        if parent.exists() or parent.is_symlink():
            if not parent.is_dir():
                raise CLIError(
                    f"{flag} {path}: cannot create the {what}: {parent} is a file, not a directory; "
                    f"pick another {flag}"
                )
            if not os.access(parent, os.W_OK | os.X_OK):
                raise CLIError(f"{flag} {path}: {parent} is not writable; pick another {flag}")
            return


def check_output_dir(path: str | os.PathLike, *, flag: str = "--out") -> Path:
    """Refuse an output directory that cannot be created or written: an existing file, one under a
    regular file, or one below a directory without write permission. Creates nothing."""
    p = Path(path)
    if p.exists() or p.is_symlink():
        if not p.is_dir():
            raise CLIError(f"{flag} {p}: it is a file, not a directory; pick another {flag}")
        if not os.access(p, os.W_OK | os.X_OK):
            raise CLIError(f"{flag} {p}: the directory is not writable; pick another {flag}")
        return p
    _check_parents(p, flag, "directory")
    return p


def check_output_file(path: str | os.PathLike, *, flag: str) -> Path:
    """Refuse an output file that cannot be written: a directory, or one under a regular file or an
    unwritable directory. Creates nothing."""
    p = Path(path)
    if p.is_dir():
        raise CLIError(f"{flag} {p}: it is a directory; give a file name")
    if p.exists() and not os.access(p, os.W_OK):
        raise CLIError(f"{flag} {p}: the file is not writable; pick another {flag}")
    _check_parents(p, flag, "file")
    return p


# -- optional dependencies ------------------------------------------------------------------------
def installed(module: str) -> bool:
    """Whether the top-level package ``module`` can be imported (found; nothing is imported)."""
    try:
        return importlib.util.find_spec(module) is not None
    except (ImportError, ValueError):
        return False


def check_module(module: str, *, needed_by: str, alternative: str | None = None) -> None:
    """Refuse a missing optional package: ``<needed_by> needs <module>, which is not installed;
    install leap-nav[<extra>] [or <alternative>]``."""
    if not installed(module):
        extra = EXTRAS.get(module)
        fix = f"install leap-nav[{extra}]" if extra else f"pip install {module}"
        if alternative:
            fix += f" or {alternative}"
        raise CLIError(f"{needed_by} needs the {module} package, which is not installed; {fix}")
