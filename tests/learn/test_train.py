"""Tests of the training loop, checkpoints/resume, divergence handling, multi-process and the CLI."""

from __future__ import annotations

import functools
import json
import math
import os
import re
import socket
import sys
from dataclasses import replace

import pytest
import torch
import torch.multiprocessing as mp
from tiny_run import tiny_config

from leap.learn import checkpoint as ckpt
from leap.learn import distributed as D
from leap.learn import train as T
from leap.learn.config import TrainConfig, cpu, paper
from leap.learn.policy import ActorCritic, PolicyConfig
from leap.learn.ppo import PPO, NonFiniteLossError

pytestmark = pytest.mark.usefixtures("single_thread")


def tiny(log_dir, **overrides) -> TrainConfig:
    """4 fake envs × rollout 4, 1 epoch of 2 minibatches, a 1-layer width-16 policy, 4 iterations."""
    return tiny_config(log_dir, **overrides)


def _params(policy) -> torch.Tensor:
    return torch.cat([p.detach().reshape(-1) for p in policy.state_dict().values()])


def test_train_runs_logs_and_checkpoints(tmp_path, env_factory):
    """A 4-iteration run completes, logs metrics and leaves a checkpoint at iteration 4."""
    result = T.train(tiny(tmp_path), env_factory=env_factory)
    assert result.iteration == 4 and result.global_step == 64
    state = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)
    assert state["iteration"] == 4 and state["world_size"] == 1
    assert torch.equal(_params(result.policy), torch.cat([v.reshape(-1) for v in state["policy"].values()]))
    for key in ("success_rate", "difficulty", "steps_per_s", "approx_kl", "explained_variance"):
        assert key in result.stats
    assert any(p.name.startswith("events.") or p.name == "metrics.jsonl" for p in tmp_path.iterdir())


def test_without_tensorboard_metrics_go_to_jsonl(tmp_path, env_factory, monkeypatch, capsys):
    """With tensorboard unimportable, each iteration appends one JSON line and stderr says so."""
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # makes the import fail
    T.train(tiny(tmp_path, total_steps=4 * 4 * 2), env_factory=env_factory)
    lines = (tmp_path / "metrics.jsonl").read_text().splitlines()
    assert [json.loads(line)["step"] for line in lines] == [16, 32]
    assert "success_rate" in json.loads(lines[0])
    assert "tensorboard is not installed" in capsys.readouterr().err


def test_resume_continues_exactly(tmp_path, env_factory):
    """Stop after 2 of 4 iterations, resume from the checkpoint: parameters equal an uninterrupted run."""
    full = T.train(tiny(tmp_path / "full"), env_factory=env_factory)
    part = T.train(tiny(tmp_path / "part", stop_after=2), env_factory=env_factory)
    assert part.iteration == 2
    assert not torch.equal(_params(part.policy), _params(full.policy))
    resumed = T.train(
        tiny(tmp_path / "part", resume=str(tmp_path / "part" / T.CHECKPOINT_NAME)), env_factory=env_factory
    )
    assert resumed.iteration == 4 and resumed.global_step == full.global_step
    assert torch.equal(_params(resumed.policy), _params(full.policy))


