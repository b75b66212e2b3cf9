"""``leap-export``: the deployment actors as ONNX files (docs/export.md).

* **Navigation policy** (``leap-export SRC DST.onnx``): SRC is what ``leap-eval --checkpoint`` takes — a
  ``leap-train`` checkpoint, a policy file, or ``shipped:<variant>`` / ``shipped:<set>/<variant>``. The
  graph is :meth:`ActorCritic.act_deterministic <leap.learn.policy.ActorCritic.act_deterministic>`:
  only the actor's tokens ([CLS] and the belief-map patches; the GT patches too in the ``gt`` variant),
  no [CRITIC] token, no privileged vector (§10 deployment). Inputs, float32, batch axis dynamic:
  ``robot`` (B, 33), ``bm_fine`` and ``bm_coarse`` (B, 5, 32, 32) RAW belief views (μ̂, σ̂, n_c, n_g, n_v:
  the graph applies ``log1p`` to the counts), and for the ``gt`` variant ``gt_fine``, ``gt_coarse``
  (B, 2, 32, 32). Outputs: ``action_mean`` (B, 4), the raw (pre-tanh) Gaussian mean, 0 on the channels
  the variant does not control, and ``command`` (B, 4), that mean squashed to (v [m/s], ψ̇ [rad/s],
  pan rate, tilt rate [rad/s]) by :func:`leap.learn.env.dynamics.squash_actions`.
* **π_loco** (``leap-export --loco SRC DST.onnx``): SRC is a ``leap-go2 train-loco`` policy file or
  checkpoint (as ``leap-go2 eval-loco --policy``), or ``shipped:pi_loco`` (the packaged one). Input
  ``obs`` (B, 66), output ``action`` (B, 12): the deterministic actor, joint target =
  stand pose + action_scale · clip(action, ±action_clip) [rad].

Input normalisation travels inside the graph: the navigation policy's running statistics
(``policy.obs_norm``, float64 buffers) become float32 constants computed exactly as
:class:`~leap.learn.policy.RunningNorm` computes them at run time, and π_loco's normaliser is part of
its actor. The same statistics and the file's metadata (kind, variant, inputs and outputs with their
shapes, action channels and command ranges, source, training progress, exporter) are written into the
ONNX ``metadata_props`` (one entry per top-level key; values other than strings JSON-encoded) and into
a JSON sidecar next to the model (``DST.onnx`` → ``DST.json``). Both files are written atomically, and
only after ONNX Runtime has run the exported graph and matched the torch actor on random inputs.

Needs ``onnx`` and ``onnxruntime`` (``pip install 'leap-nav[export]'``); ``--exporter dynamo`` also
needs ``onnxscript``. Bad arguments are reported in one line with exit status 2.
"""

from __future__ import annotations

import copy
import hashlib
import importlib.util
import io
import json
import math
import os
import pickle
import sys
import warnings
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Annotated, Any, Final, Literal, get_args

import numpy as np
import torch
import tyro
from torch import Tensor, nn

from leap import constants as C
from leap._io import atomic_output, write_text_atomic

FORMAT: Final = "leap-onnx-v1"
"""``format`` entry of every exported file's metadata."""
DEFAULT_OPSET: Final = 17
"""ONNX opset of the export (17: native LayerNormalization; ONNX Runtime ≥ 1.13)."""
MIN_OPSET: Final = 14
"""The lowest opset the attention layers export at (the TorchScript exporter's SDPA needs 14)."""
Exporter = Literal["torchscript", "dynamo"]
EXPORTERS: Final = get_args(Exporter)
"""``torch.onnx.export`` back ends: the TorchScript tracer (``dynamo=False``, the default: no onnxscript
needed) or the torch.export-based exporter (``dynamo=True``, needs onnxscript)."""
CHECK_ATOL: Final = 1e-4
"""The export is refused if ONNX Runtime's outputs differ from torch's by more than this on random inputs."""
LOCO_SHIPPED: Final = "shipped:pi_loco"
"""``--loco`` SRC naming the π_loco policy shipped in the package (``leap/go2/data/pi_loco.pt``)."""

