"""Complexity of a sway series: sample entropy and detrended fluctuation analysis.

Pure functions on arrays. A series is ``(..., N)`` with time along the last axis; leading axes
are trials. Both measures are unitless.

Why not a library: antropy (0.2.3), the maintained package for these, gives the same numbers
-- with ``r = 0.2`` and ``scales = antropy_scales(N)`` its ``sample_entropy`` and
``detrended_fluctuation`` agree with these to 1e-11 on white noise (3000 and 8000 samples), a
random walk, a quantised series and head-sway increments -- but its DFA takes no scales or
order (always 4 .. N/10 samples in steps of x1.2, linear detrending), it is no faster here,
and it brings numba, llvmlite and scikit-learn (about 260 MB). Here every choice is a
parameter reported with the result.

Sample entropy (Richman & Moorman 2000)
---------------------------------------
With templates :math:`u_m(i) = (x_i, \\dots, x_{i+m-1})` for :math:`i = 1 .. N-m` (the same
N - m start points for length m and m + 1), B the number of pairs :math:`i < j` with
:math:`\\max_k |u_m(i)_k - u_m(j)_k| \\le r` and A the same for length m + 1,
:math:`SampEn(m, r) = -\\ln(A / B)`. Self-matches are not counted. ``r`` is a fraction of the
series' SD (divisor N) unless ``r_absolute`` is set. For independent normal samples,
:math:`A/B = P(|x - y| \\le r) = 2\\Phi(r / (\\sigma\\sqrt 2)) - 1`: with r = 0.2 SD,
SampEn = 2.1851 (the analytic reference of the tests). SampEn of a position series is
dominated by its low-frequency drift; posturography often takes it of the increments
(``series="increments"`` in the analyses).

Detrended fluctuation analysis (Peng et al. 1994)
-------------------------------------------------
Profile :math:`y_k = \\sum_{i \\le k} (x_i - \\bar x)`; for each scale n it is cut into
:math:`\\lfloor N/n \\rfloor` non-overlapping windows from the start, a polynomial of degree
``order`` (default 1) is fitted in each by least squares, and :math:`F(n)` is the RMS of all
residuals. :math:`\\alpha` is the OLS slope of :math:`\\log F(n)` on :math:`\\log n`. White
noise gives 0.5, a random walk 1.5, 1/f noise 1.0. Default scales: 16 log-spaced window sizes
from 10 samples to N/4 (Peng et al. 1995 advise no more than N/4).

References
----------
Richman, J. S., & Moorman, J. R. (2000). Physiological time-series analysis using approximate
entropy and sample entropy. Am. J. Physiol. Heart Circ. Physiol. 278, H2039-H2049.
Peng, C.-K., Buldyrev, S. V., Havlin, S., Simons, M., Stanley, H. E., & Goldberger, A. L.
(1994). Mosaic organization of DNA nucleotides. Phys. Rev. E 49, 1685-1689.
Peng, C.-K., Havlin, S., Stanley, H. E., & Goldberger, A. L. (1995). Quantification of scaling
exponents and crossover phenomena in nonstationary heartbeat time series. Chaos 5, 82-87.
"""

from __future__ import annotations

import math

import numpy as np

from ..alongside import stage_threads
from ..errors import InputError

__all__ = ["sample_entropy", "dfa", "default_scales", "antropy_scales"]


def _series(x) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.ndim < 1 or a.shape[-1] < 10:
        raise InputError(f"a series needs at least 10 samples; got shape {a.shape}", key="x")
    if not np.isfinite(a).all():
        raise InputError("the series holds non-finite values", key="x")
    return a


#: most templates counted with bit sets (:func:`_bit_counts`, memory N^2 / 8 bytes: 2 MB at
#: the limit); longer series are counted by a k-d tree, in bounded memory
PAIR_LIST_MAX = 4096

#: template rows of :func:`_bit_counts` handled at once (their bit sets stay in the cache)
_BIT_ROWS = 256


def _exact_runs(xs: np.ndarray, tol: float) -> np.ndarray:
    """For sorted ``xs``: ``hi[p]``, one past the last q with ``xs[q] - xs[p] <= tol``.

    ``searchsorted`` on ``xs + tol`` and then stepped to the exact end of each run: the sum
    ``xs[p] + tol`` rounds, the float difference ``xs[q] - xs[p]`` is what a pair-by-pair count
    compares (it is monotone in q, so the run is exactly the set that ``|x_i - x_j| <= tol``
    selects above p)."""
    n = len(xs)
    idx = np.arange(n)
    hi = np.searchsorted(xs, xs + tol, side="right")
    while True:
        inc = hi < n
        inc[inc] = xs[hi[inc]] - xs[inc] <= tol
        if not inc.any():
            break
        hi[inc] += 1
    while True:
        dec = hi - 1 > idx
        dec[dec] = xs[hi[dec] - 1] - xs[dec] > tol
        if not dec.any():
            break
        hi[dec] -= 1
    return hi


