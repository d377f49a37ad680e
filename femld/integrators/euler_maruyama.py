r"""``euler-maruyama``: the paper's explicit FEM-LD step (Eqs. 9-11).

Linear path (no ``EA``): the semi-discrete equation (10) is ``C q' = -K q + f + F``, with ``F``
the random nodal load of the bath (:mod:`femld.noise`), advanced by the explicit step (11)

.. math:: q^{j+1} = q^j + \Delta t\, C^{-1}\big(-K q^j + f + S z^j/\sqrt{\Delta t}\big),
          \qquad z^j \sim N(0, I).

Order: weak order 1 in ``dt`` (the stationary variance of a mode with rate ``lambda`` is
biased by ``1/(1 - lambda dt / 2)``, which :func:`femld.theory.linear.em_stationary_covariance`
gives exactly); strong order 1 for this additive noise.

Extensible path (``EA`` given, the paper's three-step scheme, Eqs. 13-18): the reduced DOFs
split into the *fast* axial set ``a`` (directions with no transverse component in any adjacent
element and no drag when ``xi_axial = 0``) and the *slow* rest ``s``.  Each step

1. solves axial equilibrium with the deflections frozen (Eqs. 13-14),
   ``a* = a + H_aa^-1 r_a(q)`` with ``r = f - grad U``; ``U`` is quadratic in ``a`` with the
   constant Hessian ``H_aa = EA/dx`` (assembled), factorised once, so one solve is exact.
   With the co-rotational frame (``element_options: {frame: corotational}``) ``U`` is not
   quadratic in ``a``: the equilibrium is solved by Newton's method on the fast block,
   warm-started from the previous step, to a strain error below ``1e-12``
   (:class:`femld.assembly.CondensedForce`, :class:`femld.assembly.FastEquilibrium`);
2. computes the transverse velocity from Eq. 15/17, ``C_ss s' = r_s(q*) + F_s``, with
   ``a' = 0`` (Eq. 16);
3. updates ``s <- s + dt s'`` (Eq. 18).

At a crosslink, a node whose axial direction for one filament is transverse for another has no
fast direction, so it moves with the slow set: the paper's junction rule (Eqs. B5-B6) follows
from the global formulation without special cases.  With ``xi_axial > 0`` the fast set is empty
and every DOF takes the explicit step (Appendix A; see ``finite-axial-drag``).

Stability: the step is stable only for ``dt < 2 / lambda_max(C^-1 K)``; the limit shrinks like
``dx^4``.  The constructor refuses a larger ``dt`` with a message giving the limit.

Cost: ``C`` is factorised once.  Up to :attr:`DENSE_MAX` free DOFs the step matrices
``M = I - dt C^-1 K`` and the noise map are formed densely and whole blocks of random numbers are
drawn and mapped at once; above it the step uses the sparse factorisation.  Random numbers are
drawn only when the model has a bath, loads are added only when the scene has some.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import scipy.linalg as sla
import scipy.sparse.linalg as spla

from .. import registry
from ..errors import ModelError, StabilityError
from ..linalg import sparse_lu
from ..noise import noise_generator
from .base import Integrator, State, advance_linear_chain

__all__ = ["EulerMaruyama", "explicit_stability_limit"]


def _quadratic_strain(model) -> bool:
    return bool(model.elements.quadratic_strain)


def explicit_stability_limit(K, C) -> float:
    """``2 / lambda_max`` of the pencil ``K v = lambda C v`` (sparse or dense SPD matrices)."""
    n = K.shape[0]
    if n <= 1500:
        lam = sla.eigh(
            K.toarray() if hasattr(K, "toarray") else K,
            C.toarray() if hasattr(C, "toarray") else C,
            eigvals_only=True,
            subset_by_index=[n - 1, n - 1],
        )[0]
    else:
        lam = spla.eigsh(K, k=1, M=C, which="LA", tol=1e-8, return_eigenvectors=False)[0]
    return 2.0 / lam


@registry.integrators.register("euler-maruyama")
class EulerMaruyama(Integrator):
    """Explicit Euler-Maruyama FEM-LD step (see module docstring)."""

    name: ClassVar[str] = "euler-maruyama"
    DENSE_MAX: ClassVar[int] = 400
    #: random numbers and noise loads are mapped in blocks of at most this many floats
    BLOCK_FLOATS: ClassVar[int] = 2_000_000

    def __init__(self, model, dt: float, **options):
        super().__init__(model, dt, **options)
        self.nonlinear = not model.linear
        if self.nonlinear:
            self._setup_nonlinear()
        else:
            self._limit = explicit_stability_limit(model.K, model.C)
        if self.dt >= self._limit:
            raise StabilityError(
                f"integrator.dt = {self.dt:.6g} is above the explicit stability limit "
                f"2/lambda_max(C^-1 K) = {self._limit:.6g} of this model; use dt < "
                f"{self._limit:.6g} (e.g. {0.5 * self._limit:.3g}) or a finer time step"
            )
        self.noisy = model.bath is not None
        self.loaded = model.has_loads
        if self.nonlinear:
            self._setup_nonlinear_noise()
            self.n_random = self._DT.shape[0] if self.noisy else 0
            return
        n = model.n_red
        self.dense = n <= self.DENSE_MAX
        if self.dense:
            C = model.C.toarray()
            Ci = sla.cho_solve(sla.cho_factor(C), np.eye(n))
            self._MT = (np.eye(n) - self.dt * Ci @ model.K.toarray()).T.copy()
            self._b = self.dt * Ci @ model.f if self.loaded else None
            if self.noisy:
                if model.bath.noise == "consistent":
                    # D D^T = dt C^-1 (2 kT C) C^-1 = 2 kT dt C^-1: draw n normals, not 6 n_el
                    D = np.sqrt(2 * model.bath.kT * self.dt) * np.linalg.cholesky(0.5 * (Ci + Ci.T))
                else:
                    D = np.sqrt(self.dt) * Ci @ noise_generator(model).toarray()
                self._DT = D.T.copy()
        else:
            self._lu = sparse_lu(model.C)
            self._K = model.K.tocsr()
            if self.noisy:
                self._S = noise_generator(model)
                self._sqdt = 1.0 / np.sqrt(self.dt)
        self.n_random = self._n_random()

    def _setup_nonlinear(self) -> None:
        from ..assembly import ForceEvaluator, tangent_stiffness
        from ..timestep import linearised_pencil

        model = self.model
        n = model.n_red
        if n > self.DENSE_MAX * 8:
            raise ModelError(
                f"integrator {self.name}: {n} free DOFs is beyond the explicit nonlinear path's "
                f"dense limit ({self.DENSE_MAX * 8}); use an implicit integrator"
            )
        fast = model.fast_axial
        self._fe = ForceEvaluator(model)
        self._cond = None
        # quadratic strain: closed-form condensation; non-quadratic (co-rotational frame):
        # Newton on the fast block at every force evaluation (CondensedForce does both)
        if len(fast) and (self._fe.quadratic or not _quadratic_strain(model)):
            from ..assembly import CondensedForce

            self._cond = CondensedForce(model, fast)
        slow = np.setdiff1d(np.arange(n), fast)
        self._fast, self._slow = fast, slow
        if len(fast):
            K0 = tangent_stiffness(model, np.zeros(n)).toarray()  # axial Hessian is constant
            self._Hcho = sla.cho_factor(K0[np.ix_(fast, fast)])
        Keff, Css = linearised_pencil(model)
        self._Ci = sla.cho_solve(sla.cho_factor(Css), np.eye(len(slow)))
        lam = sla.eigh(Keff, Css, eigvals_only=True)
        self._limit = 2.0 / lam.max()
        # Dense maps on the whole reduced vector (zero outside their block) keep the step to
        # a few matrix products without fancy indexing.
        self._Hfull = None
        if len(fast):
            Hf = np.zeros((n, n))
            Hf[np.ix_(fast, fast)] = sla.cho_solve(self._Hcho, np.eye(len(fast)))
            self._Hfull = Hf
        Mf = np.zeros((n, n))
        Mf[np.ix_(slow, slow)] = self.dt * self._Ci.T
        self._Mfull = Mf
        self._Mslow = self.dt * self._Ci.T

    def _setup_nonlinear_noise(self) -> None:
        model, slow, Ci = self.model, self._slow, self._Ci
        if not self.noisy:
            return
        if model.bath.noise == "consistent":
            D = np.sqrt(2 * model.bath.kT * self.dt) * np.linalg.cholesky(0.5 * (Ci + Ci.T))
        else:
            D = np.sqrt(self.dt) * Ci @ noise_generator(model).toarray()[slow]
        DT = np.zeros((D.shape[1], model.n_red))
        DT[:, slow] = D.T
        self._DT = DT
        self._DT_slow = D.T.copy()

    def _advance_condensed(self, state: State, n: int) -> State:
        """Steps 1-3 with the axial equilibrium condensed out (see CondensedForce)."""
        cond, rng = self._cond, state.rng
        # contiguous, so that the rounding of every step is independent of how the run is split
        s = np.ascontiguousarray(state.q[:, self._slow])
        cond.warm_start(state.q[:, self._fast])  # Newton start of the non-quadratic path
        B = s.shape[0]
        M = self._Mslow
        m = self.n_random
        block = max(1, self.BLOCK_FLOATS // max(1, B * max(m, 1)))
        done = 0
        while done < n:
            k = min(block, n - done)
            noise = rng.standard_normal((k, B, m)) @ self._DT_slow if self.noisy else None
            for i in range(k):
                r, _ = cond.slow_residual(s)
                s = s + r @ M
                if noise is not None:
                    s += noise[i]
            done += k
        q = np.empty_like(state.q)
        q[:, self._slow] = s
        q[:, self._fast] = cond.fast_dofs(cond.slow_residual(s)[1], s)
        return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng)

    def _advance_nonlinear(self, state: State, n: int) -> State:
        if self._cond is not None:
            return self._advance_condensed(state, n)
        q, rng = state.q, state.rng
        B = q.shape[0]
        fe, H, M = self._fe, self._Hfull, self._Mfull
        m = self.n_random
        block = max(1, self.BLOCK_FLOATS // max(1, B * max(m, 1)))
        done = 0
        while done < n:
            k = min(block, n - done)
            noise = rng.standard_normal((k, B, m)) @ self._DT if self.noisy else None
            for i in range(k):
                if H is not None:  # step 1: axial equilibrium, deflections frozen
                    q = q + fe.residual(q) @ H
                q = q + fe.residual(q) @ M  # steps 2-3: transverse velocity and update
                if noise is not None:
                    q += noise[i]
            done += k
        return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng)

    def _n_random(self) -> int:
        if not self.noisy:
            return 0
        return self._DT.shape[0] if self.dense else self._S.shape[1]

    def step_matrices(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """``(M, b, D)`` of the linear chain ``q' = M q + b + D z`` (dense linear models)."""
        if self.nonlinear or not self.dense:
            raise ValueError("step matrices exist for dense linear models only")
        D = self._DT.T if self.noisy else None
        return self._MT.T, self._b, D

    def stability_limit(self) -> float:
        return self._limit

    @classmethod
    def recommended_dt(cls, model, accuracy=0.01, theta=None, scales=None):
        """Variance bias ``1/(1 - lambda dt/2)`` of the slowest mode below ``accuracy``, and at
        most half the stability limit."""
        from ..timestep import explicit_rule, time_scales

        return explicit_rule(scales or time_scales(model), accuracy)

    @classmethod
    def dt_variants(cls, model):
        return [(cls.name, {})]

    def step(self, state: State) -> State:
        return self.advance(state, 1)

    def advance(self, state: State, n: int) -> State:
        if self.nonlinear:
            return self._advance_nonlinear(state, n)
        q, rng = state.q, state.rng
        if self.dense:
            DT = self._DT if self.noisy else None
            q = advance_linear_chain(q, rng, n, self._MT, DT, self._b, self.BLOCK_FLOATS)
            return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng)
        # sparse path: one solve with the factorised friction matrix per step
        B, m = q.shape[0], self.n_random
        f = self.model.f if self.loaded else None
        for _ in range(n):
            rhs = -(self._K @ q.T)
            if f is not None:
                rhs += f[:, None]
            if self.noisy:
                z = rng.standard_normal((B, m))
                rhs += self._sqdt * (self._S @ z.T)
            q = q + self.dt * self._lu.solve(rhs).T
        return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng)
