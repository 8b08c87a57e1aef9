"""Whole-column (batched, grouped) measures against the per-trial reference path.

The reference values are computed in each test by the per-trial path the analyses used before
they worked on whole columns: a Python loop over trials calling the public per-trial
functions (pipeline.measures.sway.sway_path, distance_from_center_point, ... and
pipeline.measures.aiming.angular_distance_from_center_direction, vmf_concentration,
tangent_angles, sway_compensation). Batched and grouped results must agree to 1e-12
(relative), and the gap rule is checked by hand calculation.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.measures import aiming as am
from pipeline.measures import sway as sw

RTOL = 1e-12


#: the aiming analyses' column options for the synthetic trials (subject, azimuth, elevation)
AIM_OPTS = {
    "subject": "subject",
    "azimuth": "azimuth_deg",
    "elevation": "elevation_deg",
    "factors": ["subject"],
    "target_distance_m": 3.0,
}


def _single(p, rate):
    """The per-trial reference: every measure from its own public function."""
    return {
        "sway_path": sw.sway_path(p),
        "distance_from_center_point": sw.distance_from_center_point(p),
        "sway_path_horizontal": sw.sway_path(p[..., :2]),
        "mean_distance": sw.mean_distance(p),
        "rms_distance": sw.rms_distance(p),
        "rms_ml": sw.rms_ml(p),
        "rms_ap": sw.rms_ap(p),
        "range_ml": sw.range_ml(p),
        "range_ap": sw.range_ap(p),
        "mean_velocity": sw.mean_velocity(p, rate),
        "ellipse_area_95": sw.ellipse_area_95(p),
        "principal_sway_direction_deg": sw.principal_sway_direction(p),
    }


@settings(max_examples=25, deadline=None)
@given(
    st.integers(1, 7),
    st.integers(5, 300),
    st.sampled_from([2, 3]),
    st.integers(1, 5000),
    st.integers(0, 2**32 - 1),
)
def test_sway_batched_planar_and_chunked_equal_the_per_trial_functions(t, n, dim, chunk, seed):
    rng = np.random.default_rng(seed)
    p = np.cumsum(rng.normal(size=(t, n, dim)), axis=1) * 1e-3 + np.r_[0.1, -0.2, 1.7][:dim]
    batched = sw.sway_measures(p, 100.0)
    planar = sw.sway_measures(
        [np.ascontiguousarray(p[..., k]) for k in range(dim)], 100.0, chunk_samples=chunk
    )
    for i in range(t):
        ref = _single(p[i], 100.0)
        for k, v in ref.items():
            assert batched[k][i] == pytest.approx(v, rel=RTOL, abs=1e-15), k
            assert planar[k][i] == pytest.approx(v, rel=RTOL, abs=1e-15), k
    assert np.all(batched["n_missing"] == 0) and np.all(batched["n_gaps"] == 0)


def test_sway_gap_breaks_the_path_and_distances_ignore_missing_samples():
    # hand calculation: steps (0,0)->(3,4) = 5 and (6,8)->(6,9) = 1; the two steps touching
    # the missing sample are not counted, so the path is 6 over 2 counted steps
    p = np.array([[0, 0], [3, 4], [np.nan, np.nan], [6, 8], [6, 9]], float)
    m = sw.sway_measures(p, 10.0)
    assert m["sway_path"] == pytest.approx(6.0)
    assert m["mean_velocity"] == pytest.approx(6.0 / (2 / 10.0))
    assert m["n_missing"] == 1 and m["n_gaps"] == 1
    present = p[np.isfinite(p).all(1)]
    ref = _single(present, 10.0)
    for k in (
        "distance_from_center_point",
        "mean_distance",
        "rms_distance",
        "rms_ml",
        "rms_ap",
        "range_ml",
        "range_ap",
        "ellipse_area_95",
        "principal_sway_direction_deg",
    ):
        assert m[k] == pytest.approx(ref[k], rel=RTOL), k
    # a NaN in one coordinate makes the whole sample missing; two runs of gaps are counted
    q = np.cumsum(np.ones((3, 40, 3)), axis=1)
    q[1, 5, 2] = np.nan
    q[1, 20:23] = np.nan
    mq = sw.sway_measures(q, 1.0)
    assert list(mq["n_missing"]) == [0, 4, 0] and list(mq["n_gaps"]) == [0, 2, 0]
    assert mq["sway_path"][0] == pytest.approx(39 * np.sqrt(3))
    assert mq["sway_path"][1] == pytest.approx((39 - 2 - 4) * np.sqrt(3))
    # fewer than three present samples: no measure
    few = sw.sway_measures(np.array([[0.0, 0], [np.nan, 0], [1, 1]]), 1.0)
    assert np.isnan(few["sway_path"]) and np.isnan(few["distance_from_center_point"])


def _aiming_trials(seed=3, n_trials=6, with_gaps=True):
    rng = np.random.default_rng(seed)
    rows = []
    for i in range(n_trials):
        n = int(rng.integers(40, 400))
        az, el = np.radians(rng.uniform(-60, 60)), np.radians(rng.uniform(-10, 10))
        m = np.array([np.sin(az) * np.cos(el), np.cos(az) * np.cos(el), np.sin(el)])
        d = m + rng.normal(0, 0.004, (n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        e = np.r_[0.0, 0.0, 1.7] + np.cumsum(rng.normal(0, 1e-4, (n, 3)), axis=0)
        if with_gaps and i % 2:
            d[rng.integers(0, n, 5)] = np.nan
            e[rng.integers(0, n, 3), 1] = np.nan
        rows.append((f"t{i:02d}", np.arange(n) / 50.0, e, d))
    return rows


def test_segment_measures_equal_the_per_trial_functions():
    tr = _aiming_trials()
    e = np.vstack([r[2] for r in tr])
    d = np.vstack([r[3] for r in tr])
    t = np.concatenate([r[1] for r in tr])
    off = np.r_[0, np.cumsum([len(r[1]) for r in tr])]
    got = am.segment_measures(e, d, off, t_s=t, distance_m=4.0)
    for i, (_, ti, ei, di) in enumerate(tr):
        ok = np.isfinite(di).all(1) & np.isfinite(ei).all(1)
        dk, ek, tk = di[ok], ei[ok], ti[ok]
        yaw, pitch = am.tangent_angles(dk)
        maz, mel = am.direction_angles(am.mean_direction(dk))
        # the path: steps between two kept samples only (a dropped sample breaks it)
        step = ok[1:] & ok[:-1]
        path = np.linalg.norm(np.diff(ei, axis=0)[step], axis=1).sum()
        ref = {
            "n": ok.sum(),
            "n_dropped": (~ok).sum(),
            "adcd_deg": am.angular_distance_from_center_direction(dk),
            "kappa": am.vmf_concentration(dk),
            "sd_yaw_deg": np.std(yaw, ddof=1),
            "sd_pitch_deg": np.std(pitch, ddof=1),
            "mean_azimuth_deg": maz,
            "mean_elevation_deg": mel,
            "sway_path_m": path,
            "duration_s": tk[-1] - tk[0],
            "adcd_compensated_deg": am.sway_compensation(ek, dk, distance_m=4.0),
        }
        for k, v in ref.items():
            assert got[k][i] == pytest.approx(v, rel=RTOL), (i, k)


def _row_form_segment_measures(e, d, off, t_s, dist):
    """The whole-column measures in the row form (each step on (N, 3) rows, NumPy's einsum
    contractions, ``m[seg]`` gathers): the reference that the column form must equal to the
    bit. Returns the per-trial measures, the angles per row and the burn pattern vectors."""
    d = am.as_directions(d)
    n_seg = len(off) - 1
    seg = np.repeat(np.arange(n_seg), np.diff(off))
    ok = np.isfinite(d).all(1) & np.isfinite(e).all(1)
    st_ = ok[1:] & ok[:-1] & (seg[1:] == seg[:-1])
    de = np.diff(e, axis=0)[st_]
    out = {"sway_path_m": np.bincount(seg[1:][st_], weights=am._norm3(de), minlength=n_seg)}
    rows = np.flatnonzero(ok)
    seg, e, d = seg[ok], e[ok], d[ok]
    n = np.bincount(seg, minlength=n_seg)

    def adcd(u, sg, cnt):
        s = am._seg_sum(sg, n_seg, u)
        m = s / am._norm3(s)[:, None]
        th = am._angles(u, m[sg], rows=True)
        return m, np.degrees(am._seg_sum(sg, n_seg, th) / cnt), th

    def tangent(u, m, sg):
        c = np.einsum("ik,ijk->ij", u, am.tangent_frame(m)[sg])
        return (
            np.degrees(np.arctan2(c[:, 0], c[:, 1])),
            np.degrees(np.arctan2(c[:, 2], np.hypot(c[:, 0], c[:, 1]))),
        )

    m, out["adcd_deg"], th = adcd(d, seg, n)
    out["kappa"] = am._kappa_from_delta(am._seg_sum(seg, n_seg, 2.0 * np.sin(th / 2.0) ** 2) / n, n)
    yaw, pitch = tangent(d, m, seg)
    for key, a in (("sd_yaw_deg", yaw), ("sd_pitch_deg", pitch)):
        mu = am._seg_sum(seg, n_seg, a) / n
        out[key] = np.sqrt(am._seg_sum(seg, n_seg, (a - mu[seg]) ** 2) / (n - 1))
    out["mean_azimuth_deg"], out["mean_elevation_deg"] = am.direction_angles(m)
    e0 = am._seg_sum(seg, n_seg, e) / n[:, None]
    target = e0 + dist * m
    w = target - e0
    nrm = w / np.linalg.norm(w, axis=1, keepdims=True)
    dn = np.einsum("ij,ij->i", d, nrm[seg])
    s = np.einsum("ij,ij->i", target[seg] - e, nrm[seg]) / dn
    u = e + s[:, None] * d
    u[~(dn > 0) | ~(s > 0)] = np.nan
    u -= e0[seg]
    u = u / am._norm3(u)[:, None]
    okp = np.isfinite(u).all(1)
    segp, u = seg[okp], u[okp]
    mu, out["adcd_compensated_deg"], _ = adcd(u, segp, np.bincount(segp, minlength=n_seg))
    yc, pc = tangent(u, mu, segp)
    per_row = {"yaw_deg": yaw, "pitch_deg": pitch, "rows": rows, "yaw_compensated_deg": yc}
    per_row.update(pitch_compensated_deg=pc, rows_compensated=rows[okp])
    return out, per_row, u, mu


@pytest.mark.parametrize("layout", ["C", "F"])
def test_segment_measures_columns_equal_the_row_form_to_the_bit(layout):
    """The measures computed a column at a time are those of the row form (einsum
    contractions and gathers on (N, 3) rows) exactly, for row- and column-major input, with
    gaps; the burn pattern vectors too."""
    tr = _aiming_trials(seed=11, n_trials=7)
    e = np.asarray(np.vstack([r[2] for r in tr]), order=layout)
    d = np.asarray(np.vstack([r[3] for r in tr]) * 1.5, order=layout)  # normalised inside
    t = np.concatenate([r[1] for r in tr])
    off = np.r_[0, np.cumsum([len(r[1]) for r in tr])]
    ref, rows_ref, u_ref, mu_ref = _row_form_segment_measures(e, d, off, t, 4.0)
    got = am.segment_measures(e, d, off, t_s=t, distance_m=4.0, samples=True)
    for k, v in ref.items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    for k, v in rows_ref.items():
        np.testing.assert_array_equal(got[k], v, err_msg=k)
    burn = am.segment_measures(e, d, off, distance_m=4.0, measures="adcd", burn=True)
    np.testing.assert_array_equal(np.column_stack(burn["directions_compensated"]), u_ref)
    np.testing.assert_array_equal(burn["mean_compensated"], mu_ref)
    np.testing.assert_array_equal(burn["adcd_compensated_deg"], ref["adcd_compensated_deg"])


_FINITE = st.floats(-1e3, 1e3, allow_nan=False, allow_subnormal=False)


@settings(max_examples=60, deadline=None)
@given(rows=st.integers(1, 40), data=st.data())
def test_dot3_sums_three_products_as_einsum(rows, data):
    """The column form's dot products sum the three products as NumPy's einsum does
    (the reference: ``einsum("ij,ij->i")`` and ``einsum("ik,ijk->ij")``), bit for bit."""
    a = np.array(data.draw(st.lists(_FINITE, min_size=3 * rows, max_size=3 * rows)))
    b = np.array(data.draw(st.lists(_FINITE, min_size=9 * rows, max_size=9 * rows)))
    a, b = a.reshape(rows, 3), b.reshape(rows, 3, 3)
    cols = am.columns(a)
    ref = np.einsum("ij,ij->i", a, b[:, 0])
    assert np.array_equal(am._dot3(cols, am.columns(b[:, 0])), ref)
    c = np.einsum("ik,ijk->ij", a, b)
    for j in range(3):
        assert np.array_equal(am._dot3(cols, am.columns(b[:, j])), c[:, j])


@settings(max_examples=40, deadline=None)
@given(rows=st.integers(0, 30), data=st.data())
def test_take_columns_equals_boolean_indexing(rows, data):
    """``take_columns`` holds ``a[mask]`` (the reference) in column-major order, -0.0 and NaN
    kept, and ``columns`` gives its columns as contiguous arrays of the same values."""
    vals = data.draw(st.lists(_VALUES, min_size=rows * 3, max_size=rows * 3))
    a = np.array(vals, dtype=float).reshape(rows, 3)
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=rows, max_size=rows)), bool)
    got, ref = am.take_columns(a, mask), a[mask]
    assert got.shape == ref.shape and got.flags["F_CONTIGUOUS"]
    assert np.array_equal(got, ref, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(ref))
    for j, c in enumerate(am.columns(got)):
        assert c.flags["C_CONTIGUOUS"] and np.array_equal(c, ref[:, j], equal_nan=True)


def _samples_table(tr, shuffle_seed=None):
    df = pd.concat(
        [
            pd.DataFrame(
                {
                    "trial": name,
                    "t_s": t,
                    "eye_x_m": e[:, 0],
                    "eye_y_m": e[:, 1],
                    "eye_z_m": e[:, 2],
                    "dir_x": d[:, 0],
                    "dir_y": d[:, 1],
                    "dir_z": d[:, 2],
                }
            )
            for name, t, e, d in tr
        ],
        ignore_index=True,
    )
    if shuffle_seed is not None:  # rows in any order: grouped sorts by trial, then time
        df = df.sample(frac=1.0, random_state=shuffle_seed).reset_index(drop=True)
    return df


@pytest.mark.parametrize("shuffle", [None, 7])
def test_trial_measures_on_grouped_samples_equal_the_per_trial_loop(shuffle):
    from analyses import _aiming as A

    tr = _aiming_trials(seed=5)
    samples = _samples_table(tr, shuffle)
    trials = pd.DataFrame(
        {
            "trial": [r[0] for r in tr],
            "subject": ["01", "02"] * 3,
            "azimuth_deg": ["0", "30", "x", "60", "-30", "0"],
        }
    )
    opts = dict(AIM_OPTS)
    table = A.trial_measures(samples, trials, opts, compensate=True)
    assert list(table["trial"]) == [r[0] for r in tr]
    for i, (_name, _t, e, d) in enumerate(tr):
        ok = np.isfinite(d).all(1) & np.isfinite(e).all(1)
        row = table.iloc[i]
        assert row["n"] == ok.sum() and row["subject"] == trials.subject[i]
        assert row["adcd_deg"] == pytest.approx(
            am.angular_distance_from_center_direction(d[ok]), rel=RTOL
        )
        assert row["adcd_compensated_deg"] == pytest.approx(
            am.sway_compensation(e[ok], d[ok], distance_m=3.0), rel=RTOL
        )
    assert np.isnan(table["azimuth_nominal_deg"][2]) and table["azimuth_nominal_deg"][3] == 60


def test_binned_compensation_equals_the_per_trial_and_bin_loop():
    from analyses.sway_compensation import binned

    tr = _aiming_trials(seed=11, n_trials=4)
    samples = _samples_table(tr, shuffle_seed=3)
    got = binned(samples, [r[0] for r in tr], 3.0, 4, 1.5, start_s=None)
    ref = []
    for name, t, e, d in tr:
        b = am.time_bins(t, n_bins=4, width_s=1.5)
        for k in range(4):
            sel = (b == k) & np.isfinite(d).all(1) & np.isfinite(e).all(1)
            if sel.sum() >= 3:
                ref.append(
                    (
                        name,
                        k + 1,
                        sel.sum(),
                        am.angular_distance_from_center_direction(d[sel]),
                        am.sway_compensation(e[sel], d[sel], distance_m=3.0),
                    )
                )
    assert [(r.trial, r.bin, r.n) for r in got.itertuples()] == [r[:3] for r in ref]
    np.testing.assert_allclose(got["adcd_deg"], [r[3] for r in ref], rtol=RTOL)
    np.testing.assert_allclose(got["adcd_compensated_deg"], [r[4] for r in ref], rtol=RTOL)


@settings(max_examples=30, deadline=None)
@given(
    st.integers(0, 3000),
    st.integers(1, 9),
    st.sampled_from(["%.6f", "%.6g", "%d"]),
    st.integers(0, 2**32 - 1),
)
def test_simulated_text_rows_equal_one_format_per_row(n, width, f, seed):
    from pipeline.simulate.writers import _format_rows

    v = np.random.default_rng(seed).normal(size=(n, width)) * 1e3
    fmts = ["%d"] + [f] * (width - 1)
    # reference: one ``%`` per row, rows joined by the line end (the writers' layout)
    ref = "".join((",".join(fmts) % tuple(r)) + "\r\n" for r in v.tolist()) or "\r\n"
    assert _format_rows(v, fmts, ",", "\r\n") == ref


def test_trial_measures_every_column_equals_the_per_trial_functions():
    """Every column of the whole-column trial_measures against the public per-trial functions
    on each trial's kept samples (the loop the analyses ran before), with gaps, a trial with
    orientations only (positions NaN: direction measures only) and a trial with 2 samples
    (left out)."""
    from analyses import _aiming as A
    from pipeline.measures.sway import sway_path

    tr = _aiming_trials(seed=9, n_trials=5)
    name, t, e, d = tr[2]
    tr[2] = (name, t, np.full_like(e, np.nan), d)  # orientations only
    tr.append(("t99", np.arange(2) / 50.0, tr[0][2][:2], tr[0][3][:2]))
    samples = _samples_table(tr, shuffle_seed=2)
    trials = pd.DataFrame({"trial": [r[0] for r in tr], "subject": ["01", "02", "03"] * 2})
    opts = dict(AIM_OPTS)
    table = A.trial_measures(samples, trials, opts, compensate=True)
    assert list(table["trial"]) == [r[0] for r in tr[:-1]]  # t99 has fewer than 3 samples
    for i, (name, t, e, d) in enumerate(tr[:-1]):
        has_pos = np.isfinite(e).any()
        ok = np.isfinite(d).all(1) & (np.isfinite(e).all(1) if has_pos else True)
        dk, ek, tk = d[ok], e[ok], t[ok]
        yaw, pitch = am.tangent_angles(dk)
        maz, mel = am.direction_angles(am.mean_direction(dk))
        saz, sel = am.direction_angles(dk)
        ref = {
            "n": ok.sum(),
            "n_dropped": (~ok).sum(),
            "adcd_deg": am.angular_distance_from_center_direction(dk),
            "kappa": am.vmf_concentration(dk),
            "sd_yaw_deg": np.std(yaw, ddof=1),
            "sd_pitch_deg": np.std(pitch, ddof=1),
            "mean_azimuth_deg": maz,
            "mean_elevation_deg": mel,
            "sample_elevation_mean_deg": np.mean(sel),
            "azimuth_sectors_visited": np.count_nonzero(
                np.histogram(saz, bins=12, range=(-180, 180))[0]
            ),
            "sway_path_m": sway_path(ek) if has_pos else np.nan,  # kept samples, bridged
            "duration_s": tk[-1] - tk[0],
            "adcd_compensated_deg": (
                am.sway_compensation(ek, dk, distance_m=3.0) if has_pos else np.nan
            ),
        }
        row = table.iloc[i]
        for k, v in ref.items():
            if np.isnan(v):
                assert np.isnan(row[k]), (name, k)
            else:
                assert row[k] == pytest.approx(v, rel=RTOL), (name, k)


def test_sectors_visited_follow_the_histogram_bin_rule():
    # edges of np.histogram(range=(-180, 180), bins=12) at -180 + 30 k; 180 falls in the last
    from analyses._aiming import _sectors_visited

    az = np.array([-180.0, -150.0, -150.0 - 1e-13, 179.999, 180.0, 0.0, 30.0, 29.9999])
    seg = np.array([0, 0, 0, 0, 0, 1, 1, 1])
    got = _sectors_visited(az, seg, 2)
    ref = [
        np.count_nonzero(np.histogram(az[seg == s], bins=12, range=(-180, 180))[0])
        for s in range(2)
    ]
    assert list(got) == ref == [3, 2]


def _tangent_loop(samples, keep, most):
    """The per-trial path tangent_samples took before it worked on whole columns: each kept
    trial's finite rows, in time order, through the public tangent_angles."""
    from analyses import _aiming as A

    names, ts, yaws, pitches = [], [], [], []
    for trial, (t, _, d) in A.by_trial(samples).items():
        if trial not in set(keep):
            continue
        ok = np.isfinite(d).all(1)
        if ok.sum() < 3:
            continue
        yaw, pitch = am.tangent_angles(d[ok])
        idx = A._subsample(len(yaw), most)
        names += [trial] * len(idx)
        ts.append(t[ok][idx])
        yaws.append(yaw[idx])
        pitches.append(pitch[idx])
    return names, np.concatenate(ts), np.concatenate(yaws), np.concatenate(pitches)


