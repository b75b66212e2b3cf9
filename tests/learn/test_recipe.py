"""The training recipe: bounded action noise, input normalisation, schedules over the budget (and
across resume and warm starts), the KL-adaptive learning rate, legacy configs, the stall truncation
and the fixed-difficulty validation."""

from __future__ import annotations

import math
import pickle
from dataclasses import replace

import numpy as np
import pytest
import torch
from tiny_run import tiny_config

from leap.learn import checkpoint as ckpt
from leap.learn import train as T
from leap.learn.config import TrainConfig, cpu, paper
from leap.learn.env.config import EnvConfig
from leap.learn.policy import ActorCritic, PolicyConfig, RunningNorm
from leap.learn.ppo import PPO, PPOConfig

pytestmark = pytest.mark.usefixtures("single_thread")

SMALL = PolicyConfig(width=16, heads=2, layers=1, mlp_ratio=1)


def tiny(log_dir, **overrides) -> TrainConfig:
    """4 fake envs × rollout 4, 1 epoch of 2 minibatches, 6 iterations, no validation."""
    return tiny_config(log_dir, iterations=6, **overrides)


# -- the action distribution ----------------------------------------------------------------------
def test_sigma_stays_within_its_bounds_under_entropy_only_optimisation(make_obs):
    """Maximising (then minimising) the entropy alone for many Adam steps drives log σ to its bounds and
    never past them: the effective σ and the parameter itself stay in [σ_min, σ_max]."""
    pi = ActorCritic(variant="active", config=SMALL)
    lo, hi = SMALL.log_std_bounds
    opt = torch.optim.Adam(pi.parameters(), lr=0.05)
    mean = torch.zeros(8, 4)
    for sign in (1.0, -1.0):
        for _ in range(400):
            _, ent = pi.log_prob_entropy(mean, torch.zeros(8, 4))
            opt.zero_grad()
            (-sign * ent.mean()).backward()
            opt.step()
            pi.project_log_std_()
            std = pi.std()
            assert bool((std >= math.exp(lo) - 1e-6).all() and (std <= math.exp(hi) + 1e-6).all())
            assert bool((pi.log_std >= lo - 1e-6).all() and (pi.log_std <= hi + 1e-6).all())
        target = hi if sign > 0 else lo
        torch.testing.assert_close(pi.effective_log_std(), torch.full((4,), target))


def test_ppo_entropy_bonus_cannot_push_sigma_past_its_bound(env_factory, tmp_path):
    """A run with a large entropy coefficient ends with σ at its upper bound, not beyond."""
    cfg = tiny(
        tmp_path, entropy_coef=5.0, entropy_coef_final=5.0, lr=0.05, lr_final=0.05, epochs=4, minibatches=4
    )
    result = T.train(cfg, env_factory=env_factory)
    hi = math.exp(cfg.policy.log_std_bounds[1])
    assert float(result.policy.std().detach().max()) <= hi + 1e-6
    assert result.stats["action_std"] == pytest.approx(hi, rel=1e-3)


def test_unbounded_config_keeps_the_raw_log_std():
    """log_std_bounds=None (the legacy policies) uses log_std as it is; bad bounds are refused."""
    pi = ActorCritic(variant="active", config=replace(SMALL, log_std_bounds=None, init_log_std=0.0))
    with torch.no_grad():
        pi.log_std.fill_(2.0)
    pi.project_log_std_()
    torch.testing.assert_close(pi.std(), torch.full((4,), math.exp(2.0)))
    with pytest.raises(ValueError, match="log_std_bounds"):
        PolicyConfig(log_std_bounds=(0.0, -1.0))
    with pytest.raises(ValueError, match="init_log_std"):
        PolicyConfig(init_log_std=1.0)


# -- input normalisation ---------------------------------------------------------------------------
def test_running_norm_merges_batches_like_one_pass():
    """Batch-wise updates give the mean and variance of all the data at once (per feature / channel)."""
    g = torch.Generator().manual_seed(0)
    vec = [torch.randn(n, 7, generator=g) * 3 + 2 for n in (5, 1, 40, 13)]
    maps = [torch.rand(n, 3, 4, 4, generator=g) * 10 for n in (2, 7, 1)]
    for batches in (vec, maps):
        norm = RunningNorm(batches[0].shape[1])
        for b in batches:
            norm.update(b)
        allx = torch.cat(batches).double()
        dims = [d for d in range(allx.dim()) if d != 1]
        torch.testing.assert_close(norm.mean, allx.mean(dim=dims), rtol=1e-5, atol=1e-6)
        torch.testing.assert_close(norm.var, allx.var(dim=dims, correction=0), rtol=1e-5, atol=1e-6)
        assert float(norm.count) == allx.numel() / allx.shape[1]
        z = norm(batches[0])
        assert z.dtype == batches[0].dtype and float(z.abs().max()) <= 5.0