def test_resume_after_a_kill_logs_each_step_once(tmp_path, env_factory, monkeypatch):
    """A run killed after logging iterations 3 and 4 but before checkpointing them resumes from
    iteration 2: the steps it repeats replace the lost ones (metrics.jsonl lines; TensorBoard's
    purge_step) instead of appearing twice."""
    import shutil

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # the metrics.jsonl log
    ck = tmp_path / T.CHECKPOINT_NAME
    T.train(tiny(tmp_path, stop_after=2), env_factory=env_factory)
    shutil.copy(ck, tmp_path / "at2.pt")
    T.train(tiny(tmp_path, resume=str(ck)), env_factory=env_factory)
    shutil.copy(tmp_path / "at2.pt", ck)  # the kill: steps 48 and 64 logged, their checkpoints lost
    T.train(tiny(tmp_path, resume=str(ck)), env_factory=env_factory)
    steps = [json.loads(x)["step"] for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert steps == [16, 32, 48, 64]


def test_a_fresh_run_replaces_the_log_of_a_run_killed_before_its_first_checkpoint(
    tmp_path, env_factory, monkeypatch
):
    """A run killed before its first checkpoint (here mid-append: a torn last line) is started again
    without --resume: its logged steps are dropped, not logged twice, and the torn line does not end
    up in the middle of the log."""
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # the metrics.jsonl log
    (tmp_path / "metrics.jsonl").write_text('{"step": 16, "loss": 1.0}\n{"step": 32, "lo')
    T.train(tiny(tmp_path), env_factory=env_factory)
    steps = [json.loads(x)["step"] for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert steps == [16, 32, 48, 64]


def test_resume_purges_tensorboard_steps_past_the_checkpoint(tmp_path, env_factory):
    """The same kill with TensorBoard: as TensorBoard reads the run directory back, each step is there
    once, the resumed run's (the SummaryWriter opens with purge_step = checkpoint step + 1)."""
    pytest.importorskip("tensorboard")
    import shutil

    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ck = tmp_path / T.CHECKPOINT_NAME
    T.train(tiny(tmp_path, stop_after=2), env_factory=env_factory)
    shutil.copy(ck, tmp_path / "at2.pt")
    T.train(tiny(tmp_path, resume=str(ck)), env_factory=env_factory)
    shutil.copy(tmp_path / "at2.pt", ck)
    T.train(tiny(tmp_path, resume=str(ck)), env_factory=env_factory)
    events = EventAccumulator(str(tmp_path))
    events.Reload()
    assert [e.step for e in events.Scalars("success_rate")] == [16, 32, 48, 64]


def test_compact_checkpoint_resumes_at_the_saved_curriculum(tmp_path, env_factory):
    """exact_resume=False stores no episode state and no observations; the resume restores the policy,
    optimiser, schedule and curriculum, starts fresh episodes and runs to the end."""
    part = T.train(tiny(tmp_path, stop_after=2, exact_resume=False), env_factory=env_factory)
    state = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)
    rank = state["ranks"][0]
    assert "obs" not in rank and "target" not in rank["env"] and "difficulty" in rank["env"]
    exact = T.train(tiny(tmp_path / "exact", stop_after=2), env_factory=env_factory)
    assert torch.equal(_params(exact.policy), _params(part.policy))  # the flag changes only the file
    assert "obs" in ckpt.load_checkpoint(tmp_path / "exact" / T.CHECKPOINT_NAME)["ranks"][0]
    resumed = T.train(
        tiny(tmp_path, exact_resume=False, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory=env_factory
    )
    assert resumed.iteration == 4 and resumed.global_step == 64
    assert not torch.equal(_params(resumed.policy), _params(part.policy))


def test_compact_copy_writes_both_checkpoints(tmp_path, env_factory):
    """compact_copy writes the compact form next to the exact checkpoint, with the same policy,
    optimiser and progress; either one resumes."""
    T.train(tiny(tmp_path, stop_after=2, compact_copy=True), env_factory=env_factory)
    exact = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)
    compact = ckpt.load_checkpoint(tmp_path / T.COMPACT_CHECKPOINT_NAME)
    assert "obs" in exact["ranks"][0] and "obs" not in compact["ranks"][0]
    assert "target" in exact["ranks"][0]["env"] and "target" not in compact["ranks"][0]["env"]
    assert compact["iteration"] == exact["iteration"] == 2
    assert _params_of(compact).equal(_params_of(exact))
    assert compact["ranks"][0]["env"]["difficulty"].equal(exact["ranks"][0]["env"]["difficulty"])
    resumed = T.train(
        tiny(tmp_path / "next", resume=str(tmp_path / T.COMPACT_CHECKPOINT_NAME)), env_factory=env_factory
    )
    assert resumed.iteration == 4
    with pytest.raises(ValueError, match="compact_copy needs exact_resume"):
        tiny(tmp_path, compact_copy=True, exact_resume=False)


def _params_of(state: dict) -> torch.Tensor:
    return torch.cat([v.reshape(-1) for v in state["policy"].values()])


def test_init_from_starts_a_fresh_run_from_trained_weights(tmp_path, env_factory):
    """init_from with restart_schedules loads the weights of a policy file (or checkpoint) and nothing
    else: the run starts at iteration 0 with a fresh optimiser, and records the steps the weights had seen."""
    src = T.train(tiny(tmp_path / "src", stop_after=2), env_factory=env_factory)
    policy_file = ckpt.export_policy(tmp_path / "src" / T.CHECKPOINT_NAME, tmp_path / "p.pt")
    seen = []
    run = T.train(
        tiny(tmp_path / "ft", init_from=str(policy_file), restart_schedules=True, stop_after=1, seed=5),
        env_factory=env_factory,
        on_iteration=lambda it, stats: seen.append(it),
    )
    assert seen == [1] and run.global_step == 16
    state = ckpt.load_checkpoint(tmp_path / "ft" / T.CHECKPOINT_NAME)
    assert state["pretrained_steps"] == src.global_step == 32
    assert state["ppo"]["optimizer"]["state"] != {}  # its own Adam moments, from one update
    # One update moves the weights a little from the source; the run's own seed would start far away.
    fresh = T.train(tiny(tmp_path / "fresh", stop_after=1, seed=5), env_factory=env_factory)
    weights = lambda pi: torch.cat([p.detach().reshape(-1) for p in pi.parameters()])  # noqa: E731
    d_src = (weights(run.policy) - weights(src.policy)).norm()
    d_fresh = (weights(fresh.policy) - weights(src.policy)).norm()
    assert d_src < 0.1 * d_fresh
    # Chained: warm-starting from the fine-tuned checkpoint adds its steps, resume keeps the count.
    again = tiny(
        tmp_path / "again",
        init_from=str(tmp_path / "ft" / T.CHECKPOINT_NAME),
        restart_schedules=True,
        stop_after=1,
    )
    T.train(again, env_factory=env_factory)
    assert ckpt.load_checkpoint(tmp_path / "again" / T.CHECKPOINT_NAME)["pretrained_steps"] == 48
    T.train(
        tiny(tmp_path / "again", resume=str(tmp_path / "again" / T.CHECKPOINT_NAME)), env_factory=env_factory
    )
    assert ckpt.load_checkpoint(tmp_path / "again" / T.CHECKPOINT_NAME)["pretrained_steps"] == 48
    assert ckpt.load_checkpoint(policy_file)["pretrained_steps"] == 0


def test_init_from_refuses_another_variant_or_architecture(tmp_path, env_factory):
    """A policy of another variant or width is refused naming init_from; init_from with resume too."""
    T.train(tiny(tmp_path / "src", stop_after=1), env_factory=env_factory)
    path = str(tmp_path / "src" / T.CHECKPOINT_NAME)
    with pytest.raises(ValueError, match=r"init_from=.*'active' policy.*'gt'"):
        T.train(tiny(tmp_path / "a", variant="gt", init_from=path), env_factory=env_factory)
    # Another initial log-std is no architecture change: the loaded weights replace it.
    other_std = PolicyConfig(width=16, heads=2, layers=1, mlp_ratio=1, init_log_std=-1.0)
    T.train(tiny(tmp_path / "std", policy=other_std, init_from=path, stop_after=1), env_factory=env_factory)
    wide = PolicyConfig(width=32, heads=2, layers=1, mlp_ratio=1)
    with pytest.raises(ValueError, match=r"init_from=.*architecture"):
        T.train(tiny(tmp_path / "b", policy=wide, init_from=path), env_factory=env_factory)
    state = ckpt.load_checkpoint(path)
    del state["train_config"]
    ckpt.save_checkpoint(tmp_path / "bare.pt", state)
    with pytest.raises(ValueError, match=r"init_from=.*does not fit"):
        T.train(
            tiny(tmp_path / "c", policy=wide, init_from=str(tmp_path / "bare.pt")), env_factory=env_factory
        )
    with pytest.raises(ValueError, match="init_from and resume"):
        tiny(tmp_path, init_from=path, resume=path)
    with pytest.raises(FileNotFoundError):
        T.train(tiny(tmp_path / "d", init_from=str(tmp_path / "nope.pt")), env_factory=env_factory)


def test_time_budget_stops_after_the_iteration_that_spends_it(tmp_path, env_factory):
    """A budget already spent at the first check stops after iteration 1 with its checkpoint; the
    resumed run continues to the end."""
    part = T.train(tiny(tmp_path, time_budget_s=1e-9), env_factory=env_factory)
    assert part.iteration == 1
    assert ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)["iteration"] == 1
    rest = T.train(tiny(tmp_path, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory=env_factory)
    assert rest.iteration == 4


def test_slice_clock_expects_the_last_iterations_times():
    """The next iteration is expected to take the last one's time, plus the last validation's when it
    validates, plus the last checkpoint's."""
    clock = T._SliceClock()
    assert clock.next_s(validates=True) == 0.0
    clock.took(0.0, 2.0, 2.5, validated=False)  # rollout + update 2 s, logging 0.5 s
    assert clock.next_s(validates=False) == 2.5
    clock.took(10.0, 12.0, 42.0, validated=True)  # a 30 s validation
    clock.save_s = 1.0
    assert clock.next_s(validates=False) == 3.0
    assert clock.next_s(validates=True) == 33.0


def test_time_budget_leaves_out_an_iteration_that_would_end_past_it(tmp_path, env_factory, monkeypatch):
    """A slow validation due at the next iteration stops the run before it, not after: the run ends
    within its budget when the iterations take what the last ones did."""
    import leap.learn.validation as V

    clock = {"t": 0.0}

    def perf_counter():  # a clock the test moves (and a microsecond per reading)
        clock["t"] += 1e-6
        return clock["t"]

    def iteration_10s(run, it):
        clock["t"] += 10.0
        return real_iteration(run, it)

    def validation_100s(self, it):
        clock["t"] += 100.0
        return {}

    real_iteration = T._iteration
    monkeypatch.setattr(T.time, "perf_counter", perf_counter)
    monkeypatch.setattr(T, "_iteration", iteration_10s)
    monkeypatch.setattr(V, "Validator", lambda *args, **kwargs: None)
    monkeypatch.setattr(T._Logs, "validate", validation_100s)
    cfg = tiny(tmp_path, iterations=40, time_budget_s=150.0, validate_every=2)
    result = T.train(cfg, env_factory=env_factory)
    # 10 s, then 10 + 100 s (validation at 2), then 10 s ends at 130 s: a 4th iteration would
    # validate and end at 240 s, past 150 s, so the run stops after 3 (at 130 s, within budget).
    assert result.iteration == 3
    assert clock["t"] <= 150.0


class _RecordingBar:
    """Stands in for the tqdm bar: records ``total`` at every update."""

    def __init__(self, total: int, initial: int) -> None:
        self.total, self.n, self.totals = total, initial, [total]

    def update(self, k: int) -> None:
        self.n += k
        self.totals.append(self.total)

    def set_postfix(self, **kwargs) -> None:
        pass

    def close(self) -> None:
        pass


def test_progress_bar_total_follows_a_binding_time_budget(tmp_path, env_factory, monkeypatch):
    """With --time-budget-s the bar's total (hence its ETA) is the iteration the budget lets the run
    reach, not the whole budget of steps: it shrinks, and ends at the iteration the run stopped after."""
    bars = []
    monkeypatch.setattr(
        T, "_progress_bar", lambda cfg, total, initial: bars.append(_RecordingBar(total, initial)) or bars[-1]
    )
    result = T.train(
        tiny(tmp_path, iterations=500, progress=True, time_budget_s=1.0), env_factory=env_factory
    )
    (bar,) = bars
    assert result.iteration < 500
    assert bar.totals[0] == 500 and bar.totals[-1] == result.iteration == bar.n
    assert all(t < 500 for t in bar.totals[1:])
    # Without a budget the total stays the number of iterations.
    bars.clear()
    T.train(tiny(tmp_path / "b", iterations=3, progress=True), env_factory=env_factory)
    assert bars[0].totals == [3, 3, 3, 3]


def test_budget_total():
    """The iteration a time budget lets a run reach (it stops before an iteration that would end past it)."""
    assert T._budget_total(100, 10, 2.0, 7.0) == 13  # a 4th iteration would end at 8 s, past the budget
    assert T._budget_total(100, 10, 2.0, 8.0) == 14  # the 4th ends exactly at the budget
    assert T._budget_total(100, 10, 2.0, 0.0) == 10  # spent: stops now
    assert T._budget_total(100, 10, 2.0, -3.0) == 10
    assert T._budget_total(100, 10, 2.0, 1e6) == 100  # the budget does not bind
    assert T._budget_total(100, 10, 0.0, 5.0) == 100


def test_time_budget_must_be_positive(tmp_path):
    """A zero or negative time budget is refused, naming the field."""
    with pytest.raises(ValueError, match="time_budget_s"):
        tiny(tmp_path, time_budget_s=0.0)


def test_resume_refuses_an_incompatible_checkpoint(tmp_path, env_factory):
    """Resuming with another num_envs names the mismatching field."""
    T.train(tiny(tmp_path, stop_after=1), env_factory=env_factory)
    with pytest.raises(ValueError, match="num_envs"):
        T.train(tiny(tmp_path, num_envs=8, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory=env_factory)


def test_nan_reward_stops_and_keeps_last_good_checkpoint(tmp_path, env_factory, capsys):
    """A NaN reward in iteration 2's rollout stops the run naming it; the iteration-2 checkpoint stays."""
    factory = functools.partial(env_factory, nan_reward_at=4 * 2 + 3)  # step 3 of iteration index 2
    with pytest.raises(
        T.NonFiniteRolloutError, match=r"non-finite reward .* iteration 2 \(step 2, env 0, rank 0\)"
    ):
        T.train(tiny(tmp_path), env_factory=factory)
    assert ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)["iteration"] == 2
    assert "last good checkpoint kept" in capsys.readouterr().err


def test_nan_action_stops_the_run_naming_the_iteration(tmp_path, env_factory, monkeypatch, capsys):
    """A NaN action from the policy (step 1 of iteration 1, env 2) stops the run after that rollout
    with an error naming the actions, the iteration, step and env; the iteration-1 checkpoint stays."""
    orig, calls = ActorCritic.sample, []

    def sample(self, mean, generator=None):
        actions = orig(self, mean, generator)
        calls.append(None)
        if len(calls) == 4 + 2:  # the second step of the second rollout (4 steps each)
            actions = actions.clone()
            actions[2, 1] = float("nan")
        return actions

    monkeypatch.setattr(ActorCritic, "sample", sample)
    with pytest.raises(
        T.NonFiniteRolloutError,
        match=r"policy produced non-finite actions .* iteration 1 \(first at step 1, env 2, rank 0\)",
    ):
        T.train(tiny(tmp_path), env_factory=env_factory)
    assert len(calls) == 8  # the rollout ran to its end: the flag is read once, after it
    assert ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)["iteration"] == 1