@pytest.mark.parametrize("most", [0, 25])
def test_tangent_samples_equal_the_per_trial_loop_to_the_bit(most):
    """tangent_samples without compensation (all trials at once) against the per-trial
    tangent_angles loop: the same rows and every yaw and pitch equal (==, the statistics of
    circularity use them); gaps, shuffled rows, a trial left out, one with 2 finite rows."""
    from analyses import _aiming as A

    tr = _aiming_trials(seed=5, n_trials=7)
    t, e, d = tr[4][1][:6], tr[4][2][:6].copy(), tr[4][3][:6].copy()
    d[2:6] = np.nan  # 2 finite rows: left out by both
    tr[4] = ("t04", t, e, d)
    samples = _samples_table(tr, shuffle_seed=9)
    keep = [r[0] for r in tr if r[0] != "t02"]
    names, ts, yaws, pitches = _tangent_loop(samples, keep, most)
    got = A.tangent_samples(samples, keep, max_per_trial=most)
    assert list(got["trial"]) == names and "t04" not in names and "t02" not in names
    np.testing.assert_array_equal(got["t_s"].to_numpy(), ts)
    np.testing.assert_array_equal(got["yaw_deg"].to_numpy(), yaws)
    np.testing.assert_array_equal(got["pitch_deg"].to_numpy(), pitches)


