"""Tests of ``leap-eval``'s action modes: the policy's mean action (the default) and sampled actions
(``EvalConfig.action``, ``--action``, ``PolicyController(action=...)``) on tiny sizes."""

from __future__ import annotations

import json
import math

import pytest
import torch

from leap.camera import Intrinsics
from leap.learn import evaluate as ev
from leap.learn.env import cpu_test_config
from leap.learn.policy import ActorCritic, PolicyConfig

SMALL = PolicyConfig(width=32, heads=4, layers=3, mlp_ratio=2)
TINY_NET = PolicyConfig(width=8, heads=2, layers=1, mlp_ratio=1)
"""For the many-sample check (a forward pass of thousands of rows)."""

TINY = dict(
    families=("decoys",),
    layouts=1,
    episodes=2,
    difficulty=0.1,
    robustness=(0.2,),
    robustness_layouts=1,
    robustness_episodes=1,
    rollout_episodes=1,
    batch_size=4,
    backend="numpy",
    max_steps=4,
)

# one torch thread; held-out tiles solved once into a private cache for this module (conftest.py)
pytestmark = pytest.mark.usefixtures("single_thread", "heldout_tile_cache")


def _policy(variant: str, stds=(0.3, 0.6, 0.2, 0.9), config: PolicyConfig = SMALL) -> ActorCritic:
    torch.manual_seed(0)
    pi = ActorCritic(variant=variant, config=config)
    with torch.no_grad():
        pi.log_std.copy_(torch.log(torch.tensor(stds)))
    return pi.eval()


def _checkpoint(path, *, variant: str, seed: int):
    from leap.learn.checkpoint import save_checkpoint
    from leap.learn.config import cpu

    cfg = cpu(variant, seed=seed, num_envs=4, env=cpu_test_config(camera=Intrinsics(width=8, height=6)))
    torch.manual_seed(seed)
    policy = ActorCritic(variant=variant, config=cfg.policy)
    save_checkpoint(path, {"config": repr(cfg), "variant": variant, "policy": policy.state_dict()})
    return policy


class _OldController:
    """The controller before action modes existed: always the Gaussian mean."""

    def __init__(self, policy):
        self.policy = policy.eval()

    def reset(self, env, mask):
        pass

    @torch.no_grad()
    def act(self, env, obs):
        return self.policy.act_deterministic(obs).float()


# -- the controller ---------------------------------------------------------------------------------
def test_mean_controller_is_the_deterministic_actor(make_obs):
    """The default (and 'mean') controller returns act_deterministic bit for bit, seeded or not."""
    pi, obs = _policy("active"), make_obs(5)
    want = pi.act_deterministic(obs)
    for ctrl in (ev.PolicyController(pi), ev.PolicyController(pi, action="mean", seed=3)):
        ctrl.seed_batch(11)
        assert ctrl.action == "mean" and torch.equal(ctrl.act(None, obs), want)


def test_sampled_actions_have_the_policys_std_and_mask(make_obs):
    """Sampled raw actions are mean + std·N(0, 1): they differ from the mean, their residual has
    mean ≈ 0 and the policy's std per channel (2000 draws; std within 12 %, ≈ 8σ of its estimate;
    mean within 5σ), and the uncontrolled channels (passive: the camera rates) stay exactly 0."""
    n = 2000
    one = make_obs(1)
    obs = {k: v.expand(n, *v.shape[1:]).contiguous() for k, v in one.items()}  # one mean for all rows
    for variant in ("active", "passive"):
        pi = _policy(variant, config=TINY_NET)
        ctrl = ev.PolicyController(pi, action="sample", seed=0)
        ctrl.seed_batch(123)
        mean = pi.act_deterministic(one)
        a = ctrl.act(None, obs)
        assert a.shape == (n, 4) and a.dtype == torch.float32
        res = a - mean
        mask = pi.action_mask.bool()
        std = pi.std()
        assert bool((res[:, mask].abs() > 0).all())
        assert torch.equal(a[:, ~mask], torch.zeros(n, int((~mask).sum())))
        got_std = res[:, mask].std(dim=0)
        assert torch.allclose(got_std, std[mask], rtol=0.12), (got_std, std[mask])
        assert bool((res[:, mask].mean(dim=0).abs() < 5 * std[mask] / math.sqrt(n)).all())


