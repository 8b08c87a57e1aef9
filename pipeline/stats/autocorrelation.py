"""Effective sample sizes of autocorrelated tracker series (60-120 Hz samples are not
independent observations).

- :func:`integrated_autocorrelation_time` of a series (Sokal 1997, automatic windowing);
- :func:`effective_sample_size_mean`: how many independent samples a series is worth for its
  mean, ``n / τ``;
- :func:`effective_sample_size_second_moments`: the same for variances and covariances (the
  autocorrelation time of the centred squares and cross-products; for a Gaussian series
  ``τ₂ = 1 + 2 Σ ρ_k²``, much shorter than ``τ``);
- :func:`thin`: every ``ceil(τ)``-th sample of each segment (trial), an approximately
  independent subsample for goodness-of-fit tests and likelihood comparisons.

References
----------
Sokal, A. (1997). Monte Carlo methods in statistical mechanics: foundations and new
algorithms. In Functional Integration, Springer, 131-192.
Bartlett, M. S. (1946). On the theoretical specification and sampling properties of
autocorrelated time-series. J. R. Stat. Soc. Suppl. 8, 27-41 (variance of sample
autocovariances: the products' autocorrelation ρ_k²).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "integrated_autocorrelation_time",
    "effective_sample_size_mean",
    "effective_sample_size_second_moments",
    "thin",
]


def integrated_autocorrelation_time(x, c: float = 5.0) -> float:
    """Integrated autocorrelation time ``τ = 1 + 2 Σ_{k=1}^{M} ρ_k`` (Sokal 1997).

    ``ρ_k`` is the sample autocorrelation (FFT), and the window ``M`` is the smallest with
    ``M >= c τ(M)`` (automatic windowing). For an AR(1) series with coefficient φ,
    ``τ = (1 + φ) / (1 - φ)``. At least 1.
    """
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    n = len(x)
    if n < 4 or x.std() == 0:
        return 1.0
    x = x - x.mean()
    f = np.fft.rfft(x, 2 * n)
    acf = np.fft.irfft(f * np.conj(f))[:n]
    acf /= acf[0]
    taus = 2.0 * np.cumsum(acf) - 1.0
    m = np.arange(n)
    ok = m >= c * taus
    win = int(np.argmax(ok)) if ok.any() else n - 1
    return float(max(1.0, taus[win]))


def effective_sample_size_mean(*series) -> float:
    """``n / max_j τ_j`` over the given equally long series (conservative)."""
    n = len(np.asarray(series[0]))
    return n / max(integrated_autocorrelation_time(s) for s in series)


def effective_sample_size_second_moments(*series) -> float:
    """Independent samples the series are worth for their variances and covariances.

    ``n / max τ`` over the centred squares ``x_j²`` and cross-products ``x_j x_k`` of the
    given series (the statistics a covariance matrix averages); at most ``n``.
    """
    xs = [np.asarray(s, float) - np.nanmean(s) for s in series]
    n = len(xs[0])
    prods = [a * b for i, a in enumerate(xs) for b in xs[i:]]
    return float(min(n, n / max(_autocorrelation_times(prods))))


def effective_sample_sizes_second_moments(datasets, c: float = 5.0, chunk: int = 64) -> list:
    """:func:`effective_sample_size_second_moments` of each dataset (a tuple of equally long
    series), the same values to the bit: the squares and cross-products of datasets of one
    length, all finite, go through one FFT per ``chunk`` datasets (each row of a 2-D ``rfft``,
    and its mean, SD and cumulative sum, is that of the row alone); the others one by one."""
    prods_all = []
    for series in datasets:
        xs = [np.asarray(s, float) - np.nanmean(s) for s in series]
        prods_all.append([a * b for i, a in enumerate(xs) for b in xs[i:]])
    return _second_moment_sizes(prods_all, c, chunk)


def _second_moment_sizes(prods_all: list, c: float, chunk: int) -> list:
    """The sizes of :func:`effective_sample_sizes_second_moments` from each dataset's products."""
    out: list = [None] * len(prods_all)
    by_len: dict = {}
    for k, prods in enumerate(prods_all):
        n = len(prods[0])
        if n >= 4 and all(len(x) == n and np.isfinite(x).all() for x in prods):
            by_len.setdefault((n, len(prods)), []).append(k)
        else:
            out[k] = float(min(n, n / max(_autocorrelation_times(prods, c))))
    for (n, m), ks in by_len.items():
        for a in range(0, len(ks), chunk):
            part = ks[a : a + chunk]
            taus = _times_of_rows(np.stack([x for k in part for x in prods_all[k]]), c, m)
            for j, k in enumerate(part):
                out[k] = float(min(n, n / max(taus[j * m : (j + 1) * m])))
    return out


def _autocorrelation_times(series, c: float = 5.0) -> list[float]:
    """:func:`integrated_autocorrelation_time` of each series, the same values to the bit:
    equally long finite series go through one FFT (the rows of a 2-D ``rfft`` and their
    means, SDs and cumulative sums are those of each row alone), others one by one."""
    xs = [np.asarray(s, dtype=float).ravel() for s in series]
    n = len(xs[0]) if xs else 0
    if n < 4 or any(len(x) != n for x in xs) or not all(np.isfinite(x).all() for x in xs):
        return [integrated_autocorrelation_time(x, c) for x in xs]
    return _times_of_rows(np.stack(xs), c)


def _times_of_rows(x: np.ndarray, c: float = 5.0, group: int | None = None) -> list[float]:
    """:func:`integrated_autocorrelation_time` of each row of a finite ``(k, n)`` array, the
    rows through one 2-D FFT (``n >= 4``). The power spectrum is taken ``group`` rows at a time
    (all at once without): the complex product's vector loop rounds its last elements
    differently from the others, so the rows of one dataset keep the bits of their own
    product only when it is taken over those rows."""
    n = x.shape[1]
    flat = x.std(axis=1) == 0
    x = x - x.mean(axis=1, keepdims=True)
    f = np.fft.rfft(x, 2 * n, axis=-1)
    if group is None or group >= len(f):
        power = f * np.conj(f)
    else:
        power = np.empty_like(f)
        for a in range(0, len(f), group):
            power[a : a + group] = f[a : a + group] * np.conj(f[a : a + group])
    acf = np.fft.irfft(power, axis=-1)[:, :n]
    with np.errstate(invalid="ignore", divide="ignore"):  # a constant row: 1.0 below
        acf /= acf[:, :1]
        taus = 2.0 * np.cumsum(acf, axis=1) - 1.0
        ok = np.arange(n) >= c * taus
    out = []
    for k in range(len(x)):
        if flat[k]:
            out.append(1.0)
            continue
        win = int(np.argmax(ok[k])) if ok[k].any() else n - 1
        out.append(float(max(1.0, taus[k, win])))
    return out


def thin(x, segments=None) -> tuple[np.ndarray, np.ndarray]:
    """Every ``ceil(τ)``-th value of each segment, ``τ`` the segment's own
    :func:`integrated_autocorrelation_time`.

    Returns ``(thinned values, lag per segment)``; without ``segments`` the whole array is one
    segment.
    """
    x = np.asarray(x, float)
    seg = np.zeros(len(x), int) if segments is None else np.asarray(segments)
    out, lags = [], []
    for s in dict.fromkeys(seg.tolist()):
        v = x[seg == s]
        lag = max(1, math.ceil(integrated_autocorrelation_time(v)))
        out.append(v[::lag])
        lags.append(lag)
    return (np.concatenate(out) if out else np.array([])), np.asarray(lags)