@settings(max_examples=30, deadline=None)
@given(
    st.lists(st.integers(3, 120), min_size=1, max_size=5),
    st.floats(1e-4, 0.5),
    st.integers(0, 2**32 - 1),
)
def test_tangent_samples_equal_the_loop_for_any_spread(sizes, spread, seed):
    """The same equality (==) for trials of any length and spread around any direction."""
    from analyses import _aiming as A

    rng = np.random.default_rng(seed)
    tr = []
    for i, n in enumerate(sizes):
        m = rng.normal(size=3) * [1, 1, 0.3] + [0, 0.5, 0]
        d = m / np.linalg.norm(m) + rng.normal(0, spread, (n, 3))
        d *= rng.uniform(0.5, 2.0, (n, 1))  # not unit: normalised on the way
        tr.append((f"s{i}", np.arange(n) / 60.0, np.zeros((n, 3)), d))
    samples = _samples_table(tr, shuffle_seed=seed % 1000)
    keep = [r[0] for r in tr]
    names, ts, yaws, pitches = _tangent_loop(samples, keep, 0)
    got = A.tangent_samples(samples, keep, max_per_trial=0)
    assert list(got["trial"]) == names
    np.testing.assert_array_equal(got["yaw_deg"].to_numpy(), yaws)
    np.testing.assert_array_equal(got["pitch_deg"].to_numpy(), pitches)