def _shift_down(flat: np.ndarray, s: int) -> np.ndarray:
    """Bit j of the result is bit j + s of ``flat`` (64-bit words, bit j in word j // 64 at
    position j % 64); zeros come in at the top."""
    q, r = divmod(s, 64)
    if q == 0:  # (every m < 64)
        out = flat >> np.uint64(r)
        out[:-1] |= flat[1:] << np.uint64(64 - r)
        return out
    out = np.zeros_like(flat)
    src = flat[q:]
    if r == 0:
        out[: len(src)] = src
    else:
        out[: len(src)] = src >> np.uint64(r)
        out[: len(src) - 1] |= src[1:] << np.uint64(64 - r)
    return out


def _bit_counts(s: np.ndarray, m: int, tol: float):
    """B and A of :func:`_match_counts` from bit sets of single-value matches.

    Pair (i, j) of templates matches at length k when ``|x_{i+l} - x_{j+l}| <= tol`` for
    l < k. In the order of the sorted values, the values within ``tol`` of a value are one run
    of ranks, found exactly (:func:`_exact_runs`; a run below p is the set of q whose run above
    reaches p); ``P[k]``, the bit set of the times of the k smallest values (a cumulative sum
    of one bit per time: the bits are distinct, so the sum is the union), gives the set of
    times matching x_i as ``P[hi] ^ P[lo]``. Row i of the set for length k is the AND of the
    sets of x_i .. x_{i+k-1}, the l-th shifted down by l bits (its bit j stands for j + l);
    the bits j >= N - m are cleared (the N - m template starts of both lengths), the popcounts
    summed, the N - m self-pairs taken off and each other pair counted once. The same float
    comparisons as a pair-by-pair count, so the same integers; O(N^2 / 64) word operations,
    rows :data:`_BIT_ROWS` at a time."""
    n = len(s)
    nt = n - m
    order = np.argsort(s, kind="stable")
    xs = s[order]
    idx = np.arange(n)
    hi = _exact_runs(xs, tol)
    lo = np.searchsorted(hi, idx, side="right")  # first q whose run reaches p
    words = (n + 63) >> 6
    pref = np.zeros((n + 1, words), np.uint64)
    pref[idx + 1, order >> 6] = np.left_shift(np.uint64(1), (order & 63).astype(np.uint64))
    np.cumsum(pref, axis=0, out=pref)
    rank = np.empty(n, np.intp)
    rank[order] = idx
    his, los = hi[rank], lo[rank]
    k0 = nt >> 6
    mask = np.zeros(words - k0, np.uint64)
    if nt & 63:
        mask[0] = np.uint64((1 << (nt & 63)) - 1)
    b = a = 0
    for i0 in range(0, nt, _BIT_ROWS):
        rows = min(nt, i0 + _BIT_ROWS) - i0
        g = pref[his[i0 : i0 + rows + m]]
        g ^= pref[los[i0 : i0 + rows + m]]
        acc = g[:rows].copy()
        acc[:, k0:] &= mask
        if m == 1:
            b += int(np.bitwise_count(acc).sum())
        for sft in range(1, m + 1):
            acc &= _shift_down(g[sft : sft + rows].reshape(-1), sft).reshape(rows, words)
            if sft == m - 1:
                b += int(np.bitwise_count(acc).sum())
            elif sft == m:
                a += int(np.bitwise_count(acc).sum())
    return (b - nt) // 2, (a - nt) // 2


