"""Given frictional contact problems (fclib): reader, independent error measure, NLGS, bad input."""
from pathlib import Path

import h5py
import numpy as np
import pytest

import grainbreak
from grainbreak import FrictionProblem, _core, frictional_error
from grainbreak.fclib import CSRMatrix, FclibFormatError

EPS = np.finfo(float).eps
FCLIB = Path(__file__).resolve().parent / "data" / "fclib"
FILES = sorted(FCLIB.glob("*.hdf5"))

# Sweeps Siconos' NSGS needs to reach 1e-4 on these problems (tests/data/fclib/README.md). The same
# Gauss-Seidel with an exact local solver and a per-sweep full error check reaches the same
# error on the same iterates no later, so these are honest upper bounds.
NSGS_SWEEPS_1E4 = {
    "BoxesStack1-i100000-32": 1418, "Capsules-i100-1090": 137, "Capsules-i101-404": 914,
    "Capsules-i125-1213": 374, "Confeti-ex03-Fc3D-SBM": 35, "Confeti-ex13-Fc3D-SBM": 24,
    "FC3D_Example1": 2, "FrictionContact3D_1c": 2, "KaplasTower-i1061-4": 202,
    "NESpheres_10_1": 12, "OneObject-i1028-138": 397, "Rover1039": 11, "Rover1040": 11,
    "Rover1041": 11, "Rover3865": 8, "Rover4144": 8,
}


def error_floor(problem, r):
    """Round-off floor of the error measure: u = W r + q carries eps (|W||r| + |q|)."""
    absW = CSRMatrix(problem.W.row_ptr, problem.W.col_index, np.abs(problem.W.values), problem.W.shape)
    u = problem.velocity(r)
    scale = max(np.linalg.norm(problem.q), np.linalg.norm(r), np.linalg.norm(u))
    return EPS * (np.linalg.norm(absW @ np.abs(r)) + np.linalg.norm(problem.q) + np.linalg.norm(r)) / scale


# ---------------------------------------------------------------- the error measure, by hand

def test_error_measure_hand_cases():
    W = np.diag([2.0, 3.0, 3.0])
    # r = 0 and a separating velocity: exact solution, error 0
    assert frictional_error(W, np.array([1.0, 0.5, -0.2]), [0.3], np.zeros(3)) == 0.0
    # r = 0, u = q = (-1, 0, 0): x = (1, 0, 0) inside the cone, e = -(1, 0, 0); scale max(1, 0, 1)
    assert frictional_error(W, np.array([-1.0, 0, 0]), [0.3], np.zeros(3)) == 1.0
    # the exact slide solution of a diagonal problem: r_n = 2, r_t = -mu r_n q_t/|q_t|
    q = np.array([-4.0, 3.0, -4.0])
    r = np.array([2.0, -0.3 * 2 * 0.6, 0.3 * 2 * 0.8])
    assert frictional_error(W, q, [0.3], r) < 4 * EPS
    # a wrong tangential direction is caught
    assert frictional_error(W, q, [0.3], np.array([2.0, 0.36, 0.48])) > 0.1


def test_error_measure_accepts_dense_and_sparse_and_agrees_with_core():
    rng = np.random.default_rng(0)
    n = 7
    A = rng.standard_normal((3 * n, 3 * n))
    W = A @ A.T + 3 * n * np.eye(3 * n)
    W[np.abs(W) < 0.5] = 0.0
    q = rng.standard_normal(3 * n)
    mu = rng.uniform(0, 1.5, n)
    S = CSRMatrix.from_dense(W)
    for _ in range(20):
        r = rng.standard_normal(3 * n)
        e_dense = frictional_error(W, q, mu, r)
        assert frictional_error(S, q, mu, r) == pytest.approx(e_dense, rel=1e-13)
        e_core = _core.frictional_error(S.row_ptr, S.col_index, S.values, q, mu, r)
        assert e_core == pytest.approx(e_dense, rel=1e-12)


# ---------------------------------------------------------------- the reader