@pytest.mark.parametrize("compensated", [False, True])
@pytest.mark.parametrize("most", [0, 25])
def test_figure_points_equal_the_per_trial_tangent_samples(compensated, most):
    """figure_points (all trials at once) against tangent_samples (the per-trial
    sway_compensation with compensation; without, the path checked against the per-trial
    tangent_angles above): the same samples in the same order, yaw and pitch equal to
    rounding; a trial outside the list is left out."""
    from analyses import _aiming as A

    tr = _aiming_trials(seed=21, n_trials=5)
    samples = _samples_table(tr, shuffle_seed=4)
    keep = [r[0] for r in tr if r[0] != "t03"]
    kw = {"max_per_trial": most, "compensated": compensated, "distance_m": 3.0}
    ref = A.tangent_samples(samples, keep, **kw)
    got = A.figure_points(samples, keep, **kw)
    assert "t03" not in set(got["trial"]) and len(ref) > 0
    assert list(got["trial"]) == list(ref["trial"])
    np.testing.assert_array_equal(got["t_s"], ref["t_s"])
    for c in ("yaw_deg", "pitch_deg"):  # degrees, spread about 0.2
        np.testing.assert_allclose(got[c], ref[c], rtol=RTOL, atol=1e-12)
    if most:
        assert got.groupby("trial").size().max() == most


