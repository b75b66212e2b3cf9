"""``leap-export`` (leap/export.py): the ONNX deployment actors match the torch ones.

Every exported file is run with ONNX Runtime and compared with the torch actor
(``ActorCritic.act_deterministic``, π_loco's ``Actor``) to 1e-5 on random observations and on
observations of a real environment, for a shipped policy, a gt-variant policy and policies with input
normalisation; plus the metadata, the command line and its one-line errors.
"""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")

import onnx

from leap import export as E
from leap.learn.env.dynamics import squash_actions
from leap.learn.policy import OBS_SHAPES, ActorCritic, PolicyConfig

ATOL = 1e-5
SMALL = {"width": 32, "heads": 4, "layers": 2, "mlp_ratio": 2}


@pytest.fixture(autouse=True, scope="module")
def _single_thread():
    """Tiny tensors on a shared box: torch threading only adds contention (seconds per forward)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _envtools():
    """tests/learn/env/envtools.py (hand-made solved tiles, small NavEnvs), loaded by path."""
    path = Path(__file__).parent / "learn" / "env" / "envtools.py"
    spec = importlib.util.spec_from_file_location("_export_envtools", path)
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # its dataclasses look their module up
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def env_obs():
    """``env_obs(variant)``: observations of a small NavEnv (cpu_test_config, NumPy backend) after a
    reset and a few random steps, concatenated over steps (batch 4 · 4)."""
    et = _envtools()
    h = et.flat_heights()
    et.paint(h, 1.5, 2.0, 0.5, 2.5, 0.3)
    tiles = [et.solved_tile(h, goal_xy=(3.5, 1.5), chain=[(0.5, 1.5), (3.5, 1.5)])]
    cache: dict[str, dict[str, torch.Tensor]] = {}

    def get(variant: str) -> dict[str, torch.Tensor]:
        if variant not in cache:
            env = et.make_env(tiles, variant=variant, num_envs=4, initial_difficulty=0.5, seed=1)
            g = torch.Generator().manual_seed(0)
            steps = [env.reset()]
            for _ in range(3):
                steps.append(env.step(torch.randn(4, 4, generator=g))[0])
            cache[variant] = {k: torch.cat([s[k] for s in steps]) for k in OBS_SHAPES}
        return cache[variant]

    return get


def _onnx_inputs(model: onnx.ModelProto) -> dict[str, list]:
    return {
        i.name: [d.dim_param or d.dim_value for d in i.type.tensor_type.shape.dim] for i in model.graph.input
    }


def _metadata(path: Path) -> dict:
    model = onnx.load(str(path))
    return {p.key: p.value for p in model.metadata_props}


def _check_nav(policy: ActorCritic, path: Path, obs: dict[str, torch.Tensor]) -> None:
    """ONNX Runtime's action_mean/command on ``obs`` equal the torch actor's to ATOL."""
    feed = {k: obs[k] for k in E.nav_input_names(policy.variant)}
    got = E.run_onnx(path, feed)
    with torch.no_grad():
        ref = policy.act_deterministic(obs)
    assert got["action_mean"].shape == tuple(ref.shape)
    np.testing.assert_allclose(got["action_mean"], ref.numpy(), rtol=0, atol=ATOL)
    np.testing.assert_allclose(got["command"], squash_actions(ref).numpy(), rtol=0, atol=ATOL)


def _normalised_policy(variant: str, obs: dict[str, torch.Tensor]) -> ActorCritic:
    torch.manual_seed(3)
    policy = ActorCritic(variant=variant, config=PolicyConfig(**SMALL, normalize_obs=True)).eval()
    with torch.no_grad():
        policy.actor_head.weight.normal_(0.0, 0.3)  # actions of order 1, not the init's ≈ 0
    policy.update_normalization(obs)
    policy.update_normalization(
        E.nav_sample_inputs(variant, 8, seed=5) | {"privileged": obs["privileged"][:8]}
    )
    return policy


# -- navigation policy ----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def shipped_exports(tmp_path_factory):
    """shipped:active and shipped:gt (the cpu set) exported through :func:`export_nav`."""
    out = tmp_path_factory.mktemp("onnx")
    res = {}
    for variant in ("active", "gt"):
        dst = out / f"{variant}.onnx"
        meta = E.export_nav(f"shipped:{variant}", dst)
        policy, _, _ = E.load_nav_policy(f"shipped:{variant}")
        res[variant] = (policy, dst, meta)
    return res


@pytest.mark.parametrize("variant", ["active", "gt"])
def test_shipped_policy_matches_torch(shipped_exports, env_obs, variant):
    policy, dst, meta = shipped_exports[variant]
    _check_nav(policy, dst, E.nav_sample_inputs(variant, 7, seed=11))
    _check_nav(
        policy, dst, {k: v[:1] for k, v in E.nav_sample_inputs(variant, 7, seed=12).items()}
    )  # batch 1
    _check_nav(policy, dst, env_obs(variant))
    model = onnx.load(str(dst))
    inputs = _onnx_inputs(model)
    assert list(inputs) == list(E.nav_input_names(variant))  # no privileged vector; GT only for gt
    assert all(shape[0] == "batch" and shape[1:] == list(OBS_SHAPES[k]) for k, shape in inputs.items())
    assert [o.name for o in model.graph.output] == ["action_mean", "command"]
    assert meta["variant"] == variant and meta["normalization"] is None
    assert meta["training"]["global_step"] > 0 and meta["training"]["steps_trained"] > 0
    assert meta["source"] == f"shipped:{variant}" and meta["source_file"].endswith(f"{variant}.pt")
    assert len(meta["source_sha256"]) == 64


def test_gt_variant_reads_the_gt_maps(shipped_exports):
    """The gt graph depends on the GT inputs (they are not dead inputs)."""
    _, dst, _ = shipped_exports["gt"]
    obs = E.nav_sample_inputs("gt", 4, seed=2)
    a = E.run_onnx(dst, obs)["action_mean"]
    b = E.run_onnx(dst, obs | {"gt_fine": obs["gt_fine"] + 1.0})["action_mean"]
    assert np.abs(a - b).max() > 1e-4


@pytest.mark.parametrize("variant", ["active", "gt"])
def test_normalised_policy_matches_torch(tmp_path, env_obs, variant):
    obs = env_obs(variant)
    policy = _normalised_policy(variant, obs)
    assert policy.obs_norm["robot"].mean.dtype == torch.float64
    dst = tmp_path / "norm.onnx"
    meta = E.write_nav_onnx(policy, dst, source="in-memory")
    _check_nav(policy, dst, obs)
    _check_nav(policy, dst, E.nav_sample_inputs(variant, 5, seed=9))
    # The statistics are baked in: no double-precision tensor in the graph, and they are also in the metadata.
    model = onnx.load(str(dst))
    assert all(t.data_type != onnx.TensorProto.DOUBLE for t in model.graph.initializer)
    stats = meta["normalization"]["stats"]
    assert sorted(stats) == sorted(E.nav_input_names(variant))
    for k, s in stats.items():
        np.testing.assert_array_equal(s["mean"], policy.obs_norm[k].mean.numpy())
        np.testing.assert_array_equal(s["var"], policy.obs_norm[k].var.numpy())
        assert s["count"] == float(policy.obs_norm[k].count)
    props = _metadata(dst)
    assert json.loads(props["normalization"]) == meta["normalization"]
    assert props["variant"] == variant and props["kind"] == "nav" and props["source"] == "in-memory"
    assert json.loads(E.sidecar_path(dst).read_text()) == meta
    assert json.loads(props["inputs"]) == meta["inputs"]


def test_nav_actor_leaves_the_policy_alone(env_obs):
    obs = env_obs("active")
    policy = _normalised_policy("active", obs)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    actor = E.nav_actor(policy)
    with torch.no_grad():
        mean, command = actor(*(obs[k] for k in actor.input_names))
        torch.testing.assert_close(mean, policy.act_deterministic(obs), rtol=0, atol=0)
    torch.testing.assert_close(command, squash_actions(mean), rtol=0, atol=0)
    for k, v in policy.state_dict().items():
        assert v.dtype == before[k].dtype and torch.equal(v, before[k])


def test_metadata_describes_the_actions(shipped_exports):
    _, dst, meta = shipped_exports["active"]
    props = _metadata(dst)
    assert props["format"] == E.FORMAT
    assert json.loads(props["command_low"]) == list(E.COMMAND_LOW)
    assert json.loads(props["command_high"]) == list(E.COMMAND_HIGH)
    assert json.loads(props["action_channels"]) == ["v", "yaw_rate", "pan_rate", "tilt_rate"]
    assert json.loads(props["training"]) == meta["training"]
    assert meta["check_max_abs_error"] <= E.CHECK_ATOL


# -- π_loco -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def loco_export(tmp_path_factory):
    dst = tmp_path_factory.mktemp("loco") / "pi_loco.onnx"
    meta = E.export_loco(E.LOCO_SHIPPED, dst)
    actor, _, _ = E.load_loco_policy(E.LOCO_SHIPPED)
    return actor, dst, meta


def _check_loco(actor, path: Path, obs: torch.Tensor) -> None:
    got = E.run_onnx(path, {"obs": obs})["action"]
    with torch.no_grad():
        ref = actor(obs)
    np.testing.assert_allclose(got, ref.numpy(), rtol=0, atol=ATOL)


def test_loco_matches_torch_random(loco_export):
    actor, dst, meta = loco_export
    _check_loco(actor, dst, E.loco_sample_inputs(9, seed=4, actor=actor)["obs"])
    assert _onnx_inputs(onnx.load(str(dst))) == {"obs": ["batch", 66]}
    assert meta["kind"] == "loco" and meta["action_scale"] == pytest.approx(0.25)
    stats = meta["normalization"]["stats"]["obs"]
    np.testing.assert_array_equal(np.float32(stats["mean"]), actor.norm.mean.numpy())
    assert meta["training"]["steps_trained"] > 0
    assert len(meta["joint_names"]) == len(meta["stand_pose"]) == 12


def test_loco_matches_torch_on_env_observations(loco_export):
    pytest.importorskip("mujoco")
    from leap.go2.env import EnvConfig, LocoEnv
    from leap.go2.terrain import TerrainConfig

    actor, dst, _ = loco_export
    env = LocoEnv(
        EnvConfig(num_envs=4, nthread=1, seed=3, terrain=TerrainConfig(levels=1, patch=4.0, resolution=0.1))
    )
    obs = [env.obs.numpy().copy()]
    with torch.no_grad():
        for _ in range(5):
            action = actor(torch.from_numpy(obs[-1]))
            obs.append(env.step(action)[0].numpy().copy())
    _check_loco(actor, dst, torch.from_numpy(np.concatenate(obs)))


# -- command line -----------------------------------------------------------------------------------
def test_cli_writes_model_and_sidecar(tmp_path, capsys):
    dst = tmp_path / "sub" / "passive.onnx"
    assert E.main(["shipped:passive", str(dst)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {dst}" in out and "passive" in out
    meta = json.loads((tmp_path / "sub" / "passive.json").read_text())
    assert meta["variant"] == "passive" and meta["controlled_channels"] == [True, True, False, False]
    assert sorted(p.name for p in dst.parent.iterdir()) == ["passive.json", "passive.onnx"]  # no temp files
    assert E.main(["--loco", "--quiet", E.LOCO_SHIPPED, str(tmp_path / "loco.onnx")]) == 0
    assert capsys.readouterr().out == ""
    assert _metadata(tmp_path / "loco.onnx")["kind"] == "loco"


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["missing.pt"], "does not exist"),
        (["shipped:nope"], "no shipped policy"),
        (["shipped:foo/active"], "no shipped policy set"),
        (["BAD"], "BAD"),
        (["--loco", "missing.pt"], "does not exist"),
        (["--loco", "shipped:active"], "no shipped π_loco"),
        (["--loco", "BAD"], "BAD"),
    ],
)
def test_cli_bad_source(tmp_path, capsys, argv, needle):
    bad = tmp_path / "bad.pt"
    bad.write_text("not a checkpoint")
    argv = [str(bad) if a == "BAD" else a for a in argv]
    needle = str(bad) if needle == "BAD" else needle
    dst = tmp_path / "x.onnx"
    assert E.main([*argv, str(dst)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("leap-export: error: ") and needle in err and err.count("\n") == 1
    assert not dst.exists()


def test_cli_bad_destination(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert E.main(["shipped:active", str(blocker / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "is a file, not a directory" in err and err.count("\n") == 1
    assert E.main(["shipped:active", str(tmp_path)]) == 2
    assert "is a directory" in capsys.readouterr().err


def test_cli_missing_onnx(tmp_path, capsys, monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "onnxruntime" else real(name, *a)
    )
    assert E.main(["shipped:active", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert "install leap-nav[export]" in err and "onnxruntime" in err and err.count("\n") == 1
    assert not (tmp_path / "x.onnx").exists()


@pytest.mark.heavy
def test_dynamo_exporter(tmp_path, env_obs):
    pytest.importorskip("onnxscript")
    obs = env_obs("gt")
    policy = _normalised_policy("gt", obs)
    dst = tmp_path / "gt.onnx"
    E.write_nav_onnx(policy, dst, exporter="dynamo")
    _check_nav(policy, dst, obs)


def test_cli_normalised_training_checkpoint(tmp_path, env_obs, capsys):
    """A leap-train checkpoint (no ``kind``) of a normalised policy, through the command line."""
    from dataclasses import replace

    from leap.learn.checkpoint import load_checkpoint, save_checkpoint
    from leap.learn.evaluate.runs import resolve_checkpoint

    obs = env_obs("active")
    policy = _normalised_policy("active", obs)
    state = load_checkpoint(resolve_checkpoint("shipped:active"))
    state.pop("kind", None)
    state.pop("version", None)
    state["train_config"] = replace(state["train_config"], policy=policy.config)
    state["config"] = repr(state["train_config"])
    state["policy"] = policy.state_dict()
    state["global_step"], state["iteration"] = 1234, 5
    src = save_checkpoint(tmp_path / "checkpoint.pt", state)
    dst = tmp_path / "out.onnx"
    assert E.main([str(src), str(dst)]) == 0
    assert "normalised inputs" in capsys.readouterr().out
    _check_nav(policy, dst, obs)
    meta = json.loads((tmp_path / "out.json").read_text())
    assert meta["training"]["global_step"] == 1234 and meta["training"]["kind"] == "checkpoint"
    assert meta["normalization"] is not None and meta["policy_config"]["normalize_obs"] is True


@pytest.mark.parametrize("opset", [13, 99])
def test_cli_bad_opset(tmp_path, capsys, opset):
    assert E.main(["--opset", str(opset), "shipped:active", str(tmp_path / "x.onnx")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("leap-export: error: ") and "opset" in err and err.count("\n") == 1
    assert list(tmp_path.iterdir()) == []