def test_rollout_steps_the_env_with_value_checks_off(tmp_path, env_factory):
    """The rollout's env.step runs inside finite_checks(False): no per-step host read of the actions."""
    from leap._arrays import value_checks_enabled

    seen = []

    def factory(cfg, device, seed):
        env = env_factory(cfg, device, seed)
        step = env.step

        def step_and_record(actions):
            seen.append(value_checks_enabled())
            return step(actions)

        env.step = step_and_record
        return env

    T.train(tiny(tmp_path, iterations=2), env_factory=factory)
    assert seen == [False] * 8 and value_checks_enabled()


def test_cuda_graphs_refuses_a_backend_a_graph_cannot_capture(tmp_path, monkeypatch):
    """--cuda-graphs graphs the env step too: on CUDA it refuses, before anything is built, a backend
    whose kernels a CUDA graph cannot capture (NumPy), naming both flags."""
    from leap.cli_checks import CLIError

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "device_count", lambda: 1)
    cfg = replace(cpu(), device="cuda", cuda_graphs=True, backend="numpy", log_dir=str(tmp_path / "run"))
    with pytest.raises(
        CLIError, match=r"--cuda-graphs also graphs the environment step.*'numpy'.*--backend warp"
    ):
        T.check_invocation(cfg, ["--device", "cuda", "--cuda-graphs", "--backend", "numpy"])
    assert not (tmp_path / "run").exists()


