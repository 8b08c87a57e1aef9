"""Tracker model: what a real tracker does to the true head pose before it is written.

* sampling at ``rate_hz`` with timestamp jitter (``timestamp_jitter_s``, clipped to a fifth
  of a frame so timestamps stay increasing);
* position and orientation noise: **magnetic** trackers' precision deteriorates with the
  square of the emitter-sensor distance (thesis 3.2, Holloway p. 125):
  ``sd(d) = sd_ref (d / d_ref)^2``; **optical** trackers' noise is roughly constant;
* occasional **spikes** (a single sample displaced by ``spike_m`` in a random direction,
  rate ``spike_rate`` per sample) and **dropouts** (runs of missing samples, rate
  ``dropout_rate`` per sample, mean length ``dropout_mean_samples``);
* a **working volume** (an axis-aligned box in the world frame): optical samples outside it
  are lost; magnetic samples outside it are kept but flagged in the truth (the thesis
  estimated the magnetic tracker's accurate volume, 7.2.1).

Quantisation by the output format's decimals happens in the writers (:mod:`.writers`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.quaternion import quat_multiply, rotation_to_quat

__all__ = ["TrackerModel", "measure", "Measured"]


@dataclass
class TrackerModel:
    kind: str = "magnetic"  #: "magnetic" or "optical"
    rate_hz: float = 120.0
    timestamp_jitter_s: float = 0.0
    position_sd_m: float = 0.0001  #: at reference_distance_m (magnetic) or always
    orientation_sd_deg: float = 0.02
    reference_distance_m: float = 0.76
    emitter_m: tuple = (0.0, 0.0, 1.2)  #: magnetic source position, world
    spike_rate: float = 0.0
    spike_m: float = 0.02
    dropout_rate: float = 0.0
    dropout_mean_samples: float = 5.0
    volume_min_m: tuple = (-5.0, -5.0, -1.0)
    volume_max_m: tuple = (5.0, 5.0, 4.0)
    extra: dict = field(default_factory=dict)

    @classmethod
    def from_config(cls, cfg: dict) -> TrackerModel:
        keys = {k: v for k, v in cfg.items() if k in cls.__dataclass_fields__ and k != "extra"}
        for k in ("emitter_m", "volume_min_m", "volume_max_m"):
            if k in keys:
                keys[k] = tuple(float(v) for v in keys[k])
        return cls(**keys)


@dataclass
class Measured:
    t_s: np.ndarray  #: (N,) reported timestamps
    position_m: np.ndarray  #: (N, 3) world, NaN where lost
    quat: np.ndarray  #: (N, 4) world, NaN where lost
    spike: np.ndarray  #: (N,) bool
    dropout: np.ndarray  #: (N,) bool (lost samples, incl. out of an optical volume)
    out_of_volume: np.ndarray  #: (N,) bool

    def counts(self) -> dict:
        return {
            "spikes": int(self.spike.sum()),
            "dropouts": int(self.dropout.sum()),
            "out_of_volume": int(self.out_of_volume.sum()),
        }


def measure(
    rng: np.random.Generator, position_m: np.ndarray, quat: np.ndarray, model: TrackerModel
) -> Measured:
    """Apply the tracker model to a true sensor pose series sampled at ``model.rate_hz``.

    Draw order (fixed, for reproducibility): timestamp jitter, position noise, orientation
    noise, spike mask, spike directions, dropout starts, dropout lengths.
    """
    pos = np.asarray(position_m, float)
    n = len(pos)
    dt = 1.0 / model.rate_hz
    jit = rng.standard_normal(n) * model.timestamp_jitter_s
    jit = np.clip(jit, -0.2 * dt, 0.2 * dt)
    t = np.arange(n) * dt + jit
    t -= t[0]
    if model.kind == "magnetic":
        d = np.linalg.norm(pos - np.asarray(model.emitter_m), axis=1)
        scale = (d / model.reference_distance_m) ** 2
    elif model.kind == "optical":
        scale = None  # noise independent of the distance: a scale of 1 (products by 1.0 are exact)
    else:
        from ..errors import InputError

        raise InputError(
            f"unknown tracker kind {model.kind!r}; expected magnetic or optical",
            key="simulate.tracker.kind",
        )
    if scale is None:
        pn = rng.standard_normal((n, 3)) * model.position_sd_m
        rv = rng.standard_normal((n, 3)) * np.radians(model.orientation_sd_deg)
    else:
        pn = rng.standard_normal((n, 3)) * (model.position_sd_m * scale)[:, None]
        rv = rng.standard_normal((n, 3)) * np.radians(model.orientation_sd_deg) * scale[:, None]
    out_p = pos + pn
    out_q = quat_multiply(rotation_to_quat(Rotation.from_rotvec(rv)), quat)
    spike = rng.random(n) < model.spike_rate
    dirs = rng.standard_normal((n, 3))  # drawn for every sample, used at the spikes
    at = np.flatnonzero(spike)
    d = dirs[at]
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    out_p[at] += model.spike_m * d
    starts = rng.random(n) < model.dropout_rate
    lengths = rng.geometric(1.0 / max(model.dropout_mean_samples, 1.0), n)
    drop = np.zeros(n, bool)
    for i in np.flatnonzero(starts):
        drop[i : i + lengths[i]] = True
    drop[0] = False  # a trial starts with a valid sample
    lo, hi = np.asarray(model.volume_min_m), np.asarray(model.volume_max_m)
    oov = np.zeros(n, bool)
    for j in range(pos.shape[1]):  # any axis outside the volume, a column at a time
        oov |= (pos[:, j] < lo[j]) | (pos[:, j] > hi[j])
    if model.kind == "optical":
        drop |= oov
    lost = np.flatnonzero(drop)
    out_p[lost] = np.nan
    out_q[lost] = np.nan
    return Measured(
        t_s=t, position_m=out_p, quat=out_q, spike=spike & ~drop, dropout=drop, out_of_volume=oov
    )