ACTION_CHANNELS: Final = ("v", "yaw_rate", "pan_rate", "tilt_rate")
"""The navigation action's channels, in order."""
COMMAND_UNITS: Final = ("m/s", "rad/s", "rad/s", "rad/s")
COMMAND_LOW: Final = (C.V_MIN, -C.YAW_RATE_MAX, -C.GIMBAL_RATE_MAX, -C.GIMBAL_RATE_MAX)
COMMAND_HIGH: Final = (C.V_MAX, C.YAW_RATE_MAX, C.GIMBAL_RATE_MAX, C.GIMBAL_RATE_MAX)
LOCO_OBS_LAYOUT: Final = (
    ("base_lin_vel_body", 3),
    ("base_ang_vel_body", 3),
    ("projected_gravity", 3),
    ("joint_pos_minus_stand", 12),
    ("joint_vel", 12),
    ("previous_action", 12),
    ("command_v_yaw_rate", 2),
    ("height_scan", 19),
)
"""π_loco's actor observation (66), as ``leap.go2.env`` documents it (units there)."""


class ExportError(ValueError):
    """A source or destination that cannot be exported (``leap-export`` exits with status 2)."""


class MissingDependencyError(ImportError):
    """onnx / onnxruntime (or onnxscript for the dynamo exporter) is not installed."""


def require_onnx(exporter: str = "torchscript") -> None:
    """Raise :class:`MissingDependencyError` unless the packages the export needs are importable."""
    need = ["onnx", "onnxruntime"] + (["onnxscript"] if exporter == "dynamo" else [])
    missing = [m for m in need if importlib.util.find_spec(m) is None]
    if missing:
        extra = " and onnxscript" if "onnxscript" in missing else ""
        raise MissingDependencyError(
            f"the ONNX export needs {', '.join(missing)}: install leap-nav[export]{extra} "
            f"(pip install 'leap-nav[export]'{' onnxscript' if extra else ''})"
        )


# -- the exported modules -------------------------------------------------------------------------
class _FrozenNorm(nn.Module):
    """A :class:`~leap.learn.policy.RunningNorm` frozen to float32 constants.

    ``mean`` and ``1/sqrt(var + eps)`` are computed in float64 and cast to float32 exactly as
    ``RunningNorm.forward`` does for float32 inputs, so the result is bit-identical to it.
    """

    def __init__(self, norm: nn.Module) -> None:
        super().__init__()
        from leap.learn.policy import NORM_CLIP

        self.clip = float(NORM_CLIP)
        self.register_buffer("mean", norm.mean.detach().to(torch.float32).cpu().clone())
        self.register_buffer(
            "inv_std", torch.rsqrt(norm.var.detach() + norm.eps).to(torch.float32).cpu().clone()
        )

    def forward(self, x: Tensor) -> Tensor:
        shape = (1, -1) + (1,) * (x.dim() - 2)
        return ((x - self.mean.reshape(shape)) * self.inv_std.reshape(shape)).clamp(-self.clip, self.clip)


def nav_input_names(variant: str) -> tuple[str, ...]:
    """The deployment inputs of a navigation-policy variant (GT maps only for ``gt``)."""
    return ("robot", "bm_fine", "bm_coarse") + (("gt_fine", "gt_coarse") if variant == "gt" else ())


class NavActor(nn.Module):
    """The navigation policy's deployment actor: raw observations → ``(action_mean, command)``.

    A frozen float32 CPU copy of ``policy`` (input statistics as constants, :class:`_FrozenNorm`);
    ``action_mean`` is ``policy.act_deterministic(obs)`` and ``command`` its
    :func:`~leap.learn.env.dynamics.squash_actions`.

    Args:
        policy: A :class:`leap.learn.policy.ActorCritic` (left untouched).
    """

    def __init__(self, policy: nn.Module) -> None:
        super().__init__()
        p = copy.deepcopy(policy).cpu().float().eval()
        keys = nav_input_names(p.variant)
        if p.obs_norm is not None:
            # .float() above cast the float64 statistics; take them from the original, in float64.
            p.obs_norm = nn.ModuleDict({k: _FrozenNorm(policy.obs_norm[k]) for k in keys})
        for q in p.parameters():
            q.requires_grad_(False)
        self.policy = p
        self.variant = str(p.variant)
        self.input_names = keys

    def forward(
        self, robot: Tensor, bm_fine: Tensor, bm_coarse: Tensor, *gt: Tensor
    ) -> tuple[Tensor, Tensor]:
        from leap.learn.env.dynamics import squash_actions

        obs = dict(zip(self.input_names, (robot, bm_fine, bm_coarse, *gt), strict=True))
        mean = self.policy.act_deterministic(obs)
        return mean, squash_actions(mean)