@pytest.mark.parametrize("most", [0, 25])
def test_compensated_figure_points_from_the_kept_burn_patterns(most):
    """After trial_measures has measured the compensated ADCD, figure_points takes the burn
    patterns it kept: the same samples, in the same order, as the per-trial
    sway_compensation of tangent_samples, yaw and pitch equal to rounding (1e-12); a trial
    without positions and one not asked for are left out, as by the path that computes them
    (also compared)."""
    from analyses import _aiming as A

    tr = _aiming_trials(seed=23, n_trials=6)
    name, t, e, d = tr[5]
    tr[5] = (name, t, np.full_like(e, np.nan), d)  # orientations only
    samples = _samples_table(tr, shuffle_seed=2)
    samples["trial"] = samples["trial"].astype("category")  # as load gives it
    keep = [r[0] for r in tr if r[0] != "t01"]
    kw = {"max_per_trial": most, "compensated": True, "distance_m": 3.0}
    fresh = A.figure_points(samples, keep, **kw)  # nothing kept yet: computed here
    trials = pd.DataFrame({"trial": [r[0] for r in tr], "subject": ["01", "02"] * 3})
    opts = dict(AIM_OPTS)
    A.trial_measures(samples, trials, opts, compensate=True)
    g = A.grouped(samples)
    assert A._burn_points(g, np.ones(len(g.names), bool), 3.0, most) is not None  # kept
    got = A.figure_points(samples, keep, **kw)
    ref = A.tangent_samples(samples, keep, **kw)
    assert set(got["trial"]) == {r[0] for r in tr} - {"t01", "t05"}
    for other in (ref, fresh):
        assert list(got["trial"]) == list(other["trial"])
        np.testing.assert_array_equal(got["t_s"], other["t_s"])
        for c in ("yaw_deg", "pitch_deg"):
            np.testing.assert_allclose(got[c], other[c], rtol=RTOL, atol=1e-12)


