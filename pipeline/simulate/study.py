"""Simulate a study's raw logs from its ``[simulate]`` table: ``simulate_study(study)``.

Writes ``data/<study>/raw/<files pattern>`` in the study's tracker format and
``data/<study>/raw/truth.parquet`` (every drawn parameter per subject and trial, the true eye
offsets and, for calibration studies, the true camera; ``truth.parquet`` is in the ingest
ignore list). Models (``[simulate].model``):

``standing-hud``   Papers I-II: a standing subject boresighting through a HUD (sway, eye on the
                   line through two markers, magnetic tracker).
``hmd-aiming``     Papers III-IV: a standing subject holding an HMD's head-slaved pixel on
                   background markers (sway, compensatory rotation, jitter, optical tracker).
``spaam``          Papers VI-VII: SPAAM calibration sessions (alignment logs).

Determinism: ``SeedSequence(seed)`` is the root; subject ``i`` (its index in
``design.subjects``) gets ``SeedSequence(seed, spawn_key=(i, 0))`` for its own parameters and
trial ``j`` of that subject (the index of its design cell) ``spawn_key=(i, 1 + j)``, exactly
what ``SeedSequence.spawn`` hands out, so a trial's bytes do not depend on which other
subjects or trials are simulated in the same call.
"""

from __future__ import annotations

import logging
import math
import os
import shutil
from pathlib import Path

import numpy as np
import pandas as pd

from .. import paths
from ..confine import inside
from ..errors import InputError
from ..store import provenance, temp_dir, write_json, write_parquet
from ..study import Study, expected_cells, load_study, pattern_fields
from . import writers
from ._quatcols import norm3, rotate
from .aiming import (
    direction_from_angles,
    head_rotation_quaternions,
    hmd_orientation,
    hud_orientation,
    jitter_quaternions,
    torso_heading_deg,
)
from .eye import draw_eye_offsets, sensor_from_eye, skull_model
from .sway import SwayModel, distance_from_center_point, sway_path, sway_trajectories
from .tracker import TrackerModel, measure

log = logging.getLogger("boresight.simulate")

__all__ = ["simulate_study", "child_rng", "MODELS", "trial_cells", "truth_path"]


def child_rng(seed: int, *key: int) -> np.random.Generator:
    """``default_rng(SeedSequence(seed, spawn_key=key))``: the child ``SeedSequence.spawn``
    would give at that position of the spawn tree."""
    return np.random.default_rng(np.random.SeedSequence(int(seed), spawn_key=tuple(key)))


def truth_path(study: Study) -> Path:
    return paths.data_dir(study.name) / "raw" / "truth.parquet"


def trial_cells(study: Study) -> dict[str, list[dict]]:
    """Design cells per subject, in design order (the trial index ``j`` is the position)."""
    cells = expected_cells(study)
    reps = int(study.design.get("repetitions", 1))
    if "repetition" in pattern_fields(study.tracker.get("files", "")):
        # a {repetition} field without explicit levels: repetitions 1..design.repetitions
        cells = [
            c2
            for c in cells
            for c2 in (
                [c] if "repetition" in c else [{**c, "repetition": r} for r in range(1, reps + 1)]
            )
        ]
    out: dict[str, list[dict]] = {s: [] for s in study.subjects}
    for c in cells:
        out.setdefault(c.get("subject", ""), []).append(c)
    return out


def _fill(pattern: str, cell: dict) -> str:
    rel = pattern
    for f in pattern_fields(pattern):
        if f not in cell:
            raise InputError(
                f"pattern field {{{f}}} has no value in design cell {cell}", key="tracker.files"
            )
        rel = rel.replace("{" + f + "}", str(cell[f]))
    return rel


def _cfg(study: Study) -> dict:
    return study.config.get("simulate", {})


def _lognormal_factor(rng, sd_log):
    return float(np.exp(sd_log * rng.standard_normal() - 0.5 * sd_log**2))


# --------------------------------------------------------------------------- posture / aiming
def _condition(cfg: dict, level: str, where: str) -> dict:
    conds = cfg.get("conditions", {})
    c = conds.get(level)
    if c is None:
        raise InputError(
            f"no parameters for condition {level!r}; expected a table "
            f"[simulate.conditions.{level}]",
            key=f"{where}.conditions",
        )
    return c


