"""The batched navigation environment (SPEC §5–§9, §11), composed of small parts:

* :mod:`.config` — :class:`EnvConfig`, :class:`Variant` and the config factories;
* :mod:`.tiles` — :class:`TilePool`: solved tiles stacked into device tensors, plus one scene;
* :mod:`.curriculum` — spawn difficulty d_i, its update rule and the episode time budget (§5);
* :mod:`.dynamics` — action squash, actuation randomisation, unicycle with blocked/fall rules (§6);
* :mod:`.camera` — gimbal, camera pose, depth, noise and point clouds (§6, §7);
* :mod:`.gaze` — the passive and sweep scripted gaze (§11);
* :mod:`.observations` — robot state, privileged vector and GT maps (§9);
* :mod:`.reward` — reward terms and success (§9);
* :mod:`.env` — :class:`NavEnv`, the lockstep composition.
"""

from leap.learn.env.config import EnvConfig, Variant, cpu_test_config, default_config
from leap.learn.env.env import NavEnv
from leap.learn.env.tiles import TilePool

__all__ = ["EnvConfig", "NavEnv", "TilePool", "Variant", "cpu_test_config", "default_config"]
