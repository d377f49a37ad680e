r"""``metropolis``: Metropolis-adjusted linearly implicit step, exact equilibrium at any ``dt``.

Target: the Boltzmann distribution of the discrete model on its slow DOFs ``s``,

.. math:: \pi(s) \propto \exp(-U_\mathrm{eff}(s)/kT), \qquad
          U_\mathrm{eff}(s) = \min_a \big[U(s, a) - f\cdot x\big],

with ``a`` the drag-free DOFs (axial DOFs with ``xi_axial = 0``, frictionless twist) held at
equilibrium: the fast-axial limit that ``euler-maruyama`` and ``implicit`` simulate, in the
fixed and the co-rotational frame alike.  With ``xi_axial > 0`` every DOF is slow and the target
is ``exp(-U/kT)``; on the linear path it is ``N(K^-1 f, kT K^-1)``.

Proposal (one linearised implicit step of the overdamped dynamics ``C s' = -grad U_eff + F``):

.. math:: A(s)\,\Delta = -\Delta t\, g(s) + \sqrt{\Delta t}\,\xi, \qquad
          A = C_{ss} + \theta\,\Delta t\,H(s), \quad
          \xi \sim N\big(0,\ 2kT\,N(s)\big), \quad N = C_{ss} + (\theta - \tfrac12)\Delta t\,H(s),

with ``g = grad U_eff`` (the slow residual with the fast DOFs at equilibrium, negated) and
``H`` its Hessian, the Schur complement ``K_ss - K_sf K_ff^-1 K_fs`` of the tangent.  The
proposal is Gaussian, ``s' ~ N(s + mu, Sigma)`` with ``Sigma = 2 kT dt A^-1 N A^-T``, and is
accepted with the Metropolis-Hastings probability

.. math:: \alpha = \min\Big(1,\ \frac{\pi(s')\,q(s \mid s')}{\pi(s)\,q(s' \mid s)}\Big), \quad
          \log q(s' \mid s) = -\frac{w^T N(s)^{-1} w}{4 kT \Delta t} + \log|\det A(s)|
          - \tfrac12 \log\det N(s),

``w = A(s)(s' - s) + dt g(s)``, evaluated with the tangent at both ends of the move.  A rejected
move keeps the state; time advances either way.  So the chain is exactly stationary with respect
to ``pi`` for any ``dt`` (up to round-off): no time-step bias on any observable.

On a linear model (``H = K``) the proposal is ``s' = M s + b + D z`` with ``M = f(C^-1 K)``
rational and exactly reversible with respect to ``N(K^-1 f, kT K^-1)``: every move is accepted
(``alpha = 1`` to round-off) and the chain is the ``implicit`` chain with ``stationary: exact``.
``theta = 1/2`` damps the stiffest modes least (amplification ``-> -1`` for
``lambda dt >> 1``) but needs no state-dependent noise; ``theta = 1`` decorrelates them in one
step (amplification ``1/(1 + lambda dt)``) at the price of a Cholesky factor of ``N(s)`` per
proposal, and needs ``N(s)`` positive definite (a move to a state where it is not is rejected).

Projected proposal (``proposal: auto`` where the model has thin stretching shells, or
``projected``).  A stiff filament (``EA L / kT`` of 1e7 to 1e9) holds its length to within
``sigma_j = (kT / k_j)^{1/2}`` of the shells ``c_j(s) = const`` of :mod:`femld.stiff`, which the
linearised step leaves by its curvature, ``O(|Delta|^2)``.  The step ``d`` is drawn as above,
with the operator ``H`` the Schur complement of the tangent without the shells' elements' axial
geometric stiffness (their Gauss-Newton tangent, which does not follow the thermal tension), and
put back onto the shells along ``W = A^-1 G_s^T`` (``G_s`` the shells' total gradients on the
slow DOFs):

.. math:: s' = s + d + W\lambda, \qquad c(s') = c(s) + G_s(s)\, d ,

solved for ``lambda`` by Newton's method (:meth:`Metropolis._project`).  The map ``d -> s'`` has
the explicit inverse ``d = Delta - W lambda``, ``lambda = (G_s W)^{-1}(c(s) + G_s Delta -
c(s'))``, and the Jacobian determinant ``det(G_s(s') W) / det(G_s W)``, so

.. math:: \log q(s' \mid s) = \log q_\text{lin}(d \mid s)
          + \log|\det G_s(s') W| - \log|\det G_s(s) W| ,

exactly (:meth:`Metropolis._log_q`).  The shells' equations can have several roots, so a move is
accepted only if the projection of the reverse step from ``s'`` lands on ``s`` (Zappa,
Holmes-Cerfon & Goodman 2018); a projection that fails, or does not return, is a rejection and
is counted (``summary["projection_failed"]``, ``["projection_irreversible"]``).  The kernel is a
fixed function of the state, which is all detailed balance asks: a state whose shells'
gradients are degenerate (the straight reference) or whose anchored shells store less than
:data:`SHELL_REACH_MIN` widths of length (a taut filament) proposes the linearised step with the
full tangent instead.  ``auto`` projects where a pilot of :data:`SHELL_PILOT_DRAWS` noise draws at
the reference state finds the linearised step leaving the shells by ``(sum_j rho_j^2)^{1/2} >=``
:data:`SHELL_RATIO_MIN` widths; elsewhere (every softer model) it is the linear proposal,
unchanged.  Cost: the projection (a few force and strain evaluations per member, twice with the
reverse check) and one more Schur complement: 2.9x the linearised step on the 1.2 um paper
network at gamma = 1e-3 (17.9 against 6.1 ms per member-step, ``benchmarks/accuracy_vs_cost.py``
part D), far more at large strain, where the drag-free DOFs' equilibration inside the
projection dominates.

Implicit proposal (``proposal: implicit``, or ``auto`` where its pilot accepts several times
more than the projected one).  The theta step itself, solved to convergence by Newton's
method instead of linearised:

.. math:: w(s') \equiv C_{ss}(s' - s) + \Delta t\,\big(\theta\, g(s') + (1 - \theta)\, g(s)\big)
          = \sqrt{\Delta t}\,\xi, \qquad \xi \sim N\big(0,\ 2kT\,N(s)\big),

from the linearised step (its first iterate), with the Jacobian ``A(s') = C_ss + theta dt
H(s')`` (:meth:`Metropolis._implicit_solve`).  The noise is explicit in the end point, so

.. math:: \log q(s' \mid s) = -\frac{w^T N(s)^{-1} w}{4 kT \Delta t} - \tfrac12 \log\det N(s)
          + \log|\det A(s')| ,

the Gaussian at the start and the Jacobian at the end (:meth:`Metropolis._log_q_implicit`).
The step's equations can have several roots (a buckled filament, a large ``dt``), so a move is
accepted only if the same solver, from ``s'`` with the reverse noise ``w`` of ``s' -> s``,
returns to ``s`` (Zappa, Holmes-Cerfon & Goodman 2018); a solve that does not converge is a
rejection, counted in ``summary["newton_failed"]`` (``["newton_irreversible"]`` for the
check).  The stiff stretching direction is solved at the end point, where the linearised step
takes it from the start: a taut filament (every shell anchored, a stored length of a few widths,
where the projection has no root to put a step onto) accepts 0.52-0.88 of these moves against
0.26-0.65 projected (EA L/kT = 1e7 to 1e9, 2D and 3D, dt = 0.01 and 0.1 tau_1, from the taut
start of :mod:`femld.start`).  Its theta is the scene's (default 1, as for the linear
proposal).  At theta = 1/2 it accepts more (0.83-0.88) but maps a stiff mode close to its
mirror image, which leaves even observables (the tension, the energy) where they were: on the
taut 1e9 filaments 8 chains of 200 steps gave an ESS of 11 and R-hat 2 at theta = 1/2, 79-101
and 1.06-1.09 at theta = 1 (``benchmarks/bench_proposals.py``).  On a linear model it is the
linear proposal (one Newton iteration).  Cost: a Newton iteration is one point (fast
equilibrium, tangent, factor), 3-4 per solve, and the reverse solve for the moves that would be
accepted: 2.5-4x the projected step on the stiff filament, 2.8x the linear one on the paper
network.  ``auto`` runs a pilot (:data:`PROPOSAL_PILOT_MEMBERS` members,
:data:`PROPOSAL_PILOT_STEPS` steps of each proposal from the same burnt-in states, its own
seeded stream) on models whose shells can be taut (anchored), before any sampling, and takes
the implicit proposal where it accepts more than :data:`IMPLICIT_COST_RATIO` times the
projected one's (its cost per step), the projected one elsewhere (``summary["proposal_pilot"]``):
per second, with the taut start, the linearised step of the projected proposal gave as many
effective samples of a taut filament's force as the implicit one.

Dynamics: the accepted chain is a discretisation of the overdamped Langevin dynamics whose
time-step error is that of the proposal (weak order 1, order 2 for linear models at
``theta = 1/2``), so time correlations are approximate while every static average is exact.
The acceptance rate falls as ``dt`` grows past the scale where the tangent changes over one
step; ``femld validate`` and ``--dt auto`` pick ``dt`` for an acceptance near
:data:`TARGET_ACCEPTANCE` from a short pilot (:func:`pilot_dt`), before any sampling starts.

Cost per step: one fast-DOF equilibrium, one residual, one energy and one tangent at the
proposal, one factorisation of ``A`` there (dense LU batched over members up to
:attr:`Metropolis.DENSE_MAX` slow DOFs, sparse LU of the bordered system above it), and the
quantities of the current state are kept from the step that accepted it (across ``advance``
calls too, for the state the previous call returned).  Linear models
factorise ``A`` once.  The proposal noise is the consistent noise ``2 kT C`` whatever
``bath.noise`` says: the target does not depend on the noise model.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import scipy.linalg as sla
import scipy.sparse as sp

from .. import registry
from ..errors import ModelError
from ..linalg import sparse_lu
from ..noise import noise_generator
from .base import Integrator, State

__all__ = ["Metropolis", "pilot_dt", "pilot_acceptance", "TARGET_ACCEPTANCE"]

#: the proposal pilots' acceptances per model and ``(dt, theta)`` (:meth:`_choose_proposal`)
_PILOTS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()

#: acceptance rate that :func:`pilot_dt` aims for
TARGET_ACCEPTANCE = 0.6
#: ``proposal: auto`` projects where the shell pilot's ``(sum rho_j^2)^(1/2)`` reaches this:
#: the variance of the linear proposal's log acceptance ratio that the shells alone cause
SHELL_RATIO_MIN = 1.0
#: noise draws of the shell pilot (deterministic: its own seeded stream)
SHELL_PILOT_DRAWS = 16
SHELL_PILOT_SEED = 20_261_222
#: the projection solves the shells to this fraction of their thermal widths
PROJECTION_TOL = 1e-9
PROJECTION_MAX_ITER = 20
#: ``auto`` takes the implicit proposal where its pilot acceptance exceeds the projected one's
#: this many times: its cost per member-step on the stiff filament (2.8x in 2D, 3.4x in 3D,
#: ``benchmarks/bench_proposals.py``), so that the choice is the one with more accepted moves
#: per second
IMPLICIT_COST_RATIO = 3.0
#: members and steps of the pilot that chooses between the projected and the implicit proposal
PROPOSAL_PILOT_MEMBERS = 8
PROPOSAL_PILOT_STEPS = 16
PROPOSAL_PILOT_SEED = 20_261_223
#: the implicit proposal's Newton solve stops where its residual is this many noise widths
IMPLICIT_TOL = 1e-9
IMPLICIT_MAX_ITER = 25
#: the reverse projection must return to the start within this fraction of the move
REVERSE_TOL = 1e-6
#: a shell anchored at both ends is projected while its stored length exceeds this many widths
SHELL_REACH_MIN = 5.0
#: smallest eigenvalue of the diagonally scaled ``Gs W`` for which a state is projected (below,
#: e.g. at the straight reference state, where the shells' gradients vanish, the proposal from
#: that state is the linear one)
PROJECTION_MIN_EIG = 1e-8


@dataclass
class _Point:
    """Everything the Metropolis ratio needs at one state of every member."""

    q: np.ndarray  # (B, n) reduced state, fast DOFs at equilibrium
    E: np.ndarray  # (B,) total energy U - f.x
    g: np.ndarray  # (B, n_s) gradient of U_eff on the slow DOFs
    logdetA: np.ndarray  # (B,) log|det A|
    logdetN: np.ndarray  # (B,) log det N (zeros when N is the constant C_ss)
    ok: np.ndarray  # (B,) bool: A invertible and N positive definite
    fac: object  # factor of A (per member)
    A: object  # A itself, for the reverse density
    LN: np.ndarray | None  # (B, n_s, n_s) Cholesky factors of 2 kT N, when state dependent
    da: np.ndarray | None  # (B, n_s, n_f) linearised fast response -K_ff^-1 K_fs (warm start)
    # the projected proposal (stiff shells, see the module docstring); None on the linear one
    c: np.ndarray | None = None  # (B, m) stretching coordinates
    Gs: np.ndarray | None = None  # (B, m, n_s) their total gradients on the slow DOFs
    W: np.ndarray | None = None  # (B, n_s, m) projection directions A^-1 Gs^T
    GWinv: np.ndarray | None = None  # (B, m, m) (Gs W)^-1
    logdetGW: np.ndarray | None = None  # (B,) log det(Gs W)
    proj: np.ndarray | None = None  # (B,) bool: the projection is defined at this state
    theta: np.ndarray | None = None  # (B,) the theta of A and N here (1/2 where N is not PD)

    def take(self, other: _Point, acc: np.ndarray) -> _Point:
        """This point with the members ``acc`` replaced by those of ``other``."""

        def mix(a, b):
            if a is None:
                return None
            if isinstance(a, list):
                return [bb if m else aa for aa, bb, m in zip(a, b, acc, strict=True)]
            out = a.copy()
            out[acc] = b[acc]
            return out

        return _Point(
            q=mix(self.q, other.q),
            E=mix(self.E, other.E),
            g=mix(self.g, other.g),
            logdetA=mix(self.logdetA, other.logdetA),
            logdetN=mix(self.logdetN, other.logdetN),
            ok=mix(self.ok, other.ok),
            fac=self.fac if self.fac is other.fac else mix(self.fac, other.fac),
            A=self.A if self.A is other.A else mix(self.A, other.A),
            LN=mix(self.LN, other.LN),
            da=mix(self.da, other.da),
            c=mix(self.c, other.c),
            Gs=mix(self.Gs, other.Gs),
            W=mix(self.W, other.W),
            GWinv=mix(self.GWinv, other.GWinv),
            logdetGW=mix(self.logdetGW, other.logdetGW),
            proj=mix(self.proj, other.proj),
            theta=mix(self.theta, other.theta),
        )


@registry.integrators.register("metropolis")
class Metropolis(Integrator):
    """Metropolis-adjusted linearly implicit step (see module docstring).

    Parameters
    ----------
    model : Model
        Compiled model; needs a bath.
    dt : float
        Proposal time step [time].
    theta : float, optional
        Implicitness of the proposal, ``1/2 <= theta <= 1``.  Default ``1`` (its stiff modes
        decorrelate in one step, which measured better per second of run time on networks and
        the double-well test) up to :attr:`DENSE_MAX` slow DOFs, ``1/2`` above (the sparse
        path has no state-dependent noise factor).
    """

    name: ClassVar[str] = "metropolis"
    option_names: ClassVar[tuple[str, ...]] = ("theta", "proposal")
    #: the chain samples the model's Boltzmann distribution exactly (zero-variance estimators
    #: and equilibrium claims rely on it)
    exact_equilibrium: ClassVar[bool] = True
    #: theta is chosen by the proposal's form (1 dense, 1/2 sparse) when the scene gives none
    default_theta: ClassVar[float | None] = None
    DENSE_MAX: ClassVar[int] = 400
    #: slow DOFs up to which ``A`` is factorised by one batched call for all members (small
    #: models, large ensembles); above, member by member (LU of ``A`` and its determinant at once)
    BATCH_MAX: ClassVar[int] = 64

    def per_member_tangents(self) -> bool:
        return not self.model.linear and self.dense

    def __init__(self, model, dt: float, theta: float | None = None, proposal: str = "auto"):
        if model.bath is None:
            raise ModelError(
                "integrator metropolis samples the Boltzmann distribution exp(-U/kT) and needs "
                "model.bath (a temperature); at zero temperature use integrator implicit "
                "(relaxation dynamics) or `femld solve` (static equilibrium)"
            )
        if proposal not in ("auto", "linear", "projected", "implicit"):
            raise ModelError(
                f"integrator.proposal = {proposal!r}; use 'auto' (projected or implicit, by a "
                "pilot, where the model has stiff stretching shells, linear otherwise), 'linear' "
                "(the linearised implicit step), 'projected' (the step put back onto the stiff "
                "shells) or 'implicit' (the nonlinear implicit step solved by Newton's method)"
            )
        super().__init__(model, dt, theta=theta, proposal=proposal)
        n = model.n_red
        self.nonlinear = not model.linear
        fast = model.fast_axial if self.nonlinear else np.zeros(0, np.int64)
        slow = np.setdiff1d(np.arange(n), fast)
        self.fast, self.slow = fast, slow
        ns = len(slow)
        self.dense = ns <= self.DENSE_MAX
        if theta is None:  # the better-mixing proposal wherever it can be formed
            theta = 1.0 if self.dense else 0.5
        if isinstance(theta, bool) or not (
            isinstance(theta, int | float) and 0.5 <= float(theta) <= 1.0
        ):
            raise ModelError(
                f"integrator.theta = {theta!r}; the metropolis proposal needs 0.5 <= theta <= 1 "
                "(0.5: trapezoidal, constant noise; 1: backward Euler, stiff modes decorrelate "
                "in one step)"
            )
        self.theta = float(theta)
        self.kT = float(model.bath.kT)
        self.noisy = True
        self.state_noise = self.theta > 0.5
        if self.state_noise and not self.dense:
            raise ModelError(
                f"integrator.theta = {theta} needs a state-dependent noise factor, which the "
                f"metropolis integrator forms densely (up to {self.DENSE_MAX} slow DOFs; this "
                f"model has {ns}); use theta: 0.5"
            )
        Css = model.C.tocsc()[slow][:, slow]
        if self.dense:
            self._Css = Css.toarray()
            self._Cinv = sla.cho_solve(sla.cho_factor(self._Css), np.eye(ns))
            self._SC = np.linalg.cholesky(2.0 * self.kT * self._Css)  # square noise factor
        else:
            self._Css = Css.tocsc()
            self._Cfac = sparse_lu(self._Css)
            self._SC = noise_generator(model, "consistent").tocsr()[slow]
        self._Cw = None  # C_ss embedded in the (n, n) pattern, built on first use
        self.n_random = self._SC.shape[1]
        from ..assembly import FastEquilibrium, ForceEvaluator, TangentAssembler

        self._fe = ForceEvaluator(model)
        self._ta = TangentAssembler(model)
        self._newton = None
        self._Kff_inv = self._Kff_lu = None
        self._constant = None  # the (A, fac, logdet) of a linear model, factorised once
        #: log Metropolis-Hastings ratio of each member's last move (diagnostics)
        self.last_log_alpha = None
        self._last = None  # the point of the state the last advance() returned
        if len(fast):
            if not model.elements.quadratic_strain:
                # co-rotational frame: U is not quadratic in the fast DOFs; Newton on them
                self._newton = FastEquilibrium(model, fast)
            else:
                # fixed frame: U is quadratic in the fast DOFs with a constant Hessian
                K0 = self._ta.sparse(np.zeros((1, n)))[0].tocsc()[fast][:, fast]
                if self.dense:
                    self._Kff_inv = np.linalg.inv(K0.toarray())
                else:
                    self._Kff_lu = sparse_lu(K0)
                EA = model.elements.EA
                self._tol = 1e-12 * (float(np.max(EA)) if EA is not None else 1.0)
        #: the proposal in use, ``"linear"`` or ``"projected"`` (module docstring)
        self.proposal = "linear"
        #: why a model with stretching runs the linear proposal (None where it does not)
        self.linear_reason = None
        #: ``(sum_j rho_j^2)^(1/2)`` of the shell pilot (:meth:`_setup_projection`), or None
        self.shell_ratio = None
        self._stretch = None
        if proposal == "projected" and not self.nonlinear:
            raise ModelError(
                "integrator.proposal = projected puts the proposal back onto the stretching "
                "shells of an extensible model, but this model is linear (no material.EA): its "
                "linear proposal is exact and accepts every move already; use proposal: auto or "
                "linear"
            )
        #: the acceptances of the proposal pilot that chose between the projected and the
        #: implicit proposal (``proposal: auto`` on stiff models), or None
        self.proposal_pilot = None
        if proposal == "implicit":
            if not self.nonlinear:
                raise ModelError(
                    "integrator.proposal = implicit solves the nonlinear implicit step to "
                    "convergence, but this model is linear (no material.EA): its linear proposal "
                    "is that step already and accepts every move; use proposal: auto or linear"
                )
            self.proposal = "implicit"
        elif self.nonlinear and proposal != "linear":
            self._setup_projection(proposal)
            if proposal == "auto" and self.proposal == "projected":
                self._choose_proposal()

    # -- description -------------------------------------------------------------------------------
    def stability_limit(self) -> None:
        return None

    def describe(self) -> list[str]:
        lines = super().describe()
        lines[-1] = (
            "stability limit: none; exact Boltzmann equilibrium at any dt (Metropolis-Hastings "
            f"on a theta = {self.theta:g} implicit proposal)"
        )
        if self.proposal == "projected":
            lines.append(
                f"proposal: projected onto {self._stretch.m} stretching shell(s) (shell ratio "
                f"{self.shell_ratio:.3g}: the linearised step would leave them by that many "
                "thermal widths)"
            )
        elif self.proposal == "implicit":
            why = ""
            if self.proposal_pilot is not None:
                a = self.proposal_pilot
                why = (
                    f" (pilot acceptance {a['implicit']:.2f} against {a['projected']:.2f} "
                    "projected)"
                )
            lines.append(
                f"proposal: implicit (the theta = {self.theta:g} step solved by Newton's method, "
                f"reverse-checked){why}"
            )
        elif self.linear_reason is not None:
            lines.append(f"proposal: linear ({self.linear_reason})")
        return lines

    @classmethod
    def recommended_dt(cls, model, accuracy: float = 0.01, theta: float | None = None, scales=None):
        """``dt`` for an acceptance near :data:`TARGET_ACCEPTANCE` (a short pilot)."""
        dt, acc = pilot_dt(model, theta=theta, scales=scales)
        return dt, f"pilot acceptance {acc:.2f} (target {TARGET_ACCEPTANCE:.2f}; exact at any dt)"

    @classmethod
    def dt_variants(cls, model):
        return [(cls.name, {})] if model.bath is not None else []

    # -- the projected proposal: set-up ------------------------------------------------------------
    def _setup_projection(self, proposal: str) -> None:
        """Build the stretching coordinates and decide the proposal (``auto``: projected where
        the shell pilot's ratio reaches :data:`SHELL_RATIO_MIN`)."""
        from ..stiff import stretch_coordinates

        model = self.model
        why = None
        sc = None
        if not self.dense:
            why = (
                f"the projected proposal is formed densely, up to {self.DENSE_MAX} slow DOFs "
                f"(this model has {len(self.slow)})"
            )
        elif not model.elements.stretch_coordinates:
            why = (
                f"element {model.spec.element!r} gives no stretching coordinates here (they "
                "need material.EA and element_options.membrane: averaged)"
            )
        else:
            sc = stretch_coordinates(model, self.slow, self.fast)
            if sc is None:
                why = "the model has no stretching coordinate on its slow DOFs"
        if why is not None:
            if proposal == "projected":
                raise ModelError(
                    f"integrator.proposal = projected: {why}; use proposal: linear or auto"
                )
            self.linear_reason = why
            return
        self._stretch = sc
        self._sigma = sc.sigma(self.kT)
        self._Kgeo_mask = sc.element_mask.astype(float)[None, :, None, None]

        self.shell_ratio = self._shell_pilot()
        if proposal == "auto" and self.shell_ratio < SHELL_RATIO_MIN:
            self._stretch = None
            self.linear_reason = (
                f"its stretching shells are thick against what one proposal leaves them by "
                f"(shell ratio {self.shell_ratio:.2g} < {SHELL_RATIO_MIN:g})"
            )
            return
        self.proposal = "projected"

    def _choose_proposal(self) -> None:
        """``proposal: auto`` on a model with thin shells: the projected proposal or the
        implicit one (both at the scene's theta, default 1), whichever accepts more in a
        short pilot from an equilibrium start (its own seeded stream), counted per unit of cost:
        the implicit one only where it accepts :data:`IMPLICIT_COST_RATIO` times more.  The
        projected one wins where the shells are thin against their stored length (a buckled
        stiff filament), and on taut filaments started at their tension, whose linearised
        step accepts a third to two thirds of the implicit one's at a third of its cost.  The
        choice is made once, before any sampling, so the chain is exact either way (and kept
        per model, ``dt`` and ``theta``: a rebuilt integrator, a resumed run, does not pilot
        again)."""
        if not np.any(self._stretch.anchored):
            return  # no shell can be taut: the projection reaches every state
        key = (self.dt, self.theta)  # theta: the scene's, or the default (1 on this dense path)
        memo = _PILOTS.setdefault(self.model, {})
        if key not in memo:  # a deterministic function of (model, dt, theta): run once
            memo[key] = self._run_proposal_pilot()
        acc = dict(memo[key])
        self.proposal_pilot = acc
        # per second, not per step: an implicit step costs about IMPLICIT_COST_RATIO projected
        # ones, and the effective samples follow the acceptance (benchmarks/bench_proposals.py)
        if acc["implicit"] > IMPLICIT_COST_RATIO * acc["projected"]:
            self.proposal = "implicit"
            self._stretch = None

    def _run_proposal_pilot(self) -> dict:
        """The acceptances of the two proposals in the pilot of :meth:`_choose_proposal`, both
        at this integrator's theta."""
        from ..start import equilibrium_start

        n, m = PROPOSAL_PILOT_STEPS, PROPOSAL_PILOT_MEMBERS
        seq = np.random.SeedSequence(PROPOSAL_PILOT_SEED)
        rng = np.random.Generator(np.random.PCG64(seq))
        # the equilibrium start of a taut filament is not its equilibrium (its stored length
        # is a few widths, not the Laplace draw's): a burn-in first, with the implicit proposal,
        # then both proposals from the same states with the same stream
        q = equilibrium_start(self.model, m, rng)
        burn = Metropolis(self.model, self.dt, theta=self.theta, proposal="implicit")
        with np.errstate(all="ignore"):
            q = burn.advance(State(q=q, t=0.0, step=0, rng=rng), n).q
            acc = {}
            child = seq.spawn(1)[0]
            for prop in ("projected", "implicit"):
                integ = Metropolis(self.model, self.dt, theta=self.theta, proposal=prop)
                r = np.random.Generator(np.random.PCG64(child))
                st = integ.advance(State(q=q.copy(), t=0.0, step=0, rng=r), n)
                acc[prop] = float(st.accepted.mean() / n)
        return acc

    def _shell_pilot(self) -> float:
        r"""``(sum_j rho_j^2)^(1/2)``, ``rho_j = |<c_j(q + d) - c_j(q) - Gs_j d>| / sigma_j``: how
        far the noise part ``d`` of one linearised proposal from the reference state leaves each
        shell (second order in ``d``) in units of its thermal width.  :data:`SHELL_PILOT_DRAWS`
        draws of a fixed stream, so the decision is a function of the model and ``dt``."""
        sc, S, F = self._stretch, self.slow, self.fast
        nd = SHELL_PILOT_DRAWS
        q0 = np.repeat(np.asarray(self.model.initial_q(), float)[None], nd, axis=0)
        with np.errstate(all="ignore"):
            p = self._point(q0, project=True)
            rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(SHELL_PILOT_SEED)))
            xi = np.sqrt(self.dt) * self._noise(p, rng.standard_normal((nd, self.n_random)))
            ds, da = self._solve(p, xi)
            qb = p.q.copy()
            qb[:, S] += ds
            if da is not None:
                qb[:, F] += da
            qb, _, good = self._equilibrate(qb)
            kap = sc.values(sc.element_dofs(qb)) - p.c - np.einsum("bms,bs->bm", p.Gs, ds)
        kap = np.where(good[:, None], kap, np.nan)
        rho = np.abs(np.nanmean(kap, axis=0)) / self._sigma
        return float(np.sqrt(np.nansum(rho**2)))

    # -- one point ---------------------------------------------------------------------------------
    def _equilibrate(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """States with the fast DOFs at equilibrium, their residuals, and which members made it.

        Members already at equilibrium come back bit for bit (so a run continued from a state
        repeats the uninterrupted run).  A proposal whose fast equilibrium cannot be found
        (far off, co-rotational Newton fails) is marked and will be rejected.
        """
        good = np.all(np.isfinite(q), axis=1)
        if self._newton is not None:
            from ..static import ConvergenceError

            try:
                q, r = self._newton.solve(q)
            except ConvergenceError:
                q, r = q.copy(), np.empty_like(q)
                for b in range(len(q)):
                    try:
                        q[b : b + 1], r[b : b + 1] = self._newton.solve(q[b : b + 1])
                    except ConvergenceError:
                        good[b] = False
                        r[b] = np.nan
            return q, r, good & np.all(np.isfinite(r), axis=1)
        r = self._fe.residual(q)
        if not len(self.fast):
            return q, r, good
        F = self.fast
        todo = np.abs(r[:, F]).max(axis=1) > self._tol
        if todo.any():
            q = q.copy()
            rF = r[todo][:, F]
            if self._Kff_inv is not None:
                q[np.ix_(todo, F)] += rF @ self._Kff_inv
            else:
                q[np.ix_(todo, F)] += self._Kff_lu.solve(np.ascontiguousarray(rF.T)).T
            r = self._fe.residual(q)
        return q, r, good

    def _schur(self, q: np.ndarray, projected: np.ndarray | None = None):
        """Dense ``H`` (B, n_s, n_s) and the fast response ``-K_ff^-1 K_fs`` at ``q``.

        For the members ``projected`` (the projected proposal) ``H`` is the Schur complement of
        the tangent without the axial geometric stiffness of the shells' elements (their
        Gauss-Newton tangent, which does not follow the thermal tension: see the module
        docstring); the fast response is always that of the full tangent (the exact derivative
        of the fast equilibrium)."""
        S, F = self.slow, self.fast
        Kt = self._ta.dense(q)
        if projected is not None and projected.any():
            xe = self._fe.element_dofs(q)
            mask = self._Kgeo_mask * projected[:, None, None, None]
            Kg = self.model.elements.axial_geometric_stiffness(xe) * mask
            Kop = Kt - self._ta.assemble_dense(Kg)
        else:
            Kop = Kt
        Kss = Kop[:, S][:, :, S]
        if not len(F):
            return Kss, None
        Ksf = Kop[:, S][:, :, F]
        Kfs = Kt[:, F][:, :, S]
        if self._Kff_inv is not None:
            X = self._Kff_inv @ Kfs
        else:
            X = np.linalg.solve(Kt[:, F][:, :, F], Kfs)
        Xop = X if Kop is Kt else np.linalg.solve(Kop[:, F][:, :, F], Kop[:, F][:, :, S])
        # contiguous: a cached copy (``_Point.take``) must have the layout of a fresh one, or
        # the products that use it round differently and runs would depend on their splitting
        return Kss - Ksf @ Xop, np.ascontiguousarray(-np.swapaxes(X, 1, 2))

    def _factor_dense(self, A: np.ndarray):
        B = A.shape[0]
        if A.shape[1] <= self.BATCH_MAX:
            sign, logdet = np.linalg.slogdet(A)
            ok = (sign != 0) & np.isfinite(logdet)
            fac = np.zeros_like(A)
            for b in np.flatnonzero(ok) if not ok.all() else [slice(None)]:
                try:
                    fac[b] = np.linalg.inv(A[b])
                except np.linalg.LinAlgError:  # pragma: no cover - slogdet said invertible
                    ok[b] = False
            return fac, logdet, ok
        fac, logdet, ok = [], np.zeros(B), np.ones(B, bool)
        for b in range(B):
            lu, piv = sla.lu_factor(A[b], check_finite=False)
            d = np.abs(np.diag(lu))
            ok[b] = bool(np.all(d > 0) and np.all(np.isfinite(d)))
            logdet[b] = np.sum(np.log(d)) if ok[b] else -np.inf
            fac.append((lu, piv))
        return fac, logdet, ok

    def _solve_dense(self, fac, rhs: np.ndarray) -> np.ndarray:
        if isinstance(fac, np.ndarray):
            return np.einsum("bij,bj->bi", fac, rhs)
        return np.stack(
            [sla.lu_solve(f, r, check_finite=False) for f, r in zip(fac, rhs, strict=True)]
        )

    def _point(self, q: np.ndarray, equilibrate: bool = True, project=None) -> _Point:
        """Equilibrate (unless told the fast DOFs are there already), then evaluate energy,
        gradient and the proposal operators at ``q``."""
        from ..assembly import total_energy

        q = np.array(q, float, ndmin=2)
        if equilibrate:
            q, r, good = self._equilibrate(q)
        else:
            r, good = self._fe.residual(q), np.all(np.isfinite(q), axis=1)
        B = q.shape[0]
        E = total_energy(self.model, q)
        g = np.ascontiguousarray(-r[:, self.slow])
        if not self.nonlinear:
            # H = K: the operators are the same for every state, factorised once
            if self._constant is None:
                K = self.model.K.toarray()[None] if self.dense else q[:1]
                self._constant = self._operators(K)
            A, fac, logdetA, ok, LN, logdetN, _, th_b = self._constant
            rep = lambda a: None if a is None else np.repeat(a, B, axis=0)  # noqa: E731
            return _Point(
                q,
                E,
                g,
                rep(logdetA),
                rep(logdetN),
                rep(ok) & good,
                fac,
                A,
                rep(LN),
                None,
                theta=rep(th_b),
            )
        projected = None
        if self._stretch is not None:
            sc = self._stretch
            xe = sc.element_dofs(q)
            c = sc.values(xe)
            # a shell anchored at both ends (its coordinate changes through the stored length
            # alone) is projected only while that stored length is many widths: a taut filament
            # stores too little length for the projection to reach every shell it is asked for,
            # and the linearised step with the full tangent is the right proposal there
            stored = c - sc.c_ref
            projected = np.all(~sc.anchored | (stored > SHELL_REACH_MIN * self._sigma), axis=1)
            if project is not None:  # the shell pilot asks for the Gauss-Newton operator
                projected = np.full(len(q), bool(project))
        H = self._schur(q, projected) if self.dense else q
        A, fac, logdetA, ok, LN, logdetN, da, th_b = self._operators(H)
        p = _Point(q, E, g, logdetA, logdetN, ok & good, fac, A, LN, da, theta=th_b)
        if self._stretch is not None:
            p.c = c
            self._shell_fields(p, xe, projected)
        return p

    def _shell_fields(self, p: _Point, xe: np.ndarray, projected: np.ndarray) -> None:
        """The total gradients ``Gs`` of the stretching coordinates on the slow DOFs, the
        projection directions ``W = A^-1 Gs^T`` and ``Gs W`` (symmetric positive definite
        where the gradients are independent).  ``p.proj`` says which members project: those
        ``projected`` whose ``Gs W`` is well conditioned; from the others the proposal is the
        linear one."""
        sc = self._stretch
        X = None if p.da is None else -np.swapaxes(p.da, 1, 2)
        p.Gs = sc.slow_gradients(xe, X)
        W = self._solve_many(p.fac, np.swapaxes(p.Gs, 1, 2))
        GW = p.Gs @ W
        GW = 0.5 * (GW + np.swapaxes(GW, 1, 2))
        d = np.sqrt(np.abs(np.diagonal(GW, axis1=1, axis2=2)))
        with np.errstate(all="ignore"):
            Gn = GW / (d[:, :, None] * d[:, None, :])
            finite = np.all(np.isfinite(Gn), axis=(1, 2)) & np.all(d > 0, axis=1)
            lam_min = np.full(len(GW), -np.inf)
            if finite.any():
                lam_min[finite] = np.linalg.eigvalsh(Gn[finite])[:, 0]
        proj = projected & finite & (lam_min > PROJECTION_MIN_EIG)
        # where the projection is undefined the proposal is the linear one: W = 0, Gs W = I
        eye = np.eye(GW.shape[1])
        p.W = np.where(proj[:, None, None], W, 0.0)
        GWs = np.where(proj[:, None, None], GW, eye)
        p.GWinv = np.linalg.inv(GWs)
        p.logdetGW = np.linalg.slogdet(GWs)[1]
        p.proj = proj

    def _solve_many(self, fac, R: np.ndarray) -> np.ndarray:
        """``A^-1 R`` for every member, ``R`` (B, n_s, m) (dense path)."""
        if isinstance(fac, np.ndarray):
            return fac @ R
        return np.stack(
            [sla.lu_solve(f, r, check_finite=False) for f, r in zip(fac, R, strict=True)]
        )

    def _operators(self, H):
        """``A``, its factor and log-determinant, and the noise factor, from the Schur tangent
        ``H`` (dense: ``(H, da)`` or an array (B, n_s, n_s)) or from states ``q`` (sparse)."""
        th, dt = self.theta, self.dt
        if not self.dense:
            A, fac, logdetA, ok = self._factor_sparse(H)
            return A, fac, logdetA, ok, None, np.zeros(len(logdetA)), None, np.full(len(ok), th)
        da = None
        if isinstance(H, tuple):
            H, da = H
        LN, logdetN, th_b = None, np.zeros(len(H)), np.full(len(H), th)
        if self.state_noise:
            # N = C + (theta - 1/2) dt H must be positive definite; where it is not (near a
            # saddle of U_eff) the proposal from that state is the theta = 1/2 one: the kernel
            # is still a fixed function of the state, which is all detailed balance asks
            Nm = 2.0 * self.kT * (self._Css + (th - 0.5) * dt * H)
            try:
                LN = np.linalg.cholesky(Nm)
            except np.linalg.LinAlgError:
                LN = np.empty_like(Nm)
                for b in range(len(Nm)):
                    try:
                        LN[b] = np.linalg.cholesky(Nm[b])
                    except np.linalg.LinAlgError:
                        LN[b] = self._SC
                        th_b[b] = 0.5
            logdetN = 2.0 * np.sum(np.log(np.diagonal(LN, axis1=1, axis2=2)), axis=1)
        A = self._Css + (th_b * dt)[:, None, None] * H
        fac, logdetA, ok = self._factor_dense(A)
        return A, fac, logdetA, ok, LN, logdetN, da, th_b

    def _factor_sparse(self, q: np.ndarray):
        """Sparse LU of the bordered matrix ``[[C_ss + th dt K_ss, th dt K_sf], [K_fs, K_ff]]``
        per member; ``det A = det(bordered) / det K_ff`` (``K_ff`` constant in the fixed frame,
        so its determinant cancels there)."""
        th, dt = self.theta, self.dt
        n, S, F = self.model.n_red, self.slow, self.fast
        w = np.ones(n)
        w[S] = th * dt
        if self._Cw is None:  # C_ss embedded in the full (n, n) pattern, kept sparse, once
            E = sp.csr_matrix((np.ones(len(S)), (S, np.arange(len(S)))), shape=(n, len(S)))
            self._Cw = (E @ sp.csc_matrix(self._Css) @ E.T).tocsc()
        Cw = self._Cw
        Ws = sp.diags(w)
        mats = self._ta.sparse(q) if self.nonlinear else [self.model.K.tocsc()]
        facs, As, logdet, ok = [], [], np.zeros(len(mats)), np.ones(len(mats), bool)
        for b, Kt in enumerate(mats):
            Afull = (Cw + Ws @ Kt).tocsc()
            try:
                lu = sparse_lu(Afull)
            except RuntimeError:  # exactly singular
                facs.append(None)
                As.append(None)
                ok[b] = False
                logdet[b] = -np.inf
                continue
            ld = np.sum(np.log(np.abs(lu.U.diagonal())))
            Kff_lu = None
            if len(F) and self._newton is not None:
                Kff_lu = sparse_lu(Kt.tocsc()[F][:, F])
                ld -= np.sum(np.log(np.abs(Kff_lu.U.diagonal())))
            elif len(F):
                Kff_lu = self._Kff_lu
            facs.append(lu)
            As.append((Kt.tocsr(), Kff_lu))
            logdet[b] = ld
        return As, facs, logdet, ok

    # -- the proposal operators --------------------------------------------------------------------
    def _solve(self, p: _Point, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        """``A(p)^-1 rhs`` for every member, and the linearised fast response."""
        if self.dense:
            if not self.nonlinear:
                fac = p.fac
                if isinstance(fac, np.ndarray):
                    d = rhs @ fac[0].T
                else:
                    d = sla.lu_solve(fac[0], rhs.T, check_finite=False).T
                return d, None
            d = self._solve_dense(p.fac, rhs)
            da = None if p.da is None else np.einsum("bsf,bs->bf", p.da, d)
            return d, da
        n, S, F = self.model.n_red, self.slow, self.fast
        out = np.zeros((rhs.shape[0], len(S)))
        da = np.zeros((rhs.shape[0], len(F))) if len(F) else None
        for b in range(rhs.shape[0]):
            lu = p.fac[b] if self.nonlinear else p.fac[0]
            full = np.zeros(n)
            full[S] = rhs[b]
            x = lu.solve(full)
            out[b] = x[S]
            if da is not None:
                da[b] = x[F]
        return out, da

    def _apply(self, p: _Point, v: np.ndarray) -> np.ndarray:
        """``A(p) v`` for every member (v: (B, n_s))."""
        th, dt = self.theta, self.dt
        if self.dense:
            if not self.nonlinear:
                return v @ p.A[0].T
            return np.einsum("bij,bj->bi", p.A, v)
        S, F = self.slow, self.fast
        out = np.empty_like(v)
        for b in range(v.shape[0]):
            Kt, Kff_lu = p.A[b] if self.nonlinear else (self.model.K.tocsr(), None)
            Kt_s = Kt[S]
            full = np.zeros(self.model.n_red)
            full[S] = v[b]
            if len(F):
                Kfs_v = Kt[F] @ full
                full[F] = -Kff_lu.solve(Kfs_v)
            out[b] = self._Css @ v[b] + th * dt * (Kt_s @ full)
        return out

    def _noise_quadratic(self, p: _Point, w: np.ndarray) -> np.ndarray:
        """``w^T N^-1 w / (2 kT)`` per member."""
        if p.LN is not None:
            y = np.linalg.solve(p.LN, w[..., None])[..., 0]
            return np.einsum("bi,bi->b", y, y)
        if self.dense:
            y = w @ self._Cinv
        else:
            y = self._Cfac.solve(np.ascontiguousarray(w.T)).T
        return np.einsum("bi,bi->b", w, y) / (2.0 * self.kT)

    def _noise(self, p: _Point, z: np.ndarray) -> np.ndarray:
        """``xi = sqrt(2 kT N) z`` per member (B, n_s)."""
        if p.LN is not None:
            return np.einsum("bij,bj->bi", p.LN, z)
        if self.dense:
            return z @ self._SC.T
        return (self._SC @ z.T).T

    # -- stepping ----------------------------------------------------------------------------------
    def step(self, state: State) -> State:
        return self.advance(state, 1)

    def advance(self, state: State, n: int) -> State:
        rng = state.rng
        # a state this integrator produced (it counts acceptances) has its fast DOFs at
        # equilibrium already: evaluating it as it is repeats, bit for bit, what the step that
        # accepted it computed, so a run continued from it is the uninterrupted run
        last = self._last
        if last is not None and state.accepted is not None and np.array_equal(last.q, state.q):
            # the state the previous call returned: its point is that call's last one (the
            # same values a re-evaluation gives, bit for bit, at none of its cost)
            cur = last
        else:
            cur = self._point(state.q, equilibrate=state.accepted is None)
        if not np.all(cur.ok):
            b = int(np.flatnonzero(~cur.ok)[0])
            raise ModelError(
                f"metropolis: the proposal is undefined at the current state of member {b} "
                "(C + theta dt H singular, or its noise matrix not positive definite); use "
                "theta: 0.5 or a smaller dt"
            )
        accepted = (
            np.zeros(state.q.shape[0], np.int64) if state.accepted is None else state.accepted
        ).copy()
        dt, kT, S = self.dt, self.kT, self.slow
        sq = np.sqrt(dt)
        B = state.q.shape[0]
        extra = dict(state.extra)
        projected = self._stretch is not None
        implicit = self.proposal == "implicit"
        if projected or implicit:
            failed = np.array(extra.get(self.FAILED_KEY, np.zeros(B, np.int64)), np.int64)
            irreversible = np.array(
                extra.get(self.IRREVERSIBLE_KEY, np.zeros(B, np.int64)), np.int64
            )
        for _ in range(n):
            z = rng.standard_normal((B, self.n_random))
            u = rng.random(B)
            xi = sq * self._noise(cur, z)
            ds, da = self._solve(cur, xi - dt * cur.g)
            if projected:
                with np.errstate(all="ignore"):
                    qp, moved = self._project(cur, ds)
                    new = self._point(qp, equilibrate=False)
                    fwd, _ = self._log_q(cur, new)
                    rev, d_rev = self._log_q(new, cur)
                    log_alpha = -(new.E - cur.E) / kT + rev - fwd
                    acc = new.ok & moved & np.isfinite(log_alpha) & (np.log(u) < log_alpha)
                    # the reverse move must be the one the projection from the proposal finds
                    # (the shells' equations can have several roots); only the moves that would
                    # be accepted need the check
                    back = self._returns(new, d_rev, cur, acc)
                failed += ~moved
                irreversible += acc & ~back
                acc &= back
            elif implicit:
                with np.errstate(all="ignore"):
                    new, conv = self._implicit_solve(cur, xi, ds, da)
                    fwd, _ = self._log_q_implicit(cur, new)
                    rev, w_r = self._log_q_implicit(new, cur)
                    log_alpha = -(new.E - cur.E) / kT + rev - fwd
                    acc = new.ok & conv & np.isfinite(log_alpha) & (np.log(u) < log_alpha)
                    # the step from the proposal with the reverse noise must be solved back to
                    # the start (the step's equations can have several roots): checked for the
                    # moves that would be accepted
                    back = self._implicit_returns(new, w_r, cur, acc)
                failed += ~conv
                irreversible += acc & ~back
                acc &= back
            else:
                qp = cur.q.copy()
                qp[:, S] += ds
                if da is not None:
                    qp[:, self.fast] += da  # linearised fast response: the Newton start
                with np.errstate(all="ignore"):
                    new = self._point(qp)
                    fwd = (
                        -0.5 * self._noise_quadratic(cur, xi) / dt + cur.logdetA - 0.5 * cur.logdetN
                    )
                    wr = dt * new.g - self._apply(new, ds)
                    rev = (
                        -0.5 * self._noise_quadratic(new, wr) / dt + new.logdetA - 0.5 * new.logdetN
                    )
                    log_alpha = -(new.E - cur.E) / kT + rev - fwd
                    acc = new.ok & np.isfinite(log_alpha) & (np.log(u) < log_alpha)
            self.last_log_alpha = log_alpha  # diagnostics only (not part of the state)
            if acc.any():
                cur = cur.take(new, acc)
                accepted += acc
        self._last = cur
        if projected or implicit:
            extra[self.FAILED_KEY] = failed
            extra[self.IRREVERSIBLE_KEY] = irreversible
        return State(
            q=cur.q.copy(),
            t=(state.step + n) * self.dt,
            step=state.step + n,
            rng=rng,
            accepted=accepted,
            extra=extra,
        )

    # -- the projected proposal -------------------------------------------------------------------
    #: :attr:`State.extra` keys of the per-member counts of proposals whose projection (or, with
    #: the implicit proposal, whose Newton solve) failed (no root found: rejected) and of moves
    #: rejected by the reversibility check
    FAILED_KEY = "metropolis_projection_failed"
    IRREVERSIBLE_KEY = "metropolis_projection_irreversible"

    def _project(self, p: _Point, ds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        r"""Put the linearised step ``ds`` from ``p`` back onto the stiff shells.

        Solves ``c(q + ds + W lam) = c(q) + Gs ds`` for ``lam`` (m,) by Newton's method with the
        Jacobian ``Gs(q') W`` (the fast response of ``p`` in ``Gs``), the drag-free DOFs
        re-equilibrated at every iterate.  Returns the states (B, n_red) and whether each
        member converged (to :data:`PROJECTION_TOL` of the shells' widths within
        :data:`PROJECTION_MAX_ITER` iterations); a member whose projection is undefined
        (``p.proj`` False) takes the linear step.  Every iterate evaluates the whole batch, so
        a member's result does not depend on the others."""
        S, F, sc = self.slow, self.fast, self._stretch
        B = ds.shape[0]
        base = p.q.copy()
        base[:, S] += ds
        if p.da is not None:
            base[:, F] += np.einsum("bsf,bs->bf", p.da, ds)
        target = p.c + np.einsum("bms,bs->bm", p.Gs, ds)
        tol = PROJECTION_TOL * self._sigma
        X = None if p.da is None else -np.swapaxes(p.da, 1, 2)
        lam = np.zeros((B, sc.m))
        out = base.copy()
        conv = np.zeros(B, bool)
        settled = np.zeros(B, bool)
        for it in range(PROJECTION_MAX_ITER + 1):
            step = np.einsum("bsm,bm->bs", p.W, lam)
            qt = base.copy()
            qt[:, S] += step
            if p.da is not None:
                qt[:, F] += np.einsum("bsf,bs->bf", p.da, step)
            qt, _, good = self._equilibrate(qt)
            xe = sc.element_dofs(qt)
            R = sc.values(xe) - target
            now = ~settled & good & (~p.proj | np.all(np.abs(R) <= tol, axis=1))
            out[now] = qt[now]
            conv |= now
            settled |= now | ~good | ~np.all(np.isfinite(R), axis=1)
            if settled.all() or it == PROJECTION_MAX_ITER:
                break
            todo = np.flatnonzero(~settled)
            J = sc.slow_gradients(xe[todo], None if X is None else X[todo]) @ p.W[todo]
            try:
                lam[todo] -= np.linalg.solve(J, R[todo][..., None])[..., 0]
            except np.linalg.LinAlgError:
                for i, b in enumerate(todo):
                    try:
                        lam[b] -= np.linalg.solve(J[i], R[b])
                    except np.linalg.LinAlgError:
                        settled[b] = True
        return out, conv

    def _log_q(self, frm: _Point, to: _Point) -> tuple[np.ndarray, np.ndarray]:
        r"""Log density of the projected proposal ``frm -> to`` (up to a constant common to
        both directions), and the linearised step ``d`` it came from.

        The map ``d -> q'`` has the explicit inverse ``d = Delta - W lam``, ``lam = (Gs W)^-1
        (c(q) + Gs Delta - c(q'))`` (``Delta = q' - q`` on the slow DOFs), and its Jacobian
        determinant is ``det(Gs(q') W) / det(Gs(q) W)``, so the density is that of the
        linearised step's Gaussian at ``d`` times that ratio."""
        S, dt = self.slow, self.dt
        D = to.q[:, S] - frm.q[:, S]
        r = frm.c + np.einsum("bms,bs->bm", frm.Gs, D) - to.c
        lam = np.einsum("bij,bj->bi", frm.GWinv, r)
        d = D - np.einsum("bsm,bm->bs", frm.W, lam)
        w = self._apply(frm, d) + dt * frm.g
        sign, ldj = np.linalg.slogdet(to.Gs @ frm.W)
        jac = np.where(frm.proj, ldj - frm.logdetGW, 0.0)
        lq = -0.5 * self._noise_quadratic(frm, w) / dt + frm.logdetA - 0.5 * frm.logdetN + jac
        return np.where(frm.proj & (sign == 0), -np.inf, lq), d

    def _returns(self, new: _Point, d_rev: np.ndarray, cur: _Point, which: np.ndarray):
        """Whether the projection of the reverse step ``d_rev`` from ``new`` lands on ``cur``
        (checked for the members ``which``; True elsewhere)."""
        return self._lands_on(new, cur, which, lambda sub, todo: self._project(sub, d_rev[todo]))

    def _lands_on(self, new: _Point, cur: _Point, which: np.ndarray, solve_back):
        """The reversibility check of a proposal defined by a solver: ``solve_back(sub, todo)``
        runs that solver from ``new`` (its members ``todo``, the point ``sub``) with the
        reverse move's input and returns the states it reaches and whether it converged; a
        member returns where it converged to within :data:`REVERSE_TOL` of the move's size from
        ``cur`` (checked for the members ``which``; True elsewhere)."""
        out = np.ones(len(which), bool)
        todo = np.flatnonzero(which)
        if todo.size == 0:
            return out
        sub = _Point(**{k: _rows(v, todo) for k, v in vars(new).items()})
        q_back, conv = solve_back(sub, todo)
        S = self.slow
        dist = np.abs(q_back[:, S] - cur.q[todo][:, S]).max(axis=1)
        size = np.abs(new.q[todo][:, S] - cur.q[todo][:, S]).max(axis=1)
        out[todo] = conv & (dist <= REVERSE_TOL * size)
        return out

    # -- the implicit proposal ---------------------------------------------------------------------
    def _residual_w(self, frm: _Point, to_q: np.ndarray, to_g: np.ndarray) -> np.ndarray:
        r"""``w = C (s' - s) + dt (theta g(s') + (1 - theta) g(s))``: the noise ``sqrt(dt) xi``
        that the theta step from ``frm`` (its own theta) solves to ``s'``."""
        S, dt = self.slow, self.dt
        th = frm.theta[:, None]
        D = to_q[:, S] - frm.q[:, S]
        CD = D @ self._Css.T if self.dense else (self._Css @ D.T).T
        return CD + dt * (th * to_g + (1.0 - th) * frm.g)

    def _implicit_solve(self, cur: _Point, xi: np.ndarray, ds: np.ndarray, da):
        r"""Solve the theta step from ``cur`` with the noise ``xi`` to convergence.

        Newton's method on ``R(s') = C (s' - s) + dt (theta g(s') + (1 - theta) g(s)) - xi``
        with the Jacobian ``A(s') = C + theta dt H(s')``, from the linearised step ``ds``
        (``da`` its fast response), the drag-free DOFs re-equilibrated at every iterate.
        Converged where ``|R|`` in widths of the noise ``xi``, ``(R^T (2 kT N)^-1 R / dt)^(1/2)``,
        is below :data:`IMPLICIT_TOL`, within :data:`IMPLICIT_MAX_ITER` iterations.  Every iterate
        evaluates the whole batch (a converged member at its converged state, which repeats its
        point bit for bit), so a member's result does not depend on the others.  Returns the
        point at the solutions and which members converged."""
        S, F = self.slow, self.fast
        q = cur.q.copy()
        q[:, S] += ds
        if da is not None:
            q[:, F] += da
        B = q.shape[0]
        conv = np.zeros(B, bool)
        settled = np.zeros(B, bool)
        new = None
        for it in range(IMPLICIT_MAX_ITER + 1):
            p = self._point(q)
            new = p if new is None else new.take(p, ~settled)
            R = self._residual_w(cur, p.q, p.g) - xi
            size = np.sqrt(np.maximum(self._noise_quadratic(cur, R), 0.0) / self.dt)
            now = ~settled & p.ok & (size <= IMPLICIT_TOL)
            conv |= now
            settled |= now | ~p.ok | ~np.isfinite(size)
            if settled.all() or it == IMPLICIT_MAX_ITER:
                break
            dq, dqa = self._solve(self._jacobian_point(p, cur.theta), R)
            todo = ~settled
            q = p.q.copy()
            q[np.ix_(todo, S)] -= dq[todo]
            if dqa is not None:
                q[np.ix_(todo, F)] -= dqa[todo]
        return new, conv

    def _jacobian_point(self, p: _Point, theta: np.ndarray) -> _Point:
        """``p`` with its ``A`` formed at ``theta`` (per member) where its own differs (a state
        whose noise matrix is not positive definite runs theta = 1/2; the step from a state
        that does not is solved with that state's theta)."""
        diff = p.theta != theta
        if not diff.any() or not self.dense:
            return p
        H = (p.A - self._Css) / (p.theta * self.dt)[:, None, None]
        A = self._Css + (theta * self.dt)[:, None, None] * H
        fac, logdet, ok = self._factor_dense(A)
        out = _Point(**vars(p))
        out.A, out.fac, out.logdetA, out.ok = A, fac, logdet, ok & p.ok
        out.theta = theta
        return out

    def _log_q_implicit(self, frm: _Point, to: _Point) -> tuple[np.ndarray, np.ndarray]:
        r"""Log density of the implicit proposal ``frm -> to`` (up to a constant common to both
        directions), and the noise ``w`` it took.

        The noise is explicit in the end point, ``w(s') = C (s' - s) + dt (theta g(s') +
        (1 - theta) g(s))``, so ``p(s' | s) = phi_N(s)(w) |det A(s')|`` with ``A(s') = C +
        theta dt H(s')`` the Jacobian ``dw/ds'``: the Gaussian of the noise at ``s`` and the
        determinant at ``s'``."""
        w = self._residual_w(frm, to.q, to.g)
        J = self._jacobian_point(to, frm.theta)
        lq = -0.5 * self._noise_quadratic(frm, w) / self.dt - 0.5 * frm.logdetN + J.logdetA
        return np.where(J.ok, lq, -np.inf), w

    def _implicit_returns(self, new: _Point, w_r: np.ndarray, cur: _Point, which: np.ndarray):
        """Whether the implicit step from ``new`` with the reverse noise ``w_r`` is solved to
        ``cur`` (checked for the members ``which``; True elsewhere)."""

        def solve_back(sub, todo):
            xi = w_r[todo]
            ds, da = self._solve(sub, xi - self.dt * sub.g)
            back, conv = self._implicit_solve(sub, xi, ds, da)
            return back.q, conv

        return self._lands_on(new, cur, which, solve_back)

    def summary_items(self, state: State) -> dict:
        """What the run summary reports of the sampler: the proposal, the shell pilot's ratio
        and, with the projected proposal, the counts of failed and irreversible projections."""
        out = {"proposal": self.proposal}
        if self.shell_ratio is not None:
            out["shell_ratio"] = self.shell_ratio
        if self.proposal_pilot is not None:
            out["proposal_pilot"] = dict(self.proposal_pilot)
        if self.proposal in ("projected", "implicit"):
            # the projection's or the implicit step's Newton solve
            what = "projection" if self.proposal == "projected" else "newton"
            f = state.extra.get(self.FAILED_KEY)
            i = state.extra.get(self.IRREVERSIBLE_KEY)
            n = max(1, int(state.step) * int(state.q.shape[0]))
            out[f"{what}_failed"] = 0 if f is None else int(np.sum(f))
            out[f"{what}_irreversible"] = 0 if i is None else int(np.sum(i))
            out[f"{what}_failed_fraction"] = out[f"{what}_failed"] / n
        return out


def _rows(a, idx):
    """Rows ``idx`` of a per-member field of :class:`_Point` (arrays and lists; shared factors of
    a linear model, and None, as they are)."""
    if a is None:
        return None
    if isinstance(a, list):
        return [a[i] for i in idx]
    if isinstance(a, np.ndarray) and a.ndim >= 1:
        return a[idx]
    return a


def pilot_acceptance(
    model, dt: float, theta: float | None = None, ensemble: int = 4, steps: int = 20, seed=12345
) -> float:
    """Acceptance of ``ensemble`` chains of ``steps`` proposals at ``dt`` from an equilibrium
    start (:func:`femld.start.equilibrium_start`): what a run at that ``dt`` will accept, for a
    generated scene to say before it is run.  Its own seeded stream, apart from any run."""
    from ..start import equilibrium_start

    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    q0 = equilibrium_start(model, ensemble, rng)
    st = Metropolis(model, dt, theta=theta).advance(State(q=q0, t=0.0, step=0, rng=rng), steps)
    return float(st.accepted.mean() / st.step)


def pilot_dt(
    model,
    theta: float | None = None,
    target: float = TARGET_ACCEPTANCE,
    ensemble: int = 8,
    steps: int = 20,
    seed: int = 12345,
    scales=None,
) -> tuple[float, float]:
    """Largest ``dt`` (factor-2 grid from the slowest relaxation time) whose pilot acceptance
    reaches ``target``; returns ``(dt, acceptance)``.

    Each candidate runs ``ensemble`` chains for ``steps`` steps from an equilibrium start
    (:func:`femld.start.equilibrium_start`); one whose acceptance after a quarter of the steps
    is below a quarter of the target is dropped there.  The pilot runs before, and apart from, the
    sampling run: the run itself uses one fixed ``dt``, so its chain stays exact.
    """
    from ..start import equilibrium_start
    from ..timestep import time_scales

    ts = scales or time_scales(model)
    rng = np.random.Generator(np.random.PCG64(np.random.SeedSequence(seed)))
    q0 = equilibrium_start(model, ensemble, rng)
    dt = 4.0 * ts.tau_1
    best = None
    chunk = max(1, steps // 4)
    for _ in range(60):
        integ = Metropolis(model, dt, theta=theta)
        st = State(q=q0.copy(), t=0.0, step=0, rng=rng)
        while st.step < steps:
            st = integ.advance(st, min(chunk, steps - st.step))
            # a candidate far below the target after a quarter of its proposals is dropped
            # early (the search spends most of its time on too-large steps)
            if st.step < steps and float(st.accepted.mean() / st.step) < 0.25 * target:
                break
        acc = float(st.accepted.mean() / st.step)
        if st.step == steps and acc >= target:
            best = (dt, acc)
            break
        dt *= 0.5
    if best is None:
        raise ModelError(
            f"metropolis pilot: no dt down to {dt:.3g} reached acceptance {target}; the model "
            "may be unstable at its athermal equilibrium"
        )
    return best