def _subject_params(seed: int, i: int, cfg: dict, eye_model: str) -> dict:
    """Subject-level draws, in a fixed order (spawn key (i, 0))."""
    rng = child_rng(seed, i, 0)
    sm = SwayModel.from_config(cfg.get("sway", {}))
    rom = cfg.get("romberg", {"mean": 0.73, "sd": 0.09})
    ecfg = cfg.get("eye", {})
    mean, sd = skull_model(ecfg.get("model", eye_model), ecfg.get("mean_m"), ecfg.get("sd_m"))
    subj = cfg.get("subject", {})
    p = {
        "spread_factor": _lognormal_factor(rng, sm.subject_sd_log),
        "path_factor": _lognormal_factor(rng, sm.subject_sd_log),
        "romberg": float(np.clip(rom["mean"] + rom["sd"] * rng.standard_normal(), 0.3, 1.0)),
        "breathing_hz": float(sm.breathing_hz + sm.breathing_sd_hz * rng.standard_normal()),
    }
    e = draw_eye_offsets(rng, mean, sd)[0]
    p.update({"eye_offset_x_m": e[0], "eye_offset_y_m": e[1], "eye_offset_z_m": e[2]})
    p["eye_height_m"] = float(
        subj.get("eye_height_mean_m", 1.60)
        + subj.get("eye_height_sd_m", 0.07) * rng.standard_normal()
    )
    return p


def _romberg_coefficients(seed: int, n_subjects: int, cfg: dict) -> np.ndarray | None:
    """Every subject's Romberg coefficient (eyes open / eyes closed, thesis 3.3.1) when
    ``[simulate.romberg] match = "sample"``: the subjects' own standard-normal draws (the same
    ones :func:`_subject_params` makes) standardised to sample mean 0 and SD 1 (ddof 1), then
    ``mean + sd * z``, so the simulated subjects have exactly the stated sample mean and SD.
    The thesis's 0.73 (SD 0.09; 6.1.2) is the statistic of its 12 subjects; independent draws
    would give a sample mean off by about ``sd / sqrt(n)``. ``match = "population"`` (the
    default) keeps independent draws; None then."""
    rom = cfg.get("romberg", {})
    match = rom.get("match", "population")
    if match not in ("population", "sample"):
        raise InputError(
            f'expected "population" or "sample", got {match!r}', key="simulate.romberg.match"
        )
    if match != "sample" or n_subjects < 2:
        return None
    z = np.empty(n_subjects)
    for i in range(n_subjects):
        rng = child_rng(seed, i, 0)
        rng.standard_normal(2)  # spread_factor, path_factor (see _subject_params)
        z[i] = rng.standard_normal()
    z = (z - z.mean()) / z.std(ddof=1)
    return np.clip(float(rom.get("mean", 0.73)) + float(rom.get("sd", 0.09)) * z, 0.3, 1.0)


def _sway_factors(level_cfg: dict, sp: dict) -> tuple[float, float, float]:
    """(spread, path, settling depth) of one trial: subject factor x condition factor; a
    condition with ``romberg = true`` scales both by ``1 / romberg`` of the subject."""
    spread = float(level_cfg.get("spread", 1.0))
    path = float(level_cfg.get("path", 1.0))
    if level_cfg.get("romberg", False):
        spread /= sp["romberg"]
        path /= sp["romberg"]
    return (
        spread * sp["spread_factor"],
        path * sp["path_factor"],
        float(level_cfg.get("settling", 0.0)),
    )


