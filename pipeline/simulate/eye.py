"""The eye's offset from the head sensor, drawn from an anthropometric skull model.

The offset ``e`` is a vector in the head (sensor) frame, RAS letters when the head faces
forward (x right, y anterior, z superior), such that ``eye_world = sensor_world + R(q) e``
with ``q`` the sensor-to-world orientation (thesis 6.2.1, Paper II: the offset vector of an
average skull, counter-rotated by the tracker's orientation). Each subject's offset is drawn
per axis from a normal distribution; the simulator records the true offset in
``truth.parquet`` so that preprocessing (``pipeline/preprocess/eye.py``) can be checked.

Skull models (mean, SD per axis, metres):

``average-skull`` (sensor on a headband at the vertex, HUD studies, Papers I-II)
    the model preprocessing uses, :data:`pipeline.preprocess.eye.AVERAGE_SKULL` (Pheasant &
    Haslegrave 2006, Bodyspace: x = 0 (cyclopean eye), y = +0.07375 ± 0.00375 (half head
    length less 20 mm), z = -0.1075 ± 0.0043 (stature less eye height)); one model, so the
    simulated truth and the preprocessing's nominal offset agree on average and differ per
    subject by the model's SD, as real subjects do.
``hmd`` (rigid body on top of the HMD, Papers III-VII)
    x = +0.0317 ± 0.0019: half the interpupillary distance of the right eye, adult mean
    63.4 mm, SD 3.8 mm (Dodgson 2004, "Variation and extrema of human interpupillary
    distance", Proc. SPIE 5291); y = -0.020 ± 0.005, z = -0.080 ± 0.005: the eye behind and
    below the HMD's tracked origin, the SDs standing for donning differences between subjects
    (thesis 6.4.2 and 7.2: the HMD sat differently every time it was put on). Assumed values.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SKULL_MODELS", "skull_model", "draw_eye_offsets", "eye_from_sensor", "sensor_from_eye"]

#: model name -> (mean (3,), sd (3,)) in metres, head frame RAS
SKULL_MODELS: dict[str, tuple[tuple, tuple]] = {
    "hmd": ((0.0317, -0.020, -0.080), (0.0019, 0.005, 0.005)),
}


def _average_skull() -> tuple[tuple, tuple]:
    from ..preprocess.eye import AVERAGE_SKULL

    return tuple(AVERAGE_SKULL["mean_m"]), tuple(AVERAGE_SKULL["sd_m"])


def skull_model(name: str, mean_m=None, sd_m=None) -> tuple[np.ndarray, np.ndarray]:
    """Mean and SD of a named skull model, optionally overridden (``[simulate.eye]``)."""
    from ..errors import InputError

    models = {**SKULL_MODELS, "average-skull": _average_skull()}
    if name not in models and (mean_m is None or sd_m is None):
        raise InputError(
            f"unknown skull model {name!r}; expected one of {', '.join(models)} or mean_m and sd_m",
            key="simulate.eye.model",
        )
    m, s = models.get(name, (mean_m, sd_m))
    m = np.asarray(mean_m if mean_m is not None else m, float)
    s = np.asarray(sd_m if sd_m is not None else s, float)
    return m, s


def draw_eye_offsets(rng: np.random.Generator, mean_m, sd_m, n: int = 1) -> np.ndarray:
    """``n`` offsets ``e ~ N(mean, diag(sd^2))``, shape (n, 3)."""
    return np.asarray(mean_m, float) + np.asarray(sd_m, float) * rng.standard_normal((n, 3))


def eye_from_sensor(sensor_m: np.ndarray, quat: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """``eye = s + R(q) e`` for (N, 3) positions and (N, 4) quaternions."""
    from ..geometry.quaternion import quat_rotate

    off = np.broadcast_to(np.asarray(offset_m, float), np.shape(sensor_m))
    return np.asarray(sensor_m, float) + quat_rotate(quat, off)


def sensor_from_eye(eye_m: np.ndarray, quat: np.ndarray, offset_m: np.ndarray) -> np.ndarray:
    """``s = eye - R(q) e``: where the sensor is when the eye is at ``eye_m`` (``R(q) e`` a
    component at a time, :func:`pipeline.simulate._quatcols.rotate`: the bits of
    ``quat_rotate``)."""
    from ._quatcols import rotate

    eye = np.asarray(eye_m, float)
    off = np.broadcast_to(np.asarray(offset_m, float), np.shape(eye_m))
    if eye.ndim != 2 or eye.shape[-1] != 3 or np.shape(quat) != (len(eye), 4):
        from ..geometry.quaternion import quat_rotate

        return eye - quat_rotate(quat, off)
    r = rotate(quat, off)
    out = np.empty_like(eye)
    for k in range(3):
        np.subtract(eye[:, k], r[k], out=out[:, k])
    return out
