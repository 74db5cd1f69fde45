"""The per-cycle Lyapunov factorization against scipy, and its conditioning."""

import numpy as np
import scipy.linalg as sla

from fsw.gains import lyapunov


def _random_stable(rng, n):
    a = rng.standard_normal((n, n))
    shift = np.max(np.linalg.eigvals(a).real) + 0.5
    return a - shift * np.eye(n)


def test_solution_matches_scipy_on_random_stable_systems(rng):
    for n in (2, 3, 6, 9):
        for _ in range(10):
            a_cl = _random_stable(rng, n)
            c = rng.standard_normal((n, n))
            c = c + c.T
            fac = lyapunov.factorize(a_cl)
            t = lyapunov.solve(fac.v, fac.w, fac.m, c)
            # scipy solves A X + X Aᴴ = Q; ours is T Acl + Aclᵀ T = C, i.e. A = Aclᵀ.
            ref = sla.solve_continuous_lyapunov(a_cl.T, c)
            assert np.linalg.norm(t - ref) <= 1e-10 * fac.kappa_v ** 2 * np.linalg.norm(ref)
            residual = t @ a_cl + a_cl.T @ t - c
            assert np.linalg.norm(residual) <= 1e-10 * fac.cond * np.linalg.norm(c)


def test_condition_number_is_that_of_the_kronecker_form(rng):
    a_cl = _random_stable(rng, 4)
    fac = lyapunov.factorize(a_cl)
    assert np.isclose(fac.cond, np.linalg.cond(lyapunov.kronecker_form(a_cl)), rtol=1e-9)


def test_the_kronecker_forms_are_the_definitions_to_the_bit(rng):
    """K = I⊗Aᵀ + Aᵀ⊗I (and I − Φᵀ⊗Φᵀ) in values against np.kron, and byte for byte (signed
    zeros included) the outer-product form of the einsum they were built with before."""
    for n in (1, 2, 3, 6):
        a = rng.standard_normal((40, n, n)) * (rng.random((40, n, n)) < 0.7)
        a[::2] *= -1.0
        a[:, 0, 0] = -0.0
        a_t = np.swapaxes(a, -1, -2)
        eye = np.eye(n)
        einsum_lyap = (np.einsum("ij,...kl->...ikjl", eye, a_t)
                       + np.einsum("...ij,kl->...ikjl", a_t, eye)).reshape(40, n * n, n * n)
        einsum_stein = np.eye(n * n) - np.einsum("...ij,...kl->...ikjl", a_t, a_t).reshape(
            40, n * n, n * n)
        lyap, stein = (lyapunov.kronecker_form(a, op) for op in ("lyapunov", "stein"))
        assert lyap.tobytes() == einsum_lyap.tobytes()
        assert stein.tobytes() == einsum_stein.tobytes()
        assert lyapunov.kronecker_form(a[3]).tobytes() == lyap[3].tobytes()   # one row alike
        for r in range(3):
            assert np.array_equal(lyap[r], np.kron(eye, a_t[r]) + np.kron(a_t[r], eye))
            assert np.array_equal(stein[r], np.eye(n * n) - np.kron(a_t[r], a_t[r]))


def test_singular_operator_is_detected():
    # eigenvalues +1 and -1: lambda_1 + lambda_2 = 0, the operator is singular
    fac = lyapunov.factorize(np.diag([1.0, -1.0]))
    assert fac.cond > 1e15
    assert np.all(np.isfinite(fac.m))


def test_the_stacked_factorization_has_the_bits_of_one_row_at_a_time(rng):
    """Design factorizes every row at once; each row must be byte for byte what a lone call
    gives (signed zeros included), whether its eigenvalues are real or complex."""
    a = rng.standard_normal((64, 4, 4))
    a[::3] = np.triu(a[::3])                        # real eigenvalues among complex ones
    v, w, m, cond, kappa = lyapunov.factorize_stack(a, chunk=16)
    for i in range(a.shape[0]):
        one = lyapunov.factorize(a[i])
        for stacked, alone in ((v[i], one.v), (w[i], one.w), (m[i], one.m)):
            assert stacked.tobytes() == alone.tobytes()
        assert cond[i] == one.cond and kappa[i] == one.kappa_v
        lam, vec = np.linalg.eig(a[i])              # the 2-D LAPACK call, as before the stack
        assert np.array_equal(one.v, vec.astype(complex))
