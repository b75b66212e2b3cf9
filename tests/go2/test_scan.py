"""Height-scan geometry (§13): 17 × 8 critic grid, 19-point actor T, yaw alignment, values."""

from __future__ import annotations

import numpy as np
import pytest

from leap.go2 import scan
from leap.go2.model import HeightField


def test_critic_grid_geometry():
    """136 points on a 17 × 8 lattice spanning 1.6 m × 0.7 m at 0.1 m, centred on the base."""
    p = scan.critic_pattern()
    assert p.shape == (136, 2) and scan.CRITIC_SHAPE == (17, 8)
    xs, ys = np.unique(p[:, 0].round(9)), np.unique(p[:, 1].round(9))
    assert xs.size == 17 and ys.size == 8
    assert np.ptp(xs) == pytest.approx(1.6) and np.ptp(ys) == pytest.approx(0.7)
    assert np.allclose(np.diff(xs), 0.1) and np.allclose(np.diff(ys), 0.1)
    assert np.allclose(p.mean(0), 0.0)


def test_actor_t_shape_straight_and_backwards():
    """19 points: bar y ∈ {−0.3…0.3} at x = 0; with ψ̇ = 0 the strip is x = 0.1…1.2 (or −x for v < 0)."""
    p = scan.actor_pattern(np.array([[1.0, 0.0], [-0.3, 0.0]]))
    assert p.shape == (2, 19, 2) and scan.ACTOR_POINTS == 19 == len(scan.BAR_Y) + len(scan.STRIP_S)
    assert np.allclose(p[0, :7], np.stack([np.zeros(7), np.arange(-3, 4) * 0.1], -1))
    assert np.allclose(p[0, 7:], np.stack([np.arange(1, 13) * 0.1, np.zeros(12)], -1))
    assert np.allclose(p[1, 7:], np.stack([-np.arange(1, 13) * 0.1, np.zeros(12)], -1))


def test_actor_strip_follows_the_commanded_arc():
    """For (v, ψ̇) = (0.5, 0.5) the strip lies on the unicycle circle of radius v/ψ̇ = 1 m about (0, 1)."""
    p = scan.actor_pattern(np.array([[0.5, 0.5]]))[0, 7:]
    assert np.allclose(np.hypot(p[:, 0], p[:, 1] - 1.0), 1.0)
    # arc length of the last point = 1.2 m → angle 1.2 rad on the unit circle
    assert np.allclose(p[-1], [np.sin(1.2), 1 - np.cos(1.2)])
    # turning on the spot: drawn at the 0.2 m/s floor, radius 0.2/1.0
    q = scan.actor_pattern(np.array([[0.0, 1.0]]))[0, 7:]
    assert np.allclose(np.hypot(q[:, 0], q[:, 1] - 0.2), 0.2)


def test_scan_rotates_with_yaw():
    """Rotating the base by ψ rotates every world scan point by ψ about the base."""
    pattern = scan.critic_pattern()
    base = np.array([[2.0, -1.0]])
    p0 = scan.scan_points(base, np.array([0.0]), pattern)[0]
    p90 = scan.scan_points(base, np.array([np.pi / 2]), pattern)[0]
    rel0, rel90 = p0 - base, p90 - base
    assert np.allclose(rel90, np.stack([-rel0[:, 1], rel0[:, 0]], -1))  # (x, y) → (−y, x)
    # the point 0.8 m ahead is at +y when facing +y
    i = np.argmax(pattern[:, 0] - np.abs(pattern[:, 1]))
    assert p90[i, 1] - base[0, 1] == pytest.approx(0.8)


def test_height_scan_values_on_a_step_ahead():
    """On a 0.2 m step starting 0.5 m ahead the strip reads 0 then 0.2; facing away it reads 0 only."""
    h = np.zeros((40, 40), np.float32)
    h[:, 25:] = 0.2  # x ≥ 2.5 m is raised, the base stands at x = 2.0
    field = HeightField(heights=h, resolution=0.1)
    base = np.array([[2.0, 2.0, 0.3], [2.0, 2.0, 0.3]])
    pattern = scan.actor_pattern(np.array([[1.0, 0.0], [1.0, 0.0]]))
    v = scan.height_scan(field, base, np.array([0.0, np.pi]), pattern, nominal_height=0.3)
    assert v.shape == (2, 19) and v.dtype == np.float32
    strip = v[0, 7:]  # x = 2.1 … 3.2
    assert np.allclose(strip[:4], 0.0) and np.allclose(strip[4:], 0.2)  # 2.5 m lies in the raised cell
    assert np.allclose(v[1], 0.0)
    # standing 0.1 m higher than nominal reads the ground 0.1 m lower; values are clipped at ±1 m
    v2 = scan.height_scan(
        field, base[:1] + np.array([0, 0, 0.1]), np.zeros(1), pattern[:1], nominal_height=0.3
    )
    assert np.allclose(v2[0, :7], -0.1)
    v3 = scan.height_scan(
        field, base[:1] + np.array([0, 0, 5.0]), np.zeros(1), pattern[:1], nominal_height=0.3
    )
    assert np.allclose(v3, -1.0)


def test_scan_validation():
    """Bad shapes name the argument."""
    with pytest.raises(ValueError, match="command"):
        scan.actor_pattern(np.zeros(2))
    with pytest.raises(ValueError, match="yaw"):
        scan.scan_points(np.zeros((2, 2)), np.zeros(3), scan.critic_pattern())
    with pytest.raises(ValueError, match="base_pos"):
        scan.height_scan(
            HeightField(heights=np.zeros((3, 3)), resolution=0.1),
            np.zeros((1, 2)),
            np.zeros(1),
            scan.critic_pattern(),
            nominal_height=0.3,
        )
