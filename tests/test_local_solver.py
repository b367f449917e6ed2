"""The exact 3x3 Signorini-Coulomb solve (MODEL.md §4, §6): residual at round-off, every branch."""
import numpy as np
import pytest

from grainbreak import _core, frictional_error

OPEN, STICK, SLIDE = 0, 1, 2
EPS = np.finfo(float).eps


def random_spd(rng, anisotropy, coupling):
    """SPD 3x3 with eigenvalues spread by `anisotropy` and normal-tangent coupling in [0, ~1)."""
    Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
    ev = np.exp(rng.uniform(0, np.log(anisotropy), 3))
    W = Q @ np.diag(ev) @ Q.T
    if coupling == 0:  # decouple normal from tangent, keep an anisotropic tangent block
        W[0, 1:] = W[1:, 0] = 0
    return W


def natural_map_residual(W, q, mu, r):
    """Independent numpy residual, relative to max(|q|, |r|, |u|) (MODEL.md §6 on one contact)."""
    return frictional_error(W, q, np.array([mu]), r)


def cases(seed, count):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        anisotropy = rng.choice([1.0, 10.0, 1e3, 1e6])
        coupling = rng.choice([0, 1])
        W = random_spd(rng, anisotropy, coupling)
        q = rng.standard_normal(3) * 10.0 ** rng.uniform(-3, 3)
        mu = rng.uniform(0, 2) if rng.random() > 0.05 else 0.0
        yield W, q, mu


def test_random_problems_solved_to_round_off_in_every_branch():
    seen = {OPEN: 0, STICK: 0, SLIDE: 0}
    for W, q, mu in cases(12345, 6000):
        r, status = _core.solve_local_coulomb(W, q, mu)
        seen[status] += 1
        res = natural_map_residual(W, q, mu, r)
        u = W @ r + q
        # Round-off floor of evaluating the residual itself: u = W r + q carries eps |W||r| + eps |q|.
        scale = max(np.linalg.norm(q), np.linalg.norm(r), np.linalg.norm(u))
        floor = EPS * (np.linalg.norm(np.abs(W) @ np.abs(r)) + np.linalg.norm(q) + np.linalg.norm(r)) / scale
        assert res <= 16 * floor, (W, q, mu, r, status, res, floor)
        cond = np.linalg.cond(W)
        if status == OPEN:
            assert np.all(r == 0) and q[0] >= 0
        elif status == STICK:
            assert np.hypot(r[1], r[2]) <= mu * r[0] * (1 + 1e-12)
            assert np.linalg.norm(u) <= 1e-12 * cond * max(np.linalg.norm(q), 1e-300)
        else:
            assert np.hypot(r[1], r[2]) == pytest.approx(mu * r[0], rel=1e-12, abs=1e-300)
            ut = u[1:]
            if mu > 0:  # the slip opposes the friction impulse
                cosine = ut @ r[1:] / (np.linalg.norm(ut) * np.linalg.norm(r[1:]))
                assert cosine == pytest.approx(-1.0, abs=1e-10)
    assert min(seen.values()) > 500, seen


def test_well_conditioned_residual_is_at_round_off():
    for W, q, mu in cases(7, 3000):
        if np.linalg.cond(W) > 20:
            continue
        r, _ = _core.solve_local_coulomb(W, q, mu)
        assert natural_map_residual(W, q, mu, r) < 1e-13


def test_non_symmetric_w():
    """fclib's Delassus blocks are not exactly symmetric; the solve must not read one triangle only."""
    rng = np.random.default_rng(3)
    seen = set()
    for _ in range(3000):
        W = random_spd(rng, 50.0, 1) + 0.05 * rng.standard_normal((3, 3)) * np.array([1, 1, 1])
        if np.any(np.linalg.eigvalsh(0.5 * (W + W.T)) <= 0):
            continue
        q = rng.standard_normal(3)
        mu = rng.uniform(0.05, 2)
        r, status = _core.solve_local_coulomb(W, q, mu)
        seen.add(status)
        assert natural_map_residual(W, q, mu, r) < 1e-13 * np.linalg.cond(W)
    assert seen == {OPEN, STICK, SLIDE}


