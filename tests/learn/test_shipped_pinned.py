"""The shipped ``cpu`` policies' held-out outcomes on a small protocol are pinned: a refactor of the
environment, the policy, the evaluation loop or the backends that changes what they do fails here.

The values were recorded with the NumPy reference on 2026-12-19 (2-core CPU machine) and are the
same before and after the package's restructuring into one PPO core, one locomotion environment and
the split full-body evaluation. Outcomes are compared exactly; an episode's length to within one
step (STEP_TOL) and its return to within RETURN_RTOL: floating-point differences between CPUs and
library versions can move the step on which a trajectory crosses the goal or fall threshold by one
(2026-12-24, an AMD EPYC machine: the last GT episode succeeded at step 76, with a return 8e-4 lower,
instead of 75).
"""

from __future__ import annotations

import math

from leap.learn import evaluate as ev

# (row, family, episode, outcome, steps, episode return; None while still running at the step cap)
PINNED = [
    ("passive", "islands", 0, "success", 54, 0.96578),
    ("passive", "islands", 1, "fall", 6, -2.53233),
    ("passive", "pillars", 0, "timeout", 120, None),
    ("passive", "pillars", 1, "success", 18, 1.01472),
    ("sweep", "islands", 0, "success", 32, 1.00978),
    ("sweep", "islands", 1, "fall", 6, -2.53233),
    ("sweep", "pillars", 0, "timeout", 120, None),
    ("sweep", "pillars", 1, "timeout", 120, None),
    ("active", "islands", 0, "success", 24, 1.02577),
    ("active", "islands", 1, "fall", 6, -2.53233),
    ("active", "pillars", 0, "success", 71, 0.90794),
    ("active", "pillars", 1, "fall", 30, -2.562),
    ("gt", "islands", 0, "success", 17, 1.04125),
    ("gt", "islands", 1, "fall", 18, -2.52474),
    ("gt", "pillars", 0, "success", 77, 0.89478),
    ("gt", "pillars", 1, "success", 75, 0.89877),
]
RETURN_RTOL = 1e-3
STEP_TOL = 1


def test_shipped_cpu_policies_give_the_pinned_outcomes(single_thread):
    cfg = ev.EvalConfig(
        families=("islands", "pillars"),
        layouts=1,
        episodes=2,
        difficulty=0.1,
        robustness=(),
        robustness_layouts=1,
        robustness_episodes=1,
        rollout_episodes=1,
        backend="numpy",
        device="cpu",
        max_steps=120,
    )
    runs = [ev.load_policy_run(ev.shipped_name(v)) for v in ("passive", "sweep", "active", "gt")]
    episodes = ev.evaluate(runs, cfg).episodes
    got = [
        (e["method"], e["family"], e["episode"], e["outcome"], e["steps"], e["episode_return"])
        for e in episodes
    ]
    assert [g[:4] for g in got] == [p[:4] for p in PINNED]
    for g, p in zip(got, PINNED, strict=True):
        assert abs(g[4] - p[4]) <= STEP_TOL, (g, p)
        if p[5] is None:
            assert g[5] is None, g
        else:
            assert math.isclose(g[5], p[5], rel_tol=RETURN_RTOL, abs_tol=1e-4), (g, p)