def test_sampled_actions_are_reproducible_per_batch(make_obs):
    """Same seed and batch seed ⇒ the same draws; another batch seed or run seed ⇒ other draws; the
    global RNG is not touched."""
    pi, obs = _policy("active"), make_obs(6)

    def draws(seed, batch):
        c = ev.PolicyController(pi, action="sample", seed=seed)
        c.seed_batch(batch)
        return torch.stack([c.act(None, obs) for _ in range(3)])

    state = torch.get_rng_state()
    a = draws(0, 5)
    assert torch.equal(torch.get_rng_state(), state)
    assert torch.equal(a, draws(0, 5))
    assert not torch.equal(a[0], a[1])  # the stream runs on from step to step
    assert not torch.equal(a, draws(0, 6)) and not torch.equal(a, draws(1, 5))


# -- validation -------------------------------------------------------------------------------------
def test_bad_action_modes_are_refused():
    """Unknown modes raise ValueError naming the field and the allowed values (config, controller,
    with_action, action_runs); the CLI refuses them and defaults to the mean."""
    with pytest.raises(ValueError, match=r"action must be one of 'mean', 'sample', 'both'; got 'greedy'"):
        ev.EvalConfig(action="greedy")
    with pytest.raises(ValueError, match=r"action must be one of 'mean', 'sample'; got 'both'"):
        ev.PolicyController(_policy("active"), action="both")
    planner = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    with pytest.raises(ValueError, match="action must be one of"):
        ev.with_action(planner, "noisy")
    with pytest.raises(ValueError, match="action must be one of"):
        ev.action_runs([planner], "noisy")
    from leap.learn.evaluate.cli import _parser

    assert _parser().parse_args([]).action == "mean"
    assert _parser().parse_args(["--action", "both"]).action == "both"
    with pytest.raises(SystemExit):
        _parser().parse_args(["--action", "greedy"])


def test_action_runs_twin_checkpoints_only(tmp_path):
    """'both' adds a '<variant>+sampled' twin (same seed, action 'sample') after each checkpoint run;
    'sample' replaces it; planner runs stay single in every mode."""
    _checkpoint(tmp_path / "a.pt", variant="active", seed=5)
    run = ev.load_policy_run(tmp_path / "a.pt")
    planner = ev.planner_runs(["active"], [0], camera=(8, 6))[0]
    assert ev.action_runs([run, planner], "mean") == [run, planner]
    both = ev.action_runs([run, planner], "both")
    assert [(r.name, r.seed, r.action) for r in both] == [
        ("active", 5, "mean"),
        ("active+sampled", 5, "sample"),
        ("planner-active", 0, "mean"),
    ]
    assert both[1].env == run.env and both[1].policy is run.policy
    assert isinstance(both[1].make_controller(), ev.PolicyController)
    assert both[1].make_controller().action == "sample"
    assert [r.name for r in ev.action_runs([run, planner], "sample")] == ["active+sampled", "planner-active"]
    assert ev.with_action(both[1], "sample") is both[1]