class _GTNavActor(NavActor):
    """:class:`NavActor` of the ``gt`` variant (five named inputs, for the exporters' signatures)."""

    def forward(  # type: ignore[override]
        self, robot: Tensor, bm_fine: Tensor, bm_coarse: Tensor, gt_fine: Tensor, gt_coarse: Tensor
    ) -> tuple[Tensor, Tensor]:
        return super().forward(robot, bm_fine, bm_coarse, gt_fine, gt_coarse)


def nav_actor(policy: nn.Module) -> NavActor:
    """The :class:`NavActor` of an ``ActorCritic`` (of the right signature for its variant)."""
    return (_GTNavActor if policy.variant == "gt" else NavActor)(policy)


class LocoActor(nn.Module):
    """π_loco's deterministic actor (normaliser + MLP) as a float32 CPU copy: obs (B, 66) → action (B, 12)."""

    def __init__(self, actor: nn.Module) -> None:
        super().__init__()
        self.actor = copy.deepcopy(actor).cpu().float().eval()
        for q in self.actor.parameters():
            q.requires_grad_(False)
        self.input_names = ("obs",)

    def forward(self, obs: Tensor) -> Tensor:
        return self.actor(obs)


# -- sample inputs ----------------------------------------------------------------------------------
def nav_sample_inputs(variant: str, batch: int, *, seed: int = 0) -> dict[str, Tensor]:
    """Random float32 inputs of the navigation actor (belief counts and σ̂ non-negative)."""
    from leap.learn.policy import OBS_SHAPES

    g = torch.Generator().manual_seed(seed)
    out = {}
    for k in nav_input_names(variant):
        x = torch.randn(batch, *OBS_SHAPES[k], generator=g)
        if k.startswith("bm_"):
            x[:, 1:] = x[:, 1:].abs() * 3
        out[k] = x
    return out


def loco_sample_inputs(batch: int, *, seed: int = 0, actor: nn.Module | None = None) -> dict[str, Tensor]:
    """Random float32 observations of π_loco's actor: N(0, 1), or with ``actor`` drawn from its
    normaliser's statistics (mean + std · N(0, 1): observations of the scale it was trained on)."""
    from leap.go2.env import ACTOR_OBS_DIM

    x = torch.randn(batch, ACTOR_OBS_DIM, generator=torch.Generator().manual_seed(seed))
    if actor is not None:
        norm = actor.norm
        x = norm.mean.detach().float().cpu() + norm.var.detach().float().cpu().sqrt() * x
    return {"obs": x}


