r"""``implicit``: linearly implicit theta-method, unconditionally stable.

For the overdamped equation ``C q' = r(q) + F`` with ``r = f - grad U`` and ``F`` the random
load, one step solves (one factorisation with the tangent ``K_t = -dr/dq`` at the old state)

.. math:: (C + \theta\,\Delta t\,K_t(q^j))\,\Delta q = \Delta t\, r(q^j)
          + \sqrt{\Delta t}\, S z^j, \qquad q^{j+1} = q^j + \Delta q .

On an extensible model the axial DOFs always take the backward-Euler weight (``theta = 1``):
they are the stiffest modes and the trapezoidal rule would not damp them.  Drag-free (fast)
axial DOFs of an extensible model with ``xi_axial = 0`` have zero rows in
``C``; for them the step solves the linearised axial equilibrium
``K_t[a, :] Delta q = r_a(q^j)`` instead (an index-1 DAE step), so axial equilibrium is
re-established at every step: the fast-axial limit of the paper, at any ``dt``.  With
``xi_axial > 0`` every DOF has drag and this is the finite-xi_ax model.

Accuracy: weak order 2 for ``theta = 1/2`` on linear models and order 1 otherwise (the
linearisation adds an ``O(dt^2)`` local error on nonlinear models, so order 1 there).
Stability: A-stable for ``theta >= 1/2`` on linear models, no step-size limit.

Stationary statistics on linear models (mode with rate ``lambda``):
``theta = 1/2`` with ``noise: consistent`` keeps the variance ``kT / lambda`` exactly at any
``dt``; ``theta = 1`` shrinks it to ``kT / (lambda (1 + lambda dt / 2))``.  The option
``stationary: exact`` adds the noise covariance ``2 kT (theta - 1/2) K`` (so the total is
``2 kT (C + (theta - 1/2) dt K) / dt``), which makes the stationary distribution exact for any
``theta`` (linear models, consistent noise).

``solve: newton`` (with ``theta: 1``) solves the backward-Euler equation
``C (q^{j+1} - q^j) = W r(q^{j+1}) + sqrt(dt) S z^j`` to convergence instead of taking one
linearised solve.  Its solution minimises the step potential

.. math:: \Phi(q) = E(q) + \frac{(q - q^j)^T C (q - q^j)}{2 \Delta t}
          - \frac{(q - q^j)^T \sqrt{\Delta t}\, S z^j}{\Delta t}

(``E`` the elastic energy minus the work of the loads), so Newton with the exact tangent runs with
a line search on ``Phi`` (a direction that does not descend is replaced by that of ``K_t + mu I``),
and after every trial point the drag-free DOFs are brought back to equilibrium with the others
frozen. Converged when the gradient ``G / W`` is below the larger of ``PROJECTION_STRAIN_TOL
max(EA)`` (an axial force) and ``1e-9`` of the step's own forces. What it removes is the
linearisation's ``O(|dq|^2)`` error per step, which a curved stiff constraint turns into a bias: on
a closed, nearly inextensible filament (``networks.closed``, EA L^2 / kappa = 1e7, a random step of
0.2 element lengths) the linearised step holds the mean tension at ``+2.0 sqrt(kT EA / L)``, the
converged step at the start's value within its standard error. Cost: Newton iterations (a tangent
and a factorisation each, per member) of 5.8, 4.6, 4.0 and 3.2 per step there at random steps of
0.23, 0.07, 0.02 and 0.007 element lengths; a step whose Newton does not converge in
``NEWTON_MAX_ITER`` raises :class:`femld.errors.ConvergenceError` naming the step (runs stop there
and keep their samples). It keeps backward Euler's stationary variances ``kT / (lambda (1 + lambda
dt / 2))`` on linear modes (and a linear model takes the linear path).

Cost: linear models factorise once (dense step matrices up to ``DENSE_MAX`` DOFs, sparse LU
above); nonlinear models factorise ``C + theta dt K_t`` per ensemble member and step
(batched dense LU for small models, sparse LU otherwise) with ``tangent: per-member``
(default).  ``tangent: shared`` linearises every member about the ensemble-mean state and
refreshes that one factorisation every ``tangent_every`` steps (default 10): the step becomes
one force evaluation plus one multi-right-hand-side triangular solve, which is what large
networks need.  The difference ``K_t(q) - K_shared`` is then treated explicitly, so the step
stays stable while the tangent grows by less than a factor ``1/theta`` between refreshes
(use ``theta: 1`` for strongly stiffening networks); near an equilibrium state (a network
held at a strain level) the shared tangent is the natural linearisation and the accuracy is
that of the per-member scheme to first order in the thermal excursion.  Where thermal members
wander far from the ensemble mean that condition fails: a thermal 3D network of 1e4
fixed-frame elements (kT = 1, ``benchmarks/bench_periodic.py``) goes non-finite within 16
steps with B = 8 even at a tenth of the paper's dt.  B = 1 (the member is its own mean)
stayed finite over 150 steps, but eight members each on its own tangent refreshed every 5 or
10 steps lost one by step 17: a tangent a few steps old is not safe there, so run such
networks with ``tangent: per-member``.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .. import registry
from ..errors import ConvergenceError, ModelError
from ..linalg import sparse_lu
from ..noise import element_factor_generator, noise_generator
from .base import Integrator, State, advance_linear_chain

__all__ = ["Implicit", "PROJECTION_STRAIN_TOL"]

#: strain tolerance of the co-rotational fast-DOF projection after each step
PROJECTION_STRAIN_TOL = 1e-9


@registry.integrators.register("implicit")
class Implicit(Integrator):
    """Linearly implicit theta-method (see module docstring)."""

    name: ClassVar[str] = "implicit"
    option_names: ClassVar[tuple[str, ...]] = (
        "theta",
        "stationary",
        "tangent",
        "tangent_every",
        "solve",
    )
    DENSE_MAX: ClassVar[int] = 400
    uses_linear_solver: ClassVar[bool] = True
    BLOCK_FLOATS: ClassVar[int] = 2_000_000
    driven_strain: ClassVar[bool] = True

    def samples_exactly(self) -> bool:
        """Exact stationary law on linear models with the consistent noise, at ``theta = 1/2``
        or with ``stationary: exact`` (the Lyapunov equation of the step is solved)."""
        bath = self.model.bath
        return (
            self.model.linear
            and bath is not None
            and bath.noise == "consistent"
            and (self.theta == 0.5 or self.stationary == "exact")
        )

    def sparse_factorisations(self) -> bool:
        """The nonlinear sparse path factorises ``C + W K_t`` per member and step (or per
        shared tangent) through :meth:`pattern_solver`."""
        return not self.model.linear and not self.dense

    def per_member_tangents(self) -> bool:
        return not self.model.linear and self.dense and not self.shared

    def forcing_fraction(self) -> float:
        return self.theta

    def rebind(self, model) -> None:
        """Step on ``model`` (:meth:`femld.model.Model.at_strain` of the model this step was
        built for): the nonlinear path's force and tangent evaluators and its fast-DOF
        solver follow the prescribed DOFs; the drag, noise and reference Hessian of the
        drag-free block do not depend on them."""
        if not self.nonlinear:
            raise ModelError(
                "a time-dependent strain needs an extensible model (material.EA): the linear "
                "path's step matrices hold the prescribed displacement"
            )
        self.model = model
        self._fe.rebind(model)
        self._ta.rebind(model)
        if self._fast_newton is not None:
            self._fast_newton.rebind(model)

    def memory_advice(self) -> str:
        return "" if self.shared else "use integrator option tangent: shared"

    def __init__(
        self,
        model,
        dt: float,
        theta: float = 0.5,
        stationary: str = "plain",
        tangent: str = "per-member",
        tangent_every: int = 10,
        solve: str = "linear",
    ):
        super().__init__(
            model,
            dt,
            theta=theta,
            stationary=stationary,
            tangent=tangent,
            tangent_every=tangent_every,
            solve=solve,
        )
        if solve not in ("linear", "newton"):
            raise ModelError(
                f"integrator.solve = {solve!r}; use 'linear' (one linearised solve per step) or "
                "'newton' (backward Euler solved to convergence, theta: 1)"
            )
        self.newton = solve == "newton" and not model.linear
        #: Newton iterations (largest over the members) summed over the steps taken, and steps
        self.newton_iterations = 0
        self.newton_steps = 0
        if solve == "newton" and (float(theta) != 1.0 or tangent != "per-member"):
            raise ModelError(
                f"integrator.solve: newton solves backward Euler exactly (a minimisation, stable "
                f"at any dt); it needs theta: 1 and tangent: per-member (got theta = {theta}, "
                f"tangent = {tangent!r})"
            )
        if tangent not in ("per-member", "shared"):
            raise ModelError(
                f"integrator.tangent = {tangent!r}; use 'per-member' (exact linearisation of "
                "every member at every step) or 'shared' (one factorisation for the ensemble, "
                "refreshed every tangent_every steps)"
            )
        if not (isinstance(tangent_every, int) and tangent_every >= 1):
            raise ModelError(
                f"integrator.tangent_every = {tangent_every!r}; give a whole number of steps >= 1"
            )
        self.shared = tangent == "shared"
        self.tangent_every = int(tangent_every)
        self._shared_lu = None
        self._shared_step = -1
        self._shared_q = None
        if not 0.5 <= float(theta) <= 1.0:
            raise ModelError(
                f"integrator.theta = {theta}; the implicit theta-method needs 0.5 <= theta <= 1 "
                "(0.5: trapezoidal, exact stationary variance; 1: backward Euler)"
            )
        if stationary not in ("plain", "exact"):
            raise ModelError(f"integrator.stationary = {stationary!r}; use 'plain' or 'exact'")
        self.theta = float(theta)
        self.stationary = stationary
        self.noisy = model.bath is not None
        self.loaded = model.has_loads
        if stationary == "exact" and self.noisy and model.bath.noise != "consistent":
            raise ModelError(
                "integrator.stationary: exact needs model.bath.noise: consistent (the element "
                "noise of Eq. 8 is not fluctuation-dissipation consistent to begin with)"
            )
        self._S = self._noise_matrix() if self.noisy else None
        self.nonlinear = not model.linear
        if self.nonlinear:
            self._setup_nonlinear()
        else:
            self._setup_linear()

    # -- set-up ------------------------------------------------------------------------------------
    def _noise_matrix(self) -> sp.csr_matrix:
        S = noise_generator(self.model)
        extra = (self.theta - 0.5) * self.dt
        if self.stationary == "exact" and extra > 0:
            el = self.model.elements
            Ke = el.bending_stiffness() + el.axial_stiffness()
            SK = element_factor_generator(self.model, Ke, 2.0 * self.model.bath.kT * extra)
            S = sp.hstack([S, SK]).tocsr()
        return S

    def _setup_linear(self) -> None:
        model, dt, th = self.model, self.dt, self.theta
        n = model.n_red
        A = (model.C + th * dt * model.K).tocsc()
        self.dense = n <= self.DENSE_MAX
        if self.dense:
            Ai = sla.lu_solve(sla.lu_factor(A.toarray()), np.eye(n))
            self._MT = (np.eye(n) - dt * Ai @ model.K.toarray()).T.copy()
            self._b = dt * Ai @ model.f if self.loaded else None
            if self.noisy:
                D = np.sqrt(dt) * Ai @ self._S.toarray()
                if D.shape[1] > n:  # compress: n normals per step instead of m > n
                    cov = D @ D.T
                    D = np.linalg.cholesky(0.5 * (cov + cov.T))
                self._DT = D.T.copy()
        else:
            self._lu = sparse_lu(A)
            self._K = model.K.tocsr()
        self.n_random = (
            0 if not self.noisy else (self._DT.shape[0] if self.dense else self._S.shape[1])
        )

    def _setup_nonlinear(self) -> None:
        from ..assembly import ForceEvaluator, TangentAssembler

        model, th, dt = self.model, self.theta, self.dt
        n = model.n_red
        self._fe = ForceEvaluator(model)
        self._ta = TangentAssembler(model)
        fast = model.fast_axial
        if len(fast) == 0 and len(model.axial_dofs) and not model.brownian:
            # finite axial drag whose relaxation time xi_ax dx^2 / (4 EA) is below 1e-3 dt:
            # the axial motion is instantaneous on the scale of the step, so it is solved as
            # equilibrium (the fast-axial limit), exactly as for xi_axial = 0.  Not with
            # Brownian rigid modes: sliding along itself costs a free filament no energy, so
            # its axial drag sets a slow mode (and the affine stretch of a suspension)
            el = model.elements
            tau_ax = (model.bath.xi_axial if model.bath else 0.0) * np.min(
                el.length**2 / (4.0 * el.EA)
            )
            if tau_ax < 1e-3 * dt:
                fast = model.axial_dofs
        self.algebraic_axial = fast
        # row weights: theta dt on rows with drag, 1 on drag-free axial rows (equilibrium).
        # Axial rows with drag use backward Euler (weight dt): the axial modes are the
        # stiffest of the model (rate ~ EA / (xi_axial dx^2)) and the trapezoidal rule would
        # leave them undamped (amplification -> -1), which the von Karman coupling turns into
        # an instability; their equilibrium mean is unaffected.
        w = np.full(n, th * dt)
        rhs_w = np.full(n, dt)
        w[model.axial_dofs] = dt
        w[fast] = 1.0
        rhs_w[fast] = 1.0
        self._w, self._rhs_w = w, rhs_w
        # U is quadratic in the drag-free axial DOFs with a constant Hessian, so after each
        # step one solve restores axial equilibrium exactly (the linearised step leaves an
        # O(|ds|^2) strain error that would otherwise bias the axial force by EA |ds|^2)
        # algebraic rows (no effect when xi_axial = 0): zeroed by a diagonal row mask, which
        # stays sparse (LIL row assignment costs minutes on 1e4-element networks)
        keep = np.ones(n)
        keep[fast] = 0.0
        C = sp.diags(keep) @ model.C
        self._C = C.toarray() if n <= self.DENSE_MAX else C.tocsc()
        self.dense = n <= self.DENSE_MAX
        self._fast = fast
        self._quadratic = bool(model.elements.quadratic_strain)
        self._Pfast = self._fast_lu = self._fast_newton = None
        if len(fast) and not self._quadratic:
            from ..assembly import FastEquilibrium

            # co-rotational frame: U is not quadratic in the fast DOFs and the reference
            # Hessian no longer fits once the filament has rotated; Newton with the current
            # fast-block tangent (and a line search) restores equilibrium.  A strain error of
            # 1e-9 leaves an axial force error of 1e-9 EA, far below the thermal force
            # fluctuations sqrt(kT EA / dx), and saves a third of the step against 1e-12
            self._fast_newton = FastEquilibrium(model, fast, strain_tol=PROJECTION_STRAIN_TOL)
        if len(fast):
            K0 = self._ta.sparse(np.zeros((1, n)))[0].tocsc()[fast][:, fast]
            if self.dense:
                Pf = np.zeros((n, n))
                Pf[np.ix_(fast, fast)] = np.linalg.inv(K0.toarray())
                self._Pfast = Pf
            else:
                self._fast_lu = sparse_lu(K0)
        if self.stationary == "exact" and th > 0.5:
            raise ModelError(
                "integrator.stationary: exact is defined for linear models (no material.EA); "
                "on the nonlinear model use theta: 0.5 or stationary: plain"
            )
        if self.noisy:
            S = sp.diags(keep) @ sp.csr_matrix(self._S)  # no random load on equilibrium rows
            S = S.toarray() if self.dense else S.tocsr()
            self._Sd = np.sqrt(dt) * S
            self.n_random = self._S.shape[1]
        else:
            self.n_random = 0

    def step_matrices(self) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
        """``(M, b, D)`` of the linear chain ``q' = M q + b + D z`` (dense linear models)."""
        if self.nonlinear or not self.dense:
            raise ValueError("step matrices exist for dense linear models only")
        D = self._DT.T if self.noisy else None
        return self._MT.T, self._b, D

    def stability_limit(self) -> None:
        return None

    @classmethod
    def recommended_dt(cls, model, accuracy=0.01, theta=None, scales=None):
        """Linear models: ``theta = 1/2`` keeps the variance exact and errs on the slowest
        decay rate by ``(lambda dt)^2 / 12``, so ``dt = sqrt(12 acc) / lambda_1``; ``theta >
        1/2`` biases the variance by ``(theta - 1/2) lambda dt``.  Nonlinear models: the
        stretching coupling sets the bias, so the explicit rule."""
        from ..timestep import explicit_rule, time_scales

        ts = scales or time_scales(model)
        theta = 0.5 if theta is None else float(theta)
        if not model.linear:
            dt, _ = explicit_rule(ts, accuracy)
            return dt, "explicit rule (nonlinear bias set by the stretching coupling)"
        l1 = ts.lambda_min
        if theta == 0.5:
            return float(np.sqrt(12 * accuracy) / l1), "slowest-mode decay rate (theta = 1/2)"
        return min(accuracy / ((theta - 0.5) * l1), 2 * accuracy / l1), "theta bias"

    @classmethod
    def dt_variants(cls, model):
        return [(f"{cls.name} theta={th:g}", {"theta": th}) for th in (0.5, 1.0)]

    # -- stepping ----------------------------------------------------------------------------------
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
        # sparse path: the factorisation of C + theta dt K is reused at every step
        B, m = q.shape[0], self.n_random
        f = self.model.f if self.loaded else None
        sq = np.sqrt(self.dt)
        for _ in range(n):
            rhs = -(self._K @ q.T)
            if f is not None:
                rhs += f[:, None]
            rhs *= self.dt
            if self.noisy:
                rhs += sq * (self._S @ rng.standard_normal((B, m)).T)
            q = q + self._lu.solve(rhs).T
        return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng)

    #: :attr:`State.extra` key of the state the shared tangent is linearised about
    SHARED_KEY = "implicit_shared_tangent_q"

    def _shared_factor_for(self, q: np.ndarray, step: int, extra: dict) -> None:
        """Make the cached shared factorisation the one this step uses.

        The tangent is refreshed at absolute steps that are multiples of ``tangent_every``
        (about the ensemble mean there) and in between it is the one about
        ``extra[SHARED_KEY]``, the mean state of the latest refresh: the factorisation is a
        function of the state, so a run split at any step, or resumed from a checkpoint,
        takes the same steps as the uninterrupted run.  A state without that entry (a run
        started off a refresh step) refreshes at once."""
        qm = extra.get(self.SHARED_KEY)
        if step % self.tangent_every == 0 or qm is None:
            qm = q.mean(axis=0, keepdims=True)
            extra[self.SHARED_KEY] = qm
        elif self._shared_lu is not None and self._shared_q is qm:
            return
        elif self._shared_lu is not None and np.array_equal(self._shared_q, qm):
            self._shared_q = qm
            return
        self._factor_shared(qm, step)
        self._shared_q = qm

    def _factor_shared(self, qm: np.ndarray, step: int) -> None:
        """Factorise ``C + w K_t(qm)`` once for the whole ensemble."""
        w = self._w
        if self.dense:
            A = self._C + w[:, None] * self._ta.dense(qm)[0]
            self._shared_lu = ("dense", sla.lu_factor(A))
        else:
            A = self._ta.shifted_sparse(qm, self._C, w)[0]
            self._shared_lu = ("sparse", self.pattern_solver().factor(A, row_scale=w))
        self._shared_step = step

    def _solve_shared(self, rhs: np.ndarray) -> np.ndarray:
        kind, lu = self._shared_lu
        if kind == "dense":
            return sla.lu_solve(lu, rhs.T).T
        return lu.solve(np.ascontiguousarray(rhs.T)).T

    @property
    def _has_fast_projection(self) -> bool:
        """Whether drag-free DOFs are re-equilibrated after a step (:meth:`_project_fast`)."""
        return self._Pfast is not None or self._fast_lu is not None

    def _project_fast(self, q: np.ndarray) -> np.ndarray:
        """Restore equilibrium of the drag-free DOFs (exact in one solve for quadratic U)."""
        if self._fast_newton is not None:
            return self._fast_newton.solve(q)[0]
        r = self._fe.residual(q)
        if self._Pfast is not None:
            return q + r @ self._Pfast
        q[:, self._fast] += self._fast_lu.solve(np.ascontiguousarray(r[:, self._fast].T)).T
        return q

    def _advance_nonlinear(self, state: State, n: int) -> State:
        # a diverging step overflows on its way to inf/NaN; the caller names the step (the
        # simulation checks the state), so numpy's warnings are silenced here
        with np.errstate(all="ignore"):
            return self._advance_nonlinear_steps(state, n)

    def _advance_nonlinear_steps(self, state: State, n: int) -> State:
        q, rng = state.q, state.rng
        extra = dict(state.extra)
        B = q.shape[0]
        w, rw = self._w, self._rhs_w
        for k in range(n):
            step = state.step + k
            r0 = self._fe.residual(q)
            rhs = r0 * rw
            if not np.isfinite(rhs).all():
                # the force overflowed at a finite but runaway state: the step would give NaN
                # there, and the solves below refuse non-finite input; stop at that step
                q = np.where(np.isfinite(rhs), q + 0.0 * rhs, np.nan)
                return State(q=q, t=(step + 1) * self.dt, step=step + 1, rng=rng, extra=extra)
            if self.noisy:
                z = rng.standard_normal((B, self.n_random))
                rhs += z @ self._Sd.T if self.dense else (self._Sd @ z.T).T
            if self.newton:
                q = self._newton(q, r0, rhs, step)
                if not np.isfinite(q).all():
                    return State(q=q, t=(step + 1) * self.dt, step=step + 1, rng=rng, extra=extra)
                continue
            if self.shared:
                self._shared_factor_for(q, step, extra)
                dq = self._solve_shared(rhs)
            elif self.dense:
                A = self._C + w[:, None] * self._ta.dense(q)
                dq = np.linalg.solve(A, rhs[..., None])[..., 0]
            else:
                ps = self.pattern_solver()
                dq = np.stack(
                    [
                        ps.factor(A, row_scale=w).solve(rhs[b])
                        for b, A in enumerate(self._ta.shifted_sparse(q, self._C, w))
                    ]
                )
            q = q + dq
            if self._has_fast_projection:
                q = self._project_fast(q)
            if not np.isfinite(q).all():
                # stop at the step that diverged: the next factorisation would refuse the
                # non-finite tangent, and the caller reports this state
                return State(q=q, t=(step + 1) * self.dt, step=step + 1, rng=rng, extra=extra)
        return State(q=q, t=(state.step + n) * self.dt, step=state.step + n, rng=rng, extra=extra)

    # -- backward Euler solved by Newton (solve: newton) ------------------------------------------
    #: relative tolerance on the backward-Euler residual, against the step's own forces
    NEWTON_TOL = 1e-9
    NEWTON_MAX_ITER = 40
    #: scaled residual below which a full Newton step is taken without the energy test
    NEWTON_NEAR = 1e-3

    def _apply_C(self, d: np.ndarray) -> np.ndarray:
        return d @ self._C.T if self.dense else (self._C @ d.T).T

    def _merit(self, q: np.ndarray, q0: np.ndarray, b: np.ndarray) -> np.ndarray:
        r"""Step potential ``Phi(q) = E(q) + (q - q0)^T C (q - q0) / (2 dt) - (q - q0)^T b /
        dt`` (``E`` elastic energy minus load work, ``b`` the random load of the step); its
        stationarity is the backward-Euler equation."""
        from ..assembly import total_energy

        d = q - q0
        return (
            total_energy(self.model, q)
            + np.einsum("bi,bi->b", d, 0.5 * self._apply_C(d) - b) / self.dt
        )

    def _newton_directions(self, q, G, todo, shift):
        """``-J^-1 G`` for the members ``todo``, ``J = C + W (K_t + shift I)``."""
        w = self._w
        if self.dense:
            K = self._ta.dense(q[todo])
            if np.any(shift[todo] > 0):
                K = K + shift[todo][:, None, None] * np.eye(K.shape[-1])
            A = self._C + w[:, None] * K
            return -np.linalg.solve(A, G[todo][..., None])[..., 0]
        ps = self.pattern_solver()
        mats = self._ta.shifted_sparse(q[todo], self._C, w, shift[todo])
        return np.stack(
            [-ps.factor(A, row_scale=w).solve(G[b]) for b, A in zip(todo, mats, strict=True)]
        )

    def _newton(self, q0: np.ndarray, r: np.ndarray, rhs: np.ndarray, step: int) -> np.ndarray:
        r"""One backward-Euler step ``C (q - q0) = W r(q) + b`` solved to convergence.

        ``r = r(q0)``; ``rhs = W r(q0) + b`` is the linearised step's right-hand side (``W = dt``
        on rows with drag, 1 on drag-free rows, where the equation is ``r(q) = 0``). The solution
        minimises the step potential :meth:`_merit`, so Newton (exact tangent) runs with a line
        search on it; a direction that does not descend (the tangent indefinite there) is replaced
        by that of ``K_t + mu I``. Converged when every entry of the potential's gradient ``G / W``
        (``G = C (q - q0) - W r(q) - b``, a force) is below the larger of ``PROJECTION_STRAIN_TOL
        max(EA)`` (the axial force of that strain error) and :data:`NEWTON_TOL` times the step's
        own forces ``max(|r(q0)|, |b / W|)``.
        """
        w = self._w
        b = rhs - w * r  # the random load (zero on drag-free rows)
        B = q0.shape[0]
        # force tolerance on the gradient G / W of the step potential: the axial force that a
        # strain error PROJECTION_STRAIN_TOL makes, or NEWTON_TOL of the step's own forces
        EA = self.model.elements.EA
        f0 = np.maximum(np.abs(r).max(axis=1), np.abs(b / w).max(axis=1))
        ftol = np.maximum(
            PROJECTION_STRAIN_TOL * (float(np.max(EA)) if EA is not None else 0.0),
            self.NEWTON_TOL * f0,
        )
        ftol = np.maximum(ftol, np.finfo(float).tiny)
        q = q0.copy()
        phi = None
        shift = np.zeros(B)
        kmax = None
        for it in range(self.NEWTON_MAX_ITER + 1):
            G = self._apply_C(q - q0) - w * r - b
            err = np.abs(G / w).max(axis=1) / ftol
            todo = np.flatnonzero(~(err <= 1.0))
            if todo.size == 0 or not np.isfinite(q).all():
                self.newton_iterations += it
                self.newton_steps += 1
                return q
            if it == self.NEWTON_MAX_ITER:
                raise ConvergenceError(
                    f"implicit (solve: newton), step {step + 1}: backward Euler did not converge "
                    f"in {self.NEWTON_MAX_ITER} Newton iterations (largest force residual "
                    f"{(err * ftol)[todo].max():.3g}, tolerance {ftol[todo].max():.3g}); lower "
                    "integrator.dt"
                )
            d = self._newton_directions(q, G, todo, shift)
            grad = G[todo] / w  # gradient of the step potential
            slope = np.einsum("bi,bi->b", grad, d)
            for _ in range(12):  # an indefinite tangent: shift it until d descends
                bad = ~(slope < 0)
                if not bad.any():
                    break
                if kmax is None:
                    K0 = self._ta.sparse(q[:1])[0] if not self.dense else self._ta.dense(q[:1])[0]
                    kmax = float(np.abs(K0.diagonal()).max())
                ib = todo[bad]
                shift[ib] = np.where(shift[ib] > 0, 10.0 * shift[ib], 1e-3 * kmax)
                d[bad] = self._newton_directions(q, G, ib, shift)
                slope[bad] = np.einsum("bi,bi->b", grad[bad], d[bad])
            alpha = np.ones(len(todo))
            near = err[todo] * ftol[todo] <= self.NEWTON_NEAR * f0[todo]
            grad_norm = np.linalg.norm(grad, axis=1)
            for _ in range(40):
                qt = q.copy()
                qt[todo] += alpha[:, None] * d
                if self._has_fast_projection:
                    # the drag-free DOFs back to equilibrium with the others frozen: the
                    # linearised update leaves them an O(|d|^2) axial strain (the chords turn),
                    # which full Newton would take several iterations to remove; this lowers
                    # the step potential (it minimises U over those DOFs) and is cheap
                    try:
                        qt = self._project_fast(qt)
                    except ConvergenceError:
                        alpha *= 0.5
                        continue
                rt = self._fe.residual(qt)  # the whole batch (rounding independent of todo)
                Gt = self._apply_C(qt[todo] - q0[todo]) - w * rt[todo] - b[todo]
                trial_norm = np.linalg.norm(Gt / w, axis=1)
                ok = near & (trial_norm < 0.5 * grad_norm)
                if not ok.all():
                    if phi is None:
                        phi = self._merit(q, q0, b)
                    phit = self._merit(qt, q0, b)[todo]
                    flat = np.abs(phit - phi[todo]) <= 1e-12 * np.abs(phi[todo])
                    ok |= (phit <= phi[todo] + 1e-4 * alpha * slope) | (
                        flat & (trial_norm < grad_norm)
                    )
                if ok.all() or alpha.min() < 2.0**-30:
                    break
                alpha[~ok] *= 0.5
            q, r = qt, rt
            phi = None
            shift[todo] = 0.0
        raise AssertionError("unreachable")
