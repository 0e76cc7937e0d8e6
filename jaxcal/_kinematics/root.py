"""Newton's method for square nonlinear systems, differentiated implicitly.

The solution ``x*(theta)`` of ``f(x, theta) = 0`` gets its derivative from the implicit function
theorem, ``dx* = -(df/dx)^-1 (df/dtheta) dtheta``, never by differentiating through the Newton
iterations. The rule is written as a ``jax.custom_jvp`` whose tangent is linear in ``dtheta`` and
built from differentiable primitives, so forward mode, reverse mode (JAX transposes the linear
tangent) and higher derivatives (the rule differentiates itself) all work.
"""

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np


class NewtonOptions(NamedTuple):
    """Options of :func:`newton_root`: Python numbers or arrays (data of the compiled solve, so
    that other limits reuse the same program; :meth:`as_data` makes them arrays).

    **Arguments:**

    - `max_iterations`: Newton steps before giving up.
    - `step_tolerance`: stop once ``max|dx|`` falls below this (units of ``x``).
    - `max_step`: a Newton step longer than this (``max|dx|``, units of ``x``) is shortened to
      it, which keeps the iterates from jumping to another assembly mode.
    """

    max_iterations: int = 60
    step_tolerance: float = 1e-13
    max_step: float = 0.2

    def as_data(self) -> "NewtonOptions":
        """The same options as NumPy scalars: under ``eqx.filter_jit`` they are arguments of the
        program, not constants compiled into it."""
        return NewtonOptions(np.int32(self.max_iterations), np.float64(self.step_tolerance), np.float64(self.max_step))


def _newton_iterations(fn, x0, theta, options):
    def value_twice(x):
        value = fn(x, theta)
        return value, value

    def step(x):
        # The residual as jacfwd's auxiliary output: one trace of ``fn`` per step, not two
        # (the tracker's forward kinematics, 200 poses from home: 1.58 -> 1.39 ms).
        jac, value = jax.jacfwd(value_twice, has_aux=True)(x)
        return jnp.linalg.solve(jac, value)

    def cond(carry):
        _, dx_size, k = carry
        return (k < options.max_iterations) & (dx_size > options.step_tolerance)

    def body(carry):
        x, _, k = carry
        dx = step(x)
        size = jnp.max(jnp.abs(dx))
        dx = dx * jnp.minimum(1.0, options.max_step / size)
        return x - dx, size, k + 1

    # A non-finite step stops the loop: NaN comparisons are false.
    init = (x0, jnp.asarray(jnp.inf, x0.dtype), jnp.asarray(0))
    x, _, _ = jax.lax.while_loop(cond, body, init)
    return x


# ``options`` is an ordinary argument (its tangent is ignored), not a non-differentiable one, so
# that its limits may be traced values: data of a compiled program.
@functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
def newton_root(fn: Callable, x0, theta, options: NewtonOptions = NewtonOptions()):
    """Root ``x`` (n,) of ``fn(x, theta) = 0`` by Newton's method from ``x0`` (n,).

    **Arguments:**

    - `fn`: ``fn(x, theta) -> (n,)``, smooth in both arguments. It must not close over JAX
      arrays or tracers: pass everything it depends on through ``theta``.
    - `x0`: the warm start; the solution is treated as independent of it.
    - `theta`: a pytree of parameters the root is differentiated with respect to.
    - `options`: a :class:`NewtonOptions` (numbers or arrays; not differentiated).

    The result is not checked: evaluate ``fn`` at it to decide convergence.
    """
    return _newton_iterations(fn, x0, theta, options)


@newton_root.defjvp
def _newton_root_jvp(fn, primals, tangents):
    x0, theta, options = primals
    _, dtheta, _ = tangents
    x = newton_root(fn, x0, theta, options)
    jac = jax.jacfwd(fn, argnums=0)(x, theta)
    _, dfn = jax.jvp(lambda t: fn(x, t), (theta,), (dtheta,))
    return x, -jnp.linalg.solve(jac, dfn)