def test_reader_matches_raw_datasets():
    path = FCLIB / "NESpheres_10_1.hdf5"
    p = FrictionProblem.from_fclib(path)
    with h5py.File(path, "r") as h:
        g = h["fclib_local"]
        m = int(g["W/m"][0])
        rp, ci, x = g["W/p"][()], g["W/i"][()], g["W/x"][()]
        dense = np.zeros((m, m))
        for row in range(m):
            for k in range(rp[row], rp[row + 1]):
                dense[row, ci[k]] += x[k]
        np.testing.assert_array_equal(p.W.toarray(), dense)
        np.testing.assert_array_equal(p.q, g["vectors/q"][()])
        np.testing.assert_array_equal(p.mu, g["vectors/mu"][()])
    assert p.contacts == m // 3 and p.W.shape == (m, m)


def write_fclib(path, W, q, mu, form="rows", spacedim=3, drop=None, override=None):
    """A small fclib_local file; `drop` removes a dataset, `override` replaces some."""
    W = np.asarray(W, dtype=float)
    m = W.shape[0]
    rows, cols = np.nonzero(W)
    if form == "rows":
        p = np.concatenate([[0], np.cumsum(np.bincount(rows, minlength=m))])
        i, x, nz = cols, W[rows, cols], -2
    elif form == "columns":
        order = np.lexsort((rows, cols))
        rows, cols = rows[order], cols[order]
        p = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=m))])
        i, x, nz = rows, W[rows, cols], -1
    else:
        p, i, x, nz = rows, cols, W[rows, cols], rows.size
    data = {
        "W/m": [m], "W/n": [m], "W/nz": [nz], "W/nzmax": [x.size], "W/p": p, "W/i": i, "W/x": x,
        "vectors/q": q, "vectors/mu": mu, "spacedim": [spacedim],
    }
    data.update(override or {})
    with h5py.File(path, "w") as h:
        for key, value in data.items():
            if key == drop:
                continue
            value = np.asarray(value)
            if value.dtype.kind in "iu":
                value = value.astype(np.int32)
            h.create_dataset("fclib_local/" + key, data=value)


def small_problem():
    rng = np.random.default_rng(4)
    A = rng.standard_normal((9, 9))
    W = A @ A.T + 9 * np.eye(9)
    W[0:3, 6:9] = W[6:9, 0:3] = 0
    return W, rng.standard_normal(9), np.array([0.3, 0.5, 0.8])


@pytest.mark.parametrize("form", ["rows", "columns", "triplet"])
def test_reader_storage_forms(tmp_path, form):
    W, q, mu = small_problem()
    write_fclib(tmp_path / "p.hdf5", W, q, mu, form=form)
    p = FrictionProblem.from_fclib(tmp_path / "p.hdf5")
    np.testing.assert_array_equal(p.W.toarray(), W)
    r, u, info = p.solve(1e-12, 1000)
    assert info["converged"]
    assert frictional_error(W, q, mu, r) <= 1e-12
    np.testing.assert_allclose(u, W @ r + q, rtol=0, atol=1e-14)


def test_triplet_duplicates_are_summed(tmp_path):
    W, q, mu = small_problem()
    rows, cols = np.nonzero(W)
    p = np.concatenate([rows, [0]])
    i = np.concatenate([cols, [0]])
    x = np.concatenate([W[rows, cols], [1.5]])
    write_fclib(tmp_path / "p.hdf5", W, q, mu, form="triplet",
                override={"W/p": p, "W/i": i, "W/x": x, "W/nz": [x.size], "W/nzmax": [x.size]})
    expected = W.copy()
    expected[0, 0] += 1.5
    np.testing.assert_array_equal(FrictionProblem.from_fclib(tmp_path / "p.hdf5").W.toarray(), expected)


def test_array_constructors_agree():
    W, q, mu = small_problem()
    a = FrictionProblem(W, q, mu)
    b = FrictionProblem(CSRMatrix.from_dense(W), q, mu)
    ra, ua, ia = a.solve(1e-10)
    rb, ub, ib = b.solve(1e-10)
    np.testing.assert_array_equal(ra, rb)
    assert ia["iterations"] == ib["iterations"]
    assert set(ia) == {"error", "iterations", "converged", "seconds"}


# ---------------------------------------------------------------- bad files

@pytest.mark.parametrize("drop", ["W/m", "W/n", "W/nz", "W/nzmax", "W/p", "W/i", "W/x",
                                  "vectors/q", "vectors/mu", "spacedim"])
def test_missing_dataset_is_named(tmp_path, drop):
    W, q, mu = small_problem()
    path = tmp_path / "broken.hdf5"
    write_fclib(path, W, q, mu, drop=drop)
    with pytest.raises(FclibFormatError, match=f"broken.hdf5.*fclib_local/{drop}"):
        FrictionProblem.from_fclib(path)


