"""Learning the navigation policy: the batched environment (:mod:`leap.learn.env`), the policy,
PPO and the training entry point. Importing this package loads nothing heavy; import the
submodules you need (``from leap.learn.env import NavEnv, EnvConfig``).
"""
