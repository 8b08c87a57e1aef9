"""Stochastic model of head translation during quiet standing (postural sway).

The head (or centre of pressure) wanders about a mean position as the sum of

* a **slow** component: white noise through a 2nd-order Butterworth low-pass at
  ``slow_corner_hz`` (most power below 1 Hz; thesis 3.3.1, the inverted-pendulum sway of the
  ankles), which sets the *spread* (Distance from Center Point);
* a **fast** component: white noise through a low-pass at ``fast_corner_hz`` which adds little
  spread but most of the *Sway Path* (the accumulated distance);
* a **breathing** component: a sinusoid of the subject's breathing rate along the
  anterior-posterior axis (thesis 7.1.1 mentions compensation for breathing and heartbeat).

Each component is scaled by its stationary standard deviation per axis (ML = x, AP = y,
vertical = z of the RAS world frame), AP larger than ML (thesis 7.1.1: "pronounced in the
anterior-posterior direction"). A viewing condition multiplies the spread and the path
(``spread`` scales the slow component, ``path`` the fast one); a *settling envelope*
``a(t) = 1 + depth ((t - t*) / t*)^2`` multiplies the whole deviation so precision is best at
``t* = 13.5 s`` (Paper I: best 12-15 s into a 30 s recording).

Everything is vectorised over trials: one ``numpy.random.Generator`` per trial draws that
trial's noise, then one filter call runs over the stacked array, so the bytes of a trial do
not depend on which other trials are simulated with it.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

__all__ = [
    "SwayModel",
    "sway_trajectories",
    "settling_envelope",
    "lowpass_noise",
    "sway_path",
    "distance_from_center_point",
]

#: seconds of filter run-in discarded before each trial (steady state of the low-pass)
RUN_IN_S = 20.0


@dataclass
class SwayModel:
    """Population sway parameters (metres, hertz). Defaults: see ``studies/*/study.toml``.

    Attributes
    ----------
    slow_sd_m, fast_sd_m : (3,) ML, AP, vertical stationary SD of the slow / fast component.
    slow_corner_hz, fast_corner_hz : low-pass corners.
    breathing_m : AP amplitude of the breathing sinusoid; ``breathing_hz`` its mean rate and
        ``breathing_sd_hz`` the between-subject SD of the rate.
    subject_sd_log : SD of the log of the per-subject amplitude factor (subjects differ).
    """

    slow_sd_m: tuple = (0.004, 0.006, 0.0015)
    fast_sd_m: tuple = (0.0006, 0.0009, 0.0003)
    slow_corner_hz: float = 0.15
    fast_corner_hz: float = 1.2
    breathing_m: float = 0.0005
    breathing_hz: float = 0.25
    breathing_sd_hz: float = 0.03
    subject_sd_log: float = 0.25
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_config(cls, cfg: dict) -> SwayModel:
        keys = {k: v for k, v in cfg.items() if k in cls.__dataclass_fields__ and k != "extra"}
        for k in ("slow_sd_m", "fast_sd_m"):
            if k in keys:
                keys[k] = tuple(float(v) for v in keys[k])
        return cls(**keys)


def lowpass_noise(white: np.ndarray, fs_hz: float, corner_hz: float, order: int = 2) -> np.ndarray:
    """Unit-variance low-pass noise from white noise along axis 1.

    ``y = lfilter(b, a, w) / sqrt(sum h_k^2)`` with ``(b, a)`` a Butterworth low-pass and
    ``h`` its impulse response, so the stationary variance of ``y`` is 1 for unit white ``w``
    (Parseval). The caller discards a run-in so the output is stationary.
    """
    b, a, gain = _unit_lowpass(order, float(corner_hz), float(fs_hz))
    return signal.lfilter(b, a, white, axis=1) / gain


@functools.lru_cache(maxsize=64)
def _unit_lowpass(order: int, corner_hz: float, fs_hz: float) -> tuple:
    """Butterworth ``(b, a)`` and the RMS gain ``sqrt(sum h_k^2)`` of its impulse response
    (computed once per filter: every trial of a study uses the same few)."""
    b, a = signal.butter(order, corner_hz, fs=fs_hz)
    n_imp = int(min(max(20 * fs_hz / corner_hz, 1000), 200000))
    imp = np.zeros(n_imp)
    imp[0] = 1.0
    h = signal.lfilter(b, a, imp)
    b.setflags(write=False)
    a.setflags(write=False)
    return b, a, float(np.sqrt(np.sum(h * h)))


def settling_envelope(t_s: np.ndarray, best_s: float = 13.5, depth: float = 0.45) -> np.ndarray:
    """Settling envelope ``a(t) = 1 + depth ((t - best_s) / best_s)^2``.

    ``a(0) = 1 + depth``: with ``depth = 0.45`` the precision at the start is 45 % worse than
    at ``best_s``, the ratio 16 mm / 11 mm of thesis 7.1.1 (Paper II); the quadratic is the
    trend fitted in Paper I (thesis 6.1.2, Figure 6.1).
    """
    t = np.asarray(t_s, float)
    return 1.0 + depth * ((t - best_s) / best_s) ** 2


def sway_trajectories(
    rngs: list[np.random.Generator],
    n_samples: int,
    fs_hz: float,
    model: SwayModel,
    spread: np.ndarray,
    path: np.ndarray,
    breathing_hz: np.ndarray,
    settling: np.ndarray | None = None,
    settling_best_s: float = 13.5,
) -> np.ndarray:
    """Head deviation from its mean position for a batch of trials.

    Parameters
    ----------
    rngs : one Generator per trial (drawn in a fixed order: slow, fast, breathing phase).
    spread, path : (n_trials,) multipliers of the slow and fast components (subject factor x
        condition factor).
    breathing_hz : (n_trials,) breathing rate.
    settling : (n_trials,) envelope depth (0 = no settling).

    Returns
    -------
    (n_trials, n_samples, 3) deviation in metres, RAS (x ML, y AP, z vertical).
    """
    n_tr = len(rngs)
    n_run = int(round(RUN_IN_S * fs_hz))
    n_tot = n_run + n_samples
    ws = np.empty((n_tr, n_tot, 3))
    wf = np.empty((n_tr, n_tot, 3))
    phase = np.empty(n_tr)
    for i, r in enumerate(rngs):
        ws[i] = r.standard_normal((n_tot, 3))
        wf[i] = r.standard_normal((n_tot, 3))
        phase[i] = r.uniform(0.0, 2 * np.pi)
    slow = lowpass_noise(ws, fs_hz, model.slow_corner_hz)[:, n_run:]
    fast = lowpass_noise(wf, fs_hz, model.fast_corner_hz)[:, n_run:]
    sd_s = np.asarray(model.slow_sd_m, float)
    sd_f = np.asarray(model.fast_sd_m, float)
    out = slow * sd_s * np.asarray(spread, float)[:, None, None]
    out += fast * sd_f * np.asarray(path, float)[:, None, None]
    t = np.arange(n_samples) / fs_hz
    out[:, :, 1] += (
        model.breathing_m
        * np.asarray(spread, float)[:, None]
        * np.sin(2 * np.pi * np.asarray(breathing_hz, float)[:, None] * t[None, :] + phase[:, None])
    )
    if settling is not None:
        depth = np.asarray(settling, float)
        env = 1.0 + depth[:, None] * ((t[None, :] - settling_best_s) / settling_best_s) ** 2
        out *= env[:, :, None]
    return out


def sway_path(pos: np.ndarray, axes: slice = slice(0, 2)) -> np.ndarray:
    """Sway Path: ``sum_k |p_{k+1} - p_k|`` over the horizontal plane, per trial.

    Thesis 6.1.1 (Paper I): the distance accumulated by head translations over the recording.
    ``pos`` is ``(..., n, 3)``; returns ``(...)`` metres.
    """
    d = np.diff(np.asarray(pos)[..., axes], axis=-2)
    return np.sqrt((d * d).sum(-1)).sum(-1)


def distance_from_center_point(pos: np.ndarray) -> np.ndarray:
    """Distance from Center Point: mean ``|p_k - mean(p)|`` in 3-D, per trial (Paper I)."""
    p = np.asarray(pos)
    c = p.mean(axis=-2, keepdims=True)
    return np.sqrt(((p - c) ** 2).sum(-1)).mean(-1)
