"""Proximal policy optimisation for the shared masked actor-critic (SPEC §10, paper Table III).

Written here rather than taken from rsl_rl: rsl_rl keeps separate actor and critic modules and
the LEAP network is ONE encoder whose attention mask does the split, so there is one forward pass,
one loss ``L = L_clip + c_v·L_V − c_e·H`` and one optimiser over one parameter list. (Feeding the
same encoder to two optimisers, or listing its parameters twice, would step a shared parameter
twice per update.)

Per iteration: ``epochs`` passes over the rollout in ``minibatches`` random minibatches; for each,
with r = π(a|s)/π_old(a|s) and per-minibatch normalised advantages Â::

    L_clip = mean(max(−Â·r, −Â·clip(r, 1 − ε, 1 + ε)))
    V_clip = V_old + clip(V − V_old, −ε, ε)
    L_V    = mean(max((V − R)², (V_clip − R)²))          # value clipping (same ε)
    H      = mean(entropy)                                 # controlled action channels only

Adam with gradient-norm clip 0.2 (one parameter group; a policy with an ``optimizer_groups()``
method gets one group per entry, and the learning-rate schedule then steers only the groups it marks
as scheduled: π_loco's critic keeps its learning rate while the actor's adapts). Schedules are
linear in the training progress p = iteration / (num_iterations − 1) ∈ [0, 1], so the first
iteration uses the start value and the last exactly the end value: lr 5e-4 → 0, entropy
coefficient 0.01 → −0.005. The iteration
counts over the whole budget the run trains (``leap-train --total-steps``), a warm start's steps
included (docs/training.md, "Schedules"). ``lr_schedule = "adaptive"`` replaces the linear learning
rate by rsl_rl's KL-adaptive rule: after each minibatch, lr ÷ 1.5 when its approx-KL exceeds
2·``desired_kl`` and lr × 1.5 when it is under ``desired_kl``/2, within [1e-5, 1e-2].

After every optimiser step the policy's log-std is projected into its bounds
(``ActorCritic.project_log_std_``).

The update waits for the host once, at its end: the optimiser is a fused Adam whose learning rates
are device tensors changed in place (the adaptive rule runs on the device), and the check that every
loss term and the gradient norm are finite runs on the device as the optimiser's ``found_inf``. A
minibatch that fails it, and every later one of the same update, is skipped by the fused kernel
(parameters, moments and step count unchanged); the update then raises
:class:`NonFiniteLossError` naming the first failure, so the parameters are those after the last
finite minibatch.

The policy is anything with this interface (:class:`leap.learn.policy.ActorCritic` for navigation,
:class:`leap.go2.policy.ActorCritic` for π_loco): ``forward(obs) → (mean, value)`` on the storage's
observation dict, ``log_prob_entropy(mean, actions)``, ``std()``, ``action_mask`` (the channels it
controls), ``project_log_std_()`` and ``parameters()``.

Time-outs are bootstrapped in the rollout storage (:mod:`leap.learn.storage`):
r_t ← r_t + γ·V(final_obs_t).

Diagnostics: approx-KL = mean((r − 1) − log r) (an unbiased, non-negative estimator of
KL(π_old‖π), Schulman 2020, as in CleanRL), clip fraction = mean(|r − 1| > ε) and the explained
variance of the value targets 1 − Var(R − V_old)/Var(R).
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor, nn

from leap.learn.distributed import DistInfo, all_reduce_gradients, all_reduce_mean
from leap.learn.policy import ActorCritic
from leap.learn.storage import RolloutStorage


@dataclass(frozen=True, kw_only=True)
class PPOConfig:
    """PPO hyper-parameters (defaults: paper Table III)."""

    epochs: int = 4
    """Passes over each rollout."""
    minibatches: int = 64
    """Minibatches per pass (per process)."""
    gamma: float = 0.99
    """Discount γ."""
    lam: float = 0.95
    """GAE λ."""
    lr: float = 5e-4
    """Adam learning rate at the first iteration."""
    lr_final: float = 0.0
    """Learning rate at the last iteration (linear schedule)."""
    value_coef: float = 0.5
    """Value-loss coefficient c_v."""
    clip: float = 0.2
    """Surrogate clip ε (also the value-clipping range)."""
    max_grad_norm: float = 0.2
    """Global gradient-norm clip."""
    entropy_coef: float = 0.01
    """Entropy coefficient c_e at the first iteration."""
    entropy_coef_final: float = -0.005
    """Entropy coefficient at the last iteration (linear schedule; negative = sharpen)."""
    normalize_advantages: bool = True
    """Normalise advantages to zero mean, unit std per minibatch."""
    lr_schedule: str = "linear"
    """'linear' (lr → lr_final over the budget, the paper's) or 'adaptive' (KL-adaptive, rsl_rl's rule)."""
    desired_kl: float = 0.01
    """Target approx-KL per minibatch of the adaptive learning rate."""

    def __post_init__(self) -> None:
        if self.epochs < 1 or self.minibatches < 1:
            raise ValueError(f"epochs and minibatches must be ≥ 1, got {self.epochs}, {self.minibatches}")
        if not (0.0 <= self.gamma <= 1.0 and 0.0 <= self.lam <= 1.0):
            raise ValueError(f"gamma and lam must be in [0, 1], got {self.gamma}, {self.lam}")
        if not (self.lr > 0 and self.lr_final >= 0):
            raise ValueError(f"lr must be > 0 and lr_final ≥ 0, got {self.lr}, {self.lr_final}")
        if not (self.clip > 0 and self.max_grad_norm > 0 and self.value_coef >= 0):
            raise ValueError("clip and max_grad_norm must be > 0, value_coef ≥ 0")
        if self.lr_schedule not in LR_SCHEDULES:
            raise ValueError(f"lr_schedule must be one of {LR_SCHEDULES}, got {self.lr_schedule!r}")
        if not self.desired_kl > 0:
            raise ValueError(f"desired_kl must be > 0, got {self.desired_kl}")


LR_SCHEDULES = ("linear", "adaptive")
"""Learning-rate schedules of :class:`PPOConfig`."""
ADAPTIVE_LR_RANGE = (1e-5, 1e-2)
"""Bounds of the KL-adaptive learning rate (rsl_rl's)."""


def linear_schedule(start: float, end: float, iteration: int, num_iterations: int) -> float:
    """Linear interpolation from ``start`` (iteration 0) to ``end`` (iteration num_iterations − 1)."""
    if num_iterations < 1 or not 0 <= iteration < num_iterations:
        raise ValueError(f"iteration must be in [0, {num_iterations}), got {iteration}")
    p = iteration / (num_iterations - 1) if num_iterations > 1 else 1.0
    return start + (end - start) * p


class NonFiniteLossError(FloatingPointError):
    """A loss or the gradient norm became NaN/inf; names the term and where it happened."""

    def __init__(self, term: str, iteration: int, epoch: int, minibatch: int, value: float) -> None:
        self.term, self.iteration, self.epoch, self.minibatch, self.value = (
            term,
            iteration,
            epoch,
            minibatch,
            value,
        )
        super().__init__(
            f"non-finite {term} ({value}) at iteration {iteration}, epoch {epoch}, minibatch {minibatch}; "
            "the parameters were not updated by this or any later minibatch of the update"
        )


def explained_variance(values: Tensor, returns: Tensor) -> float:
    """1 − Var(R − V)/Var(R) over all samples (NaN when Var(R) = 0)."""
    var_r = returns.float().var()
    return float(1.0 - (returns - values).float().var() / var_r) if var_r > 0 else math.nan


_STAT_NAMES = ("loss", "surrogate", "value_loss", "entropy", "approx_kl", "clip_fraction", "grad_norm")
"""The per-minibatch statistics that :meth:`PPO.update` averages (in the order of its sums)."""
GRAPH_WARMUP = 3
"""Eager minibatches before :meth:`PPO.update` captures its CUDA graph (``cuda_graphs``)."""


class _UpdateBuffers:
    """Device-side state of one PPO update, changed in place by every minibatch step."""

    def __init__(self, steps: int, *, device: torch.device, flag_device: torch.device) -> None:
        self.sums = torch.zeros(len(_STAT_NAMES), device=device)
        """Running sums of the statistics of :data:`_STAT_NAMES`."""
        self.checks = torch.zeros(steps, 4, device=device)
        """Per minibatch (epoch-major): the surrogate, value loss, entropy and gradient norm."""
        self.row = torch.zeros(1, dtype=torch.int64, device=device)
        """The next row of ``checks``."""
        self.found = torch.zeros((), dtype=torch.float32, device=flag_device)
        """1 once a minibatch of this update had a non-finite term, else 0: the fused Adam's
        ``found_inf``, so that minibatch and every later one is skipped."""

    def zero_(self) -> None:
        for t in (self.sums, self.checks, self.row, self.found):
            t.zero_()


class PPO:
    """PPO updates of one :class:`ActorCritic` (optionally through a compiled forward).

    Args:
        policy: The actor-critic whose parameters are optimised.
        config: Hyper-parameters.
        num_iterations: Total training iterations (schedule length).
        forward: Callable used for the batched forward pass (e.g. ``torch.compile(policy)``);
            defaults to ``policy`` itself.
        dist_info: Process-group membership; gradients are all-reduced when it has > 1 rank.
        autocast_dtype: Autocast dtype for the forward pass (``torch.bfloat16``) or None.
        cuda_graphs: Run each minibatch step as one replay of a CUDA graph (CUDA parameters, one
            process); the eager path is the reference.
    """

    def __init__(
        self,
        policy: ActorCritic,
        config: PPOConfig,
        *,
        num_iterations: int,
        forward: Callable[[dict[str, Tensor]], tuple[Tensor, Tensor]] | nn.Module | None = None,
        dist_info: DistInfo | None = None,
        autocast_dtype: torch.dtype | None = None,
        cuda_graphs: bool = False,
    ) -> None:
        if num_iterations < 1:
            raise ValueError(f"num_iterations must be ≥ 1, got {num_iterations}")
        self.policy, self.config, self.num_iterations = policy, config, num_iterations
        self.forward = forward if forward is not None else policy
        self.dist_info = dist_info or DistInfo()
        self.autocast_dtype = autocast_dtype
        self.params = [p for p in policy.parameters() if p.requires_grad]
        groups = policy.optimizer_groups() if hasattr(policy, "optimizer_groups") else [(self.params, True)]
        self.scheduled_groups = [i for i, (_, scheduled) in enumerate(groups) if scheduled]
        """Indices of the optimiser's parameter groups whose learning rate follows the schedule (the
        others keep ``config.lr``)."""
        if not self.scheduled_groups:
            raise ValueError("optimizer_groups() must mark at least one group as scheduled")
        device = self.params[0].device
        if cuda_graphs and (device.type != "cuda" or (dist_info is not None and dist_info.enabled)):
            raise ValueError(
                f"cuda_graphs needs the policy on a CUDA device and one process, got {device}"
                + (" with several processes" if dist_info is not None and dist_info.enabled else "")
            )
        self.cuda_graphs = cuda_graphs
        self._graph: torch.cuda.CUDAGraph | None = None
        self._graph_key: tuple | None = None
        self._graph_warm = 0
        self._run: _UpdateBuffers | None = None
        self._ent_coef = torch.zeros((), dtype=torch.float32, device=device)
        """The entropy coefficient of the current update (a device tensor, so a graph reads it)."""
        # The learning rates are device tensors (float32, as the fused kernel reads them), changed in
        # place: the adaptive rule then runs on the device, and no minibatch waits for the host.
        self._lr = torch.full((), config.lr, dtype=torch.float32, device=device)
        """The scheduled groups' learning rate (the linear schedule's value, or the adaptive rate)."""
        self._lr_fixed = torch.full((), config.lr, dtype=torch.float32, device=device)
        """The learning rate of the groups the schedule does not steer."""
        self._lr_of_group = [
            self._lr if i in self.scheduled_groups else self._lr_fixed for i in range(len(groups))
        ]
        # Fused Adam takes ``found_inf``: a minibatch with a non-finite loss or gradient is skipped on
        # the device (parameters, moments and step count untouched) without a host sync.
        self.optimizer = torch.optim.Adam(
            [{"params": list(p), "lr": lr} for (p, _), lr in zip(groups, self._lr_of_group, strict=True)],
            lr=config.lr,
            fused=True,
            capturable=cuda_graphs,
        )

    @property
    def adaptive_lr(self) -> float:
        """The KL-adaptive learning rate (``lr_schedule = "adaptive"``), carried across iterations."""
        return float(self._lr)

    @adaptive_lr.setter
    def adaptive_lr(self, value: float) -> None:
        self._lr.fill_(float(value))

    def schedules(self, iteration: int) -> tuple[float, float]:
        """``(learning rate, entropy coefficient)`` at the start of ``iteration``."""
        c = self.config
        lr = (
            self.adaptive_lr
            if c.lr_schedule == "adaptive"
            else linear_schedule(c.lr, c.lr_final, iteration, self.num_iterations)
        )
        return lr, linear_schedule(c.entropy_coef, c.entropy_coef_final, iteration, self.num_iterations)

    def _adapt_lr(self, approx_kl: Tensor | float, skip: Tensor | None = None) -> None:
        """rsl_rl's KL-adaptive step of the learning rate after one minibatch, on the device: ÷ 1.5
        above 2·desired_kl, × 1.5 in (0, desired_kl/2), within ``ADAPTIVE_LR_RANGE``; unchanged where
        ``skip`` (a minibatch that was not applied)."""
        kl = torch.as_tensor(approx_kl, dtype=torch.float32, device=self._lr.device)
        target, (low, high) = self.config.desired_kl, ADAPTIVE_LR_RANGE
        lr = self._lr
        new = torch.where(
            kl > 2.0 * target,
            (lr / 1.5).clamp_min(low),
            torch.where((kl > 0.0) & (kl < 0.5 * target), (lr * 1.5).clamp_max(high), lr),
        )
        lr.copy_(new if skip is None else torch.where(skip, lr, new))

    def _set_lr(self, lr: float) -> None:
        self._lr.fill_(lr)
        self._lr_fixed.fill_(self.config.lr)
        # optimizer.load_state_dict replaces the groups' learning rates by the saved ones.
        for group, tensor in zip(self.optimizer.param_groups, self._lr_of_group, strict=True):
            group["lr"] = tensor

    def autocast(self) -> contextlib.AbstractContextManager:
        """Autocast context for the forward pass (no-op when ``autocast_dtype`` is None)."""
        if self.autocast_dtype is None:
            return contextlib.nullcontext()
        device = next(self.policy.parameters()).device.type
        return torch.autocast(device_type=device, dtype=self.autocast_dtype)

    def losses(self, batch: dict, entropy_coef: float) -> dict[str, Tensor]:
        """Loss terms of one minibatch (see the module docstring); all scalar tensors."""
        c = self.config
        with self.autocast():
            mean, value = self.forward(batch["obs"])
        log_prob, entropy = self.policy.log_prob_entropy(mean.float(), batch["actions"])
        log_ratio = log_prob - batch["log_probs"]
        ratio = log_ratio.exp()
        adv = batch["advantages"]
        if c.normalize_advantages and adv.numel() > 1:
            adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        surrogate = torch.max(-adv * ratio, -adv * ratio.clamp(1.0 - c.clip, 1.0 + c.clip)).mean()
        old_v, ret = batch["values"], batch["returns"]
        v_clipped = old_v + (value - old_v).clamp(-c.clip, c.clip)
        value_loss = torch.max((value - ret).square(), (v_clipped - ret).square()).mean()
        entropy_mean = entropy.mean()
        total = surrogate + c.value_coef * value_loss - entropy_coef * entropy_mean
        with torch.no_grad():
            approx_kl = ((ratio - 1.0) - log_ratio).mean()
            clip_frac = ((ratio - 1.0).abs() > c.clip).float().mean()
        return {
            "loss": total,
            "surrogate": surrogate,
            "value_loss": value_loss,
            "entropy": entropy_mean,
            "approx_kl": approx_kl,
            "clip_fraction": clip_frac,
        }

    def _step(self, run: _UpdateBuffers, batch: dict) -> None:
        """One minibatch: loss, backward, gradient clip, the device-side check, the (skippable) Adam
        step, the log-std projection, the adaptive rate and the running sums; no host sync, no
        tensor whose address changes between calls (so it can be captured as a CUDA graph)."""
        c = self.config
        terms = self.losses(batch, self._ent_coef)
        self.optimizer.zero_grad(set_to_none=not self.cuda_graphs)  # a graph keeps its .grad tensors
        terms["loss"].backward()
        all_reduce_gradients(self.params, self.dist_info)
        grad_norm = nn.utils.clip_grad_norm_(self.params, c.max_grad_norm)
        checked = torch.stack(
            [terms["surrogate"], terms["value_loss"], terms["entropy"], grad_norm.to(run.sums.device)]
        ).detach()
        run.checks.index_copy_(0, run.row, checked[None])
        run.row += 1
        run.found.copy_(torch.maximum(run.found, (~torch.isfinite(checked).all()).to(run.found)))
        self.optimizer.step()  # skipped by the fused kernel where run.found is set
        self.policy.project_log_std_()
        if c.lr_schedule == "adaptive":
            kl = terms["approx_kl"].detach().float().reshape(1)
            if self.dist_info.enabled:
                kl = all_reduce_mean(kl, self.dist_info)
            self._adapt_lr(kl[0], skip=run.found > 0)
        run.sums += torch.stack([terms[n].detach().float() for n in _STAT_NAMES[:-1]] + [grad_norm.float()])

    def _buffers(self, device: torch.device) -> _UpdateBuffers:
        """The update's device-side counters, allocated once and zeroed for each update (a CUDA graph
        of :meth:`_step` holds their addresses)."""
        c = self.config
        device = torch.empty(0, device=device).device  # "cuda" → "cuda:0": compare like with like
        if self._run is None or self._run.sums.device != device:
            self._run = _UpdateBuffers(c.epochs * c.minibatches, device=device, flag_device=self._lr.device)
        self._run.zero_()
        return self._run

    def _graphed_step(self, run: _UpdateBuffers, storage: RolloutStorage, idx: Tensor) -> None:
        """:meth:`_step` as a CUDA graph over static buffers: the first ``GRAPH_WARMUP`` minibatches
        run eagerly on a side stream (compilation, allocator and library warm-up), the next one is
        captured and replayed, every later one replays it. The graph reads the minibatch indices
        from a static tensor and gathers the samples itself; a new storage or minibatch size
        captures anew. Minibatches of unequal size (``minibatches`` not dividing T·N) run eagerly."""
        if idx.numel() * self.config.minibatches != storage.num_steps * storage.num_envs:
            self._step(run, storage.gather(idx))
            return
        key = (id(storage), idx.numel())
        if self._graph_key != key:
            self._graph, self._graph_key, self._graph_warm = None, key, 0
            self._graph_idx = idx.clone()
            self._graph_batch = storage.gather(self._graph_idx)
        self._graph_idx.copy_(idx)
        if self._graph is None and self._graph_warm < GRAPH_WARMUP:
            side = torch.cuda.Stream()
            side.wait_stream(torch.cuda.current_stream())
            with torch.cuda.stream(side):
                self._step(run, storage.gather(self._graph_idx, out=self._graph_batch))
            torch.cuda.current_stream().wait_stream(side)
            self._graph_warm += 1
            return
        if self._graph is None:
            graph = torch.cuda.CUDAGraph()
            with torch.cuda.graph(graph):
                self._step(run, storage.gather(self._graph_idx, out=self._graph_batch))
            self._graph = graph
        self._graph.replay()

    def update(
        self, storage: RolloutStorage, iteration: int, *, generator: torch.Generator | None = None
    ) -> dict[str, float]:
        """Run ``epochs × minibatches`` PPO steps on a full storage (returns already computed).

        Args:
            storage: Rollout with advantages and returns filled.
            iteration: Index of this iteration (selects the schedules).
            generator: CPU generator for the minibatch permutations (saved in checkpoints).

        Returns:
            Means over minibatches of the loss terms, approx-KL and clip fraction, plus ``lr``,
            ``entropy_coef``, ``grad_norm`` and ``explained_variance``.

        Raises:
            NonFiniteLossError: a loss term or the gradient norm is NaN/inf; neither the offending
                minibatch nor any later one of this update is applied.
        """
        c = self.config
        lr, ent_coef = self.schedules(iteration)
        self._set_lr(lr)
        self._ent_coef.fill_(ent_coef)
        run = self._buffers(storage.device)
        self.optimizer.found_inf = run.found  # read by the fused kernel at every step
        try:
            for _epoch in range(c.epochs):
                for idx in storage.minibatch_indices(c.minibatches, generator):
                    if self.cuda_graphs:
                        self._graphed_step(run, storage, idx)
                    else:
                        self._step(run, storage.gather(idx))
        finally:
            del self.optimizer.found_inf
        if bool(run.found):  # the update's one host sync for the check
            row = int((~torch.isfinite(run.checks)).any(dim=1).nonzero()[0, 0])  # the first, epoch-major
            k = int((~torch.isfinite(run.checks[row])).nonzero()[0, 0])
            term = ("surrogate loss", "value loss", "entropy", "gradient norm")[k]
            epoch, mb = divmod(row, c.minibatches)
            raise NonFiniteLossError(term, iteration, epoch, mb, float(run.checks[row, k]))
        names, sums, count = _STAT_NAMES, run.sums, len(run.checks)
        stats = dict(zip(names, (sums / count).tolist(), strict=True))
        mask = self.policy.action_mask
        with torch.no_grad():
            action_std = float(self.policy.std()[mask].mean())
        stats.update(
            lr=lr,
            lr_end=float(self.optimizer.param_groups[self.scheduled_groups[0]]["lr"]),
            entropy_coef=ent_coef,
            action_std=action_std,
            explained_variance=explained_variance(storage.values, storage.returns),
        )
        return stats

    def state_dict(self) -> dict:
        """Optimiser state and the adaptive learning rate (the linear schedules' position is the
        iteration, saved by the trainer)."""
        optimizer = self.optimizer.state_dict()
        for group in optimizer["param_groups"]:  # plain numbers: a checkpoint loads on any device
            group["lr"] = float(group["lr"])
        return {"optimizer": optimizer, "adaptive_lr": self.adaptive_lr}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` (a checkpoint without ``adaptive_lr`` keeps the start value)."""
        self.optimizer.load_state_dict(state["optimizer"])
        self.adaptive_lr = float(state.get("adaptive_lr", self.config.lr))
