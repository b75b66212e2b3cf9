"""Unitree Go2 in MuJoCo and its locomotion policy π_loco (SPEC §12 full-body bits, §13).

Modules: :mod:`~leap.go2.model` (the packaged MJCF, height fields), :mod:`~leap.go2.terrain`
(pits/planks/steps training map), :mod:`~leap.go2.scan` (height scans), :mod:`~leap.go2.rewards`,
:mod:`~leap.go2.sim` (CPU ``mujoco.rollout`` / GPU ``mujoco_warp``), :mod:`~leap.go2.env`,
:mod:`~leap.go2.rules`, :mod:`~leap.go2.policy`, :mod:`~leap.go2.train`, :mod:`~leap.go2.evaluate`, :mod:`~leap.go2.cli`
(``leap-go2 train-loco`` / ``eval-loco``). Importing this package imports neither MuJoCo nor torch.
"""