def test_normalised_policy_standardises_and_keeps_the_actor_mask(make_obs):
    """After updates the inputs the encoder sees are standardised; privileged inputs still cannot reach
    the actor, and act_deterministic equals forward's mean."""
    pi = ActorCritic(variant="active", config=SMALL)
    for s in range(3):
        pi.update_normalization(make_obs(64, seed=s))
    x = pi.inputs(make_obs(256, seed=9))
    assert abs(float(x["robot"].mean())) < 0.2 and abs(float(x["robot"].std()) - 1.0) < 0.2
    assert abs(float(x["bm_fine"].mean())) < 0.2
    obs = make_obs(5, seed=4)
    for k in ("privileged", "gt_fine", "gt_coarse"):
        obs[k].requires_grad_(True)
    mean, _ = pi(obs)
    grads = torch.autograd.grad(mean.sum(), [obs[k] for k in ("privileged", "gt_fine", "gt_coarse")])
    assert all(torch.equal(g, torch.zeros_like(g)) for g in grads)
    torch.testing.assert_close(pi.act_deterministic(make_obs(5, seed=4)), pi(make_obs(5, seed=4))[0])


def test_normalisation_statistics_round_trip_through_checkpoints_and_policy_files(tmp_path, env_factory):
    """Training updates the statistics; the checkpoint and the exported policy file carry them, and
    leap-eval's loader rebuilds a policy with the same statistics and mean actions."""
    from leap.learn.evaluate.runs import load_policy_run

    result = T.train(tiny(tmp_path), env_factory=env_factory)
    norm = result.policy.obs_norm["robot"]
    assert float(norm.count) == 6 * 4 * 4  # every rollout step's observations, once
    state = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)
    torch.testing.assert_close(state["policy"]["obs_norm.robot.mean"], norm.mean)
    policy_file = ckpt.export_policy(tmp_path / T.CHECKPOINT_NAME, tmp_path / "policy.pt")
    run = load_policy_run(policy_file)
    loaded = run.make_controller().policy
    for k, v in result.policy.state_dict().items():
        if k.startswith("obs_norm."):
            assert torch.equal(loaded.state_dict()[k], v), k
    assert loaded.config.normalize_obs


# -- legacy configs and checkpoints ----------------------------------------------------------------
def _legacy_pickle(obj, missing: tuple[str, ...]):
    """Pickle ``obj`` as a version without the fields ``missing`` would have been pickled."""
    state = {k: v for k, v in obj.__dict__.items() if k not in missing}
    clone = object.__new__(type(obj))
    object.__setattr__(clone, "__dict__", state)
    return pickle.loads(pickle.dumps(clone))


def test_configs_pickled_before_the_recipe_fields_load_with_their_legacy_values():
    """An old pickled config (no new fields) comes back with the behaviour it was trained with."""
    pol = _legacy_pickle(PolicyConfig(init_log_std=0.0), ("log_std_bounds", "normalize_obs"))
    assert pol.log_std_bounds is None and pol.normalize_obs is False and pol.init_log_std == 0.0
    env = _legacy_pickle(EnvConfig(), ("history_action", "stall_timeout_s"))
    assert env.history_action == "raw" and env.stall_timeout_s is None
    cfg = _legacy_pickle(paper(), ("validate_every", "schedule_steps", "lr_schedule"))
    assert cfg.validate_every == 0 and cfg.schedule_steps is None and cfg.lr_schedule == "linear"
    # New pickles keep their values.
    assert pickle.loads(pickle.dumps(PolicyConfig())).normalize_obs is True


@pytest.mark.parametrize("which", ["cpu", "paper"])
def test_shipped_policies_of_the_old_recipe_still_load(which):
    """The shipped sets were trained before the recipe fields: they load unbounded, unnormalised and
    with the raw action history, so they evaluate as they always did."""
    from leap.learn.evaluate.runs import load_policy_run, shipped_name, shipped_policies

    if not shipped_policies(which):
        pytest.skip(f"no shipped {which} set in this installation")
    run = load_policy_run(shipped_name("active", which))
    policy = run.make_controller().policy
    assert policy.obs_norm is None and policy.config.log_std_bounds is None
    assert run.env.history_action == "raw" and run.env.stall_timeout_s is None
    obs = {k: torch.zeros(2, *s) for k, s in policy_obs_shapes().items()}
    assert torch.isfinite(policy.act_deterministic(obs)).all()


