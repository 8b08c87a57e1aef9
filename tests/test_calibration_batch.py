"""Batched DLT / decomposition against a per-case SVD reference (thesis eqs. 4.16-4.22)."""

import numpy as np
import pytest
from _calib_synth import random_cameras, scale_like_dlt
from hypothesis import given, settings
from hypothesis import strategies as st

from pipeline.calibration.batch import (
    calibrate_batch,
    condition_number_batch,
    decompose_batch,
    dlt_batch,
    linear_map,
    reprojection_rms_batch,
)
from pipeline.calibration.normalize import normalization_transform
from pipeline.calibration.projection import design_matrix, eyepoint, project
from pipeline.errors import InputError


def svd_dlt(X, x, normalize):
    """Reference: right singular vector of the normalised design matrix (numpy SVD)."""
    T = normalization_transform(x, normalize)
    U = normalization_transform(X, normalize)
    xn = x @ T[:2, :2].T + T[:2, 2]
    Xn = X @ U[:3, :3].T + U[:3, 3]
    p = np.linalg.svd(design_matrix(Xn, xn))[2][-1]
    return scale_like_dlt(np.linalg.inv(T) @ p.reshape(3, 4) @ U, X)


@pytest.mark.parametrize("normalize", ["isotropic", "per-axis", "none"])
@pytest.mark.parametrize("noise_px", [0.0, 0.5, 3.0])
def test_dlt_batch_equals_svd(normalize, noise_px):
    rng = np.random.default_rng(11)
    _, X, x, _, _, _ = random_cameras(rng, 60, 25, noise_px)
    Pb = dlt_batch(X, x, normalize=normalize)
    for b in range(len(X)):
        ref = svd_dlt(X[b], x[b], normalize)
        # tolerance 1e-9 relative (acceptance); unnormalised data is worse conditioned
        assert np.abs(Pb[b] - ref).max() <= 1e-9 * np.abs(ref).max()
    assert np.allclose(np.linalg.norm(Pb[:, 2, :3], axis=1), 1.0, rtol=0, atol=1e-14)
    w = np.einsum("bj,bnj->bn", Pb[:, 2, :3], X) + Pb[:, 2, 3:4]
    assert (w > 0).all()


def test_dlt_batch_exact_recovers_camera_and_decomposition():
    rng = np.random.default_rng(3)
    P, X, x, K, R, C = random_cameras(rng, 200, 12)
    Pb = dlt_batch(X, x)
    ref = scale_like_dlt(P, X)  # the generating camera, scaled like the DLT
    assert np.abs(Pb - ref).max() <= 1e-9 * np.abs(ref).max()
    d = decompose_batch(Pb, method="rq")
    assert np.allclose(d["K"], K, rtol=1e-8, atol=1e-8 * 1000)
    assert np.allclose(d["R"], R, atol=1e-8)
    assert np.allclose(d["C"], C, atol=1e-8)
    out = calibrate_batch(X, x)
    assert np.allclose(out["C"], C, atol=1e-8)
    assert np.allclose(out["C"], eyepoint(out["P"]), atol=1e-9)  # -M^-1 p4
    assert np.array_equal(out["P"], Pb)
    assert reprojection_rms_batch(Pb, X, x).max() < 1e-8


def test_condition_number_batch_matches_svd_and_normalisation_helps():
    rng = np.random.default_rng(5)
    _, X, x, _, _, _ = random_cameras(rng, 20, 25, 0.5)
    cn = condition_number_batch(X, x, normalize="isotropic")
    cu = condition_number_batch(X, x, normalize="none")
    for b in range(20):
        s = np.linalg.svd(design_matrix(X[b], x[b]), compute_uv=False)  # numpy SVD
        assert cu[b] == pytest.approx(s[0] / s[10], rel=1e-10)
    assert (cu / cn > 100).all()  # Hartley: orders of magnitude smaller


