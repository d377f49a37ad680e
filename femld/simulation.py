"""The simulation loop: ensembles, sampling, statistics and the summary.

``Simulation(model, integrator, run, observe)`` advances an ensemble of ``run.ensemble``
independent trajectories (one state array with a leading ensemble axis) to ``run.t_end``,
evaluates the observables every ``run.sample_every`` steps, and reduces them to means with
honest standard errors:

* ensemble of ``B >= 2``: each member's time average over the samples after ``burn_in`` is one
  independent estimate; ``sem = std(member averages, ddof=1) / sqrt(B)``;
* single trajectory: batch means over 10 consecutive time blocks (valid when a block is longer
  than the correlation time; the summary says which method was used).

A run whose state goes non-finite stops with :class:`NonFiniteError` naming the step, time and
DOF; the samples recorded until then stay available on the exception (``err.result``).  An
interrupt (``KeyboardInterrupt``; the command line also turns ``SIGTERM`` into one, see
:class:`Terminated`) stops the run with :class:`Interrupted`, which carries the result so far
the same way.

Before anything is allocated the run is checked against the memory available
(:func:`femld.resources.check_run_memory`), and with a bath its length is compared with the
slowest relaxation time ``tau_1`` (:func:`femld.timestep.slowest_relaxation_time`): a run shorter
than :attr:`Simulation.MIN_RUN_TAU` ``tau_1``, or one that starts from the reference state with a
burn-in shorter than ``tau_1``, gets a line in :attr:`Simulation.warnings`.
"""

from __future__ import annotations

import signal
import sys
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ._version import __version__
from .errors import ConvergenceError, ModelError, RunWarning
from .integrators.base import Integrator, State
from .observables import compile_observables, evaluate
from .reporters.base import Snapshot
from .scene import ObservableSpec, RunSpec
from .threads import limit

__all__ = [
    "Simulation",
    "Result",
    "NonFiniteError",
    "BoundsError",
    "StepFailedError",
    "Interrupted",
    "Terminated",
    "summarize",
    "convergence_warnings",
    "time_scale_warnings",
]


#: below this Metropolis acceptance the summary warns that the chain barely moves
LOW_ACCEPTANCE = 0.05


class NonFiniteError(FloatingPointError):
    """The state became NaN or infinite; ``result`` holds what was recorded before."""

    def __init__(self, message: str, result: Result):
        super().__init__(message)
        self.result = result


def physical_bounds(model, q: np.ndarray) -> tuple[float, float | None]:
    """Bounds a sane run stays within from the states ``q`` (B, n_red) on: a displacement of
    :attr:`Simulation.DISPLACEMENT_BOUND` model sizes, and (thermal models) the largest
    starting energy plus :attr:`Simulation.ENERGY_BOUND_KT` ``n_dof kT``.  Also used by the
    driven runs of :mod:`femld.networks.rheology`."""
    from .assembly import total_energy

    size = float(np.ptp(model.X, axis=0).max()) if len(model.X) > 1 else 1.0
    x_bound = Simulation.DISPLACEMENT_BOUND * max(size, 1e-300)
    E_bound = None
    if model.bath is not None:
        E0 = float(np.max(total_energy(model, q)))
        E_bound = E0 + Simulation.ENERGY_BOUND_KT * model.n_red * float(model.bath.kT)
    return x_bound, E_bound


class StepFailedError(NonFiniteError):
    """An implicit step could not be solved (its Newton iteration did not converge); ``result``
    holds what was recorded before."""


class BoundsError(NonFiniteError):
    """The state left a physical bound (energy, displacement); ``result`` holds what was
    recorded before."""


class Terminated(KeyboardInterrupt):
    """``SIGTERM`` turned into an exception (``femld.cli`` installs the handler), so a
    terminated run stops like an interrupted one."""

    signum = signal.SIGTERM


class Interrupted(KeyboardInterrupt):
    """The run was interrupted (``SIGINT``, or ``SIGTERM`` as :class:`Terminated`); ``result``
    holds the samples recorded until then and ``signum`` the signal."""

    def __init__(self, message: str, result: Result, signum: int = signal.SIGINT):
        super().__init__(message)
        self.result = result
        self.signum = int(signum)

    def __str__(self) -> str:
        return str(self.args[0])