def test_trial_measures_kept_for_the_same_table_only(monkeypatch):
    """The analyses of one run measure the trials once: a second call on the same table (or a
    shallow copy, as analyses._aiming.load hands out) takes the kept table, the compensated
    ADCD is added when first asked for and equals the one measured with the rest; a table
    whose direction column changed is measured again."""
    from analyses import _aiming as A

    tr = _aiming_trials(seed=13, n_trials=4)
    samples = _samples_table(tr)
    samples["trial"] = samples["trial"].astype("category")  # as load gives it
    trials = pd.DataFrame({"trial": [r[0] for r in tr], "subject": ["01", "02"] * 2})
    opts = dict(AIM_OPTS)
    calls = []
    real = am.segment_measures
    monkeypatch.setattr(am, "segment_measures", lambda *a, **k: calls.append(k) or real(*a, **k))
    plain = A.trial_measures(samples, trials, opts, compensate=False)
    comp = A.trial_measures(samples.copy(deep=False), trials.copy(), opts, compensate=True)
    assert len(calls) == 2 and calls[1]["measures"] == "adcd"  # the base table was kept
    again = A.trial_measures(samples.copy(deep=False), trials, opts, compensate=True)
    assert len(calls) == 2
    pd.testing.assert_frame_equal(comp, again, check_exact=True)
    pd.testing.assert_frame_equal(comp.drop(columns="adcd_compensated_deg"), plain)
    for i, (_, _, e, d) in enumerate(tr):
        ok = np.isfinite(d).all(1) & np.isfinite(e).all(1)
        assert comp["adcd_compensated_deg"][i] == pytest.approx(
            am.sway_compensation(e[ok], d[ok], distance_m=3.0), rel=RTOL
        )
    # a caller's edit of its copy is never seen by the next caller
    mine = A.trial_measures(samples, trials, opts, compensate=False)
    mine["adcd_deg"] = 0.0
    assert (A.trial_measures(samples, trials, opts, compensate=False)["adcd_deg"] > 0).all()
    changed = samples.copy(deep=False)
    changed["dir_x"] = changed["dir_x"] + 1e-3
    other = A.trial_measures(changed, trials, opts, compensate=False)
    assert len(calls) == 3 and not np.allclose(other["adcd_deg"], plain["adcd_deg"], rtol=1e-9)