@pytest.mark.parametrize("normalize", ["isotropic", "per-axis", "none"])
def test_condition_number_batch_is_the_svd_of_each_normalised_design_matrix(normalize):
    # reference: the design matrix of the points normalised by np.einsum with the transform
    # of normalization_transform, numpy's SVD of each case alone: equal to the bit (the
    # batch builds the matrices from the diagonal transforms, in chunks of 512 cases,
    # transposed in memory); two chunks, a non-finite case, signed zeros among the points
    rng = np.random.default_rng(17)
    _, X, x, _, _, _ = random_cameras(rng, 530, 9, 0.5)
    X[::7, 0, 0], X[::11, 1, 2], x[::13, 2, 1] = 0.0, -0.0, -0.0
    X[3, 4, 1], x[520, 0, 0] = np.nan, np.inf
    with np.errstate(invalid="ignore"):
        cn = condition_number_batch(X, x, normalize=normalize)
        T = normalization_transform(x, normalize)
        U = normalization_transform(X, normalize)
        xn = np.einsum("bij,bnj->bni", T[:, :2, :2], x) + T[:, None, :2, 2]
        Xn = np.einsum("bij,bnj->bni", U[:, :3, :3], X) + U[:, None, :3, 3]
    assert np.isnan(cn[[3, 520]]).all()
    for b in (0, 1, 7, 11, 13, 77, 511, 512, 529):
        s = np.linalg.svd(design_matrix(Xn[b], xn[b]), compute_uv=False)
        assert cn[b].view(np.uint64) == (s[0] / s[10]).view(np.uint64)


def test_dlt_batch_bad_cases_give_nan_and_shapes_are_checked():
    rng = np.random.default_rng(7)
    _, X, x, _, _, _ = random_cameras(rng, 4, 10, 0.1)
    X[1, 3, 0] = np.nan
    Pb = dlt_batch(X, x)
    assert np.isnan(Pb[1]).all() and np.isfinite(Pb[[0, 2, 3]]).all()
    with pytest.raises(InputError, match="at least 6"):
        dlt_batch(X[:, :5], x[:, :5])
    with pytest.raises(InputError, match="shape"):
        dlt_batch(X[0], x[0])


def test_eyepoint_is_null_vector():
    rng = np.random.default_rng(9)
    P = rng.normal(size=(50, 3, 4))
    C = eyepoint(P)
    assert np.abs(np.einsum("bij,bj->bi", P[:, :, :3], C) + P[:, :, 3]).max() < 1e-10


def test_near_planar_sets_equal_svd_and_coplanar_gives_nan():
    rng = np.random.default_rng(21)
    B, n = 30, 15
    K = np.array([[800.0, 0, 320, 0], [0, 800, 240, 0], [0, 0, 1, 0]])
    for thickness in (1e-2, 1e-4, 1e-7):
        X = np.concatenate(
            [rng.uniform(-1, 1, (B, n, 2)), thickness * rng.uniform(-1, 1, (B, n, 1))], axis=2
        ) + [0, 0, 3.0]
        x = project(K, X) + rng.normal(0, 0.5, (B, n, 2))
        Pb = dlt_batch(X, x)
        for b in range(B):
            ref = svd_dlt(X[b], x[b], "isotropic")  # numpy SVD, as the single case
            assert np.abs(Pb[b] - ref).max() <= 1e-9 * np.abs(ref).max()
    X[:, :, 2] = 3.0  # exactly coplanar
    assert np.isnan(dlt_batch(X, project(K, X))).all()


def test_component_first_symmetric_inverse_against_numpy():
    from pipeline.calibration.batch import inv4_sym

    rng = np.random.default_rng(2)
    A = rng.normal(size=(100, 4, 6))
    S = A @ A.transpose(0, 2, 1)  # symmetric positive definite
    inv = inv4_sym(S.transpose(1, 2, 0)).transpose(2, 0, 1)
    assert np.allclose(inv, np.linalg.inv(S), rtol=1e-9, atol=1e-12)


@settings(max_examples=80, deadline=None)
@given(
    B=st.integers(1, 700),
    N=st.integers(1, 90),
    d=st.sampled_from([2, 3]),
    diagonal=st.booleans(),
    zeros=st.booleans(),
    seed=st.integers(0, 2**32 - 1),
)
def test_linear_map_equals_einsum_bit_for_bit(B, N, d, diagonal, zeros, seed):
    # reference: np.einsum itself, on the views condition_number_batch passes (the upper-left
    # block of a (d+1) x (d+1) transform), signed zeros included
    rng = np.random.default_rng(seed)
    T = rng.normal(size=(B, d + 1, d + 1)) * 10.0 ** rng.uniform(-8, 8, size=(B, 1, 1))
    if diagonal:
        T[:, :d, :d] *= np.eye(d)
    p = rng.normal(size=(B, N, d)) * 10.0 ** rng.uniform(-3, 3)
    if zeros:
        p = np.where(rng.random(p.shape) < 0.3, -0.0, p)
        T = np.where(rng.random(T.shape) < 0.3, 0.0, T)
    ref = np.einsum("bij,bnj->bni", T[:, :d, :d], p)
    got = linear_map(T[:, :d, :d], p)
    assert np.array_equal(ref, got)
    assert np.array_equal(np.signbit(ref), np.signbit(got))