@dataclass
class Result:
    """Samples and summary of a run.

    Attributes
    ----------
    times : ndarray (n_samples,)
    steps : ndarray (n_samples,)
    samples : dict of ndarray (n_samples, B)
        Per-member observable values at each sample.
    state : State
        Final state.
    summary : dict
        What ``summary.json`` holds.
    """

    times: np.ndarray
    steps: np.ndarray
    samples: dict[str, np.ndarray]
    state: State
    summary: dict[str, Any] = field(default_factory=dict)

    def averaged(self, key: str) -> np.ndarray:
        """Ensemble mean of an observable at each sample time."""
        return self.samples[key].mean(axis=1)


def _sem_batches(x: np.ndarray, n_batches: int = 10) -> float | None:
    n = len(x) // n_batches
    if n < 1:
        return None
    means = x[: n * n_batches].reshape(n_batches, n).mean(axis=1)
    return float(means.std(ddof=1) / np.sqrt(n_batches))


def summarize(times, samples, burn_in: float) -> dict[str, dict[str, Any]]:
    """Mean and standard error of each observable over samples with ``t >= burn_in``, and the
    chains' convergence diagnostics (:mod:`femld.diagnostics`: ``rhat``, the rank-normalised
    split R-hat over the members, and ``ess``, the bulk effective sample size; None where
    undefined, e.g. a constant observable or fewer than 4 samples)."""
    from .diagnostics import chain_diagnostics

    use = np.asarray(times) >= burn_in
    out = {}
    for key, s in samples.items():
        s = np.asarray(s)[use]
        if s.shape[0] == 0:
            out[key] = {
                "mean": None,
                "sem": None,
                "n_samples": 0,
                "sem_method": None,
                "rhat": None,
                "ess": None,
            }
            continue
        B = s.shape[1]
        member = s.mean(axis=0)
        if B >= 2:
            sem = float(member.std(ddof=1) / np.sqrt(B))
            method = "ensemble members' time averages"
        else:
            sem = _sem_batches(s[:, 0])
            method = "batch means (10 time blocks)"
        out[key] = {
            "mean": float(member.mean()),
            "sem": sem,
            "n_samples": int(s.shape[0]),
            "sem_method": method,
            **chain_diagnostics(s),
        }
    return out


def convergence_warnings(observables: dict[str, dict[str, Any]]) -> list[str]:
    """One warning naming the observables whose chains have not mixed (R-hat above
    :data:`femld.diagnostics.RHAT_MAX`) or whose effective sample size is below
    :data:`femld.diagnostics.ESS_MIN`, or none."""
    from .diagnostics import ESS_MIN, RHAT_MAX

    bad = []
    for key, o in observables.items():
        r, e = o.get("rhat"), o.get("ess")
        why = []
        if r is not None and r > RHAT_MAX:
            why.append(f"R-hat {r:.3g} > {RHAT_MAX:g}")
        if e is not None and e < ESS_MIN:
            why.append(f"ESS {e:.3g} < {ESS_MIN:g}")
        if why:
            bad.append(f"{key} ({', '.join(why)})")
    if not bad:
        return []
    return [
        RunWarning(
            "not-mixed",
            "the chains have not mixed enough for these averages to be trusted: "
            + "; ".join(bad)
            + " (R-hat compares the members and the halves of each run; ESS counts the "
            "independent samples); run longer (run.t_end), with more members, or from a start "
            "nearer equilibrium",
        )
    ]


