"""The linear steps against their textbook formulas on random problems."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxcal


@pytest.fixture(scope="module")
def problem():
    key_j, key_r = jax.random.split(jax.random.PRNGKey(0))
    jacobian = jax.random.normal(key_j, (40, 6)) * jnp.array([1.0, 1.0, 0.5, 0.1, 1e-2, 1e-3])
    residual = jax.random.normal(key_r, (40,))
    return jacobian, residual


def test_least_squares_is_the_normal_equation_solution(problem):
    jacobian, residual = problem
    step = jaxcal.internal.LeastSquares().solve(jacobian, residual)
    expected, *_ = np.linalg.lstsq(np.asarray(jacobian), np.asarray(residual), rcond=None)
    np.testing.assert_allclose(step.step, expected, rtol=1e-9)
    np.testing.assert_allclose(step.filter_factors, 1.0)
    s = np.linalg.svd(np.asarray(jacobian), compute_uv=False)
    np.testing.assert_allclose(step.condition_number, s[0] / s[-1], rtol=1e-10)


@pytest.mark.parametrize("mu", [0.0, 1e-4, 1e-1, 10.0])
def test_ridge_is_tikhonov(problem, mu):
    jacobian, residual = problem
    j, r = np.asarray(jacobian), np.asarray(residual)
    expected = np.linalg.solve(j.T @ j + mu * np.eye(6), j.T @ r)
    step = jaxcal.internal.Ridge(mu).solve(jacobian, residual)
    np.testing.assert_allclose(step.step, expected, rtol=1e-8)
    # With a deviation x already accumulated, the step minimises |J dp - r|^2 + mu |x + dp|^2.
    x = np.linspace(-1.0, 1.0, 6)
    expected = np.linalg.solve(j.T @ j + mu * np.eye(6), j.T @ r - mu * x)
    np.testing.assert_allclose(jaxcal.internal.Ridge(mu).solve(jacobian, residual, x).step, expected, rtol=1e-8, atol=1e-12)


@pytest.mark.parametrize("k", [1, 3, 6])
def test_tsvd_keeps_the_k_largest_singular_values(problem, k):
    jacobian, residual = problem
    u, s, vt = np.linalg.svd(np.asarray(jacobian), full_matrices=False)
    truncated = (vt[:k].T / s[:k]) @ u[:, :k].T
    step = jaxcal.internal.TruncatedSVD(k).solve(jacobian, residual)
    np.testing.assert_allclose(step.step, truncated @ np.asarray(residual), rtol=1e-9, atol=1e-12)
    assert float(step.effective_rank) == k
    # Discarded directions are held at their starting values: the step removes the deviation.
    x = np.linspace(-1.0, 1.0, 6)
    with_deviation = jaxcal.internal.TruncatedSVD(k).solve(jacobian, residual, x).step
    after = x + np.asarray(with_deviation)
    np.testing.assert_allclose(vt[k:] @ after, 0.0, atol=1e-12)


def test_solvers_vmap_over_their_parameters(problem):
    jacobian, residual = problem
    mus = jnp.array([1e-3, 1e-2, 1e-1])
    batched = jax.vmap(lambda solver: solver.solve(jacobian, residual).step)(jaxcal.internal.Ridge(mus))
    for i, mu in enumerate(mus):
        np.testing.assert_allclose(batched[i], jaxcal.internal.Ridge(mu).solve(jacobian, residual).step, rtol=1e-12)


def test_least_squares_fails_visibly_on_a_rank_deficient_matrix(problem):
    jacobian, residual = problem
    deficient = jacobian.at[:, 5].set(jacobian[:, 0])
    step = jaxcal.internal.LeastSquares().solve(deficient, residual)
    assert float(step.condition_number) > 1e12
    tsvd = jaxcal.internal.TruncatedSVD(5).solve(deficient, residual)
    assert float(jnp.max(jnp.abs(tsvd.step))) < 1e3


def test_a_stacked_solver_solves_each_entry_like_its_own_solver(problem):
    jacobian, residual = problem
    x = jnp.linspace(-1.0, 1.0, 6)
    solvers = [jaxcal.internal.LeastSquares(), jaxcal.internal.Ridge(1e-3), jaxcal.internal.TruncatedSVD(4), jaxcal.internal.Ridge(0.5)]
    stacked = jaxcal.internal.stack_solvers(solvers)
    assert stacked.method.shape == (4,)
    steps = jax.vmap(lambda s: s.solve(jacobian, residual, x))(stacked)
    for i, solver in enumerate(solvers):
        expected = solver.solve(jacobian, residual, x)
        np.testing.assert_allclose(steps.step[i], expected.step, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(steps.filter_factors[i], expected.filter_factors, rtol=1e-12)
    with pytest.raises(jaxcal.JaxcalInputError, match="cannot stack"):
        jaxcal.internal.stack_solvers([object()])


def test_the_step_carries_the_problem_in_svd_coordinates(problem):
    jacobian, residual = problem
    x = jnp.linspace(-1.0, 1.0, 6)
    step = jaxcal.internal.TruncatedSVD(5).solve(jacobian, residual, x)
    u, s, vt = np.linalg.svd(np.asarray(jacobian), full_matrices=False)
    # Singular vectors are defined up to sign: compare the products that do not depend on it.
    np.testing.assert_allclose(step.projected_residual * step.projected_deviation,
                               (u.T @ np.asarray(residual)) * (vt @ np.asarray(x)), rtol=1e-9)
    np.testing.assert_allclose(np.abs(step.projected_residual), np.abs(u.T @ np.asarray(residual)), rtol=1e-9)


def test_a_stack_without_least_squares_skips_the_normal_equations(problem):
    jacobian, residual = problem
    stacked = jaxcal.internal.stack_solvers([jaxcal.internal.Ridge(jnp.array([1e-3, 1e-1])), jaxcal.internal.TruncatedSVD(4)])
    assert not stacked.has_least_squares
    assert jaxcal.internal.stack_solvers([stacked, jaxcal.internal.LeastSquares()]).has_least_squares
    jaxpr = str(jax.make_jaxpr(lambda s: s.solve(jacobian, residual))(jax.tree_util.tree_map(lambda a: a[0], stacked)))
    with_ls = jaxcal.internal.stack_solvers([jaxcal.internal.LeastSquares()])
    jaxpr_ls = str(jax.make_jaxpr(lambda s: s.solve(jacobian, residual))(jax.tree_util.tree_map(lambda a: a[0], with_ls)))
    # The normal equations are an LU solve; the SVD path has none.
    assert "lu" not in jaxpr and "lu" in jaxpr_ls


@pytest.mark.parametrize("shape, duplicate", [((40, 6), True), ((6, 6), False), ((4, 6), False)])
def test_the_step_matches_numpy_svd_for_rank_deficient_square_and_wide_matrices(shape, duplicate):
    # Tall matrices go through a QR of [J | r] and the SVD of its triangle; square and wide
    # ones through the SVD itself. Either way the singular values, the projected residual and
    # the step are NumPy's.
    rng = np.random.default_rng(sum(shape))
    jacobian = rng.standard_normal(shape)
    if duplicate:
        jacobian[:, 5] = jacobian[:, 4]  # an exactly unseen direction: s_6 at rounding level
    residual = rng.standard_normal(shape[0])
    x = np.linspace(-1.0, 1.0, shape[1])
    k = min(shape) - 1
    step = jaxcal.internal.TruncatedSVD(k).solve(jnp.asarray(jacobian), jnp.asarray(residual), jnp.asarray(x))
    u, s, vt = np.linalg.svd(jacobian, full_matrices=False)
    np.testing.assert_allclose(step.singular_values, s, rtol=0, atol=1e-13 * s[0])
    np.testing.assert_allclose(np.abs(step.projected_residual[:k]), np.abs(u.T @ residual)[:k], rtol=1e-10)
    beta, deviation = u.T @ residual, vt @ x
    f = np.r_[np.ones(k), np.zeros(s.size - k)]
    expected = vt.T @ (f / s * beta - (1.0 - f) * deviation)
    np.testing.assert_allclose(step.step, expected, rtol=1e-10, atol=1e-12)


def test_least_squares_holds_a_masked_column_and_solves_the_rest():
    # A parameter masked out of a problem (a second stage's unresolved one) has an exactly zero
    # column: least squares gives it a zero step and the others the reduced problem's solution.
    rng = np.random.default_rng(3)
    jacobian, residual = rng.standard_normal((12, 4)), rng.standard_normal(12)
    masked = jacobian.copy()
    masked[:, 2] = 0.0
    step = np.asarray(jaxcal.internal.LeastSquares().solve(jnp.asarray(masked), jnp.asarray(residual)).step)
    reduced = np.linalg.lstsq(np.delete(jacobian, 2, axis=1), residual, rcond=None)[0]
    assert step[2] == 0.0
    np.testing.assert_allclose(np.delete(step, 2), reduced, rtol=1e-12, atol=1e-14)