def test_diagonal_w_stick_hand_calculated():
    W = np.diag([2.0, 3.0, 5.0])
    q = np.array([-4.0, 0.3, -0.5])
    r, status = _core.solve_local_coulomb(W, q, 0.5)
    # r_n = -q_n/W_nn = 2, stick r_t = -q_t/W_tt = (-0.1, 0.1): |r_t| = 0.141 <= 0.5 * 2
    assert status == STICK
    np.testing.assert_allclose(r, [2.0, -0.1, 0.1], rtol=1e-15)


def test_diagonal_w_slide_hand_calculated():
    W = np.diag([2.0, 3.0, 3.0])  # isotropic tangent block, W_nt = 0
    q = np.array([-4.0, 3.0, -4.0])
    mu = 0.3
    r, status = _core.solve_local_coulomb(W, q, mu)
    rn = 2.0
    expected = np.array([rn, -mu * rn * 3.0 / 5.0, mu * rn * 4.0 / 5.0])
    assert status == SLIDE
    np.testing.assert_allclose(r, expected, rtol=1e-15, atol=1e-16)


def test_open_and_frictionless():
    W = np.diag([2.0, 3.0, 3.0]) + 0.1
    r, status = _core.solve_local_coulomb(W, np.array([0.5, 1.0, 2.0]), 0.7)
    assert status == OPEN and np.all(r == 0)
    r, status = _core.solve_local_coulomb(W, np.array([-0.5, 1.0, 2.0]), 0.0)
    np.testing.assert_allclose(r, [0.5 / W[0, 0], 0, 0], rtol=1e-15)


def test_slide_with_coupling_hand_checked():
    """W_nt != 0: verify the analytic conditions rather than a number from the solver."""
    W = np.array([[1.0, 0.3, -0.2], [0.3, 2.0, 0.1], [-0.2, 0.1, 0.5]])
    q = np.array([-1.0, 2.0, 1.0])
    mu = 0.4
    r, status = _core.solve_local_coulomb(W, q, mu)
    u = W @ r + q
    assert status == SLIDE
    assert abs(u[0]) < 1e-15 * np.abs(W).max() * np.abs(r).max() * 10
    assert np.hypot(r[1], r[2]) == pytest.approx(mu * r[0], rel=1e-14)
    assert r[1] * u[2] - r[2] * u[1] == pytest.approx(0.0, abs=1e-14)
    assert r[1:] @ u[1:] < 0


def test_slip_rate_lies_within_the_bounds_the_solver_starts_from():
    """local_solver.cpp starts its slide iteration from bounds on every root s of the slide
    equation (u_t = -s r_t): s <= |b|(1 + mu|g|)/(mu c) - lambda_min(sym A) and
    s >= |b|(1 - mu|g|)/(mu c) - ||A||_F. Check them on the solutions, recomputed in numpy, including
    non-symmetric W as in fclib."""
    rng = np.random.default_rng(11)
    checked = 0
    for W, q, mu in cases(21, 4000):
        if rng.random() < 0.5:
            W = W + 0.02 * np.abs(W).max() * rng.standard_normal((3, 3))
            if np.any(np.linalg.eigvalsh(0.5 * (W + W.T)) <= 0):
                continue
        r, status = _core.solve_local_coulomb(W, q, mu)
        if status != SLIDE or mu == 0:
            continue
        u = W @ r + q
        s = np.linalg.norm(u[1:]) / np.linalg.norm(r[1:])
        A = W[1:, 1:] - np.outer(W[1:, 0], W[0, 1:]) / W[0, 0]
        g = W[0, 1:] / W[0, 0]
        c = -q[0] / W[0, 0]
        b = q[1:] + W[1:, 0] * c
        lambda_min = np.linalg.eigvalsh(0.5 * (A + A.T))[0]
        nb, ng = np.linalg.norm(b), np.linalg.norm(g)
        slack = 1e-9 * (s + np.abs(A).max())
        assert s <= nb * (1 + mu * ng) / (mu * c) - lambda_min + slack
        assert s >= nb * (1 - mu * ng) / (mu * c) - np.linalg.norm(A) - slack
        checked += 1
    assert checked > 1000
