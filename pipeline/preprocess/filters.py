"""Preprocessing filters for tracker samples: spikes, resampling, low-pass, trial window,
quaternion hygiene. Every repaired or dropped sample is counted and flagged.

Each function returns the processed arrays together with what it changed, so nothing is
silent. Batched functions take ``(..., N, D)`` arrays with time along axis ``-2``.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy import ndimage, signal

from ..errors import InputError
from ..geometry.quaternion import quat_continuous
from ..ingest.recording import Flag

__all__ = [
    "hampel",
    "resample_uniform",
    "butterworth_lowpass",
    "quaternion_lowpass",
    "trial_window",
    "quaternion_hygiene",
    "is_uniform",
    "MAD_SCALE",
]

#: consistency constant of the median absolute deviation for normal data, 1 / Φ⁻¹(3/4)
MAD_SCALE = 1.482602218505602


def hampel(x, window: int, n_sigmas: float = 3.0, min_deviation: float = 0.0):
    r"""Hampel identifier: replace spikes by the running median.

    Parameters
    ----------
    x : (..., N, D) or (N,) array
        Series with time along axis -2 (or a 1-D series); each column is tested separately.
    window : int
        Half-width k of the window in samples (the window is ``2k + 1`` samples; at a rate of
        f_s Hz it spans ``(2k + 1) / f_s`` seconds). Edges use the nearest sample (``mode =
        "nearest"``).
    n_sigmas : float
        Threshold t in robust standard deviations.
    min_deviation : float
        Smallest deviation from the running median that counts as a spike, in the unit of x.
        Needed for quantised tracker output, where the running MAD is often exactly 0 and any
        one-step change would otherwise be a "spike".

    Returns
    -------
    cleaned : array like ``x``
    spikes : bool array of shape ``x.shape[:-1]`` (any column of the sample was replaced)

    Notes
    -----
    With the running median :math:`m_i = \mathrm{median}_{|j-i| \le k} x_j` and the running
    scale :math:`S_i = 1.4826\, \mathrm{median}_{|j-i| \le k} |x_j - m_j|` (the MAD of the
    residuals from the running median, which needs two median filters and no window copies),
    sample i is a spike when :math:`|x_i - m_i| > \max(t S_i, d_{min})` and is replaced by
    :math:`m_i`. Both medians are ``scipy.ndimage.median_filter`` along time. (Pearson's original scale takes
    :math:`|x_j - m_i|`; on a smooth series the two agree to first order.)

    References
    ----------
    Pearson, R. K. (2002). Outliers in process modeling and identification. IEEE Trans. Control
    Syst. Technol. 10(1), 55-63.
    """
    a = np.asarray(x, dtype=float)
    one_d = a.ndim == 1
    if one_d:
        a = a[:, None]
    k = int(window)
    if k < 1:
        raise InputError(
            f"Hampel window half-width must be >= 1 sample, got {window}",
            key="preprocess.spike_window_s",
        )
    med = _running_median(a, k)
    mad = _running_median(np.abs(a - med), k)
    s = MAD_SCALE * mad
    bad = np.abs(a - med) > np.maximum(n_sigmas * s, float(min_deviation))
    bad &= np.isfinite(a)
    out = np.where(bad, med, a)
    spikes = bad.any(axis=-1)
    if one_d:
        return out[:, 0], spikes
    return out, spikes


def _running_median(a: np.ndarray, k: int) -> np.ndarray:
    """Running median over 2k+1 samples along axis -2 with nearest-sample edges.

    Every series is padded with k copies of its end samples and all series are laid end to
    end, so one 1-D ``scipy.ndimage.median_filter`` call serves the whole batch (no window
    ever reaches into a neighbouring series).
    """
    x = np.moveaxis(a, -2, -1)  # (..., D, N)
    n = x.shape[-1]
    pad = [(0, 0)] * (x.ndim - 1) + [(k, k)]
    xp = np.pad(x, pad, mode="edge")
    flat = np.ascontiguousarray(xp).reshape(-1)
    m = ndimage.median_filter(flat, size=2 * k + 1, mode="nearest").reshape(xp.shape)
    return np.moveaxis(m[..., k : k + n], -1, -2)


def is_uniform(t_s, rel_tol: float = 0.01) -> bool:
    """True when every step of ``t_s`` is within ``rel_tol`` of the median step."""
    t = np.asarray(t_s, dtype=float)
    if len(t) < 3:
        return True
    dt = np.diff(t)
    med = np.median(dt)
    return bool(med > 0 and np.all(np.abs(dt - med) <= rel_tol * med))


def _check_resampling(t: np.ndarray, rate_hz) -> None:
    """The inputs both resamplers refuse: fewer than two or non-increasing timestamps, a rate
    that is not positive (named by ``preprocess.resample_hz``)."""
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise InputError(
            "resampling needs >= 2 strictly increasing timestamps", key="preprocess.resample_hz"
        )
    if not rate_hz or rate_hz <= 0:
        raise InputError(
            f"resample rate must be > 0 Hz, got {rate_hz!r}", key="preprocess.resample_hz"
        )


def resample_uniform(
    t_s,
    values,
    rate_hz: float,
    flags=None,
    t_start: float | None = None,
    t_end: float | None = None,
    quaternion_columns=None,
    snap_fraction: float = 0.01,
):
    """Linear interpolation of an irregular series onto a uniform grid at ``rate_hz``.

    Parameters
    ----------
    t_s : (N,) strictly increasing times (duplicate or backward stamps must be removed first).
    values : (N, D) array.
    flags : (N,) uint16, optional
        Source flags; each new sample carries the OR of its two bracketing samples' flags.
    quaternion_columns : slice or list, optional
        Columns holding a scalar-first quaternion: interpolated linearly and renormalised
        (normalised linear interpolation, nlerp, accurate to second order for the small steps
        between tracker samples). Make the series sign-continuous first.
    snap_fraction : float
        A grid time within ``snap_fraction / rate_hz`` of a source timestamp takes that
        sample's value unchanged (default 1 % of the sample interval). Trackers write
        timestamps rounded to a few decimals (Motive: 1 µs, so 120 Hz steps read 0.008333 /
        0.008334 s); snapping keeps such samples as measured instead of interpolating every one
        of them by a fraction of the rounding error. Only gaps (dropped frames) and truly
        irregular samples are interpolated.

    Returns
    -------
    t_new, values_new, flags_new, n_interpolated
        ``t_new = t_start + i / rate_hz`` for ``t_start <= t <= t_end`` (default: the source
        span); a new sample that does not coincide (within ``snap_fraction / rate_hz``) with a
        source sample is interpolated and flagged INTERPOLATED; ``n_interpolated`` counts them.
    """
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if v.ndim == 1:
        v = v[:, None]
    _check_resampling(t, rate_hz)
    t0 = t[0] if t_start is None else max(float(t_start), t[0])
    t1 = t[-1] if t_end is None else min(float(t_end), t[-1])
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    tn = t0 + np.arange(n) / rate_hz
    j = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 2)
    tj, tj1 = t[j], t[j + 1]
    vj, vj1 = v[j], v[j + 1]
    frac = (tn - tj) / (tj1 - tj)
    out = vj + (vj1 - vj) * frac[:, None]
    snap = max(float(snap_fraction) / float(rate_hz), 1e-9)
    # a grid time at (or within the snapping tolerance of) a source sample takes its value
    hit0 = np.abs(tn - tj) <= snap
    hit1 = ~hit0 & (np.abs(tn - tj1) <= snap)
    exact = hit0 | hit1
    np.copyto(out, vj, where=hit0[:, None])
    np.copyto(out, vj1, where=hit1[:, None])
    if quaternion_columns is not None:
        q = out[:, quaternion_columns]
        nrm = np.linalg.norm(q, axis=1, keepdims=True)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[:, quaternion_columns] = q / nrm
    if flags is None:
        fl = np.zeros(n, np.uint16)
    else:
        f = np.asarray(flags, dtype=np.uint16)
        fl = np.where(hit0, f[j], np.where(hit1, f[j + 1], f[j] | f[j + 1])).astype(np.uint16)
    fl[~exact] |= np.uint16(Flag.INTERPOLATED)
    return tn, out, fl, int((~exact).sum())


def butterworth_lowpass(x, rate_hz: float, cutoff_hz: float, order: int = 4):
    """Zero-phase Butterworth low-pass along time (axis -2 of ``(..., N, D)``, or a 1-D series).

    Designed with ``scipy.signal.butter(order, cutoff_hz, fs=rate_hz)`` and applied forwards
    and backwards with ``scipy.signal.filtfilt`` (default odd padding of 3·max(len(a), len(b))
    samples), so there is no phase lag; the effective magnitude response is the square of the
    design's (order doubled, -6 dB at the cutoff).
    """
    a = np.asarray(x, dtype=float)
    if not (0 < cutoff_hz < rate_hz / 2):
        raise InputError(
            f"low-pass cutoff {cutoff_hz} Hz must lie between 0 and the Nyquist "
            f"frequency {rate_hz / 2:g} Hz",
            key="preprocess.lowpass_hz",
        )
    b, aa = _butter_low(int(order), float(cutoff_hz), float(rate_hz))
    axis = 0 if a.ndim == 1 else a.ndim - 2
    return signal.filtfilt(b, aa, a, axis=axis)


@functools.lru_cache(maxsize=32)
def _butter_low(order: int, cutoff_hz: float, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """``scipy.signal.butter(order, cutoff_hz, fs=rate_hz)`` low-pass coefficients, designed
    once per (order, cutoff, rate): a study filters every group of trials with one design.
    The arrays are read-only (shared by every call)."""
    b, a = signal.butter(order, cutoff_hz, btype="low", fs=rate_hz)
    b.flags.writeable = False
    a.flags.writeable = False
    return b, a


#: largest rotation (rad) of a sample from its series' mean orientation that
#: :func:`quaternion_lowpass` accepts: the rotation vectors it filters wrap at pi
QUATERNION_LOWPASS_MAX_RAD = np.radians(170.0)


def quaternion_lowpass(q, rate_hz: float, cutoff_hz: float, order: int = 4):
    """Zero-phase Butterworth low-pass of unit-quaternion series, ``(..., N, 4)``, scalar first.

    Quaternions are not filtered component-wise (the result would leave the unit sphere and
    mix the two signs of one rotation). Per series, with ``m`` the mean orientation (the
    normalised sum of the sign-aligned samples, the chordal L2 mean):

    1. ``r_i = log(m* ⊗ q_i)``: each sample as a rotation vector about ``m`` (radians,
       ``|r_i| = 2 atan2(|v_i|, w_i)`` with the sign chosen so ``w_i >= 0``);
    2. ``r_i`` low-passed as a position would be (:func:`butterworth_lowpass`, same design);
    3. ``q_i = m ⊗ exp(r_i)``.

    For the small rotations of head aiming (a few degrees about the mean) this is the linear
    filter of the angles; a constant series is returned unchanged. A sample more than 170 deg
    from the mean (where rotation vectors wrap) is an error.
    """
    qa = np.asarray(q, dtype=float)
    if qa.shape[-1] != 4 or qa.ndim < 2:
        raise InputError(
            f"expected quaternions (..., N, 4), got shape {qa.shape}", key="quaternion"
        )
    # sign-align every sample with the first of its series, then the chordal mean
    s0 = np.sign(np.einsum("...nk,...k->...n", qa, qa[..., 0, :]))
    s0[s0 == 0] = 1.0
    aligned = qa * s0[..., None]
    m = aligned.sum(axis=-2)
    m /= np.linalg.norm(m, axis=-1, keepdims=True)
    # d = m* (x) aligned and the rest component by component (the products and sums of
    # quat_multiply, the norms' squares added in order): no (..., N, 4) stacks in between
    mw, mx, my, mz = (m[..., i, None] for i in range(4))
    cx, cy, cz = -mx, -my, -mz  # quat_conjugate(m)
    bw, bx, by, bz = (aligned[..., i] for i in range(4))
    d0 = mw * bw - cx * bx - cy * by - cz * bz
    d1 = mw * bx + cx * bw + cy * bz - cz * by
    d2 = mw * by - cx * bz + cy * bw + cz * bx
    d3 = mw * bz + cx * by - cy * bx + cz * bw
    del bw, bx, by, bz, aligned
    flip = np.where(d0 < 0, -1.0, 1.0)
    d0 *= flip
    d1 *= flip
    d2 *= flip
    d3 *= flip
    sv = np.sqrt((d1 * d1 + d2 * d2) + d3 * d3)
    ang = 2.0 * np.arctan2(sv, d0)
    if np.nanmax(ang, initial=0.0) > QUATERNION_LOWPASS_MAX_RAD:
        raise InputError(
            f"an orientation lies {np.degrees(np.nanmax(ang)):.0f} deg from its trial's mean "
            "orientation; the orientation low-pass needs them within 170 deg",
            key="preprocess.lowpass_orientation",
        )
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(sv > 1e-12, ang / np.where(sv > 0, sv, 1.0), 2.0)
    rv = np.empty(qa.shape[:-1] + (3,))
    rv[..., 0] = d1 * k
    rv[..., 1] = d2 * k
    rv[..., 2] = d3 * k
    del d0, d1, d2, d3, sv, ang, k
    r = butterworth_lowpass(rv, rate_hz, cutoff_hz, order)
    del rv
    r0, r1, r2 = r[..., 0], r[..., 1], r[..., 2]
    a = np.sqrt((r0 * r0 + r1 * r1) + r2 * r2)
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc = np.where(a > 1e-12, np.sin(a / 2) / np.where(a > 0, a, 1.0), 0.5)
    ew, ex, ey, ez = np.cos(a / 2), r0 * sinc, r1 * sinc, r2 * sinc
    # out = m (x) e, each sample then back in the hemisphere of its input (the series stays
    # sign-continuous)
    out = np.empty(qa.shape)
    out[..., 0] = (mw * ew - mx * ex - my * ey - mz * ez) * s0
    out[..., 1] = (mw * ex + mx * ew + my * ez - mz * ey) * s0
    out[..., 2] = (mw * ey - mx * ez + my * ew + mz * ex) * s0
    out[..., 3] = (mw * ez + mx * ey - my * ex + mz * ew) * s0
    return out


def trial_window(t_s, start_s: float, end_s: float):
    """Mask of the samples in the trial window ``start_s <= t < end_s`` and the count outside.

    The thesis analyses the 30 s of each trial (ch. 6.1.1); samples before or after are
    dropped and counted.
    """
    t = np.asarray(t_s, dtype=float)
    if end_s <= start_s:
        raise InputError(
            f"trial window end {end_s} s must be after its start {start_s} s",
            key="preprocess.trial_window_s",
        )
    keep = (t >= start_s - 1e-9) & (t < end_s - 1e-9)
    return keep, int((~keep).sum())


def quaternion_hygiene(q, tol: float = 1e-6):
    """Renormalise quaternions and make a series sign-continuous (one hemisphere).

    Returns ``(q_clean, changed_mask, n_renormalised, n_flipped)``: rows whose norm differed
    from 1 by more than ``tol`` are renormalised; rows negated by
    :func:`pipeline.geometry.quat_continuous` are flipped (q and -q are the same rotation, so
    only the representation changes). ``changed_mask`` marks both, for the RENORMALISED flag.
    """
    q = np.asarray(q, dtype=float)
    nrm = np.linalg.norm(q, axis=-1)
    renorm = np.isfinite(nrm) & (np.abs(nrm - 1.0) > tol)
    with np.errstate(invalid="ignore", divide="ignore"):
        qn = q / nrm[..., None]
    qc = quat_continuous(qn)
    flipped = np.isfinite(qn).all(axis=-1) & (
        np.sign(
            qc[..., 0] * qn[..., 0]
            + qc[..., 1] * qn[..., 1]
            + qc[..., 2] * qn[..., 2]
            + qc[..., 3] * qn[..., 3]
        )
        < 0
    )
    return qc, renorm | flipped, int(renorm.sum()), int(flipped.sum())


# --- the same steps on separate columns -------------------------------------------------
# One trial's components as 1-D arrays: every operation is elementwise, where the functions
# above reduce over a short trailing axis (norm, all, einsum) or gather whole rows, which
# costs numpy several times more per value. The arithmetic of each value is the same.


def _norm4(a, b, c, d):
    """``np.linalg.norm`` of the rows ``(a, b, c, d)``: it squares and adds them in order
    (checked bit for bit in tests/test_preprocess.py)."""
    return np.sqrt(((a * a + b * b) + c * c) + d * d)


def quaternion_hygiene_columns(w, x, y, z, tol: float = 1e-6):
    """:func:`quaternion_hygiene` of one series given as its four components (1-D arrays),
    with the same result bit for bit: ``([w, x, y, z] clean, changed_mask, n_renormalised,
    n_flipped)``."""
    nrm = _norm4(w, x, y, z)
    renorm = np.isfinite(nrm) & (np.abs(nrm - 1.0) > tol)
    with np.errstate(invalid="ignore", divide="ignore"):
        qn = [w / nrm, x / nrm, y / nrm, z / nrm]
    qc = _continuous_columns(qn)
    flipped = (
        np.isfinite(qn[0]) & np.isfinite(qn[1]) & np.isfinite(qn[2]) & np.isfinite(qn[3])
    ) & (np.sign(qc[0] * qn[0] + qc[1] * qn[1] + qc[2] * qn[2] + qc[3] * qn[3]) < 0)
    return qc, renorm | flipped, int(np.count_nonzero(renorm)), int(np.count_nonzero(flipped))


def _continuous_columns(q: list) -> list:
    """:func:`pipeline.geometry.quat_continuous` of one series given as its four columns.

    The sign of each step is that of the dot product of consecutive usable samples; a dot
    product within 1e-9 of zero (where the order of the additions could decide the sign) is
    taken from ``np.einsum`` as there, the others from the sum in order."""
    n = len(q[0])
    if n < 2:
        return [a.copy() for a in q]
    ok = ~(np.isnan(q[0]) | np.isnan(q[1]) | np.isnan(q[2]) | np.isnan(q[3]))
    if ok.all():
        v = q
    else:
        idx = np.flatnonzero(ok)
        if len(idx) < 2:
            return [a.copy() for a in q]
        v = [a[idx] for a in q]
    d = ((v[0][1:] * v[0][:-1] + v[1][1:] * v[1][:-1]) + v[2][1:] * v[2][:-1]) + v[3][1:] * v[3][
        :-1
    ]
    near = np.flatnonzero(~(np.abs(d) > 1e-9))
    if len(near):
        rows = np.column_stack(v)
        d[near] = np.einsum("ij,ij->i", rows[near + 1], rows[near])
    s = np.concatenate([[1.0], np.cumprod(np.where(d < 0, -1.0, 1.0))])
    if ok.all():
        return [a * s for a in q]
    out = [a.copy() for a in q]
    for o, a in zip(out, v):
        o[idx] = a * s
    return out


def resample_uniform_columns(
    t_s: np.ndarray,
    columns: list,
    rate_hz: float,
    flags: np.ndarray,
    quaternion_columns: slice | None = None,
    snap_fraction: float = 0.01,
):
    """:func:`resample_uniform` over the whole series of 1-D ``columns`` (one array each),
    with the same result bit for bit: ``(t_new, [column_new, ...], flags_new,
    n_interpolated)``. ``quaternion_columns`` selects four of the columns (scalar first)."""
    t = t_s
    _check_resampling(t, rate_hz)
    t0, t1 = t[0], t[-1]
    n = int(np.floor((t1 - t0) * rate_hz + 1e-9)) + 1
    tn = t0 + np.arange(n) / rate_hz
    j = np.clip(np.searchsorted(t, tn, side="right") - 1, 0, len(t) - 2)
    j1 = j + 1
    tj, tj1 = t.take(j), t.take(j1)
    snap = max(float(snap_fraction) / float(rate_hz), 1e-9)
    hit0 = np.abs(tn - tj) <= snap
    hit1 = ~hit0 & (np.abs(tn - tj1) <= snap)
    exact = hit0 | hit1
    # most grid times fall on a source sample (hit0): only the others are computed, by the
    # same expressions as resample_uniform, value by value
    s1 = np.flatnonzero(hit1)
    si = np.flatnonzero(~exact)
    ji, ji1 = j.take(si), j1.take(si)
    ti = tj.take(si)
    frac = (tn.take(si) - ti) / (tj1.take(si) - ti)
    js1 = j1.take(s1)
    out = []
    for a in columns:
        o = a.take(j)
        vj, vj1 = a.take(ji), a.take(ji1)
        o[si] = vj + (vj1 - vj) * frac
        o[s1] = a.take(js1)
        out.append(o)
    if quaternion_columns is not None:
        qs = out[quaternion_columns]
        nrm = _norm4(*qs)
        with np.errstate(invalid="ignore", divide="ignore"):
            out[quaternion_columns] = [a / nrm for a in qs]
    f = np.asarray(flags, dtype=np.uint16)
    fj, fj1 = f.take(j), f.take(j1)
    fl = np.where(hit0, fj, np.where(hit1, fj1, fj | fj1)).astype(np.uint16)
    fl[~exact] |= np.uint16(Flag.INTERPOLATED)
    return tn, out, fl, int(np.count_nonzero(~exact))