@pytest.mark.parametrize("override, culprit", [
    ({"spacedim": [2]}, "fclib_local/spacedim"),
    ({"vectors/q": np.zeros(8)}, "fclib_local/vectors/q"),
    ({"vectors/mu": np.zeros(4)}, "fclib_local/W"),
    ({"W/m": [12]}, "fclib_local/W"),
    ({"W/nz": [-3]}, "fclib_local/W/nz"),
    ({"W/p": np.arange(11)}, "fclib_local/W/p"),
    ({"W/i": np.full(63, 9)}, r"fclib_local/W/i\[0\] = 9 is out of range"),
    ({"W/x": np.full(63, np.nan)}, r"fclib_local/W/x\[0\]"),
    ({"vectors/q": np.full(9, np.inf)}, r"fclib_local/vectors/q\[0\]"),
    ({"vectors/mu": [0.3, -0.5, 0.8]}, r"mu\[1\]"),
    ({"W/x": np.zeros(63)}, "contact 0"),
])
def test_malformed_file_names_the_culprit(tmp_path, override, culprit):
    W, q, mu = small_problem()
    path = tmp_path / "broken.hdf5"
    write_fclib(path, W, q, mu, override=override)
    with pytest.raises(FclibFormatError, match=f"broken.hdf5.*{culprit}"):
        FrictionProblem.from_fclib(path)


def test_missing_group_not_hdf5_and_missing_file(tmp_path):
    with h5py.File(tmp_path / "other.hdf5", "w") as h:
        h.create_dataset("something", data=[1])
    with pytest.raises(FclibFormatError, match="other.hdf5.*group fclib_local"):
        FrictionProblem.from_fclib(tmp_path / "other.hdf5")
    (tmp_path / "text.hdf5").write_text("not an HDF5 file\n")
    with pytest.raises(FclibFormatError, match="text.hdf5.*not an HDF5 file"):
        FrictionProblem.from_fclib(tmp_path / "text.hdf5")
    with pytest.raises(FileNotFoundError, match="nothere.hdf5"):
        FrictionProblem.from_fclib(tmp_path / "nothere.hdf5")


# ---------------------------------------------------------------- bad arrays

def test_bad_arrays_name_the_culprit():
    W, q, mu = small_problem()
    with pytest.raises(ValueError, match=r"mu\[2\].*contact 2"):
        FrictionProblem(W, q, [0.3, 0.5, -0.1])
    bad_q = q.copy()
    bad_q[4] = np.nan
    with pytest.raises(ValueError, match=r"q\[4\].*contact 1"):
        FrictionProblem(W, bad_q, mu)
    bad_W = W.copy()
    bad_W[3:6, 3:6] = np.diag([1.0, -1.0, 1.0])
    with pytest.raises(ValueError, match="diagonal block of contact 1 is not positive definite"):
        FrictionProblem(bad_W, q, mu)
    bad_W = W.copy()
    bad_W[7, 2] = np.inf
    with pytest.raises(ValueError, match="non-finite entry in row 7"):
        FrictionProblem(bad_W, q, mu)
    with pytest.raises(ValueError, match="q has 8 entries"):
        FrictionProblem(W, q[:8], mu)
    with pytest.raises(ValueError, match=r"W has shape \(9, 9\), expected \(6, 6\)"):
        FrictionProblem(W, q[:6], mu[:2])


def test_core_rejects_bad_arrays_directly():
    """The C++ entry point validates on its own (never a crash or a silent NaN)."""
    W, q, mu = small_problem()
    S = CSRMatrix.from_dense(W)
    bad_q = q.copy()
    bad_q[5] = np.nan
    with pytest.raises(ValueError, match=r"q\[5\]"):
        _core.PreparedFrictionProblem(S.row_ptr, S.col_index, S.values, bad_q, mu)
    with pytest.raises(ValueError, match=r"mu\[0\]"):
        _core.PreparedFrictionProblem(S.row_ptr, S.col_index, S.values, q, -mu)
    bad_W = W.copy()
    bad_W[6:9, 6:9] = -np.eye(3)
    B = CSRMatrix.from_dense(bad_W)
    with pytest.raises(ValueError, match="contact 2 is not positive definite"):
        _core.PreparedFrictionProblem(B.row_ptr, B.col_index, B.values, q, mu)
    bad_col = S.col_index.copy()
    bad_col[3] = 99
    with pytest.raises(ValueError, match="column index 99"):
        _core.PreparedFrictionProblem(S.row_ptr, bad_col, S.values, q, mu)
    prepared = _core.PreparedFrictionProblem(S.row_ptr, S.col_index, S.values, q, mu)
    with pytest.raises(ValueError, match="r0 has 4 entries, expected 3 x 3 contacts = 9"):
        prepared.solve(1e-8, 10, np.zeros(4))
    with pytest.raises(ValueError, match=r"r0\[2\] is not finite"):
        prepared.solve(1e-8, 10, np.array([0, 0, np.nan, 0, 0, 0, 0, 0, 0.0]))


