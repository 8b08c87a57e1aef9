"""The faster routes of the Monte Carlo engine give the numbers of the direct ones, bit for bit:
percentiles from one sort (against ``np.percentile``), depths from shared draws (against
``rng.uniform`` / ``rng.normal``), one cell at a time with shared draws (against
``run_montecarlo``), the variance-noise fits of many series at once (against a per-series
least-squares line, as ``scipy.stats.linregress`` would fit it), the reprojection error in
blocks (against one block), and the coordinate-first inputs, DLT and reprojection error
(against the interleaved (B, N, 3|2) route)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as hst

from pipeline.calibration import montecarlo as mc
from pipeline.calibration.patterns import (
    TRANSLATIONAL_AIMING_SD_M,
    constellation_depths,
    draw_constellation_variates,
    pattern_depth_levels,
)


def _grid(**kw):
    base = dict(
        points=(9,),
        depths_m=(1.0,),
        noise_px=(3.0,),
        iterations=40,
        seed=11,
        near_m=0.9,
        condition_numbers=False,
    )
    return mc.MonteCarloGrid(**(base | kw))


@settings(max_examples=60, deadline=None)
@given(
    n=hst.integers(1, 60),
    rows=hst.integers(1, 5),
    decimals=hst.sampled_from([None, 0, 1]),
    q=hst.lists(hst.floats(0.0, 100.0), min_size=1, max_size=4),
    seed=hst.integers(0, 2**32 - 1),
)
def test_percentiles_equal_numpy_bit_for_bit(n, rows, decimals, q, seed):
    # reference: numpy's own np.percentile (linear), including the sign of zeros
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(rows, n)) * 10.0 ** rng.uniform(-3, 3)
    if decimals is not None:  # ties and signed zeros
        a = np.round(a, decimals)
    ref = np.percentile(a, q, axis=-1)
    got = mc.percentiles(a, q)
    assert np.array_equal(ref, got)
    assert np.array_equal(np.signbit(ref), np.signbit(got))


def test_percentile_of_sorted_by_hand():
    # hand calculation: n = 5, q = 25 -> virtual index 1.0 -> the 2nd value; q = 30 -> 1.2,
    # 2 + 0.2 (4 - 2) = 2.4
    s = np.array([[1.0, 2.0, 4.0, 8.0, 16.0]])
    assert mc.percentile_of_sorted(s, 25.0)[0] == 2.0
    assert mc.percentile_of_sorted(s, 30.0)[0] == pytest.approx(2.4, rel=1e-15)
    assert mc.percentile_of_sorted(s, 100.0)[0] == 16.0


@pytest.mark.parametrize("pattern", ["Random", "Sequential", "Magic", "Static"])
@pytest.mark.parametrize("near, depth", [(0.25, 0.1), (0.9, 1.0), (2.5, 1.5)])
def test_depths_from_variates_equal_direct_draws(pattern, near, depth):
    # reference: the draws of the design (rng.uniform for Random, levels + rng.normal jitter
    # for the grid patterns) from a generator in the same state
    n, B = 16, 30
    uv, w = draw_constellation_variates(pattern, n, B, np.random.default_rng(3), 1280, 1024)
    z = constellation_depths(pattern, n, w, near, depth)
    ref = np.random.default_rng(3)
    if pattern == "Random":
        ref.uniform(0.1 * 1280, (1 - 0.1) * 1280, (B, n))
        ref.uniform(0.1 * 1024, (1 - 0.1) * 1024, (B, n))
        expect = ref.uniform(near, near + depth, (B, n))
    else:
        lv = pattern_depth_levels(pattern, 4, near, depth)
        expect = lv[None, :] + ref.normal(0.0, TRANSLATIONAL_AIMING_SD_M, (B, n))
    assert np.array_equal(z, expect)


def test_cell_values_with_shared_draws_equal_run_montecarlo():
    # reference: run_montecarlo on the one-cell grid, drawn afresh for every geometry
    memo: dict = {}
    for pattern, n in (("Random", 9), ("Magic", 9)):
        for near in (0.5, 2.0):
            for hfov in (30.0, 40.0):
                g = _grid(
                    patterns=(pattern,),
                    points=(n,),
                    near_m=near,
                    noise_models=("rectangular",),
                    display=replace(mc.Display(), hfov_deg=hfov),
                )
                ref = mc.run_montecarlo(g, show_progress=False, threads=1)
                got = mc.cell_values(g, g.cells()[0], ("rq", "closed-form"), memo)
                assert np.array_equal(ref.values[0], got, equal_nan=True)
    assert len(memo) == 2  # one draw per cell, shared by 4 geometries each


def test_cell_values_refuses_the_remedy():
    g = _grid(remedy=True)
    with pytest.raises(ValueError):
        mc.cell_values(g, g.cells()[0])


def _fits_one_by_one(summary: pd.DataFrame) -> pd.DataFrame:
    """The per-series loop: sort each series by noise SD and fit two least-squares lines."""
    keys = list(mc._FIT_KEYS)
    rows = []
    for k, g in summary.groupby(keys, sort=False, observed=True):
        g = g.sort_values("noise_sd_px")
        s, y = g["noise_sd_px"].to_numpy(float), g["variance"].to_numpy(float)
        ok = np.isfinite(y)
        if ok.sum() < 3 or np.ptp(s[ok]) == 0:
            continue
        a, b, r2 = mc._line(s[ok] ** 2, y[ok])
        _, b1, r21 = mc._line(s[ok], y[ok])
        rows.append(
            dict(zip(keys, k))
            | {
                "n_levels": int(ok.sum()),
                "intercept": a,
                "slope_per_px2": b,
                "r2": r2,
                "slope_per_px": b1,
                "r2_vs_sd": r21,
            }
        )
    return pd.DataFrame(rows, columns=keys + list(rows[0])[len(keys) :])


def test_variance_noise_fits_equal_series_by_series():
    g = _grid(points=(9, 16), depths_m=(0.5, 1.0), noise_px=(0.0, 2.0, 4.0, 6.0), iterations=30)
    s = mc.run_montecarlo(g, show_progress=False).summary()
    variants = [s, s.sample(frac=1.0, random_state=2)]
    t = s.copy()
    t.loc[t.index[::7], "variance"] = np.nan  # non-finite variances drop levels
    variants.append(t)
    t = s.copy()
    t.loc[t.noise_range_px == 4.0, "noise_sd_px"] = 2.0 / 3.0  # tied noise levels
    variants.append(t)
    variants.append(s[~((s.noise_range_px == 6.0) & (s.n_points == 9))])  # unequal lengths
    for v in variants:
        pd.testing.assert_frame_equal(
            mc.variance_noise_fits(v), _fits_one_by_one(v), check_exact=True
        )
    # and the slope is the least-squares one (np.polyfit as the reference)
    f = mc.variance_noise_fits(s)
    row = f[(f.decomposition == "rq") & (f.parameter == "eyepoint_z_mm")].iloc[0]
    q = s[
        (s.decomposition == "rq")
        & (s.parameter == "eyepoint_z_mm")
        & (s.n_points == row.n_points)
        & (s.depth_range_m == row.depth_range_m)
    ]
    slope = np.polyfit(q.noise_sd_px**2, q.variance, 1)[0]
    assert row.slope_per_px2 == pytest.approx(slope, rel=1e-9)


def test_reprojection_rms_blocks_equal_one_block():
    g = _grid(points=(20,), noise_px=(4.0,), iterations=600)
    X, x, _ = mc._simulate_inputs(g, g.cells()[0])
    from pipeline.calibration import batch

    P = batch.dlt_batch(X, x)
    blocked = mc.reprojection_rms(P, X, x)  # 600 cases: three blocks
    assert X.shape[0] > mc._RMS_BLOCK
    assert np.array_equal(blocked, mc._reprojection_rms(P, X, x))


def test_cell_statistics_with_missing_values_equal_nan_functions():
    # reference: numpy's nan-aware functions on the whole array (rows without NaN, rows of
    # NaN only, rows with some NaN and rows of zeros all present)
    rng = np.random.default_rng(4)
    a = rng.normal(size=(6, 2, 50, 3))
    a[0, :, ::5, 1] = np.nan
    a[1, :, :, 2] = np.nan
    a[2, 0, ::3, 0] = np.inf
    a[3] = np.round(a[3])
    a[4, 1] = 0.0
    s = mc._stats(a, axis=2)
    b = np.moveaxis(np.where(np.isfinite(a), a, np.nan), 2, -1)
    with np.errstate(all="ignore"), pytest.warns(RuntimeWarning):
        q = np.nanpercentile(b, [25, 50, 75], axis=-1)
        var = np.nanvar(b, axis=-1, ddof=1)
    for got, ref in ((s["median"], q[1]), (s["iqr"], q[2] - q[0]), (s["variance"], var)):
        assert np.array_equal(got, ref, equal_nan=True)
        assert np.array_equal(np.signbit(got), np.signbit(ref))
    assert np.array_equal(s["n_finite"], np.isfinite(b).sum(axis=-1))


def _bits(a):
    return np.ascontiguousarray(a, dtype=float).view(np.uint64)


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(patterns=("Sequential",), noise_models=("rectangular",)),
        dict(patterns=("Magic",), noise_models=("fixed",), depths_m=(0.0,)),
        dict(cant_deg=(4.0,)),  # a canted display: the interleaved route, then split
        dict(remedy=True),
        # no noise: the coordinate-first route draws no offsets, the interleaved one adds
        # the signed zeros it draws
        dict(noise_px=(0.0,)),
        dict(noise_px=(0.0,), patterns=("Sequential",), noise_models=("rectangular",)),
        dict(noise_px=(0.0,), patterns=("Magic",), noise_models=("fixed",)),
    ],
)
def test_coordinate_first_inputs_equal_interleaved_ones(kw):
    # against _simulate_inputs (the interleaved (B, N, 3|2) route), bit for bit
    g = _grid(iterations=30, **kw)
    (cell,) = g.cells()
    X, x, H = mc._simulate_inputs(g, cell)
    world, image = np.empty((3, 30, 9)), np.empty((2, 30, 9))
    H2 = mc._simulate_into(g, cell, world, image)
    assert np.array_equal(_bits(np.moveaxis(world, 0, -1)), _bits(X))
    assert np.array_equal(_bits(np.moveaxis(image, 0, -1)), _bits(x))
    assert (H is None and H2 is None) or np.array_equal(_bits(H), _bits(H2))
    if kw.get("noise_px") == (0.0,):  # the route without offsets was taken
        assert mc._coordinate_variates(g, cell, mc._cell_rng(g, cell))[3] is None


def test_noise_offset_coordinates_by_hand():
    # hand calculation: the direction drawn first, then the magnitude, offset m (cos a, sin a)
    rng = np.random.default_rng(5)
    du, dv = mc.noise_offset_coordinates(np.random.default_rng(5), (4, 7), 6.0, "normal")
    a = rng.uniform(0.0, 2.0 * np.pi, (4, 7))
    m = rng.normal(0.0, 2.0, (4, 7))
    assert np.array_equal(_bits(du), _bits(np.cos(a) * m))
    assert np.array_equal(_bits(dv), _bits(np.sin(a) * m))
    both = mc.noise_offsets(np.random.default_rng(5), (4, 7), 6.0, "normal")
    assert np.array_equal(_bits(both[..., 0]), _bits(du))


@pytest.mark.parametrize("normalize", ["isotropic", "per-axis", "none"])
def test_dlt_batch_components_equals_dlt_batch(normalize):
    # against dlt_batch on the interleaved points: 1100 cases (three chunks of 512), a few
    # non-finite and one coplanar case, bit for bit
    from pipeline.calibration import batch

    g = _grid(iterations=1100, points=(12,), noise_px=(2.0,))
    (cell,) = g.cells()
    X, x, _ = mc._simulate_inputs(g, cell)
    X, x = X.copy(), x.copy()
    X[3, 2, 1] = np.nan
    x[700, 0, 0] = np.inf
    X[900, :, 2] = 1.0  # every point in one plane
    P = batch.dlt_batch(X, x, normalize=normalize)
    Pc = batch.dlt_batch_components(
        np.moveaxis(X, -1, 0).copy(), np.moveaxis(x, -1, 0).copy(), normalize=normalize
    )
    assert np.isnan(Pc[[3, 700]]).all()
    assert np.array_equal(_bits(Pc), _bits(P))
    with pytest.raises(mc.InputError):
        batch.dlt_batch_components(np.moveaxis(X, -1, 0)[:2], np.moveaxis(x, -1, 0))


def test_reprojection_rms_components_equal_interleaved():
    from pipeline.calibration import batch

    g = _grid(iterations=600)
    (cell,) = g.cells()
    X, x, _ = mc._simulate_inputs(g, cell)
    P = batch.dlt_batch(X, x)
    rc = mc.reprojection_rms_components(
        P, np.moveaxis(X, -1, 0).copy(), np.moveaxis(x, -1, 0).copy()
    )
    assert np.array_equal(_bits(rc), _bits(mc.reprojection_rms(P, X, x)))
    # and the calibration core's reprojection_rms_batch, to rounding
    assert np.allclose(rc, batch.reprojection_rms_batch(P, X, x), rtol=1e-12, atol=0)


@pytest.mark.parametrize("method", ["rq", "closed-form"])
def test_decompose_batch_parameters_only_equal_the_full_decomposition(method):
    # against decompose_batch's full dict (matrices, t, orthogonality error too), bit for bit
    from pipeline.calibration import batch

    g = _grid(iterations=300, noise_px=(5.0,))
    (cell,) = g.cells()
    X, x, _ = mc._simulate_inputs(g, cell)
    P = batch.dlt_batch(X, x)
    full = batch.decompose_batch(P, method)
    part = batch.decompose_batch(P, method, full=False)
    assert sorted(part) == ["C", "cx", "cy", "euler_deg", "fx", "fy", "sign", "skew"]
    for k, v in part.items():
        assert np.array_equal(_bits(v), _bits(full[k])), k


def test_remedy_homographies_equal_full_svd_and_einsum_route():
    # against homography_2d as first written (np.einsum normalisation, full SVD), bit for bit
    from pipeline.calibration.normalize import normalization_transform

    rng = np.random.default_rng(4)
    src = rng.uniform(100, 1000, (200, 9, 2))
    dst = src @ np.array([[1.01, 0.02], [-0.03, 0.99]]) + 5 + rng.normal(0, 0.5, src.shape)
    Ts, Td = normalization_transform(src), normalization_transform(dst)
    s = np.einsum("...ij,...nj->...ni", Ts[..., :2, :2], src) + Ts[..., None, :2, 2]
    d = np.einsum("...ij,...nj->...ni", Td[..., :2, :2], dst) + Td[..., None, :2, 2]
    x, y, u, v = s[..., 0], s[..., 1], d[..., 0], d[..., 1]
    z, o = np.zeros_like(x), np.ones_like(x)
    A = np.concatenate(
        [
            np.stack([-x, -y, -o, z, z, z, u * x, u * y, u], axis=-1),
            np.stack([z, z, z, -x, -y, -o, v * x, v * y, v], axis=-1),
        ],
        axis=-2,
    )
    Hn = np.linalg.svd(A)[2][..., -1, :].reshape(-1, 3, 3)
    H = np.linalg.inv(Td) @ Hn @ Ts
    ref = H / H[..., 2:3, 2:3]
    assert np.array_equal(_bits(mc.homography_2d(src, dst)), _bits(ref))


def test_zero_eye_rotation_is_scipys_identity():
    # against scipy's Rotation.from_euler, bit for bit (the default display skips scipy)
    from scipy.spatial.transform import Rotation

    ref = Rotation.from_euler("xyz", (0.0, 0.0, 0.0), degrees=True).as_matrix()
    assert np.array_equal(_bits(mc.Display().R()), _bits(ref))
    turned = mc.Display(rotation_deg=(0.0, 5.0, 0.0)).R()
    assert np.array_equal(turned, Rotation.from_euler("xyz", (0, 5, 0), degrees=True).as_matrix())