# -- the protocol end to end ------------------------------------------------------------------------
def test_both_gives_paired_rows_and_leaves_the_mean_rows_unchanged(tmp_path):
    """--action both: the mean rows are bit-identical to the old mean-only evaluation, each sampled
    row plays the same episodes (spawns, main and robustness) with other actions, results.json and the
    table carry both rows side by side, and a mean shard merged with a sample shard gives the same
    summary as the joint run."""
    _checkpoint(tmp_path / "a.pt", variant="active", seed=5)
    run = ev.load_policy_run(tmp_path / "a.pt")
    planner = ev.planner_runs(["passive"], [0], camera=(8, 6))[0]
    cfg = ev.EvalConfig(**TINY)
    old_run = ev.Run(
        name=run.name,
        seed=run.seed,
        env=run.env,
        resolution=run.resolution,
        make_controller=lambda: _OldController(run.policy),
        source=run.source,
        training_seeds=run.training_seeds,
        backend=run.backend,
    )
    old = ev.evaluate([old_run], cfg)
    mean = ev.evaluate([run], cfg)
    assert mean.episodes == old.episodes and mean.robustness == old.robustness
    both = ev.evaluate([run, planner], ev.EvalConfig(**TINY, action="both"))
    assert [r.name for r in both.runs] == ["active", "active+sampled", "planner-passive"]

    def rows(eps, name):
        return [e for e in eps if e["method"] == name]

    assert rows(both.episodes, "active") == old.episodes
    assert rows(both.robustness, "active") == old.robustness
    for group in ("episodes", "robustness"):
        m, s = rows(getattr(both, group), "active"), rows(getattr(both, group), "active+sampled")
        key = ("seed", "family", "layout", "episode", "difficulty", "spawn_xy")
        assert len(m) == len(s) > 0 and [[e[k] for k in key] for e in m] == [[e[k] for k in key] for e in s]
    assert [e["end_xy"] for e in rows(both.episodes, "active")] != [
        e["end_xy"] for e in rows(both.episodes, "active+sampled")
    ]
    assert len(rows(both.episodes, "planner-passive")) == cfg.layouts * cfg.episodes

    doc = json.loads(ev.results_json(both, [run, planner]))
    assert doc["config"]["action"] == "both"
    assert [(r["name"], r["action"]) for r in doc["runs"]] == [
        ("active", "mean"),
        ("active+sampled", "sample"),
        ("planner-passive", None),
    ]
    assert list(doc["summary"]) == ["active", "active+sampled", "planner-passive"]
    table = ev.markdown_table(ev.summarize(both.episodes, cfg.families), cfg.families, config=cfg)
    labels = [ln.split(" | ")[0] for ln in table.splitlines() if ln.startswith("| ")][1:4]
    assert labels == [
        "| Active (**LEAP**)",
        "| Active (**LEAP**), sampled actions",
        "| `planner-passive` (scripted baseline)",
    ]
    assert "Sampled actions" in table

    sample = ev.evaluate([run], ev.EvalConfig(**TINY, action="sample"))
    shards = [json.loads(ev.results_json(r, [run])) for r in (mean, sample)]
    merged = ev.merge_results(shards)
    want = {k: v for k, v in doc["summary"].items() if not k.startswith("planner")}
    assert merged["summary"] == want


def test_row_order_puts_sampled_rows_next_to_their_mean_rows():
    """Table I order with each '+sampled' row right after its variant; the planner rows last."""
    names = ["planner-active", "gt+sampled", "active+sampled", "gt", "passive", "active", "passive+sampled"]
    assert ev.row_order(names) == [
        "passive",
        "passive+sampled",
        "active",
        "active+sampled",
        "gt",
        "gt+sampled",
        "planner-active",
    ]
    assert ev.row_label("gt+sampled") == "GT (oracle), sampled actions"
    assert ev.row_label("active") == "Active (**LEAP**)"


def test_cli_action_both_writes_both_rows(tmp_path):
    """`leap-eval --checkpoint … --action both` writes one table and results.json with the mean row
    and the sampled row side by side, each recording its action mode."""
    _checkpoint(tmp_path / "p.pt", variant="passive", seed=3)
    out = tmp_path / "eval"
    args = ["--checkpoint", str(tmp_path / "p.pt"), "--families", "decoys", "--layouts", "1"]
    args += ["--episodes", "1", "--difficulty", "0.1", "--robustness", "--max-steps", "3"]
    rc = ev.main([*args, "--backend", "numpy", "--action", "both", "--quiet", "--out", str(out)])
    assert rc == 0
    doc = json.loads((out / "results.json").read_text())
    assert doc["config"]["action"] == "both"
    assert [(r["name"], r["seed"], r["action"]) for r in doc["runs"]] == [
        ("passive", 3, "mean"),
        ("passive+sampled", 3, "sample"),
    ]
    assert [e["method"] for e in doc["episodes"]] == ["passive", "passive+sampled"]
    assert doc["episodes"][0]["spawn_xy"] == doc["episodes"][1]["spawn_xy"]
    table = (out / "table.md").read_text()
    assert "| Passive | 0.0 ± 0.0 |" in table and "| Passive, sampled actions | 0.0 ± 0.0 |" in table