def _simulate_posture(study: Study, subjects, raw: Path, kind: str) -> list[dict]:
    cfg = _cfg(study)
    seed = int(cfg["seed"])
    fs = float(cfg.get("tracker", {}).get("rate_hz", 120.0))
    n = int(round(float(cfg.get("duration_s", 30.0)) * fs))
    sm = SwayModel.from_config(cfg.get("sway", {}))
    tm = TrackerModel.from_config(cfg.get("tracker", {}))
    acfg = cfg.get("aiming", {})
    cond_factor = cfg.get("condition_factor", "viewing")
    fmt = study.tracker["format"]
    pattern = study.tracker["files"]
    axes = study.tracker.get("axes", "ARI" if fmt == "polhemus" else "RSP")
    eye_model = "average-skull" if kind == "hud" else "hmd"
    settling_best = float(cfg.get("settling_best_s", 13.5))
    all_subjects = study.subjects
    cells = trial_cells(study)
    origin = tm.emitter_m if (tm.kind == "magnetic" and fmt == "polhemus") else (0.0, 0.0, 0.0)
    romberg = _romberg_coefficients(seed, len(all_subjects), cfg)
    rows = []
    checked: set = set()  # folders of raw/ found inside it
    for s in subjects:
        i = all_subjects.index(s)
        sp = _subject_params(seed, i, cfg, eye_model)
        if romberg is not None:
            sp["romberg"] = float(romberg[i])
        e_off = np.array([sp["eye_offset_x_m"], sp["eye_offset_y_m"], sp["eye_offset_z_m"]])
        jobs = []
        for j, cell in enumerate(cells[s]):
            lc = _condition(cfg, str(cell.get(cond_factor, "")), "simulate")
            spread, path, settle = _sway_factors(lc, sp)
            jobs.append((j, cell, lc, spread, path, settle))
        rngs = [child_rng(seed, i, 1 + j) for j, *_ in jobs]
        dev = sway_trajectories(
            rngs,
            n,
            fs,
            sm,
            np.array([jb[3] for jb in jobs]),
            np.array([jb[4] for jb in jobs]),
            np.full(len(jobs), sp["breathing_hz"]),
            np.array([jb[5] for jb in jobs]),
            settling_best,
        )
        for (j, cell, lc, spread, path, settle), rng, d in zip(jobs, rngs, dev):
            if kind == "hud":
                row, pos, q = _hud_trial(cfg, acfg, sp, e_off, d, rng, fs)
            else:
                row, pos, q = _hmd_trial(cfg, acfg, sp, e_off, d, rng, fs, cell, lc)
            meas = measure(rng, pos, q, tm)
            rel = _fill(pattern, cell)
            _write_pose(fmt, _target(raw, rel, checked), meas, fs, axes, study, cell, tm)
            trial = rel[4:] if rel.startswith("raw/") else rel
            trial = trial.rsplit(".", 1)[0]
            row.update(
                {
                    "subject": s,
                    "trial": trial,
                    "source": rel,
                    "trial_index": j,
                    "seed": seed,
                    "spawn_key": f"{i},{1 + j}",
                    **{k: str(v) for k, v in cell.items() if k != "subject"},
                    "spread": spread,
                    "path": path,
                    "settling_depth": settle,
                    "tracker_origin_x_m": origin[0],
                    "tracker_origin_y_m": origin[1],
                    "tracker_origin_z_m": origin[2],
                    **sp,
                    **meas.counts(),
                }
            )
            rows.append(row)
    return rows


def _eye_track(d: np.ndarray, centre: np.ndarray, heading_deg: float = 0.0) -> np.ndarray:
    """Eye positions: sway deviation (body ML, AP, V) rotated to the torso heading, + centre."""
    h = math.radians(heading_deg)
    # body AP axis points at azimuth `heading` (from +y towards +x), ML axis 90 deg to its right
    ml = np.array([math.cos(h), -math.sin(h), 0.0])
    ap = np.array([math.sin(h), math.cos(h), 0.0])
    up = (0.0, 0.0, 1.0)
    # centre + d_ml ml + d_ap ap + d_v up, a world axis at a time (the same sums in order)
    out = np.empty((len(d), 3))
    for k in range(3):
        out[:, k] = ((centre[k] + d[:, 0] * ml[k]) + d[:, 1] * ap[k]) + d[:, 2] * up[k]
    return out


