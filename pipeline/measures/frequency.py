"""Frequency-domain sway measures from a Welch power spectrum (Prieto et al. 1996).

Pure functions on arrays. A series is ``(..., N)`` with time along the last axis; leading axes
are trials (or trials x axes), so a whole study is measured in one call. Positions in a unit u
give a power spectral density in u^2/Hz and powers in u^2.

The spectrum
------------
:func:`welch_spectrum` averages modified periodograms of overlapping segments (Welch 1967,
``scipy.signal.welch``, one-sided density). Every choice that changes the numbers is a
parameter, and :func:`spectrum_parameters` returns them as they were used, for the result:

``segment_s``  segment length, default 20 s: a 0.05 Hz resolution, enough to resolve
               Prieto's lower band edge of 0.15 Hz three bins in; a shorter segment smooths
               the spectrum and pushes the mean frequency up (below 1/segment_s nothing is
               resolved), the largest single influence on the mean and median frequency.
``overlap``    fraction of a segment shared with the next, default 0.5.
``window``     taper, default ``"hann"``.
``detrend``    per segment, default ``"constant"`` (mean removed); ``"linear"`` also removes
               a drift, which lowers the power below 1/segment_s.
``band``       the frequencies the measures integrate over, default 0.15-5 Hz (Prieto et
               al. 1996: below 0.15 Hz a 30 s record holds too few cycles, above 5 Hz lies
               little sway power and mostly noise).

The measures
------------
With :math:`G(f)` the one-sided density and the spectral moments over the band
:math:`\\mu_k = \\sum_{f \\in band} f^k G(f)\\, \\Delta f` (rectangle rule on the Welch bins;
Prieto et al. 1996):

- total power :math:`\\mu_0` (POWER);
- mean frequency :math:`\\mu_1 / \\mu_0`, the spectral centroid (not Prieto's time-domain
  "mean frequency" MFREQ, mean velocity / (2 pi mean distance): a different number,
  see :func:`rotational_mean_frequency`);
- 50 % and 95 % power frequency: the frequency below which 50 % (median) and 95 % of the
  band's power lie, linearly interpolated in the cumulative power with each bin's power placed
  between its edges (f_k +- Delta f / 2), so the result is not quantised to the bin spacing;
- centroidal frequency :math:`\\sqrt{\\mu_2/\\mu_0}` (CFREQ);
- frequency dispersion :math:`\\sqrt{1 - \\mu_1^2 / (\\mu_0 \\mu_2)}` (FREQD; 0 for a
  pure tone, larger for a broad spectrum);
- band powers :math:`\\sum_{f \\in [lo, hi)} G(f)\\,\\Delta f` for named bands (default 0-0.5,
  0.5-2 and 2-5 Hz, the low / medium / high bands of posturography, e.g. Quijoux et al. 2021).

References
----------
Prieto, T. E., Myklebust, J. B., Hoffmann, R. G., Lovett, E. G., & Myklebust, B. M. (1996).
Measures of postural steadiness: differences between healthy young and elderly adults. IEEE
Trans. Biomed. Eng. 43(9), 956-966.
Welch, P. D. (1967). The use of fast Fourier transform for the estimation of power spectra.
IEEE Trans. Audio Electroacoust. 15(2), 70-73.
Quijoux, F., Nicolaï, A., Chairi, I., et al. (2021). A review of center of pressure (COP)
variables to quantify standing balance in elderly people. Physiol. Rep. 9(22), e15067.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from ..lazy import module

if TYPE_CHECKING:
    from scipy import signal as ssig
else:
    ssig = module("scipy.signal", __name__, "ssig")  # imported on first use

from ..errors import InputError

__all__ = [
    "DEFAULT_BANDS",
    "welch_spectrum",
    "spectrum_parameters",
    "spectral_moments",
    "power_frequency",
    "frequency_measures",
    "sway_frequency_measures",
    "rotational_mean_frequency",
]

#: named bands (Hz) whose power is reported; [lo, hi)
DEFAULT_BANDS = {"low": (0.0, 0.5), "medium": (0.5, 2.0), "high": (2.0, 5.0)}


def _check_rate(rate_hz) -> float:
    try:
        r = float(rate_hz)
    except (TypeError, ValueError):
        raise InputError(f"rate_hz must be a number, got {rate_hz!r}", key="rate_hz") from None
    if not math.isfinite(r) or r <= 0:
        raise InputError(
            f"rate_hz must be a positive finite number, got {rate_hz!r}", key="rate_hz"
        )
    return r


def _check_band(band, rate: float, resolution_hz: float) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in band)
    except (TypeError, ValueError):
        raise InputError(
            f"band must be two frequencies [low, high] in Hz, got {band!r}", key="band"
        ) from None
    if not (0 <= lo < hi):
        raise InputError(f"band must satisfy 0 <= low < high, got {band!r}", key="band")
    if hi > rate / 2 + 1e-12:
        raise InputError(
            f"band upper edge {hi:g} Hz is above the Nyquist frequency "
            f"{rate / 2:g} Hz of data sampled at {rate:g} Hz",
            key="band",
        )
    if hi - lo < resolution_hz:
        raise InputError(
            f"band {lo:g}-{hi:g} Hz is narrower than the spectral resolution "
            f"{resolution_hz:g} Hz; lengthen segment_s",
            key="band",
        )
    return lo, hi


def spectrum_parameters(
    rate_hz,
    n_samples: int,
    segment_s: float = 20.0,
    overlap: float = 0.5,
    window: str = "hann",
    detrend: str = "constant",
) -> dict:
    """The Welch parameters as applied to ``n_samples`` at ``rate_hz``.

    The segment is ``round(segment_s * rate_hz)`` samples, shortened to the series when the
    series is shorter (then ``segment_s_used`` says so). Returns ``{"rate_hz", "segment_s",
    "segment_s_used", "nperseg", "noverlap", "overlap", "window", "detrend",
    "resolution_hz", "n_segments"}``.
    """
    rate = _check_rate(rate_hz)
    if not (0 <= float(overlap) < 1):
        raise InputError(f"overlap must be in [0, 1), got {overlap!r}", key="overlap")
    if detrend not in ("constant", "linear", False):
        raise InputError(
            f"detrend must be 'constant', 'linear' or false, got {detrend!r}", key="detrend"
        )
    if not float(segment_s) > 0:
        raise InputError(f"segment_s must be positive, got {segment_s!r}", key="segment_s")
    n = int(n_samples)
    if n < 8:
        raise InputError(f"{n} samples are too few for a spectrum", key="positions")
    nper = min(n, max(8, int(round(float(segment_s) * rate))))
    nover = int(math.floor(float(overlap) * nper))
    step = nper - nover
    return {
        "rate_hz": rate,
        "segment_s": float(segment_s),
        "segment_s_used": nper / rate,
        "nperseg": nper,
        "noverlap": nover,
        "overlap": float(overlap),
        "window": window,
        "detrend": detrend,
        "resolution_hz": rate / nper,
        "n_segments": 1 + (n - nper) // step,
    }


def welch_spectrum(
    x,
    rate_hz,
    segment_s: float = 20.0,
    overlap: float = 0.5,
    window: str = "hann",
    detrend: str = "constant",
):
    """One-sided Welch power spectral density of ``x`` (``(..., N)``, time last).

    :math:`G(f_k) = \\frac{2}{f_s \\sum_n w_n^2} \\frac1K \\sum_{s=1}^{K}
    \\bigl|\\sum_n w_n x_{s,n} e^{-2\\pi i k n / L}\\bigr|^2` for the K segments of L samples
    (Welch 1967; ``scipy.signal.welch`` with ``scaling="density"``), so that
    :math:`\\sum_k G(f_k)\\Delta f` is the variance of the (detrended) series. Returns
    ``(freqs_hz (F,), psd (..., F))`` in input unit squared per Hz. Non-finite input is an
    error: interpolate or drop gaps before.
    """
    a = np.asarray(x, dtype=float)
    if a.ndim < 1:
        raise InputError("x must have a time axis", key="positions")
    if not np.isfinite(a).all():
        raise InputError(
            "the series holds non-finite values; a spectrum needs gap-free data", key="positions"
        )
    p = spectrum_parameters(rate_hz, a.shape[-1], segment_s, overlap, window, detrend)
    # scipy-stubs 1.17 types detrend as Literal['literal', 'constant', False] (sic: 'linear')
    f, g = ssig.welch(  # type: ignore[call-overload]
        a,
        fs=p["rate_hz"],
        window=window,
        nperseg=p["nperseg"],
        noverlap=p["noverlap"],
        detrend=detrend,
        scaling="density",
        axis=-1,
    )
    return f, g


def _eps(f) -> float:
    """Tolerance for band edges: a bin within 1e-6 of a bin width of an edge is on it (a rate
    estimated from time stamps, 30.0000000000001 Hz, must not drop the 5 Hz bin)."""
    return 1e-6 * (f[1] - f[0]) if len(f) > 1 else 0.0


def _in_band(freqs, lo, hi):
    f = np.asarray(freqs, dtype=float)
    e = _eps(f)
    return (f >= lo - e) & (f <= hi + e)


def spectral_moments(freqs, psd, band=(0.15, 5.0), orders=(0, 1, 2)) -> dict:
    """Spectral moments :math:`\\mu_k = \\sum_{f \\in band} f^k G(f)\\,\\Delta f` (Prieto 1996), band edges inclusive. Returns ``{k: array (...)}``."""
    f = np.asarray(freqs, dtype=float)
    g = np.asarray(psd, dtype=float)
    df = f[1] - f[0]
    m = _in_band(f, *band)
    fb, gb = f[m], g[..., m]
    return {k: (gb * fb**k).sum(axis=-1) * df for k in orders}


def power_frequency(freqs, psd, fraction: float, band=(0.15, 5.0)) -> np.ndarray:
    """Frequency below which ``fraction`` of the band's power lies (50 %: median frequency,
    95 %: the 95 % power frequency; Prieto 1996).

    Each bin's power :math:`G(f_k)\\Delta f` is spread evenly over ``[f_k - df/2, f_k + df/2]``
    (clipped to the band), and the cumulative power is interpolated linearly, so the result is
    continuous rather than a bin centre."""
    if not (0 < float(fraction) < 1):
        raise InputError(f"fraction must be in (0, 1), got {fraction!r}", key="fraction")
    f = np.asarray(freqs, dtype=float)
    g = np.asarray(psd, dtype=float)
    lo, hi = float(band[0]), float(band[1])
    df = f[1] - f[0]
    m = _in_band(f, lo, hi)
    fb, gb = f[m], g[..., m]
    edges = np.concatenate([[max(lo, fb[0] - df / 2)], np.minimum(fb + df / 2, hi)])
    width = np.diff(edges)
    cum = np.concatenate([np.zeros(gb.shape[:-1] + (1,)), np.cumsum(gb * width, axis=-1)], axis=-1)
    target = cum[..., -1:] * float(fraction)
    flat = cum.reshape(-1, cum.shape[-1])
    tg = target.reshape(-1)
    out = np.array([np.interp(t, c, edges) if c[-1] > 0 else np.nan for t, c in zip(tg, flat)])
    return out.reshape(cum.shape[:-1]) if cum.ndim > 1 else out[0]


def frequency_measures(freqs, psd, band=(0.15, 5.0), bands=None) -> dict:
    """The frequency-domain measures of a spectrum ``(freqs (F,), psd (..., F))``.

    Keys: ``total_power`` (:math:`\\mu_0`), ``mean_frequency_hz`` (:math:`\\mu_1/\\mu_0`),
    ``median_frequency_hz`` (50 % power), ``power_frequency_95_hz``,
    ``centroidal_frequency_hz`` (:math:`\\sqrt{\\mu_2/\\mu_0}`), ``frequency_dispersion``
    (:math:`\\sqrt{1 - \\mu_1^2/(\\mu_0\\mu_2)}`, unitless), and ``power_<name>`` per band of
    ``bands`` (default :data:`DEFAULT_BANDS`; integrated regardless of ``band``). Powers are
    in input unit squared; see the module docstring for the references.
    """
    bands = DEFAULT_BANDS if bands is None else bands
    mu = spectral_moments(freqs, psd, band)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = {
            "total_power": mu[0],
            "mean_frequency_hz": mu[1] / mu[0],
            "median_frequency_hz": power_frequency(freqs, psd, 0.5, band),
            "power_frequency_95_hz": power_frequency(freqs, psd, 0.95, band),
            "centroidal_frequency_hz": np.sqrt(mu[2] / mu[0]),
            "frequency_dispersion": np.sqrt(np.clip(1 - mu[1] ** 2 / (mu[0] * mu[2]), 0, None)),
        }
    f = np.asarray(freqs, dtype=float)
    g = np.asarray(psd, dtype=float)
    df = f[1] - f[0]
    e = _eps(f)
    for name, (lo, hi) in bands.items():
        m = (f >= lo - e) & (f < hi - e)
        out[f"power_{name}"] = g[..., m].sum(axis=-1) * df
    return out


def sway_frequency_measures(
    positions,
    rate_hz,
    segment_s: float = 20.0,
    overlap: float = 0.5,
    window: str = "hann",
    detrend: str = "constant",
    band=(0.15, 5.0),
    bands=None,
) -> tuple[dict, dict]:
    """Frequency measures of the medio-lateral (x), antero-posterior (y) and radial-distance
    series of horizontal-plane positions ``(..., N, 2|3)``.

    The radial distance is :math:`RD_i = \\sqrt{ML_i^2 + AP_i^2}` of the mean-removed series
    (Prieto 1996); its spectrum is of RD with its own mean removed by ``detrend``.
    Returns ``(measures, parameters)``: measures keyed ``<measure>_<ml|ap|rd>`` (arrays over
    the leading axes), and the parameters as used (:func:`spectrum_parameters` plus ``band``
    and ``bands``), which belong in the result next to the numbers.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim < 2 or p.shape[-1] not in (2, 3):
        raise InputError(
            f"positions must be (..., N, 2) or (..., N, 3); got shape {p.shape}", key="positions"
        )
    c = p[..., :2] - p[..., :2].mean(axis=-2, keepdims=True)
    series = {"ml": c[..., 0], "ap": c[..., 1], "rd": np.sqrt((c**2).sum(axis=-1))}
    par = spectrum_parameters(rate_hz, p.shape[-2], segment_s, overlap, window, detrend)
    lo, hi = _check_band(band, par["rate_hz"], par["resolution_hz"])
    bands = DEFAULT_BANDS if bands is None else dict(bands)
    out = {}
    for axis, s in series.items():
        f, g = welch_spectrum(s, par["rate_hz"], segment_s, overlap, window, detrend)
        for k, v in frequency_measures(f, g, (lo, hi), bands).items():
            out[f"{k}_{axis}"] = v
    par.update(
        {"band_hz": [lo, hi], "bands_hz": {k: [float(a), float(b)] for k, (a, b) in bands.items()}}
    )
    return out, par


def rotational_mean_frequency(positions, rate_hz) -> np.ndarray:
    """Prieto's time-domain mean frequency MFREQ (Prieto 1996): the rotational
    frequency, in Hz, of a point travelling the mean velocity around a circle of radius the
    mean distance, :math:`MFREQ = MVELO / (2\\pi \\cdot MDIST)`.

    Prieto writes it for the resultant path; it is reported beside the spectral
    mean frequency because the two are often confused (they differ by a factor that depends
    on the shape of the spectrum)."""
    from .sway import mean_distance, mean_velocity

    with np.errstate(divide="ignore", invalid="ignore"):
        return mean_velocity(positions, rate_hz) / (2 * np.pi * mean_distance(positions))