# -- the ONNX writer ------------------------------------------------------------------------------
def _json_safe(value: Any) -> Any:
    """``value`` with tensors/arrays as lists, tuples as lists, non-finite floats as None."""
    if isinstance(value, Tensor):
        value = value.detach().cpu().tolist()
    if isinstance(value, np.ndarray):
        value = value.tolist()
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, dict):
        return {str(k): _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    return str(value)


def sidecar_path(dst: str | os.PathLike) -> Path:
    """The JSON sidecar of an ONNX file: ``X.onnx`` → ``X.json`` (other names: ``+ '.json'``)."""
    dst = Path(dst)
    return dst.with_suffix(".json") if dst.suffix.lower() == ".onnx" else dst.with_name(dst.name + ".json")


def check_destination(dst: str | os.PathLike) -> Path:
    """Refuse a destination that cannot be written: a directory, or one under a regular file.

    Raises:
        ExportError: naming the offending path.
    """
    dst = Path(dst)
    if dst.is_dir():
        raise ExportError(f"destination {str(dst)!r} is a directory; give a file name such as model.onnx")
    for parent in dst.parents:
        if parent.exists():
            if not parent.is_dir():
                raise ExportError(f"cannot write {str(dst)!r}: {str(parent)!r} is a file, not a directory")
            break
    side = sidecar_path(dst)
    if side.is_dir():
        raise ExportError(f"cannot write the sidecar {str(side)!r}: it is a directory")
    return dst


def _to_onnx(
    module: nn.Module,
    inputs: dict[str, Tensor],
    output_names: Sequence[str],
    *,
    opset: int,
    exporter: str,
):
    """``torch.onnx.export`` of ``module`` with a dynamic batch axis; returns the ``onnx.ModelProto``."""
    if exporter not in EXPORTERS:
        raise ExportError(f"exporter must be one of {', '.join(EXPORTERS)}; got {exporter!r}")
    if opset < MIN_OPSET:
        raise ExportError(f"opset must be >= {MIN_OPSET} (scaled_dot_product_attention); got {opset}")
    top = _max_opset(exporter)
    if top is not None and opset > top:
        raise ExportError(
            f"the {exporter} exporter of torch {torch.__version__} supports opsets up to {top}; got {opset}"
        )
    try:
        return _torch_onnx_export(module, inputs, output_names, opset=opset, exporter=exporter)
    except ExportError:
        raise
    except Exception as e:  # an opset the exporter does not support, ...: one line, not a traceback
        line = (str(e).strip().splitlines() or [type(e).__name__])[0]
        raise ExportError(f"torch.onnx.export ({exporter}, opset {opset}) failed: {line}") from e


def _max_opset(exporter: str) -> int | None:
    """The highest opset this torch's exporter writes (None: unknown; the exporter itself then decides)."""
    try:
        from torch.onnx import _constants

        return int(
            _constants.ONNX_TORCHSCRIPT_EXPORTER_MAX_OPSET
            if exporter == "torchscript"
            else _constants.ONNX_MAX_OPSET
        )
    except (ImportError, AttributeError):
        return None


def _torch_onnx_export(
    module: nn.Module, inputs: dict[str, Tensor], output_names: Sequence[str], *, opset: int, exporter: str
):
    import onnx

    args = tuple(inputs.values())
    names = list(inputs)
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of dynamo=True, which needs onnxscript; it
        # remains the lighter, well-tested path for these static graphs.
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", FutureWarning)
        warnings.simplefilter("ignore", UserWarning)
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        if exporter == "torchscript":
            buf = io.BytesIO()
            axes = {k: {0: "batch"} for k in [*names, *output_names]}
            torch.onnx.export(
                module,
                args,
                buf,
                dynamo=False,
                opset_version=opset,
                input_names=names,
                output_names=list(output_names),
                dynamic_axes=axes,
                do_constant_folding=True,
            )
            return onnx.load_model_from_string(buf.getvalue())
        if exporter == "dynamo":
            batch = torch.export.Dim("batch", min=1)
            program = torch.onnx.export(
                module,
                args,
                dynamo=True,
                opset_version=opset,
                input_names=names,
                output_names=list(output_names),
                dynamic_shapes=tuple({0: batch} for _ in args),
                verbose=False,
            )
            return program.model_proto
    raise AssertionError(exporter)


def run_onnx(model: Any, inputs: dict[str, Tensor | np.ndarray]) -> dict[str, np.ndarray]:
    """Run an ONNX model (a path, bytes or ``onnx.ModelProto``) with ONNX Runtime on the CPU.

    Returns:
        Every output by name, as NumPy arrays.
    """
    import onnxruntime as ort

    if hasattr(model, "SerializeToString"):
        model = model.SerializeToString()
    elif isinstance(model, (str, os.PathLike)):
        model = str(model)
    opts = ort.SessionOptions()
    opts.log_severity_level = 3
    sess = ort.InferenceSession(model, sess_options=opts, providers=["CPUExecutionProvider"])
    feed = {
        k: np.ascontiguousarray(v.numpy() if isinstance(v, Tensor) else v, dtype=np.float32)
        for k, v in inputs.items()
    }
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(names, feed), strict=True))