def policy_obs_shapes():
    from leap.learn.policy import OBS_SHAPES

    return OBS_SHAPES


# -- schedules -------------------------------------------------------------------------------------
def _lr_log(cfg, env_factory):
    seen = []
    result = T.train(
        cfg, env_factory=env_factory, on_iteration=lambda it, s: seen.append((it, s["lr"], s["entropy_coef"]))
    )
    return result, seen


def test_schedules_end_at_their_final_values_at_the_runs_last_iteration(tmp_path, env_factory):
    """lr and entropy coefficient run linearly over total_steps: start values at the first iteration,
    final values exactly at the last."""
    cfg = tiny(tmp_path)
    _, seen = _lr_log(cfg, env_factory)
    assert [it for it, *_ in seen] == list(range(1, 7))
    assert seen[0][1:] == (cfg.lr, cfg.entropy_coef)
    assert seen[-1][1] == pytest.approx(cfg.lr_final) and seen[-1][2] == pytest.approx(cfg.entropy_coef_final)
    # schedule_steps lays them over a longer budget (today's recipe: 900 M while training far fewer).
    _, longer = _lr_log(tiny(tmp_path / "long", schedule_steps=60 * 16), env_factory)
    assert longer[-1][1] == pytest.approx(cfg.lr + (cfg.lr_final - cfg.lr) * 5 / 59)
    with pytest.raises(ValueError, match="schedule_steps"):
        tiny(tmp_path, schedule_steps=16)


def test_schedules_continue_across_resume_and_init_from(tmp_path, env_factory):
    """Stopped after 2 of 6 iterations and resumed, or warm-started from the 2-iteration weights, a run
    continues the schedules at iteration 3 and ends at their final values; restart_schedules starts
    them again."""
    _, full = _lr_log(tiny(tmp_path / "full"), env_factory)
    _lr_log(tiny(tmp_path / "part", stop_after=2), env_factory)
    part_ckpt = str(tmp_path / "part" / T.CHECKPOINT_NAME)
    policy_file = ckpt.export_policy(part_ckpt, tmp_path / "p.pt")
    _, resumed = _lr_log(tiny(tmp_path / "part", resume=part_ckpt), env_factory)
    assert resumed == full[2:]
    warm, carried = _lr_log(tiny(tmp_path / "warm", init_from=str(policy_file)), env_factory)
    assert [it for it, *_ in carried] == [3, 4, 5, 6]
    assert [v for s in carried for v in s[1:]] == pytest.approx([v for s in full[2:] for v in s[1:]])
    assert warm.global_step == 96  # the warm start's 32 steps count: the run continues them
    state = ckpt.load_checkpoint(tmp_path / "warm" / T.CHECKPOINT_NAME)
    assert state["iteration"] == 6 and state["pretrained_steps"] == 0
    _, restarted = _lr_log(
        tiny(tmp_path / "re", init_from=str(policy_file), restart_schedules=True), env_factory
    )
    assert [it for it, *_ in restarted] == list(range(1, 7)) and restarted[0][1] == full[0][1]
    # A warm start whose weights already spent the budget is refused naming the fix.
    T.train(tiny(tmp_path / "done"), env_factory=env_factory)
    with pytest.raises(ckpt.CheckpointError, match="restart-schedules"):
        T.train(
            tiny(tmp_path / "x", init_from=str(tmp_path / "done" / T.CHECKPOINT_NAME)),
            env_factory=env_factory,
        )


def test_adaptive_learning_rate_follows_the_kl_and_is_checkpointed(tmp_path, env_factory):
    """rsl_rl's rule: ÷1.5 above 2·desired_kl, ×1.5 below desired_kl/2, within [1e-5, 1e-2]; the rate
    is saved in the checkpoint and restored on resume."""
    pi = ActorCritic(variant="active", config=SMALL)
    ppo = PPO(pi, PPOConfig(lr_schedule="adaptive", lr=1e-3, desired_kl=0.01), num_iterations=4)
    ppo._adapt_lr(0.05)
    assert ppo.adaptive_lr == pytest.approx(1e-3 / 1.5)
    ppo._adapt_lr(0.001)
    ppo._adapt_lr(0.001)
    assert ppo.adaptive_lr == pytest.approx(1e-3 * 1.5)
    ppo._adapt_lr(0.01)
    assert ppo.adaptive_lr == pytest.approx(1e-3 * 1.5)
    for _ in range(40):
        ppo._adapt_lr(1.0)
    assert ppo.adaptive_lr == pytest.approx(1e-5)
    assert ppo.schedules(3)[0] == pytest.approx(1e-5)
    with pytest.raises(ValueError, match="lr_schedule"):
        PPOConfig(lr_schedule="cosine")
    cfg = tiny(tmp_path, lr_schedule="adaptive", stop_after=3)
    T.train(cfg, env_factory=env_factory)
    saved = ckpt.load_checkpoint(tmp_path / T.CHECKPOINT_NAME)["ppo"]["adaptive_lr"]
    assert saved != cfg.lr
    _, seen = _lr_log(replace(cfg, stop_after=None, resume=str(tmp_path / T.CHECKPOINT_NAME)), env_factory)
    assert seen[0][1] == pytest.approx(saved)