def _head_rotation(cfg: dict, rng: np.random.Generator, n: int, fs: float) -> np.ndarray | None:
    """The head's own pitch and yaw about the eye, ``[simulate.head]`` (``pitch_sd_deg``,
    ``yaw_sd_deg``, ``corner_hz``); None, and nothing drawn from ``rng``, when the table is
    absent or both SDs are 0."""
    hcfg = cfg.get("head", {})
    known = {"pitch_sd_deg", "yaw_sd_deg", "corner_hz"}
    for k in hcfg:
        if k not in known:
            raise InputError(
                f"unknown key {k!r}; expected one of {', '.join(sorted(known))}",
                key=f"simulate.head.{k}",
            )
    vals = {}
    for k, default in (("pitch_sd_deg", 0.0), ("yaw_sd_deg", 0.0), ("corner_hz", 0.3)):
        v = hcfg.get(k, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise InputError(f"expected a number >= 0, got {v!r}", key=f"simulate.head.{k}")
        vals[k] = float(v)
    if vals["pitch_sd_deg"] == 0.0 and vals["yaw_sd_deg"] == 0.0:
        return None
    if not 0.0 < vals["corner_hz"] < fs / 2:
        raise InputError(
            f"expected a corner between 0 and {fs / 2:g} Hz, got {vals['corner_hz']!r}",
            key="simulate.head.corner_hz",
        )
    return head_rotation_quaternions(
        rng, n, fs, vals["pitch_sd_deg"], vals["yaw_sd_deg"], vals["corner_hz"]
    )


def _hud_trial(cfg, acfg, sp, e_off, d, rng, fs):
    h0 = float(acfg.get("eyepoint_height_m", 1.60))
    far = float(acfg.get("far_marker_m", 13.80))
    eye = _eye_track(d, np.array([0.0, 0.0, h0]))
    jq = jitter_quaternions(
        rng,
        len(d),
        fs,
        float(acfg.get("jitter_deg", 0.008)),
        float(acfg.get("jitter_corner_hz", 2.0)),
    )
    hq = _head_rotation(cfg, rng, len(d), fs)
    q = hud_orientation(
        eye,
        np.array([0.0, far, h0]),
        float(acfg.get("pendulum_m", 1.55)),
        float(acfg.get("compensation", 0.8)),
        jq,
        head_q=hq,
    )
    pos = sensor_from_eye(eye, q, e_off)
    row = {
        "true_sway_path_m": float(sway_path(eye)),
        "true_dcp_m": float(distance_from_center_point(eye)),
        "true_sensor_sway_path_m": float(sway_path(pos)),
        # what the true eye offset adds to the sensor's excursion: mean |o_t - mean(o)|,
        # o = sensor - eye = -R(q) e (the correction of thesis 6.2.2 with the true offset)
        "true_offset_correction_m": float(distance_from_center_point(pos - eye)),
    }
    return row, pos, q


def _hmd_trial(cfg, acfg, sp, e_off, d, rng, fs, cell, lc):
    az = float(cell.get("azimuth_deg", 0.0))
    el = float(cell.get("elevation_deg", 0.0))
    D = float(acfg.get("marker_distance_m", 3.40))
    h0 = float(acfg.get("eyepoint_height_m", 1.65))
    ideal = np.array([0.0, 0.0, h0])
    marker = ideal + D * direction_from_angles(az, el)
    torso = acfg.get("torso_angle_deg", {})
    psi = float(torso.get(str(int(abs(az))), 0.0)) if isinstance(torso, dict) else float(torso)
    heading = torso_heading_deg(az, psi)
    centre = np.array([0.0, 0.0, sp["eye_height_m"]])
    eye = _eye_track(d, centre, heading)
    jq = jitter_quaternions(
        rng,
        len(d),
        fs,
        float(lc.get("jitter_deg", acfg.get("jitter_deg", 0.008))),
        float(acfg.get("jitter_corner_hz", 2.0)),
    )
    # head-slaved pixel: straight ahead of the HMD's nominal eyepoint at the virtual image
    nominal_eye = np.asarray(skull_model("hmd")[0])
    pixel = nominal_eye + np.array([0.0, float(acfg.get("virtual_image_m", 1.0)), 0.0])
    aiming = bool(lc.get("aiming", True))
    if aiming:
        q = hmd_orientation(eye, marker, e_off, pixel, jq)
    else:  # eyes closed / open without a task: the head faces the marker from the centre
        q = hmd_orientation(np.broadcast_to(centre, eye.shape), marker, e_off, pixel, jq)
    pos = sensor_from_eye(eye, q, e_off)
    # quat_rotate and the row norms a component at a time (the same bits, _quatcols)
    f0, f1, f2 = rotate(q, np.broadcast_to(pixel - e_off, eye.shape))
    nf = norm3(f0, f1, f2)
    fwd = np.stack([f0 / nf, f1 / nf, f2 / nf], axis=-1)
    mean = fwd.mean(axis=0)
    mean /= np.linalg.norm(mean)
    adcd = float(np.degrees(np.arccos(np.clip(fwd @ mean, -1, 1))).mean())
    row = {
        "true_sway_path_m": float(sway_path(eye)),
        "true_dcp_m": float(distance_from_center_point(eye)),
        "true_adcd_deg": adcd,
        "torso_angle_deg": psi,
        "marker_distance_m": D,
        "marker_x_m": marker[0],
        "marker_y_m": marker[1],
        "marker_z_m": marker[2],
    }
    return row, pos, q


def _write_pose(fmt, path, meas, fs, axes, study, cell, tm: TrackerModel):
    sensors = study.tracker.get("sensors", {"1": "head"})
    sid = next(iter(sensors))
    pos, q = meas.position_m, meas.quat
    if fmt == "polhemus":
        unit = study.tracker.get("position_unit", "cm")
        items = study.tracker.get("items", ["position", "euler"])
        origin = tm.emitter_m if tm.kind == "magnetic" else (0.0, 0.0, 0.0)
        writers.write_polhemus(
            path,
            {int(sid): {"position": pos, "quat": q}},
            axes=axes,
            position_unit=unit,
            items=items,
            origin_m=origin,
        )
    elif fmt == "motive":
        writers.write_motive(
            path,
            {str(sid): {"position": pos, "quat": q, "id": 1}},
            rate_hz=fs,
            axes=axes,
            take_name=Path(path).stem,
        )
    elif fmt == "vicon":
        writers.write_vicon(
            path,
            writers.head_markers(pos, q),
            rate_hz=fs,
            axes=axes,
            subject=f"sub{cell.get('subject', '')}",
        )
    elif fmt == "c3d":
        writers.write_c3d(path, writers.head_markers(pos, q), rate_hz=fs, axes=axes)
    elif fmt == "bids":
        writers.write_bids(
            path,
            {str(sid): {"position": pos, "quat": q, "t_s": meas.t_s}},
            rate_hz=fs,
            task=str(cell.get("viewing", "task")),
            axes=axes,
        )
    elif fmt == "table":
        writers.write_table(path, meas.t_s, pos, q)
    else:
        raise InputError(f"cannot simulate format {fmt!r} for a pose study", key="tracker.format")


# --------------------------------------------------------------------------- SPAAM
def _simulate_spaam(study: Study, subjects, raw: Path) -> list[dict]:
    from .spaam import simulate_session, write_alignments

    cfg = _cfg(study)
    seed = int(cfg["seed"])
    cells = trial_cells(study)
    all_subjects = study.subjects
    pattern = study.tracker["files"]
    rows = []
    for s in subjects:
        i = all_subjects.index(s)
        srng = child_rng(seed, i, 0)
        ecfg = cfg.get("eye", {})
        mean, sd = skull_model(ecfg.get("model", "hmd"), ecfg.get("mean_m"), ecfg.get("sd_m"))
        e_off = draw_eye_offsets(srng, mean, sd)[0]
        for j, cell in enumerate(cells[s]):
            rng = child_rng(seed, i, 1 + j)
            pat = str(cell.get("pattern", cfg.get("pattern", "Magic")))
            ses = simulate_session(rng, cfg, pat, e_off)
            rel = _fill(pattern, cell)
            write_alignments(_target(raw, rel), ses)
            trial = (rel[4:] if rel.startswith("raw/") else rel).rsplit(".", 1)[0]
            sidecar = _target(raw, rel).with_suffix(".json")
            write_json(
                sidecar,
                {
                    "eyepoint_device": ses["device"],
                    "description": "eyepoint measurement device reading (thesis "
                    "6.7.1): eye position in the head sensor frame "
                    "(RAS letters), metres",
                },
            )
            rows.append(
                {
                    "subject": s,
                    "trial": trial,
                    "source": rel,
                    "trial_index": j,
                    "seed": seed,
                    "spawn_key": f"{i},{1 + j}",
                    **{k: str(v) for k, v in cell.items() if k != "subject"},
                    "eye_offset_x_m": e_off[0],
                    "eye_offset_y_m": e_off[1],
                    "eye_offset_z_m": e_off[2],
                    **ses["truth"],
                }
            )
    return rows


MODELS = {"standing-hud": "hud", "hmd-aiming": "hmd", "spaam": "spaam"}


def simulate_study(
    study: Study | str, subjects: list[str] | None = None, clean: bool | None = None
) -> dict:
    """Simulate the raw logs of a study with a ``[simulate]`` table.

    Parameters
    ----------
    study : Study or name
    subjects : optional subset of ``design.subjects`` (for splitting the work; each subject's
        files are the same bytes whatever the subset).
    clean : remove ``data/<study>/raw/`` first (default: when simulating every subject).

    Returns
    -------
    dict with ``raw`` (folder), ``files`` (count), ``truth`` (path of truth.parquet; when a
    subset is simulated it holds that subset's rows).
    """
    st = study if isinstance(study, Study) else load_study(study)
    if not st.simulated:
        raise InputError(
            "the study has no [simulate] table; it is not a simulated study",
            path=st.toml_path,
            key="simulate",
        )
    cfg = _cfg(st)
    model = cfg.get("model")
    if model not in MODELS:
        raise InputError(
            f"unknown simulate.model {model!r}; expected one of {', '.join(MODELS)}",
            path=st.toml_path,
            key="simulate.model",
        )
    subs = list(st.subjects) if subjects is None else [str(s) for s in subjects]
    for s in subs:
        if s not in st.subjects:
            raise InputError(
                f"subject {s!r} is not in design.subjects", path=st.toml_path, key="design.subjects"
            )
    raw = paths.data_dir(st.name) / "raw"
    whole = clean if clean is not None else subjects is None
    # the whole folder is written under a temporary name and renamed at the end: a killed
    # simulate leaves no raw/ that looks complete (a subset is added to raw/ in place)
    for old in raw.parent.glob(".raw.*.tmp") if raw.parent.is_dir() else []:
        shutil.rmtree(old, ignore_errors=True)
    if whole:
        work = temp_dir(raw)
    else:
        raw.mkdir(parents=True, exist_ok=True)
        work = raw
    kind = MODELS[model]
    try:
        try:
            if kind == "spaam":
                rows = _simulate_spaam(st, subs, work)
            else:
                rows = _simulate_posture(st, subs, work, kind)
        except KeyError as e:
            raise InputError(f"missing parameter {e}", path=st.toml_path, key="simulate") from None
        truth = pd.DataFrame(rows)
        prov = provenance(
            stage="simulate",
            study=st.name,
            model=model,
            seed=int(cfg["seed"]),
            subjects=subs,
            parameters=cfg,
        )
        write_parquet(truth, work / "truth.parquet", prov)
        if whole:
            _swap_in(work, raw)
    except BaseException:
        if whole:
            shutil.rmtree(work, ignore_errors=True)
        raise
    log.info(f"{st.name}: simulated {len(rows)} files into {raw}")
    return {"raw": raw, "files": len(rows), "truth": truth_path(st)}


def _swap_in(new: Path, raw: Path) -> None:
    """Put the folder ``new`` in place of ``raw``: the old folder is renamed away, the new one
    renamed in, then the old one removed (a kill in between leaves no raw/, which is stale)."""
    old = None
    if raw.exists() or raw.is_symlink():
        old = raw.parent / f".raw.{os.getpid()}-old.tmp"
        if old.exists():
            shutil.rmtree(old)
        os.replace(raw, old)
    os.replace(new, raw)
    if old is not None:
        if old.is_dir() and not old.is_symlink():
            shutil.rmtree(old)
        else:
            old.unlink()


def _target(raw: Path, rel: str, checked: set | None = None) -> Path:
    """Where the raw file ``rel`` (the filled ``files`` pattern, ``raw/...``) is written under
    the folder ``raw``; refused unless it stays inside that folder once symlinks are resolved.

    ``checked``: folders already found inside ``raw`` (added to here). A file named in one of
    them, by a plain name that is not a symlink, is inside too, without resolving every
    component of its path again."""
    sub = rel.split("/", 1)[1] if rel.startswith("raw/") else rel
    path = raw / sub
    if checked is not None and path.parent in checked and not path.is_symlink():
        return path
    inside(path, [raw], key="tracker.files")
    if checked is not None and ".." not in Path(sub).parts:
        checked.add(path.parent)
    return path