def write_onnx(
    module: nn.Module,
    sample: dict[str, Tensor],
    check: dict[str, Tensor],
    output_names: Sequence[str],
    dst: str | os.PathLike,
    metadata: dict[str, Any],
    *,
    opset: int = DEFAULT_OPSET,
    exporter: str = "torchscript",
) -> dict[str, Any]:
    """Export ``module``, check it with ONNX Runtime, and write it and its JSON sidecar atomically.

    Args:
        module: The exported module (called with ``*sample.values()``; returns ``output_names``).
        sample: Named example inputs the exporter traces with.
        check: Named inputs of another batch size run by both torch and ONNX Runtime.
        output_names: Names of the module's outputs, in order.
        dst: The ONNX file; the sidecar is :func:`sidecar_path`.
        metadata: JSON-able metadata; ``check_max_abs_error``, ``opset`` and ``exporter`` are added.

    Returns:
        The metadata written.

    Raises:
        RuntimeError: ONNX Runtime's outputs differ from torch's by more than :data:`CHECK_ATOL`.
    """
    import onnx

    dst = check_destination(dst)
    require_onnx(exporter)
    module = module.eval()
    model = _to_onnx(module, sample, output_names, opset=opset, exporter=exporter)
    with torch.no_grad():
        ref = module(*check.values())
    ref = ref if isinstance(ref, tuple) else (ref,)
    got = run_onnx(model, check)
    err = max(float(np.max(np.abs(got[n] - r.numpy()))) for n, r in zip(output_names, ref, strict=True))
    if not err <= CHECK_ATOL:
        raise RuntimeError(
            f"the exported graph differs from the torch actor by {err:.3g} (> {CHECK_ATOL:g}); not written"
        )
    meta = _json_safe(
        {
            **metadata,
            "opset": int(opset),
            "exporter": exporter,
            "torch_version": torch.__version__,
            "check_max_abs_error": err,
        }
    )
    del model.metadata_props[:]
    for k, v in meta.items():
        entry = model.metadata_props.add()
        entry.key, entry.value = k, v if isinstance(v, str) else json.dumps(v)
    model.producer_name = "leap-export"
    model.doc_string = (
        f"LEAP {meta.get('kind', '')} actor ({meta.get('variant', '')}); metadata: {sidecar_path(dst).name}"
    )
    onnx.checker.check_model(model)
    with atomic_output(dst, suffix=".tmp.onnx") as tmp:
        onnx.save_model(model, str(tmp))
    write_text_atomic(sidecar_path(dst), json.dumps(meta, indent=2) + "\n")
    return meta


# -- navigation policy ----------------------------------------------------------------------------
def _norm_stats(norms: nn.ModuleDict | None, keys: Sequence[str]) -> dict[str, Any] | None:
    if norms is None:
        return None
    from leap.learn.policy import NORM_CLIP

    return {
        "formula": "clip((x - mean) / sqrt(var + eps), -clip, clip), per feature (robot) or channel (maps), "
        "after log1p of the belief count channels",
        "clip": float(NORM_CLIP),
        "stats": {
            k: {
                "mean": norms[k].mean.tolist(),
                "var": norms[k].var.tolist(),
                "count": float(norms[k].count),
                "eps": float(norms[k].eps),
            }
            for k in keys
        },
    }


