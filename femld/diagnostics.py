r"""Convergence diagnostics of an ensemble of Markov chains: rank-normalised split-R-hat and the
bulk effective sample size (Vehtari, Gelman, Simpson, Carpenter & Buerkner, Bayesian Analysis 16,
667, 2021).

The chains are the ensemble members (one column each of the samples after the burn-in).  Every
chain is split in halves, so a chain that drifts shows as two chains that disagree, and the
draws are replaced by their normal scores

.. math:: z = \Phi^{-1}\!\left(\frac{r - 3/8}{S + 1/4}\right)

(``r`` the pooled rank, ``S`` the number of draws), which makes both diagnostics insensitive to
heavy tails.  With ``M`` split chains of ``N`` draws, within-chain variance ``W`` and
between-chain variance ``B``,

.. math:: \hat R = \sqrt{\frac{(N - 1)/N\, W + B/N}{W}},

and the reported R-hat is the larger of that of ``z`` (bulk) and that of the normal scores of
``|x - median(x)|`` (folded: a difference of spread).  The bulk ESS is ``M N / tau`` with
``tau = -1 + 2 sum_t rho_t`` from the chains' autocorrelations, summed with Geyer's initial
monotone sequence.  A chain that has mixed has R-hat below 1.01; the standard error of a mean
is trustworthy with ESS above about 100.  Both are checked against ``arviz-stats`` in the tests.
"""

from __future__ import annotations

import numpy as np
from scipy import special, stats

__all__ = ["rhat", "ess_bulk", "chain_diagnostics", "RHAT_MAX", "ESS_MIN"]

#: R-hat above this means the chains have not mixed (Vehtari et al. 2021)
RHAT_MAX = 1.01
#: bulk ESS below this makes the standard error of a mean unreliable
ESS_MIN = 100.0


def _split(x: np.ndarray) -> np.ndarray:
    """Chains (M, N) -> (2M, N // 2): first and last halves (the middle draw of an odd N
    dropped)."""
    half = x.shape[1] // 2
    return np.concatenate([x[:, :half], x[:, x.shape[1] - half :]], axis=0)


def _z_scale(x: np.ndarray) -> np.ndarray:
    r = stats.rankdata(x, method="average").reshape(x.shape)
    return special.ndtri((r - 0.375) / (x.size + 0.25))


def _rhat(x: np.ndarray) -> float:
    n = x.shape[1]
    between = n * np.var(x.mean(axis=1), ddof=1)
    within = np.mean(np.var(x, axis=1, ddof=1))
    if not within > 0:  # every chain constant, not all equal: stuck where each one started
        return float("inf")
    return float(np.sqrt((between / within + n - 1) / n))


def _autocov(x: np.ndarray) -> np.ndarray:
    """Biased autocovariance of each chain (M, N) by FFT."""
    n = x.shape[1]
    m = 2 ** int(np.ceil(np.log2(2 * n)))
    xc = x - x.mean(axis=1, keepdims=True)
    f = np.fft.rfft(xc, n=m, axis=1)
    return np.fft.irfft(f * np.conj(f), n=m, axis=1)[:, :n] / n


def _ess(x: np.ndarray) -> float:
    """ESS of chains (M, N) with Geyer's initial monotone sequence (Stan's estimator)."""
    M, N = x.shape
    acov = _autocov(x)
    mean_var = np.mean(acov[:, 0]) * N / (N - 1.0)
    var_plus = mean_var * (N - 1.0) / N
    if M > 1:
        var_plus += np.var(x.mean(axis=1), ddof=1)
    rho = np.zeros(N)
    even, odd = 1.0, 1.0 - (mean_var - np.mean(acov[:, 1])) / var_plus
    rho[0], rho[1] = even, odd
    t = 1
    while t < N - 3 and even + odd > 0.0:
        even = 1.0 - (mean_var - np.mean(acov[:, t + 1])) / var_plus
        odd = 1.0 - (mean_var - np.mean(acov[:, t + 2])) / var_plus
        if even + odd >= 0.0:
            rho[t + 1], rho[t + 2] = even, odd
        t += 2
    max_t = t - 2
    if even > 0.0:  # the improved estimate of the last pair (Geyer)
        rho[max_t + 1] = even
    t = 1  # initial monotone sequence
    while t <= max_t - 2:
        if rho[t + 1] + rho[t + 2] > rho[t - 1] + rho[t]:
            rho[t + 1] = rho[t + 2] = 0.5 * (rho[t - 1] + rho[t])
        t += 2
    total = M * N
    tau = -1.0 + 2.0 * np.sum(rho[: max_t + 1]) + np.sum(rho[max_t + 1 : max_t + 2])
    tau = max(tau, 1.0 / np.log10(total))
    return float(total / tau)


def _usable(x: np.ndarray) -> bool:
    return x.ndim == 2 and x.shape[1] >= 4 and np.all(np.isfinite(x)) and np.ptp(x) > 0


def rhat(x: np.ndarray) -> float:
    """Rank-normalised split-R-hat of chains ``x`` (n_draws, n_chains), the larger of bulk and
    folded; NaN where it is undefined (fewer than 4 draws, a constant or non-finite value)."""
    x = np.asarray(x, float).T
    if not _usable(x):
        return float("nan")
    s = _split(x)
    bulk = _rhat(_z_scale(s))
    folded = np.abs(s - np.median(s))
    tail = _rhat(_z_scale(folded)) if np.ptp(folded) > 0 else bulk
    return max(bulk, tail)


def ess_bulk(x: np.ndarray) -> float:
    """Bulk effective sample size of chains ``x`` (n_draws, n_chains); NaN where undefined."""
    x = np.asarray(x, float).T
    if not _usable(x):
        return float("nan")
    return _ess(_z_scale(_split(x)))


def chain_diagnostics(x: np.ndarray) -> dict[str, float | None]:
    """``{"rhat": ..., "ess": ...}`` of chains ``x`` (n_draws, n_chains) for the summary (None
    where undefined; chains each constant at a different value, stuck where they started, have
    no R-hat and an ESS of 0)."""
    r = rhat(x)
    if r == np.inf:  # chains that never moved: no independent sample among them
        return {"rhat": None, "ess": 0.0}
    e = ess_bulk(x)
    return {
        "rhat": None if not np.isfinite(r) else r,
        "ess": None if not np.isfinite(e) else e,
    }