def test_trial_measures_compensated_in_the_same_pass(monkeypatch):
    """Asked for the compensated ADCD first, trial_measures measures everything in one pass;
    the table and the kept burn patterns are exactly those of the two passes (the plain
    table first, the compensated ADCD added later)."""
    from analyses import _aiming as A

    tr = _aiming_trials(seed=17, n_trials=5)
    samples = _samples_table(tr)
    samples["trial"] = samples["trial"].astype("category")  # as load gives it
    trials = pd.DataFrame({"trial": [r[0] for r in tr], "subject": list("abcab")})
    opts = dict(AIM_OPTS)
    calls = []
    real = am.segment_measures
    monkeypatch.setattr(am, "segment_measures", lambda *a, **k: calls.append(k) or real(*a, **k))
    one = A.trial_measures(samples, trials, opts, compensate=True)
    assert len(calls) == 1 and calls[0]["distance_m"] == 3.0 and calls[0]["measures"] == "all"
    burn_one = A._MEASURES["entry"]["burn"][3.0]
    A._GROUPED.clear()
    A._MEASURES.clear()
    A.trial_measures(samples, trials, opts, compensate=False)
    two = A.trial_measures(samples, trials, opts, compensate=True)
    assert len(calls) == 3 and calls[2]["measures"] == "adcd"
    pd.testing.assert_frame_equal(one, two, check_exact=True)
    burn_two = A._MEASURES["entry"]["burn"][3.0]
    for k in ("mean_compensated", "segment_compensated", "rows_compensated"):
        np.testing.assert_array_equal(burn_one[k], burn_two[k])
    for a, b in zip(burn_one["directions_compensated"], burn_two["directions_compensated"]):
        np.testing.assert_array_equal(a, b)
    for i, (_, _, e, d) in enumerate(tr):  # the per-trial reference
        ok = np.isfinite(d).all(1) & np.isfinite(e).all(1)
        assert one["adcd_compensated_deg"][i] == pytest.approx(
            am.sway_compensation(e[ok], d[ok], distance_m=3.0), rel=RTOL
        )