def check_run_length(run: RunSpec, dt: float) -> int:
    """The run's step count, ``round(t_end / dt)``; refuses a run that cannot give what it asks
    (:class:`~femld.errors.ModelError`, before any work): ``t_end`` shorter than one step, or no
    sample left after ``burn_in`` (samples are taken every ``sample_every`` steps from
    ``t = 0``)."""
    if run.t_end < dt * (1.0 - 1e-9):
        raise ModelError(
            f"run.t_end = {run.t_end:.6g} is shorter than one step (integrator.dt = {dt:.6g}), "
            "so the run would take one step and report a t_end it was not given; lengthen "
            "run.t_end or lower integrator.dt"
        )
    n_steps = max(1, int(round(run.t_end / dt)))
    last = (n_steps // run.sample_every) * run.sample_every * dt
    if run.burn_in > 0 and last < run.burn_in * (1.0 - 1e-12):
        raise ModelError(
            f"run: no sample is left after run.burn_in = {run.burn_in:.6g}: the last sample is "
            f"at t = {last:.6g} ({n_steps} steps of {dt:.6g}, one sample every "
            f"{run.sample_every}); lower run.burn_in or run.sample_every, or lengthen run.t_end"
        )
    return n_steps


def time_scale_warnings(model, run: RunSpec, tau_1: float | None, min_tau: float = 2.0):
    """Cautions about a thermal run, or its burn-in, short against the slowest relaxation time
    ``tau_1``: ``run.t_end < min_tau tau_1``, and a reference start with ``burn_in < tau_1``."""
    if tau_1 is None or model.bath is None:
        return []
    from .start import default_start

    start = default_start(model, run)
    out = []
    where = f"the slowest relaxation time tau_1 = {tau_1:.3g}"
    if run.t_end < min_tau * tau_1:
        exact = start == "equilibrium" and model.linear
        out.append(
            RunWarning(
                "short-run",
                f"run.t_end = {run.t_end:.3g} is {run.t_end / tau_1:.3g} tau_1 ({where}): the "
                f"slowest mode hardly moves in a run shorter than {min_tau:g} tau_1, so the "
                "averages are those of the starting states"
                + (" (exact draws here)" if exact else ", with their bias")
                + " and each member adds less than one independent sample; lengthen run.t_end "
                "to several tau_1, or check the material and drag values",
            )
        )
    if start == "reference" and run.burn_in < tau_1:
        out.append(
            RunWarning(
                "short-burn-in",
                f"run.burn_in = {run.burn_in:.3g} is {run.burn_in / tau_1:.3g} tau_1 ({where}) "
                "and the run starts from the reference state: the samples of the first tau_1 "
                "are out of equilibrium and bias the averages; set run.burn_in to a few tau_1, "
                "or use run.start: equilibrium",
            )
        )
    return out


class _Progress:
    def __init__(self, total: int, enabled: bool):
        self.total = max(total, 1)
        self.enabled = enabled and sys.stderr.isatty()
        self.t0 = time.perf_counter()
        self._last = 0.0

    def update(self, done: int) -> None:
        if not self.enabled:
            return
        now = time.perf_counter()
        if now - self._last < 0.2 and done < self.total:
            return
        self._last = now
        frac = done / self.total
        el = now - self.t0
        eta = el / frac - el if frac > 0 else float("nan")
        bar = "#" * int(30 * frac)
        sys.stderr.write(
            f"\r[{bar:<30}] {100 * frac:5.1f}%  {done}/{self.total} steps  ETA {eta:6.1f}s"
        )
        if done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()


class Simulation:
    """Drive an integrator over a run spec and collect observables.

    Parameters
    ----------
    model : Model
    integrator : Integrator
    run : RunSpec
    observe : list of ObservableSpec or str
    progress : bool
        Show a progress bar on stderr (only when stderr is a terminal).
    """

    #: state finiteness and bounds are checked at least every this many steps
    CHECK_EVERY = 1000
    #: a thermal run stops when its energy exceeds the starting one by this many n_dof kT
    ENERGY_BOUND_KT = 100.0
    #: any run stops when a node moves by more than this many times the model's size
    DISPLACEMENT_BOUND = 100.0
    #: a thermal run shorter than this many slowest relaxation times gets a warning
    MIN_RUN_TAU = 2.0

    def __init__(
        self,
        model,
        integrator: Integrator,
        run: RunSpec,
        observe=(),
        progress=False,
        reporters=(),
        *,
        start=None,
        start_label: str | None = None,
        rng=None,
        extra_observables=(),
        protocol=None,
        bounds_every: int | None = None,
    ):
        from .start import default_start

        self.model = model
        self.reporters = list(reporters)
        self.integrator = integrator
        self.run_spec = run
        specs = [ObservableSpec(name=o) if isinstance(o, str) else o for o in observe]
        self.observables = compile_observables(model, specs) + list(extra_observables)
        #: one-line cautions about this run's results (:class:`femld.errors.RunWarning`: text
        #: and code; in ``summary["warnings"]`` and ``summary["warning_codes"]``)
        self.warnings: list[RunWarning] = []
        if any(b.control is not None for b in self.observables):
            from .estimators import zero_variance_valid

            w = zero_variance_valid(model, integrator)
            if w:
                self.warnings.append(RunWarning("zero-variance-biased", w))
        self.progress = progress
        self.n_steps = check_run_length(run, integrator.dt)
        #: the time-dependent control the run imposes (:mod:`femld.protocols`), or None
        self.protocol = protocol
        self._fast = None
        if protocol is not None:
            protocol.check(model, integrator)
            if len(model.fast_axial):
                from .assembly import FastEquilibrium

                self._fast = FastEquilibrium(model, model.fast_axial)
        #: bounds are checked at least every this many steps (None: after every advance)
        self.bounds_every = None if bounds_every is None else max(1, int(bounds_every))
        #: the members' starting states (B, n_red), or None for what ``run.start`` asks for
        self._q0 = None if start is None else np.asarray(start, float)
        #: the state's random stream, or None for the one ``run.seed`` gives
        self._rng = rng
        #: how the run starts (``summary["start"]``): ``start_label``, else run.start or its
        #: default (:func:`femld.start.default_start`), "given state" for an explicit start
        if start_label is not None:
            self.start = start_label
        else:
            self.start = "given state" if start is not None else default_start(model, run)
        from .resources import check_run_memory

        check_run_memory(model, integrator, run, len(self.observables))
        #: slowest relaxation time of the model at its start (thermal runs; None if unknown)
        self.tau_1 = None
        if model.bath is not None and protocol is None:
            # a driven run has no stationary state to relax to: its own protocol sets how
            # long it runs (rheology: transient cycles)
            self.warnings += self._time_scale_warnings()

    def _time_scale_warnings(self) -> list[str]:
        from .timestep import slowest_relaxation_time

        self.tau_1 = slowest_relaxation_time(self.model)
        return time_scale_warnings(self.model, self.run_spec, self.tau_1, self.MIN_RUN_TAU)

    def _n_used(self, times) -> int:
        return int(np.count_nonzero(np.asarray(times) >= self.run_spec.burn_in))

    def _kept(self, times) -> str:
        """``"samples recorded before that: 12 kept, 8 of them after run.burn_in ..."``."""
        n, used = len(times), self._n_used(times)
        after = "" if used == n else f", {used} of them after run.burn_in (the averages use those)"
        return f"samples recorded before that: {n} kept{after}"

    def initial_state(self) -> State:
        """State at ``t = 0``, without side effects: the ``start`` the Simulation was built
        with, else what ``run.start`` asks for (:func:`femld.start.initial_states`: an
        equilibrium draw by default with a bath), with the ``rng`` it was built with."""
        q0 = self._q0
        if q0 is None:
            from .start import initial_states

            q0 = initial_states(self.model, self.run_spec)
        state = State.initial(self.model, self.run_spec.ensemble, self.run_spec.seed, q0)
        if self._rng is not None:
            state.rng = self._rng
        if self.protocol is not None:
            state.params[self.protocol.key] = self.protocol.value(0.0)
        return state

    def model_at(self, state: State):
        """The model the forces of ``state`` are evaluated on: :attr:`model` under the
        protocol's parameter in ``state.params`` (:meth:`~femld.protocols.Protocol.model_at`),
        :attr:`model` itself without a protocol."""
        p = self.protocol
        if p is None or p.key not in state.params:
            return self.model
        return p.model_at(self.model, state.params[p.key])

    def _advance(self, state: State, n: int) -> State:
        """``n`` steps: the integrator's own, or under the protocol (:mod:`femld.protocols`:
        the parameter at each step's forcing time, the drag-free DOFs re-equilibrated
        whenever it changes, and its value at the step's end in ``params``)."""
        p, integ = self.protocol, self.integrator
        if p is None:
            return integ.advance(state, n)
        frac, dt = integ.forcing_fraction(), integ.dt
        for _ in range(n):
            state = self._impose(state, p.value((state.step + frac) * dt))
            new = integ.step(state)
            state = self._impose(new, p.value(new.step * dt))
        return state

    def _impose(self, state: State, value: float) -> State:
        model = self.protocol.model_at(self.model, value)
        self.integrator.rebind(model)
        q = state.q
        if self._fast is not None:
            self._fast.rebind(model)
            q = self._fast.solve(q)[0]
        return replace(state, q=q, params={**state.params, self.protocol.key: value})

    def run(self, state: State | None = None) -> Result:
        """Run to ``t_end`` from ``state`` (default: :meth:`Model.initial_q`, ``t = 0``)."""
        with limit(self.model.n_red):  # the one thread policy (femld.threads)
            return self._run(state)

    def _run(self, state: State | None) -> Result:
        model, spec = self.model, self.run_spec
        state = self.initial_state() if state is None else state
        every = spec.sample_every
        times, steps = [], []
        samples: dict[str, list[np.ndarray]] = {b.key: [] for b in self.observables}
        bar = _Progress(self.n_steps, self.progress)
        t0 = time.perf_counter()

        def result(st: State) -> Result:
            n = min(len(times), len(steps))  # an interrupt may land inside gather()
            r = Result(
                times=np.asarray(times[:n]),
                steps=np.asarray(steps[:n], dtype=np.int64),
                samples={
                    k: np.asarray(v[:n], float).reshape(n, st.q.shape[0])
                    for k, v in samples.items()
                },
                state=st,
            )
            r.summary = self._summary(r, time.perf_counter() - t0)
            return r

        reps = self.reporters

        def gather(st: State) -> None:
            """One snapshot per step for everything due: samples and reporters."""
            due = [r for r in reps if r.wants(st.step, self.n_steps)]
            sample = st.step % every == 0
            if not (due or sample):
                return
            m = self.model_at(st)
            x = m.full(st.q)
            vals = evaluate(m, self.observables, x)
            if sample:
                for k, v in vals.items():
                    samples[k].append(v)
                times.append(st.t)
                steps.append(st.step)
            if due:
                snap = Snapshot(
                    step=st.step,
                    t=st.t,
                    q=st.q,
                    x=x,
                    observables=vals,
                    accepted=st.accepted,
                    extra=st.extra,
                    params=st.params,
                )
                for r in due:
                    r.report(self, snap)

        error: BaseException | None = None
        self._set_bounds(state)
        try:
            for r in reps:
                r.start(self, state)
            gather(state)
            while state.step < self.n_steps:
                target = self._next_stop(state.step)
                try:
                    # a diverging step overflows on its way to inf/NaN: the check below names
                    # it, so numpy's warnings would only repeat it (and hide the message)
                    with np.errstate(all="ignore"):
                        new = self._advance(state, target - state.step)
                except ConvergenceError as e:
                    raise StepFailedError(
                        f"a step between step {state.step} (t = {state.t:.6g}) and step "
                        f"{target} failed: {e}; {self._kept(times)}",
                        result(state),
                    ) from None
                except ValueError as e:
                    if "infs or NaNs" not in str(e):
                        raise
                    raise NonFiniteError(
                        f"the state became non-finite between step {state.step} "
                        f"(t = {state.t:.6g}) and step {target} (a solve refused it: {e}); "
                        f"{self._kept(times)}",
                        result(state),
                    ) from None
                if not np.all(np.isfinite(new.q)):
                    bad = np.argwhere(~np.isfinite(new.q))[0]
                    raise NonFiniteError(
                        f"the state became non-finite between step {state.step} "
                        f"(t = {state.t:.6g}) and step {new.step} (t = {new.t:.6g}), ensemble "
                        f"member {bad[0]}, {model.describe_dof(int(bad[1]))}; "
                        f"{self._kept(times)}",
                        result(state),
                    )
                if self._bounds_due(new):
                    self._check_bounds(state, new, times, result)
                    self._bounds_step, self._bounds_t = new.step, new.t
                state = new
                gather(state)
                bar.update(state.step)
        except KeyboardInterrupt as e:
            if isinstance(e, Interrupted):
                error = e
                raise
            signum = int(getattr(e, "signum", signal.SIGINT))
            name = signal.Signals(signum).name
            used = self._n_used(times)
            error = Interrupted(
                f"interrupted ({name}) at step {state.step} of {self.n_steps} "
                f"(t = {state.t:.6g}); {len(times)} samples recorded"
                + (f", {used} of them after run.burn_in" if used != len(times) else ""),
                result(state),
                signum,
            )
            raise error from None
        except BaseException as e:
            error = e
            raise
        finally:
            self.final_state = state
            for r in reps:
                r.close(self, state, error)
        return result(state)

    def _set_bounds(self, state: State) -> None:
        """Physical bounds of the run (see :meth:`_check_bounds`), raised by the energy the
        protocol's drive may store."""
        model = self.model_at(state)
        self._x_bound, self._E_bound = physical_bounds(model, state.q)
        if self.protocol is not None and self._E_bound is not None:
            self._E_bound += self.protocol.energy_allowance(model, state.q)
        self._bounds_step, self._bounds_t = state.step, state.t

    def _next_stop(self, step: int) -> int:
        """The step the loop advances to from ``step``: the next sample, a reporter's next
        step, the end, or :attr:`CHECK_EVERY` steps on, whichever comes first."""
        every = self.run_spec.sample_every
        target = min((step // every + 1) * every, self.n_steps, step + self.CHECK_EVERY)
        for r in self.reporters:
            target = min(target, r.next_step(step, self.n_steps))
        return target

    def _bounds_due(self, new: State) -> bool:
        """Whether the bounds are checked at ``new``: after every advance, or every
        :attr:`bounds_every` steps and at the last one."""
        if self.bounds_every is None or new.step == self.n_steps:
            return True
        return new.step - self._bounds_step >= self.bounds_every

    def _check_bounds(self, old: State, new: State, times, result) -> None:
        """Stop a run whose state left its physical bounds: energy above the starting energy
        plus :attr:`ENERGY_BOUND_KT` ``n_dof kT`` (thermal runs; a thermal excursion that far
        has probability ``< exp(-ENERGY_BOUND_KT n_dof)``), or a displacement larger than
        :attr:`DISPLACEMENT_BOUND` times the model's size.  Raises :class:`BoundsError` with
        the same shape of message as a non-finite state."""
        from .assembly import total_energy

        model = self.model_at(new)
        x = model.full(new.q)
        nd = model.node_dofs
        trans = np.asarray(model.elements.translation_dofs)
        u = x.reshape(x.shape[0], -1, nd)[:, :, trans]
        umax = np.abs(u).max(axis=(1, 2))
        what = None
        if np.any(umax > self._x_bound):
            b = int(np.argmax(umax))
            node = int(np.argmax(np.abs(u[b]).max(axis=1)))
            fi, j = model.dof_owner[node]
            what = (
                b,
                f"displacement {umax[b]:.3g} at filament {model.filaments[fi].id!r} node {j} "
                f"exceeds {self.DISPLACEMENT_BOUND:g} times the model size "
                f"({self._x_bound:.3g})",
            )
        elif self._E_bound is not None:
            E = total_energy(model, new.q)
            if np.any(E > self._E_bound):
                b = int(np.argmax(E))
                Ue = model.elements.energy(model.element_dofs(x[b]))
                e = int(np.argmax(Ue))
                fi, j = next(
                    (k, int(np.flatnonzero(m.elements == e)[0]))
                    for k, m in enumerate(model.filaments)
                    if e in m.elements
                )
                what = (
                    b,
                    f"energy {E[b]:.6g} above the bound {self._E_bound:.6g} (starting energy + "
                    f"{self.ENERGY_BOUND_KT:g} n_dof kT), largest in filament "
                    f"{model.filaments[fi].id!r} element {j}",
                )
        if what is None:
            return
        b, text = what
        raise BoundsError(
            f"the state left its physical bounds between step {self._bounds_step} (t = "
            f"{self._bounds_t:.6g}, the last check) and "
            f"step {new.step} (t = {new.t:.6g}), ensemble member {b}: {text}; the integrator or "
            f"its time step is unstable for this model; {self._kept(times)}",
            result(old),
        )

    def _summary(self, r: Result, wall: float) -> dict[str, Any]:
        model, spec = self.model, self.run_spec
        out = {
            "observables": summarize(r.times, r.samples, spec.burn_in),
            "steps": int(r.state.step),
            "wall_s": wall,
            "t_end": float(r.state.t),
            "dt": self.integrator.dt,
            "ensemble": spec.ensemble,
            "seed": spec.seed,
            "burn_in": spec.burn_in,
            "sample_every": spec.sample_every,
            "integrator": self.integrator.name,
            "start": self.start,
            "element": model.spec.element,
            "n_elements": model.n_elements,
            "n_dofs": model.n_red,
            "active_terms": list(model.terms),
            "femld_version": __version__,
        }
        out.update(self.integrator.summary_items(r.state))
        if self.protocol is not None:
            out["protocol"] = self.protocol.describe()
            out["params"] = dict(r.state.params)
        warns = list(self.warnings)
        if model.bath is not None:
            warns += convergence_warnings(out["observables"])
        if r.state.accepted is not None and r.state.step > 0:
            acc = float(r.state.accepted.mean() / r.state.step)
            out["acceptance"] = acc
            if acc < LOW_ACCEPTANCE:
                # exact but stuck: the averages are those of the starting states
                warns.append(
                    RunWarning(
                        "low-acceptance",
                        f"acceptance {acc:.3f}: the Metropolis chain barely moves at dt = "
                        f"{self.integrator.dt:g}, so the averages are little more than those of "
                        "the starting states; lower integrator.dt (`femld validate` or --dt auto "
                        "recommends one)",
                    )
                )
        if warns:
            out["warnings"] = warns
            out["warning_codes"] = [w.code for w in warns]
        return out