# -- presets ---------------------------------------------------------------------------------------
def test_presets_adopt_the_fixes_and_keep_the_papers_values():
    """paper and cpu: σ bounded to [0.05, 1] from 1, normalised inputs, the executed command in the
    robot state, each environment kept in one terrain family, validation on; the paper's Table III
    values unchanged."""
    for cfg in (paper(), cpu()):
        lo, hi = cfg.policy.log_std_bounds
        assert (math.exp(lo), math.exp(hi)) == pytest.approx((0.05, 1.0)) and cfg.policy.normalize_obs
        assert math.exp(cfg.policy.init_log_std) == pytest.approx(1.0)
        assert cfg.env.history_action == "command" and cfg.env.stall_timeout_s is None
        assert cfg.env.tile_sampling == "family"
        assert cfg.validate_every > 0
        assert (cfg.gamma, cfg.lam, cfg.lr, cfg.clip, cfg.max_grad_norm) == (0.99, 0.95, 5e-4, 0.2, 0.2)
        assert (cfg.entropy_coef, cfg.entropy_coef_final, cfg.lr_schedule) == (0.01, -0.005, "linear")


# -- validation ------------------------------------------------------------------------------------
def test_validation_runs_fixed_difficulty_episodes_and_repeats_itself(tmp_path, monkeypatch):
    """The validator plays one episode per row at the fixed d's, on validation seeds; each row ends
    once (success + fall + timeout = 1), and two runs of the same policy give the same numbers."""
    from leap.learn.curves import validation_key
    from leap.learn.validation import VALIDATION_SEED_OFFSET, Validator, validation_seeds

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    cfg = cpu(
        families=("pillars",),
        tile_seeds=(0,),
        validation_layouts=1,
        validation_episodes=3,
        validation_difficulties=(0.05, 0.1),
        policy=SMALL,
    )
    assert validation_seeds(2) == [VALIDATION_SEED_OFFSET, VALIDATION_SEED_OFFSET + 1]
    val = Validator(cfg, "cpu", seed=3)
    assert val.num_rows == 2 * 2 * 3
    pi = ActorCritic(variant="active", config=SMALL)
    a, b = val.run(pi), val.run(pi)
    for d in (0.05, 0.1):
        for suffix in ("", "_sampled"):
            total = sum(a[validation_key(d, n + suffix)] for n in ("success", "fall", "timeout"))
            assert total == pytest.approx(1.0)
    assert {k: v for k, v in a.items() if k != "val/seconds"} == {
        k: v for k, v in b.items() if k != "val/seconds"
    }
    assert a["val/episodes"] == 3


def _mean_validation_config(families: tuple[str, ...], *, episodes: int):
    """A small cpu-preset config validating ``episodes`` mean-action rows at d = 0.05 on one
    validation layout per family."""
    return cpu(
        families=families,
        tile_seeds=(0,),
        validation_layouts=1,
        validation_episodes=episodes,
        validation_difficulties=(0.05,),
        validation_sampled=False,
        policy=SMALL,
    )


def test_validation_environment_follows_the_trainings_cuda_graphs(tmp_path, monkeypatch):
    """With cuda_graphs the validation's environment is built graphed too (its episodes are long runs
    of a launch-bound step); without, eagerly."""
    import leap.learn.env as E
    from leap.learn.validation import Validator

    seen = []

    class Recording(E.NavEnv):
        def __init__(self, *args, cuda_graphs=False, **kwargs):
            seen.append(cuda_graphs)
            super().__init__(*args, **kwargs)  # eager: this machine may have no CUDA

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    monkeypatch.setattr(E, "NavEnv", Recording)
    cfg = _mean_validation_config(("pillars",), episodes=1)
    pi = ActorCritic(variant="active", config=SMALL)
    for graphs in (False, True):
        Validator(replace(cfg, cuda_graphs=graphs), "cpu").run(pi)
    assert seen == [False, True]