_VALUES = st.sampled_from([0.0, -0.0, 1.5, -2.0, 1e308, np.nan, np.inf, -np.inf])


@settings(max_examples=60, deadline=None)
@given(
    rows=st.integers(0, 40),
    cols=st.integers(0, 4),
    data=st.data(),
)
def test_finite_rows_and_take_rows_equal_the_numpy_reductions(rows, cols, data):
    """The column-at-a-time row check and the ``compress`` row copy give what
    ``np.isfinite(a).all(axis=-1)`` and boolean indexing give (the reference), for any mix of
    finite, NaN and infinite values, empty arrays and other dimensions."""
    vals = data.draw(st.lists(_VALUES, min_size=rows * cols, max_size=rows * cols))
    a = np.array(vals, dtype=float).reshape(rows, cols)
    ok = am.finite_rows(a)
    assert ok.dtype == bool and np.array_equal(ok, np.isfinite(a).all(axis=-1))
    mask = np.array(data.draw(st.lists(st.booleans(), min_size=rows, max_size=rows)), bool)
    got, ref = am.take_rows(a, mask), a[mask]
    assert got.shape == ref.shape and np.array_equal(got, ref, equal_nan=True)
    assert np.array_equal(np.signbit(got), np.signbit(ref))  # -0.0 kept
    b = a.reshape(1, rows, cols)  # not 2-D: the plain reduction over the last axis
    assert np.array_equal(am.finite_rows(b), np.isfinite(b).all(axis=-1))


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(0, 30), max_size=60), st.integers(0, 2**32 - 1))
def test_spreader_equals_take_for_ascending_ids(ids, seed):
    """The per-row spread of per-segment values for ascending segment ids (skipped ids, runs,
    an empty block) equals ``take`` (the reference), values and -0.0 alike."""
    g = np.sort(np.asarray(ids, dtype=np.int64))
    v = np.random.default_rng(seed).normal(size=31)
    v[3] = -0.0
    got = am._spreader(g)(v)
    assert got.shape == g.shape and np.array_equal(got, v.take(g))
    assert np.array_equal(np.signbit(got), np.signbit(v.take(g)))