def source_info(source: str | os.PathLike, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """``source`` (SRC as given, e.g. ``shipped:active``) and, for a file ``path``, its absolute path and
    SHA-256 (which bytes were exported)."""
    info: dict[str, Any] = {"source": str(source)}
    if path is not None and Path(path).is_file():
        digest = hashlib.sha256()
        with open(path, "rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                digest.update(block)
        info |= {"source_file": str(Path(path).resolve()), "source_sha256": digest.hexdigest()}
    return info


def nav_metadata(
    policy: nn.Module,
    *,
    source: str = "",
    source_file: str | os.PathLike | None = None,
    training: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The metadata of an exported navigation actor (see the module docstring)."""
    from leap.learn.policy import OBS_SHAPES

    variant = str(policy.variant)
    keys = nav_input_names(variant)
    mask = policy.action_mask.tolist()
    return {
        "format": FORMAT,
        "kind": "nav",
        "variant": variant,
        **source_info(source, source_file),
        "inputs": {k: ["batch", *OBS_SHAPES[k]] for k in keys},
        "outputs": {"action_mean": ["batch", 4], "command": ["batch", 4]},
        "input_notes": {
            "robot": "robot state (SPEC §9; leap.learn.env.observations.ROBOT_STATE_LAYOUT)",
            "bm_fine": f"raw belief view {list(C.BELIEF_CHANNELS)}; the graph applies log1p to the counts",
            "bm_coarse": f"raw belief view {list(C.BELIEF_CHANNELS)}; the graph applies log1p to the counts",
            **(
                {
                    "gt_fine": "ground-truth map view (2 channels)",
                    "gt_coarse": "ground-truth map view (2 channels)",
                }
                if variant == "gt"
                else {}
            ),
        },
        "action_mean": "raw (pre-tanh) Gaussian mean; 0 on channels the variant does not control",
        "command": "lo + (hi - lo) * (tanh(action_mean) + 1) / 2 per channel",
        "action_channels": list(ACTION_CHANNELS),
        "command_units": list(COMMAND_UNITS),
        "command_low": list(COMMAND_LOW),
        "command_high": list(COMMAND_HIGH),
        "controlled_channels": mask,
        "action_std": policy.std().detach().tolist(),
        "control_dt_s": C.DT,
        "normalization": _norm_stats(policy.obs_norm, keys),
        "policy_config": asdict(policy.config),
        "training": training or {},
        "leap_version": _leap_version(),
    }


def _leap_version() -> str:
    try:
        from importlib.metadata import version

        return version("leap-nav")
    except Exception:
        return ""


_TRAINING_KEYS: Final = ("iteration", "global_step", "pretrained_steps", "world_size", "num_envs", "rollout")


def load_nav_policy(src: str | os.PathLike) -> tuple[nn.Module, str, dict[str, Any]]:
    """The navigation policy of SRC (as ``leap-eval --checkpoint``), its resolved path and its training record.

    Raises:
        ExportError: SRC is missing, not a leap checkpoint or policy file, or names no shipped policy.
    """
    from leap.learn.checkpoint import load_checkpoint
    from leap.learn.evaluate.runs import load_policy_run

    try:
        run = load_policy_run(src)
        state = load_checkpoint(run.source)
    except (ValueError, FileNotFoundError, IsADirectoryError) as e:  # CheckpointError is a ValueError
        raise ExportError(str(e)) from e
    except (RuntimeError, EOFError, KeyError, AttributeError, pickle.UnpicklingError) as e:
        raise ExportError(f"cannot read {str(src)!r} as a leap-train checkpoint or policy file: {e}") from e
    policy = run.make_controller().policy
    training = {k: int(state[k]) for k in _TRAINING_KEYS if isinstance(state.get(k), (int, np.integer))}
    training["seed"] = int(run.seed)
    training["steps_trained"] = training.get("global_step", 0) + training.get("pretrained_steps", 0)
    training["kind"] = str(state.get("kind", "checkpoint"))
    return policy, run.source, training


def write_nav_onnx(
    policy: nn.Module,
    dst: str | os.PathLike,
    *,
    source: str = "",
    source_file: str | os.PathLike | None = None,
    training: dict[str, Any] | None = None,
    opset: int = DEFAULT_OPSET,
    exporter: str = "torchscript",
) -> dict[str, Any]:
    """Export an ``ActorCritic``'s deployment actor (:class:`NavActor`) to ``dst`` (+ its JSON sidecar).

    Returns:
        The metadata written (also in the file's ``metadata_props``).
    """
    from leap.learn.env.dynamics import squash_actions

    squash_actions(torch.zeros(1, 4))  # make its cached constants outside the trace
    module = nav_actor(policy)
    variant = module.variant
    meta = nav_metadata(policy, source=source, source_file=source_file, training=training)
    return write_onnx(
        module,
        nav_sample_inputs(variant, 2, seed=0),
        nav_sample_inputs(variant, 3, seed=1),
        ("action_mean", "command"),
        dst,
        meta,
        opset=opset,
        exporter=exporter,
    )


# -- π_loco -----------------------------------------------------------------------------------------
def load_loco_policy(src: str | os.PathLike) -> tuple[nn.Module, str, dict[str, Any]]:
    """π_loco's actor from a policy file, a ``train-loco`` checkpoint or ``shipped:pi_loco``, its path and
    the file's metadata (``leap.go2.evaluate.load_policy``).

    Raises:
        ExportError: SRC is missing or not a π_loco policy file or checkpoint.
    """
    from leap.go2.evaluate import DEFAULT_POLICY, load_policy

    text = str(src)
    path = Path(str(DEFAULT_POLICY)) if text in (LOCO_SHIPPED, "shipped:") else Path(src)
    if text.startswith("shipped:") and text not in (LOCO_SHIPPED, "shipped:"):
        raise ExportError(f"no shipped π_loco {text!r}; the shipped one is {LOCO_SHIPPED!r}")
    try:
        actor, meta = load_policy(path)
    except (ValueError, FileNotFoundError, IsADirectoryError) as e:
        raise ExportError(str(e)) from e
    except (RuntimeError, EOFError, KeyError, AttributeError, TypeError, pickle.UnpicklingError) as e:
        raise ExportError(
            f"cannot read {text!r} as a π_loco policy file or train-loco checkpoint: {e}"
        ) from e
    return actor, str(path), meta


def loco_metadata(
    actor: nn.Module,
    meta: dict[str, Any],
    *,
    source: str = "",
    source_file: str | os.PathLike | None = None,
) -> dict[str, Any]:
    """The metadata of an exported π_loco actor."""
    from leap.go2.env import ACTOR_OBS_DIM, EnvConfig
    from leap.go2.model import JOINT_NAMES, STAND_POSE

    assert sum(n for _, n in LOCO_OBS_LAYOUT) == ACTOR_OBS_DIM
    norm = actor.norm
    record = meta.get("record", {}) or {}
    return {
        "format": FORMAT,
        "kind": "loco",
        "variant": "pi_loco",
        **source_info(source, source_file),
        "inputs": {"obs": ["batch", int(meta.get("obs_dim", ACTOR_OBS_DIM))]},
        "outputs": {"action": ["batch", int(meta.get("act_dim", 12))]},
        "obs_layout": [[name, n] for name, n in LOCO_OBS_LAYOUT],
        "action": "joint target = stand_pose + action_scale * clip(action, -action_clip, action_clip) [rad], "
        "then clipped to the joint limits",
        "joint_names": list(JOINT_NAMES),
        "stand_pose": [float(v) for v in STAND_POSE],
        "action_scale": float(meta.get("action_scale", EnvConfig.action_scale)),
        "action_clip": float(EnvConfig.action_clip),
        "control_hz": C.LOCO_CONTROL_HZ,
        "hidden": list(meta.get("hidden", [])),
        "normalization": {
            "formula": "(obs - mean) / sqrt(var + eps)",
            "stats": {
                "obs": {
                    "mean": norm.mean.tolist(),
                    "var": norm.var.tolist(),
                    "count": float(norm.count),
                    "eps": float(norm.eps),
                }
            },
        },
        "training": {
            **{k: record[k] for k in ("iteration", "total_steps", "wall_s") if k in record},
            "steps_trained": record.get("total_steps"),
        },
        "leap_version": _leap_version(),
    }


def write_loco_onnx(
    actor: nn.Module,
    dst: str | os.PathLike,
    *,
    meta: dict[str, Any] | None = None,
    source: str = "",
    source_file: str | os.PathLike | None = None,
    opset: int = DEFAULT_OPSET,
    exporter: str = "torchscript",
) -> dict[str, Any]:
    """Export π_loco's actor (``leap.go2.policy.Actor``) to ``dst`` (+ its JSON sidecar); returns the metadata."""
    return write_onnx(
        LocoActor(actor),
        loco_sample_inputs(2, seed=0, actor=actor),
        loco_sample_inputs(3, seed=1, actor=actor),
        ("action",),
        dst,
        loco_metadata(actor, meta or {}, source=source, source_file=source_file),
        opset=opset,
        exporter=exporter,
    )


def export(
    src: str | os.PathLike,
    dst: str | os.PathLike,
    *,
    loco: bool = False,
    opset: int = DEFAULT_OPSET,
    exporter: str = "torchscript",
) -> dict[str, Any]:
    """``leap-export [--loco] SRC DST``: the navigation policy of SRC (checkpoint, policy file or
    ``shipped:…``), or with ``loco`` π_loco's deterministic actor, as ONNX; returns the metadata.

    Raises:
        ExportError: SRC cannot be read as that kind of policy, or DST cannot be written.
        MissingDependencyError: onnx / onnxruntime (or onnxscript for ``exporter="dynamo"``) is missing.
    """
    check_destination(dst)
    require_onnx(exporter)
    if loco:
        actor, path, meta = load_loco_policy(src)
        return write_loco_onnx(
            actor, dst, meta=meta, source=str(src), source_file=path, opset=opset, exporter=exporter
        )
    policy, path, training = load_nav_policy(src)
    return write_nav_onnx(
        policy, dst, source=str(src), source_file=path, training=training, opset=opset, exporter=exporter
    )


def export_nav(src: str | os.PathLike, dst: str | os.PathLike, **kwargs: Any) -> dict[str, Any]:
    """:func:`export` of a navigation policy."""
    return export(src, dst, loco=False, **kwargs)


def export_loco(src: str | os.PathLike, dst: str | os.PathLike, **kwargs: Any) -> dict[str, Any]:
    """:func:`export` of π_loco."""
    return export(src, dst, loco=True, **kwargs)


# -- command line -----------------------------------------------------------------------------------
@dataclass(frozen=True)
class ExportArgs:
    """Write a trained actor as ONNX for deployment (docs/export.md): the navigation policy's actor
    (act_deterministic: robot state and belief maps in, raw mean action and squashed command out), or
    with --loco the locomotion policy π_loco. Input normalisation is baked into the graph; metadata goes
    into the file and a JSON sidecar (DST.onnx → DST.json)."""

    src: Annotated[str, tyro.conf.Positional, tyro.conf.arg(metavar="SRC")]
    """leap-train checkpoint or policy file, shipped:<variant> or shipped:paper/<variant> (as leap-eval
    --checkpoint); with --loco a π_loco policy file, train-loco checkpoint or shipped:pi_loco."""
    dst: Annotated[Path, tyro.conf.Positional, tyro.conf.arg(metavar="DST")]
    """ONNX file to write (e.g. active.onnx)."""
    loco: bool = False
    """SRC is π_loco (leap-go2 train-loco), not a navigation policy."""
    opset: int = DEFAULT_OPSET
    """ONNX opset."""
    exporter: Exporter = "torchscript"
    """torch.onnx back end: torchscript, or dynamo (needs onnxscript)."""
    quiet: bool = False
    """Print nothing on success."""


PROG: Final = "leap-export"


def parse_args(argv: Sequence[str] | None = None) -> ExportArgs:
    """``leap-export``'s arguments (tyro over :class:`ExportArgs`; usage errors exit with status 2)."""
    return tyro.cli(
        ExportArgs, args=argv, prog=PROG, description=" ".join((ExportArgs.__doc__ or "").split())
    )


def main(argv: Sequence[str] | None = None) -> int:
    """Console entry point ``leap-export``; returns the exit status."""
    args = parse_args(argv)
    try:
        meta = export(args.src, args.dst, loco=args.loco, opset=args.opset, exporter=args.exporter)
    except (ExportError, MissingDependencyError) as e:
        print(f"leap-export: error: {e}", file=sys.stderr)
        return 2
    except RuntimeError as e:  # the exported graph failed its ONNX Runtime check
        print(f"leap-export: error: {e}", file=sys.stderr)
        return 1
    if not args.quiet:
        dst = Path(args.dst)
        ins = ", ".join(f"{k} {tuple(v)}" for k, v in meta["inputs"].items())
        outs = ", ".join(f"{k} {tuple(v)}" for k, v in meta["outputs"].items())
        norm = "normalised inputs" if meta.get("normalization") else "no input normalisation"
        print(
            f"wrote {dst} ({meta['kind']} {meta['variant']}; {ins} -> {outs}; {norm}; "
            f"max |onnx - torch| {meta['check_max_abs_error']:.2g})"
        )
        print(f"wrote {sidecar_path(dst)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