def _match_counts(s: np.ndarray, m: int, tol: float):
    """B and A of Richman & Moorman for one series: pairs i < j of the N - m templates within
    ``tol`` (Chebyshev, ``<=``) for lengths m and m + 1.

    Up to :data:`PAIR_LIST_MAX` templates, from bit sets (:func:`_bit_counts`: the templates
    of both lengths start at the same N - m points, so A's pairs are among B's). Longer series
    count B and A with ``count_neighbors`` on a k-d tree of each length (scipy ``cKDTree``,
    ``p = inf``; the N - m self-pairs included, each other pair twice), in bounded memory.
    Exact either way: the distances are the same float differences as a pair-by-pair count,
    and rounding is monotone, so a block's bounds decide as its members would (tests compare
    with the brute-force count, ties at the tolerance included, on both paths)."""
    nt = len(s) - m
    if nt <= PAIR_LIST_MAX:
        return _bit_counts(s, m, tol)
    from scipy.spatial import cKDTree

    emb = np.lib.stride_tricks.sliding_window_view(s, m + 1)[:nt]
    counts = []
    for k in (m, m + 1):
        tree = cKDTree(np.ascontiguousarray(emb[:, :k]), balanced_tree=False)
        counts.append((int(tree.count_neighbors(tree, tol, p=np.inf)) - nt) // 2)
    return counts[0], counts[1]


def sample_entropy(x, m: int = 2, r: float = 0.2, r_absolute: bool = False) -> np.ndarray:
    """Sample entropy SampEn(m, r) of each series (Richman & Moorman 2000; module docstring).

    ``r`` is the tolerance as a fraction of the series' SD (divisor N), or in the series'
    unit with ``r_absolute=True``. Returns ``inf`` when no pair of length m + 1 matches
    (undefined: the series is too short or r too small) and NaN for a constant series."""
    a = _series(x)
    m = int(m)
    if m < 1 or a.shape[-1] <= m + 2:
        raise InputError(f"m = {m} needs a series longer than m + 2 samples", key="m")
    flat = a.reshape(-1, a.shape[-1])
    sd = flat.std(axis=1)
    tol = np.full(len(flat), float(r)) if r_absolute else float(r) * sd
    ok = (sd > 0) & (tol > 0)
    out = np.full(len(flat), np.nan)
    todo = np.flatnonzero(ok)

    def one(k):
        return _match_counts(flat[k], m, float(tol[k]))

    # two series at once when there are several long ones: the k-d tree counts of series
    # beyond PAIR_LIST_MAX run without the GIL on two cores; the bit-set counts of shorter
    # ones took more CPU in two threads and were no faster on a loaded machine (one thread
    # each). The counts, and so the values, do not depend on it
    long = a.shape[-1] - m > PAIR_LIST_MAX
    workers = min(2, stage_threads()) if len(todo) > 1 and long else 1
    if workers > 1:
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=workers) as pool:
            counts = list(pool.map(one, todo))
    else:
        counts = [one(k) for k in todo]
    for k, (b, aa) in zip(todo, counts):
        out[k] = -math.log(aa / b) if aa > 0 and b > 0 else np.inf
    return out.reshape(a.shape[:-1]) if a.ndim > 1 else out[0]


def default_scales(n: int, n_scales: int = 16, smallest: int = 10) -> np.ndarray:
    """Window sizes for :func:`dfa`: ``n_scales`` log-spaced integers from ``smallest`` to
    N/4 samples, duplicates removed."""
    hi = n // 4
    if hi < smallest + 2:
        raise InputError(
            f"{n} samples are too few for DFA scales from {smallest} to N/4", key="scales"
        )
    return np.unique(np.round(np.geomspace(smallest, hi, n_scales)).astype(int))


def antropy_scales(n: int) -> np.ndarray:
    """The scales antropy's ``detrended_fluctuation`` uses: from 4 samples to N/10, each
    ``floor(4 * 1.2^i)`` that is larger than the previous one (for comparison)."""
    max_i = int(math.floor(math.log(0.1 * n / 4) / math.log(1.2)))
    out = [4]
    for i in range(max_i + 1):
        v = int(math.floor(4 * 1.2**i))
        if v > out[-1]:
            out.append(v)
    return np.array(out)


def dfa(x, scales=None, order: int = 1, return_fluctuation: bool = False):
    """Detrended fluctuation analysis exponent :math:`\\alpha` of each series (Peng et al.
    1994; module docstring). ``scales``: window sizes in samples (default
    :func:`default_scales`); ``order``: degree of the detrending polynomial.

    Returns alpha ``(...)``, or ``(alpha, scales, F (..., S))`` with ``return_fluctuation``."""
    a = _series(x)
    n = a.shape[-1]
    sc = default_scales(n) if scales is None else np.asarray(scales, dtype=int)
    if sc.ndim != 1 or len(sc) < 2 or sc.min() < order + 2 or sc.max() > n:
        raise InputError(
            f"scales must be at least two window sizes between {order + 2} and {n} samples",
            key="scales",
        )
    y = np.cumsum(a - a.mean(axis=-1, keepdims=True), axis=-1)
    fl = np.empty(a.shape[:-1] + (len(sc),))
    for j, w in enumerate(sc):
        k = n // w
        seg = y[..., : k * w].reshape(a.shape[:-1] + (k, w))
        t = np.arange(w, dtype=float)
        v = np.vander((t - t.mean()) / w, order + 1)  # (w, order + 1)
        q, _ = np.linalg.qr(v)
        resid = seg - (seg @ q) @ q.T  # projection off the polynomial
        fl[..., j] = np.sqrt((resid**2).mean(axis=(-2, -1)))
    lx = np.log(sc.astype(float))
    ly = np.log(fl)
    lxc = lx - lx.mean()
    alpha = ((ly - ly.mean(axis=-1, keepdims=True)) * lxc).sum(axis=-1) / (lxc**2).sum()
    return (alpha, sc, fl) if return_fluctuation else alpha