# ---------------------------------------------------------------- the real problems

def test_single_contact_problem_to_round_off():
    p = FrictionProblem.from_fclib(FCLIB / "FrictionContact3D_1c.hdf5")
    assert p.contacts == 1
    r, u, info = p.solve(tolerance=0.0, max_iterations=3)
    assert frictional_error(p.W, p.q, p.mu, r) <= 1e-14


@pytest.mark.parametrize("path", FILES, ids=lambda f: f.stem)
def test_single_contact_subproblems_to_round_off(path):
    """Each contact alone (W_ii, q_i, mu_i), through the given-problem NLGS: one sweep, exact."""
    p = FrictionProblem.from_fclib(path)
    blocks = p.diagonal_blocks()
    for i in range(0, p.contacts, max(1, p.contacts // 25)):
        sub = FrictionProblem(blocks[i], p.q[3 * i:3 * i + 3], p.mu[i:i + 1])
        r, u, info = sub.solve(tolerance=1e-14, max_iterations=2)
        e = frictional_error(blocks[i], sub.q, sub.mu, r)
        assert e <= max(1e-14, 16 * error_floor(sub, r)), (path.stem, i, e)
        assert info["converged"] and info["iterations"] <= 1


@pytest.mark.parametrize("path", FILES, ids=lambda f: f.stem)
def test_reported_error_is_the_independent_error_and_1e4_is_reached(path):
    p = FrictionProblem.from_fclib(path)
    bound = NSGS_SWEEPS_1E4[path.stem]
    r, u, info = p.solve(tolerance=1e-4, max_iterations=bound)
    e = frictional_error(p.W, p.q, p.mu, r)
    assert info["error"] == pytest.approx(e, rel=1e-10, abs=16 * error_floor(p, r))
    assert info["converged"] and e <= 1e-4
    assert 0 < info["iterations"] <= bound
    absW = CSRMatrix(p.W.row_ptr, p.W.col_index, np.abs(p.W.values), p.W.shape)
    np.testing.assert_allclose(u, p.velocity(r), rtol=0, atol=64 * EPS * np.max(absW @ np.abs(r) + np.abs(p.q)))
    # a capped, unconverged run says so and still reports its true error
    if info["iterations"] > 1:
        r2, _, info2 = p.solve(tolerance=1e-12, max_iterations=info["iterations"] - 1)
        assert not info2["converged"] and info2["iterations"] == info["iterations"] - 1
        e2 = frictional_error(p.W, p.q, p.mu, r2)
        assert info2["error"] == pytest.approx(e2, rel=1e-10, abs=16 * error_floor(p, r2))
        assert e2 > 1e-12


def test_warm_start_from_a_solution_needs_no_sweep():
    p = FrictionProblem.from_fclib(FCLIB / "KaplasTower-i1061-4.hdf5")
    r, _, info = p.solve(1e-6, 5000)
    assert info["converged"]
    r2, _, info2 = p.solve(1e-6, 5000, r0=r)
    assert info2["iterations"] == 0 and np.array_equal(r, r2)
    # the problem is prepared once and reused: a repeated cold solve is the same solve
    r3, _, info3 = p.solve(1e-6, 5000)
    assert info3["iterations"] == info["iterations"] and np.array_equal(r, r3)


def test_package_exports():
    assert grainbreak.FrictionProblem is FrictionProblem
    assert grainbreak.frictional_error is frictional_error


def test_test_data_is_in_the_repository():
    """The problems ship with the repository (tests/data/fclib): nothing above skips on a fresh clone."""
    assert len(FILES) == 16
    assert (FCLIB / "NOTICE").is_file() and (FCLIB / "README.md").is_file()