def test_validation_reports_each_familys_success(tmp_path, monkeypatch):
    """``val/d{d}/family/<family>``: the mean-action success of each family's rows; with equal rows
    per family their mean is the overall rate."""
    from leap.learn.curves import validation_family_key, validation_key
    from leap.learn.validation import Validator

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    cfg = _mean_validation_config(("pillars", "decoys"), episodes=4)
    val = Validator(cfg, "cpu", seed=1)
    out = val.run(ActorCritic(variant="active", config=SMALL))
    per_family = {f: out[validation_family_key(0.05, f)] for f in ("pillars", "decoys")}
    assert not any(
        "family" in k for k in out if k not in {validation_family_key(0.05, f) for f in per_family}
    )
    assert sum(per_family.values()) / 2 == pytest.approx(out[validation_key(0.05, "success")])
    assert validation_family_key(0.3, "islands") == "val/d0.3/family/islands"


def test_training_logs_validation_every_k_iterations(tmp_path, monkeypatch):
    """leap-train runs the validation every validate_every iterations and after the last one, and
    writes it to validation.jsonl (and the metric log)."""
    import json

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    args = [
        "--preset", "cpu", "--num-envs", "2", "--rollout", "4", "--minibatches", "2", "--epochs", "1",
        "--total-steps", "24", "--families", "pillars", "--tile-seeds", "0", "--log-dir", str(tmp_path / "run"),
        "--no-progress", "--policy.width", "16", "--policy.layers", "1", "--validate-every", "2",
        "--validation-episodes", "1", "--validation-layouts", "1", "--validation-difficulties", "0.05",
    ]  # fmt: skip
    assert T.main(args) == 0
    lines = [json.loads(x) for x in (tmp_path / "run" / T.VALIDATION_LOG_NAME).read_text().splitlines()]
    assert [x["iteration"] for x in lines] == [2, 3]
    assert [x["step"] for x in lines] == [16, 24]
    assert set(np.unique([k.split("/")[1] for k in lines[0] if k.startswith("val/d")])) == {"d0.05"}


def test_config_reprs_written_before_the_recipe_fields_rebuild_the_legacy_config():
    """Checkpoints older than ``train_config`` store only ``repr(cfg)``; fields missing from it take
    their legacy values, so such a policy is rebuilt as it was trained."""
    import re

    from leap.learn.evaluate.runs import _train_config_from_repr

    text = repr(cpu())
    for name in ("log_std_bounds", "normalize_obs", "history_action", "stall_timeout_s", "validate_every"):
        text, n = re.subn(rf", {name}=(\([^)]*\)|[^,)]*)", "", text)
        assert n == 1, name
    cfg = _train_config_from_repr(text)
    assert cfg.policy.log_std_bounds is None and cfg.policy.normalize_obs is False
    assert cfg.env.history_action == "raw" and cfg.validate_every == 0
    assert _train_config_from_repr(repr(cpu())) == cpu()


def test_fast_preset_lists_its_deviations_from_the_paper():
    """fast = paper + γ 0.995 + the 15 s stall truncation + the KL-adaptive lr, nothing else."""
    from leap.learn.config import PRESETS, fast

    f, p = fast("passive"), paper("passive")
    assert PRESETS["fast"] is fast
    assert (f.gamma, f.lr_schedule, f.env.stall_timeout_s) == (0.995, "adaptive", 15.0)
    same = replace(f, gamma=p.gamma, lr_schedule=p.lr_schedule, env=p.env, log_dir=p.log_dir)
    assert same == p


def test_validation_accepts_a_forward_without_a_truth_value(tmp_path, monkeypatch):
    """The trainer passes torch.compile's module, which has no truth value (len() raises): the
    validator must test it against None, not for truthiness."""
    from leap.learn.validation import Validator

    monkeypatch.setenv("LEAP_CACHE_DIR", str(tmp_path / "tiles"))
    cfg = cpu(families=("pillars",), tile_seeds=(0,), validation_layouts=1, validation_episodes=1,
              validation_difficulties=(0.05,), validation_sampled=False, policy=SMALL)  # fmt: skip
    pi = ActorCritic(variant="active", config=SMALL)

    class NoTruth:
        def __call__(self, obs):
            return pi(obs)

        def __len__(self):
            raise TypeError("ActorCritic does not support len()")

    out = Validator(cfg, "cpu").run(pi, NoTruth())
    assert out["val/d0.05/success"] + out["val/d0.05/fall"] + out["val/d0.05/timeout"] == pytest.approx(1.0)
