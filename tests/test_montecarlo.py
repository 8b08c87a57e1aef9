"""Monte Carlo engine and acquisition patterns (thesis 6.5-6.6, 7.1.3, 7.3)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as hst

from pipeline.calibration import batch
from pipeline.calibration.montecarlo import (
    PARAMETERS,
    Display,
    MonteCarloGrid,
    homography_2d,
    make_chunks,
    noise_offsets,
    reprojection_rms,
    run_chunk,
    run_montecarlo,
    summarize_iterations,
    variance_noise_fits,
)
from pipeline.calibration.patterns import (
    crosshair_grid,
    draw_constellations,
    magic_square,
    normal_variates,
    pattern_depth_levels,
    points_from_screen,
)
from pipeline.errors import InputError

FAST = dict(condition_numbers=False, threads=None)


def _grid(**kw):
    base = dict(
        points=(16,), depths_m=(1.0,), noise_px=(0.0, 5.0), iterations=50, condition_numbers=False
    )
    base.update(kw)
    return MonteCarloGrid(**base)


# ----------------------------------------------------------------------------- patterns
def test_lo_shu():
    # the Lo Shu square, the published 3x3 magic square (Siamese construction)
    assert magic_square(3).tolist() == [[8, 1, 6], [3, 5, 7], [4, 9, 2]]


@pytest.mark.parametrize("k", range(3, 11))
def test_magic_square_property(k):
    m = magic_square(k)
    total = k * (k * k + 1) // 2  # hand formula of the magic constant
    assert sorted(m.ravel().tolist()) == list(range(1, k * k + 1))
    assert (m.sum(axis=0) == total).all() and (m.sum(axis=1) == total).all()
    assert np.trace(m) == total and np.trace(m[:, ::-1]) == total


def test_magic_depths_equal_row_and_column_means():
    # thesis fig. 7.2b: every crosshair row and column has the same mean depth; Sequential's
    # column means grow (fig. 7.2a); Static is one plane
    k, near, rng_m = 5, 0.5, 1.0
    mag = pattern_depth_levels("Magic", k, near, rng_m).reshape(k, k)
    seq = pattern_depth_levels("Sequential", k, near, rng_m).reshape(k, k)
    mid = near + rng_m / 2  # mean of the evenly spaced levels, by hand
    np.testing.assert_allclose(mag.mean(axis=0), mid, rtol=1e-12)
    np.testing.assert_allclose(mag.mean(axis=1), mid, rtol=1e-12)
    assert np.all(np.diff(seq.mean(axis=0)) > 0)
    assert sorted(mag.ravel()) == pytest.approx(sorted(seq.ravel()))
    assert np.ptp(pattern_depth_levels("Static", k, near, rng_m)) == 0


def test_points_from_screen_reprojects_with_opencv():
    # X = C + Z R^T K^-1 (u, v, 1): OpenCV's projectPoints of X gives back (u, v)
    cv2 = pytest.importorskip("cv2")
    d = Display(eye_m=(0.1, -0.05, 0.3), rotation_deg=(5.0, -10.0, 3.0))
    rng = np.random.default_rng(1)
    uv = rng.uniform(0, 1000, (30, 2))
    z = rng.uniform(0.3, 2.0, 30)
    X = points_from_screen(uv, z, d.K(), d.R(), d.C())
    R = d.R()
    rvec, _ = cv2.Rodrigues(R)
    tvec = -R @ d.C()
    proj, _ = cv2.projectPoints(X, rvec, tvec, d.K(), None)
    np.testing.assert_allclose(proj[:, 0, :], uv, atol=1e-9)
    # depth along the principal axis, by hand: third camera coordinate
    np.testing.assert_allclose((X - d.C()) @ R.T[:, 2], z, rtol=1e-12)


def test_grid_pattern_needs_square_number():
    with pytest.raises(InputError, match="square number"):
        draw_constellations("Magic", 20, 2, np.random.default_rng(0), 100, 100, 0.5, 1.0)


def test_crosshair_grid_row_major():
    g = crosshair_grid(3, 100, 50, margin=0.0)
    assert g[1].tolist() == [50.0, 0.0] and g[3].tolist() == [0.0, 25.0]


# ----------------------------------------------------------------------------- noise, display
def test_noise_models_magnitudes():
    # thesis 6.5.2: normal magnitude with SD = range/3; rectangular U(0, r) has mean r/2; fixed
    rng = np.random.default_rng(3)
    n = 200_000
    m = np.hypot(*noise_offsets(rng, (n,), 9.0, "normal").T)
    # |N(0, s)| has RMS s (hand): RMS of m = 3 px within sampling error
    assert np.sqrt((m**2).mean()) == pytest.approx(3.0, rel=0.01)
    r = np.hypot(*noise_offsets(rng, (n,), 9.0, "rectangular").T)
    assert r.mean() == pytest.approx(4.5, rel=0.01) and r.max() <= 9.0
    f = np.hypot(*noise_offsets(rng, (100,), 9.0, "fixed").T)
    np.testing.assert_allclose(f, 9.0)
    # direction uniform: Kolmogorov-Smirnov against U(-pi, pi) (scipy)
    off = noise_offsets(rng, (20_000,), 3.0, "fixed")
    ang = np.arctan2(off[:, 1], off[:, 0])
    assert scipy.stats.kstest(ang, scipy.stats.uniform(-np.pi, 2 * np.pi).cdf).pvalue > 0.001


@settings(max_examples=60, deadline=None)
@given(
    seed=hst.integers(0, 2**32 - 1),
    loc=hst.floats(-1e3, 1e3, allow_nan=False),
    scale=hst.one_of(hst.just(0.0), hst.floats(1e-9, 1e3)),
    shape=hst.tuples(hst.integers(0, 40), hst.integers(1, 30)),
)
def test_normal_variates_are_numpys_normal(seed, loc, scale, shape):
    # the draws and the numbers of numpy's Generator.normal to the bit (numpy as reference),
    # and the generator left in the same state
    a, b = np.random.default_rng(seed), np.random.default_rng(seed)
    got = normal_variates(a, loc, scale, shape)
    want = b.normal(loc, scale, shape)
    assert got.shape == want.shape and got.dtype == want.dtype
    assert got.tobytes() == want.tobytes()
    assert a.random() == b.random()


def test_normal_variates_refuse_a_negative_sd():
    with pytest.raises(InputError, match="standard deviation >= 0"):
        normal_variates(np.random.default_rng(0), 0.0, -1.0, (3,))


def test_homography_2d_matches_opencv():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(5)
    H = np.array([[1.02, 0.03, 5.0], [-0.01, 0.98, -3.0], [1e-5, -2e-5, 1.0]])
    src = rng.uniform(0, 1000, (12, 2))
    h = np.c_[src, np.ones(12)] @ H.T
    exact = h[:, :2] / h[:, 2:]
    ref, _ = cv2.findHomography(src, exact, 0)
    np.testing.assert_allclose(homography_2d(src, exact), H, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(ref / ref[2, 2], H, rtol=1e-5, atol=1e-9)
    # with noise OpenCV refines the geometric error (LM); the linear estimate is close to it
    noisy = exact + rng.normal(0, 0.5, (12, 2))
    ref, _ = cv2.findHomography(src, noisy, 0)

    def rms(Hm):
        q = np.c_[src, np.ones(12)] @ Hm.T
        return np.sqrt(((q[:, :2] / q[:, 2:] - noisy) ** 2).sum(axis=1).mean())

    assert rms(ref) <= rms(homography_2d(src, noisy)) <= 1.01 * rms(ref)


@pytest.mark.parametrize("cant", [2.0, 4.0, 8.0])
def test_canted_display_is_pinhole_with_shifted_principal_point(cant):
    # geometry by hand: a flat display tilted by theta about the vertical axis through the
    # principal point is a pinhole with f cos(theta), cx + f sin(theta), yaw -theta, same eye
    d = Display(cant_deg=cant)
    P = d.homography() @ d.P()
    dec = batch.decompose_batch(P[None], "rq")
    th = math.radians(cant)
    assert dec["fx"][0] == pytest.approx(d.f_px * math.cos(th), rel=1e-9)
    assert dec["cx"][0] == pytest.approx(d.width_px / 2 + d.f_px * math.sin(th), rel=1e-9)
    assert abs(dec["euler_deg"][0, 1]) == pytest.approx(cant, rel=1e-9)
    np.testing.assert_allclose(dec["C"][0], d.C(), atol=1e-12)


def test_reprojection_rms_equals_calibration_core():
    g = _grid(points=(20,), noise_px=(4.0,), iterations=30)
    from pipeline.calibration.montecarlo import _simulate_inputs

    X, x, _ = _simulate_inputs(g, g.cells()[0])
    P = batch.dlt_batch(X, x)
    np.testing.assert_allclose(
        reprojection_rms(P, X, x), batch.reprojection_rms_batch(P, X, x), rtol=1e-12
    )


# ----------------------------------------------------------------------------- seeds, chunks
def test_cell_does_not_depend_on_grid_or_split():
    small = _grid(points=(16,), noise_px=(5.0,))
    big = _grid(points=(9, 16), depths_m=(0.5, 1.0), noise_px=(0.0, 5.0))
    a = run_montecarlo(small, show_progress=False)
    b = run_montecarlo(big, show_progress=False, threads=1, max_points_per_chunk=16 * 50)
    i = [k for k, c in enumerate(big.cells()) if c == small.cells()[0]][0]
    np.testing.assert_allclose(b.values[i], a.values[0], rtol=1e-10, atol=1e-12)
    # chunking is a function of the grid: one chunk per cell here
    assert len(make_chunks(big, big.cells(), 16 * 50)) == len(big.cells())


def test_zero_noise_recovers_truth():
    g = _grid(
        points=(9, 25),
        noise_px=(0.0,),
        iterations=20,
        display=Display(eye_m=(0.02, -0.03, 0.01), rotation_deg=(2.0, 3.0, -1.0)),
    )
    r = run_montecarlo(g, show_progress=False)
    for j, p in enumerate(PARAMETERS):
        for d, m in enumerate(r.decompositions):
            np.testing.assert_allclose(r.values[:, d, :, j], r.truth[m][j], atol=1e-6, err_msg=p)


def test_summary_matches_pandas_and_fits_match_scipy():
    g = _grid(points=(16,), noise_px=(0.0, 2.0, 4.0, 6.0), iterations=40)
    r = run_montecarlo(g, show_progress=False)
    s = r.summary()
    s = s[s.decomposition != "dlt"].sort_values(["cell", "decomposition", "parameter"])
    p = summarize_iterations(r.iterations()).sort_values(["cell", "decomposition", "parameter"])
    for col in ("mean", "median", "sd", "variance", "iqr"):
        np.testing.assert_allclose(
            s[col].to_numpy(), p[col].to_numpy(), rtol=1e-9, atol=1e-12, err_msg=col
        )
    f = variance_noise_fits(r.summary())
    row = f[(f.decomposition == "rq") & (f.parameter == "eyepoint_z_mm")].iloc[0]
    q = s[(s.decomposition == "rq") & (s.parameter == "eyepoint_z_mm")].sort_values("noise_sd_px")
    lr = scipy.stats.linregress(q.noise_sd_px**2, q.variance)
    assert row.slope_per_px2 == pytest.approx(lr.slope, rel=1e-9)
    assert row.r2 == pytest.approx(lr.rvalue**2, rel=1e-9)


def test_bad_grid_is_refused():
    with pytest.raises(InputError, match="Random"):
        MonteCarloGrid(patterns=("Spiral",))
    with pytest.raises(InputError, match="at least 6"):
        MonteCarloGrid(points=(4,))


# ----------------------------------------------------------------------------- acceptance
def test_variance_linear_in_noise_above_9_points():
    # thesis 6.5.2: variance of every parameter grows linearly with noise (noise variance;
    # first-order propagation) except for <= 9 points; R^2 from the squared Pearson r
    g = _grid(
        points=(16, 36), depths_m=(1.0,), noise_px=(0.0, 2.0, 4.0, 6.0, 8.0, 10.0), iterations=400
    )
    f = run_montecarlo(g, show_progress=False).fits()
    f = f[f.decomposition == "rq"]
    assert len(f) == 2 * len(PARAMETERS)
    assert f["r2"].min() > 0.95, f.sort_values("r2").head()


def test_depth_spread_lowers_eyepoint_z_variance():
    g = _grid(points=(20,), depths_m=(0.1, 0.5, 1.5), noise_px=(5.0,), iterations=300)
    s = run_montecarlo(g, show_progress=False).summary()
    v = (
        s[(s.parameter == "eyepoint_z_mm") & (s.decomposition == "rq")]
        .sort_values("depth_range_m")["variance"]
        .to_numpy()
    )
    assert v[0] > v[1] > v[2]


def test_magic_beats_sequential_beats_static():
    # thesis 6.6.2: eyepoint precision Magic > Sequential > Static
    g = _grid(
        points=(16, 25), patterns=("Static", "Sequential", "Magic"), noise_px=(3.0,), iterations=300
    )
    s = run_montecarlo(g, show_progress=False).summary()
    for par in ("eyepoint_x_mm", "eyepoint_z_mm"):
        for n in (16, 25):
            q = s[(s.parameter == par) & (s.decomposition == "rq") & (s.n_points == n)]
            v = q.set_index("pattern")["variance"]
            assert v["Magic"] < v["Sequential"] < v["Static"], (par, n, v)


def test_misfit_at_cant_zero_equals_ideal_pinhole():
    ideal = _grid(points=(16,), noise_px=(0.0, 3.0))
    misfit = _grid(
        points=(16,), noise_px=(0.0, 3.0), cant_deg=(0.0, 4.0), image_rotation_deg=(0.0, 2.0)
    )
    a = run_montecarlo(ideal, show_progress=False)
    b = run_montecarlo(misfit, show_progress=False)
    for i, c in enumerate(ideal.cells()):
        j = misfit.cells().index(c)
        assert np.array_equal(a.values[i], b.values[j])
        assert np.array_equal(a.dlt[i], b.dlt[j], equal_nan=True)
    # and a real cant changes the intrinsics but not the eyepoint (noise-free)
    k = misfit.cells().index(type(c)("Random", 16, 1.0, "normal", 0.0, 4.0, 0.0))
    jz, jcx = PARAMETERS.index("eyepoint_z_mm"), PARAMETERS.index("cx_px")
    assert np.allclose(b.values[k, 0, :, jz], 0.0, atol=1e-6)
    assert np.all(np.abs(b.values[k, 0, :, jcx] - 640.0) > 100.0)


def test_remedy_restores_nominal_intrinsics():
    g = _grid(points=(25,), noise_px=(0.0,), cant_deg=(6.0,), remedy=True, iterations=20)
    r = run_montecarlo(g, show_progress=False)
    d = r.decompositions.index("rq+homography")
    np.testing.assert_allclose(r.values[0, d, :, PARAMETERS.index("cx_px")], 640.0, atol=1e-6)
    np.testing.assert_allclose(r.values[0, d, :, PARAMETERS.index("ry_deg")], 0.0, atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(hst.integers(0, 2**32 - 1))
def test_run_chunk_same_as_cells_alone(seed):
    g = _grid(points=(12,), depths_m=(0.3, 1.2), noise_px=(2.0,), iterations=8, seed=seed)
    cells = g.cells()
    both = run_chunk(g, cells)
    for i, c in enumerate(cells):
        alone = run_chunk(g, [c])
        np.testing.assert_allclose(both["values"][i], alone["values"][0], rtol=1e-9, atol=1e-9)


def test_iterations_table_text_factors_are_categoricals_of_each_rows_cell(tmp_path):
    import pandas as pd

    from pipeline.store import write_parquet

    g = _grid(
        points=(9,),
        patterns=("Sequential", "Magic"),
        noise_models=("normal", "fixed"),
        noise_px=(1.0,),
        iterations=4,
    )
    r = run_montecarlo(g, show_progress=False)
    it = r.iterations()
    assert isinstance(it.pattern.dtype, pd.CategoricalDtype)
    assert isinstance(it.noise_model.dtype, pd.CategoricalDtype)
    # each row holds its cell's factors (by hand: the cell index of the row)
    cells = r.cells
    assert list(it.pattern.astype(str)) == [cells[c].pattern for c in it.cell]
    assert list(it.noise_model.astype(str)) == [cells[c].noise_model for c in it.cell]
    assert len(it) == len(cells) * len(r.decompositions) * 4
    # written and read back: the same names in every row
    path = tmp_path / "it.parquet"
    write_parquet(it, path, {"seed": 1})
    back = pd.read_parquet(path)
    assert list(back.pattern.astype(str)) == list(it.pattern.astype(str))
    assert list(back.noise_model.astype(str)) == list(it.noise_model.astype(str))


@pytest.mark.parametrize("condition_numbers", [False, True])
def test_summary_from_the_chunks_statistics_is_the_whole_grids_to_the_bit(condition_numbers):
    import dataclasses

    from pipeline.calibration.montecarlo import summarize_arrays

    g = _grid(
        points=(9, 16), noise_px=(0.0, 3.0), iterations=30, condition_numbers=condition_numbers
    )
    # small chunks: several per number of points, on two threads
    r = run_montecarlo(g, show_progress=False, max_points_per_chunk=1000, threads=2)
    assert r._cell_stats is not None
    whole = summarize_arrays(dataclasses.replace(r, _cell_stats=None))  # one _stats call
    got = r.summary()
    assert list(got.columns) == list(whole.columns) and len(got) == len(whole)
    for c in got.columns:
        a, b = got[c].to_numpy(), whole[c].to_numpy()
        if a.dtype == float:
            assert np.array_equal(a.view(np.uint64), b.view(np.uint64)), c
        else:
            assert (a == b).all(), c


def test_summary_of_a_grid_with_nan_is_computed_as_a_whole():
    # coplanar points (no depth range) give NaN parameters: the nan-aware route for the grid
    g = _grid(points=(9,), depths_m=(0.0, 0.5), noise_px=(1.0,), iterations=20)
    r = run_montecarlo(g, show_progress=False, threads=2)
    assert np.isnan(r.values[0]).any() and np.isfinite(r.values[1]).all()
    assert r._cell_stats is None
    s = r.summary()
    row = s[(s.depth_range_m == 0.5) & (s.decomposition == "rq") & (s.parameter == "cx_px")]
    vals = r.values[1, 0, :, 3]  # cell 1, rq, cx
    # by numpy directly: the IQR and the SD with ddof 1
    assert row["iqr"].iloc[0] == np.percentile(vals, 75) - np.percentile(vals, 25)
    assert math.isclose(row["sd"].iloc[0], np.std(vals, ddof=1), rel_tol=1e-12)


def test_cell_statistics_on_two_threads_raise_no_warning():
    """Rows without a finite value make numpy warn; _stats silences that while it holds its
    lock, so statistics computed on two threads at once (as the chunks' are) let no
    RuntimeWarning through, and give the numbers of one call (numpy's nan-functions are the
    reference of tests/test_montecarlo_equivalence.py)."""
    import threading
    import warnings

    from pipeline.calibration.montecarlo import _stats

    rng = np.random.default_rng(8)
    a = rng.normal(size=(40, 2, 300))
    a[::3, :, :] = np.nan  # whole rows missing: "Mean of empty slice", "Degrees of freedom"
    a[1, 0, ::2] = np.nan
    want = _stats(a, axis=2)
    got: list = []
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")

        def work():
            for _ in range(20):
                got.append(_stats(a, axis=2))

        threads = [threading.Thread(target=work) for _ in range(2)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    assert not [w for w in seen if issubclass(w.category, RuntimeWarning)]
    assert len(got) == 40
    for g in got:
        for k in want:
            np.testing.assert_array_equal(g[k], want[k])
    assert np.isnan(want["mean"][0]).all() and np.isfinite(want["mean"][1]).all()