def test_nan_loss_stops_and_keeps_last_good_checkpoint(tmp_path, env_factory, monkeypatch):
    """A NaN injected into the value loss at iteration 1 stops the run; the iteration-1 checkpoint is intact."""
    orig = PPO.update

    def update(self, storage, iteration, **kw):
        if iteration == 1:
            storage.returns[0, 0] = float("nan")
        return orig(self, storage, iteration, **kw)

    monkeypatch.setattr(PPO, "update", update)
    with pytest.raises(NonFiniteLossError, match="iteration 1") as e:
        T.train(tiny(tmp_path), env_factory=env_factory)
    assert e.value.iteration == 1
    state = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)
    assert state["iteration"] == 1
    assert all(torch.isfinite(v).all() for v in state["policy"].values())


def test_checkpoint_write_is_atomic(tmp_path, monkeypatch):
    """A failing write leaves the previous checkpoint untouched and no temp file behind."""
    path = tmp_path / "c.pt"
    ckpt.save_checkpoint(path, {"x": 1})

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(torch, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        ckpt.save_checkpoint(path, {"x": 2})
    assert ckpt.load_checkpoint(path)["x"] == 1
    assert [p.name for p in tmp_path.iterdir()] == ["c.pt"]


def test_ppo_learns_the_fake_task(tmp_path, env_factory):
    """On the fake task (reward −(a₀ − target)²) 15 iterations bring the mean action towards the target."""
    cfg = tiny(
        tmp_path,
        num_envs=16,
        rollout=8,
        total_steps=16 * 8 * 15,
        epochs=4,
        minibatches=2,
        checkpoint_every=100,
        entropy_coef=0.0,
        entropy_coef_final=0.0,
        lr=1e-2,
        max_grad_norm=1.0,
    )
    # Probe observations from the fake env's own distribution (the policy standardises its inputs by
    # the statistics of what it was trained on), with the targets spread evenly over [-1, 1].
    from fake_env import FakeNavEnv

    obs = FakeNavEnv(256, seed=9).reset()
    target = torch.linspace(-1, 1, 256)
    obs["robot"][:, 0] = target
    obs["privileged"][:, 0] = target.abs()
    obs["gt_fine"][:, 0] = target[:, None, None]

    def error(policy) -> float:
        with torch.no_grad():
            return (policy(obs)[0][:, 0] - target).square().mean().item()

    torch.manual_seed(cfg.seed)
    before = error(ActorCritic(variant=cfg.variant, config=cfg.policy))  # the run's initial policy
    after = error(T.train(cfg, env_factory=env_factory).policy)
    assert before > 0.3  # ≈ E[target²] = 1/3: the initial mean is ≈ 0
    assert after < 0.7 * before, (before, after)


# -- two gloo processes -----------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, log_dir: str, factory, out_dir: str) -> None:
    os.environ.update(
        MASTER_ADDR="127.0.0.1",
        MASTER_PORT=str(port),
        RANK=str(rank),
        WORLD_SIZE=str(world),
        LOCAL_RANK=str(rank),
    )
    torch.set_num_threads(1)
    info = D.init_distributed("cpu")
    try:
        result = T.train(tiny(log_dir, total_steps=4 * 4 * 2 * 3), env_factory=factory, dist_info=info)
        torch.save(
            {"params": _params(result.policy), "iteration": result.iteration, "step": result.global_step},
            os.path.join(out_dir, f"rank{rank}.pt"),
        )
    finally:
        D.shutdown(info)


def test_two_gloo_processes_keep_identical_parameters(tmp_path, env_factory):
    """2 CPU ranks (gloo), own envs and seeds, all-reduced gradients: parameters stay bit-identical."""
    mp.spawn(
        _worker,
        args=(2, _free_port(), str(tmp_path / "run"), env_factory, str(tmp_path)),
        nprocs=2,
        join=True,
    )
    r0, r1 = (torch.load(tmp_path / f"rank{r}.pt") for r in (0, 1))
    assert r0["iteration"] == r1["iteration"] == 3 and r0["step"] == 96
    assert torch.equal(r0["params"], r1["params"])
    state = ckpt.load_checkpoint(tmp_path / "run" / T.CHECKPOINT_NAME)
    assert state["world_size"] == 2 and len(state["ranks"]) == 2
    assert not torch.equal(state["ranks"][0]["obs"]["robot"], state["ranks"][1]["obs"]["robot"])  # own envs


# -- the real environment -----------------------------------------------------------------------
def _real_args(log_dir, *extra: str) -> list[str]:
    """``leap-train`` arguments of a tiny real run: cpu preset, 2 envs, rollout 4, one pillars tile."""
    return [
        "--preset", "cpu", "--num-envs", "2", "--rollout", "4", "--minibatches", "2", "--epochs", "1",
        "--total-steps", "16", "--families", "pillars", "--tile-seeds", "0", "--log-dir", str(log_dir),
        "--no-progress", "--policy.width", "16", "--policy.layers", "1", "--validate-every", "0", *extra,
    ]  # fmt: skip


def test_leap_train_runs_the_real_navenv_and_resumes_exactly(tmp_path, monkeypatch):
    """``leap-train`` on the real NavEnv: 2 iterations in one go equal 1 + resume + 1 (bit-identical)."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    assert T.main(_real_args(tmp_path / "full")) == 0
    assert T.main(_real_args(tmp_path / "part", "--stop-after", "1")) == 0
    assert ckpt.load_checkpoint(tmp_path / "part" / T.CHECKPOINT_NAME)["iteration"] == 1
    assert T.main(_real_args(tmp_path / "part", "--resume", str(tmp_path / "part" / T.CHECKPOINT_NAME))) == 0
    full, part = (ckpt.load_checkpoint(tmp_path / d / T.CHECKPOINT_NAME) for d in ("full", "part"))
    assert full["iteration"] == part["iteration"] == 2
    for k, v in full["policy"].items():
        assert torch.equal(v, part["policy"][k]), k
    assert torch.equal(full["ranks"][0]["env"]["xy"], part["ranks"][0]["env"]["xy"])


def test_leap_train_reports_a_bad_checkpoint_in_one_line(tmp_path, env_factory, capsys, monkeypatch):
    """A wrong --init-from / --resume stops leap-train with status 2 and one line, before the
    environment is built (no tile is solved) and before anything is written."""
    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    T.train(tiny(tmp_path / "src", stop_after=1), env_factory=env_factory)
    path = str(tmp_path / "src" / T.CHECKPOINT_NAME)
    for extra, want in (
        (["--variant", "gt", "--init-from", path], "init_from=.*'active' policy"),
        (["--resume", str(tmp_path / "nope.pt")], "nope.pt' does not exist"),
        (["--resume", path], "cannot resume: the checkpoint has num_envs=4"),
    ):
        capsys.readouterr()
        assert T.main(_real_args(tmp_path / "run", *extra)) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("leap-train: error: ")
        assert re.search(want, err[0]), err[0]
        assert not (tmp_path / "run").exists() and not (tmp_path / "tiles").exists()


def test_navenv_compact_state_restores_the_curriculum(tmp_path, monkeypatch):
    """NavEnv.state_dict(episodes=False) holds the curriculum and generators only (no belief grids);
    loading it into a fresh env and resetting spawns at the saved difficulties, like the original."""
    from leap.learn.train import navenv_factory

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    cfg = replace(cpu(), num_envs=3, families=("pillars",), tile_seeds=(0,))
    env = navenv_factory(cfg, torch.device("cpu"), 0)
    env.reset()
    env.curriculum.difficulty = torch.tensor([0.1, 0.5, 0.9])
    compact, full = env.state_dict(episodes=False), env.state_dict()
    assert "beliefs" not in compact and "beliefs" in full and compact["episodes"] is False
    other = navenv_factory(cfg, torch.device("cpu"), 7)
    other.load_state_dict(compact)
    torch.testing.assert_close(other.curriculum.difficulty, torch.tensor([0.1, 0.5, 0.9]))
    env.load_state_dict(compact)  # same generators in both: the resets draw the same episodes
    a, b = env.reset(), other.reset()
    for k in a:
        torch.testing.assert_close(a[k], b[k], msg=k)
    with pytest.raises(ValueError, match="envs"):
        navenv_factory(replace(cfg, num_envs=2), torch.device("cpu"), 0).load_state_dict(compact)
    # Difficulties are per env, not per tile: a compact state also loads on a larger pool, an exact
    # one (episodes on particular tiles) does not.
    larger = navenv_factory(replace(cfg, tile_seeds=(0, 1)), torch.device("cpu"), 0)
    larger.load_state_dict(compact)
    torch.testing.assert_close(larger.curriculum.difficulty, torch.tensor([0.1, 0.5, 0.9]))
    with pytest.raises(ValueError, match="tiles"):
        larger.load_state_dict(full)


# -- command line -----------------------------------------------------------------------------
def test_cli_help_lists_presets_and_fields(capsys):
    """``leap-train --help`` exits 0 and documents --preset and the config fields."""
    with pytest.raises(SystemExit) as e:
        T.main(["--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for flag in ("--preset", "--num-envs", "--total-steps", "--resume", "--bf16", "--env.initial-difficulty"):
        assert flag in out, flag


def test_cli_presets_and_overrides():
    """--preset/--variant pick the factory defaults (gt: 400 M steps); other flags override them."""
    cfg = T.parse_args(["--preset", "paper", "--variant", "gt"])
    assert cfg == paper("gt") and cfg.total_steps == 400_000_000 and cfg.num_envs == 4096
    cfg = T.parse_args(["--preset", "cpu", "--num-envs", "8", "--lr", "1e-3"])
    assert cfg == replace(cpu(), num_envs=8, lr=1e-3)
    assert cfg.env_config().num_envs == 8 and cfg.env_config().variant.value == "active"
    assert paper().total_steps == 900_000_000
    # both presets start the reverse curriculum near the goal, not at x0* (docs/training.md)
    assert paper().env.initial_difficulty == cpu().env.initial_difficulty == 0.1
    assert not paper().exact_resume and cpu().exact_resume  # compact checkpoints at paper size
    assert T.parse_args(["--preset", "paper", "--exact-resume"]).exact_resume
    assert not T.parse_args(["--preset", "cpu", "--no-exact-resume"]).exact_resume


def test_config_validation_names_the_field():
    """Bad TrainConfig values raise errors naming the field."""
    with pytest.raises(ValueError, match="variant"):
        TrainConfig(variant="oracle")
    with pytest.raises(ValueError, match="minibatches"):
        TrainConfig(num_envs=2, rollout=2, minibatches=64)
    with pytest.raises(ValueError, match="families"):
        TrainConfig(families=("mountains",))


def test_training_log_reads_back_and_plots(tmp_path, env_factory, monkeypatch):
    """read_training_log returns what a run logged (metrics.jsonl, continued by a resume), and
    plot_training_curves draws it; a directory without logs is a clear error."""
    from leap.learn.figures import CURVE_PANELS, plot_training_curves, read_training_log, save_png

    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # the jsonl fallback
    T.train(tiny(tmp_path, stop_after=2), env_factory=env_factory)
    T.train(tiny(tmp_path, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory=env_factory)
    log = read_training_log(tmp_path)
    assert log["step"] == [16.0, 32.0, 48.0, 64.0]
    assert all(len(log[k]) == 4 for k, _ in CURVE_PANELS)
    fig = plot_training_curves({"active": log, "other": {"step": [0.0, 1.0]}}, title="t", smooth=2)
    assert save_png(fig, tmp_path / "curves.png").stat().st_size > 0
    with pytest.raises(FileNotFoundError, match=r"metrics\.jsonl"):
        read_training_log(tmp_path / "empty")
    with pytest.raises(ValueError, match="step"):
        plot_training_curves({"x": {"success_rate": [1.0]}})


def test_episode_stats_report_each_familys_difficulty_and_success():
    """``family/<name>/difficulty`` is the mean d_i over the env-steps played on that family;
    ``family/<name>/success_rate`` the successes over its ended episodes (NaN if none ended); a
    family no environment played is absent."""
    from leap.constants import FAMILIES

    by_family = torch.zeros(len(FAMILIES), 4)
    by_family[FAMILIES.index("islands")] = torch.tensor([8.0, 0.8, 2.0, 1.0])  # steps, Σd, ended, successes
    by_family[FAMILIES.index("pillars")] = torch.tensor([8.0, 2.4, 0.0, 0.0])
    episode = {
        "tally": torch.tensor([2.0, 1.0, 1.0, 0.0, 0.5, 30.0, 0.0]),
        "difficulty": torch.tensor(0.2),
        "by_family": by_family,
    }
    stats = T._episode_stats(episode, D.DistInfo())
    assert stats["family/islands/difficulty"] == pytest.approx(0.1)
    assert stats["family/islands/success_rate"] == pytest.approx(0.5)
    assert stats["family/pillars/difficulty"] == pytest.approx(0.3)
    assert math.isnan(stats["family/pillars/success_rate"])
    assert not any(k.startswith(("family/crests", "family/bridges", "family/decoys")) for k in stats)
    assert stats["success_rate"] == pytest.approx(0.5) and stats["difficulty"] == pytest.approx(0.2)
