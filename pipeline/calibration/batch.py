"""Batched DLT and decomposition over a leading batch axis, for Monte Carlo studies.

The single-case :func:`pipeline.calibration.dlt` takes the right singular vector of the
design matrix A (thesis eqs. 4.16-4.22). Batched SVD of ``(B, 2N, 12)`` costs tens of
microseconds per case, so :func:`dlt_batch` instead finds the same vector as the eigenvector
of the smallest eigenvalue of the normal matrix ``A^T A`` (eq. 4.21), computed on the
normalised data (thesis 4.2.1) where its conditioning is fine.

``A^T A`` has the block structure (rows p1, p2, p3 of P, ``Xh`` homogeneous world points)::

    [ S0    0   -Su ]      S0  = sum_i Xh Xh^T
    [ 0     S0  -Sv ]      Su  = sum_i u_i Xh Xh^T,   Sv = sum_i v_i Xh Xh^T
    [ -Su  -Sv  Suv ]      Suv = sum_i (u_i^2 + v_i^2) Xh Xh^T

so solving ``(A^T A + delta I) y = x`` reduces by the Schur complement to two 4x4 systems:
``R y3 = x3 + Su G x1 + Sv G x2`` with ``G = (S0 + delta I)^{-1}`` and
``R = Suv + delta I - Su G Su - Sv G Sv``, then ``y1 = G (x1 + Su y3)``,
``y2 = G (x2 + Sv y3)``. Inverse iteration with these solves (``delta`` a tiny positive
shift that keeps the matrices invertible for exact data) converges at the rate
``lambda_12 / lambda_11``, about 1e-5 per step for 25 points with 0.5 px noise on
normalised data; cases that have not converged to 1e-13 after 8 steps take
Rayleigh-quotient steps (cubic convergence), and any left (near-degenerate sets) are solved
exactly with ``numpy.linalg.eigh``. The 4x4 algebra
is stored component-first, ``(4, 4, B)``, and inverted by Laplace expansion so that numpy
works on long contiguous vectors. The results equal the single-case SVD to about 1e-12 relative on
well-conditioned data.

Sets whose world points lie close to a plane or a line (``det(S) / (tr(S)/3)^3 < 1e-3`` for
the normalised scatter S, i.e. within about 2 % of their extent) are solved by SVD per case,
as the single-case function, because the normal matrix squares their large condition
number; other near-degenerate sets (flagged by :func:`condition_number_batch`) lose accuracy
like ``eps * cond^2``.

Cases whose inputs are not finite, or whose points are degenerate (S0 singular: coplanar
points), give NaN in every output rather than an exception, so one bad draw does not stop a
Monte Carlo run; the single-case functions refuse such input with an InputError.
"""

from __future__ import annotations

import numpy as np

from ..errors import InputError
from .decompose import decompose_arrays
from .normalize import check_normalize, normalization_transform
from .projection import design_matrix, reprojection_errors

__all__ = [
    "dlt_batch",
    "dlt_batch_components",
    "decompose_batch",
    "condition_number_batch",
    "reprojection_rms_batch",
    "calibrate_batch",
    "linear_map",
]

_CHUNK = 512
_DECOMPOSE_CHUNK = 4096
_FLATNESS_SVD = 1e-3  # below this (points within ~2 % of a plane or a line): SVD
_PLAIN_STEPS = 8
_TOL = 1e-13


def linear_map(M: np.ndarray, p: np.ndarray) -> np.ndarray:
    """``np.einsum("bij,bnj->bni", M, p)`` for ``M`` (B, d, d) and points ``p`` (B, N, d),
    d = 2 or 3: the same numbers, 3-4x faster on long batches.

    The products ``t_j = M[b, i, j] p[b, n, j]`` are summed in the order numpy's einsum kernel
    sums them here (its two-lane loop: ``(0 + t0) + t1``, and ``((0 + t0) + t2) + t1`` for
    three terms, the third joining the first lane), so that the results are equal to the bit,
    signed zeros included (tests/test_calibration_batch.py compares them with np.einsum).
    """
    d = p.shape[-1]
    if d not in (2, 3) or M.shape[-2:] != (d, d):
        return np.einsum("bij,bnj->bni", M, p)
    out = np.empty(p.shape[:-1] + (d,))
    cols = [p[..., j] for j in range(d)]
    for i in range(d):
        acc = 0.0 + M[:, None, i, 0] * cols[0]
        if d == 3:
            acc += M[:, None, i, 2] * cols[2]
        acc += M[:, None, i, 1] * cols[1]
        out[..., i] = acc
    return out


def _check_batch(points_3d, points_2d):
    X = np.asarray(points_3d, dtype=float)
    x = np.asarray(points_2d, dtype=float)
    if X.ndim != 3 or X.shape[-1] != 3:
        raise InputError(f"expected points_3d of shape (B, N, 3), got {X.shape}", key="points_3d")
    if x.ndim != 3 or x.shape[-1] != 2:
        raise InputError(f"expected points_2d of shape (B, N, 2), got {x.shape}", key="points_2d")
    if X.shape[:2] != x.shape[:2]:
        raise InputError(
            f"points_3d {X.shape} and points_2d {x.shape} differ in B or N", key="points_2d"
        )
    if X.shape[1] < 6:
        raise InputError(
            f"the DLT needs at least 6 correspondences, got {X.shape[1]}", key="points_3d"
        )
    return X, x


# index of the 10 unique monomials of Xh Xh^T, Xh = (X, Y, Z, 1)
_MONO = np.array([[0, 1, 2, 3], [1, 4, 5, 6], [2, 5, 7, 8], [3, 6, 8, 9]])


def inv4_sym(m):
    """Inverse of symmetric 4x4 matrices stored component-first, ``m[i][j]`` arrays (B,).

    Laplace expansion by the complementary 2x2 minors of the first two and the last two
    rows (``det = s0 c5 - s1 c4 + s2 c3 + s3 c2 - s4 c1 + s5 c0``, inverse = adjugate / det),
    reading the upper triangle and computing the 10 distinct entries only.
    """
    (a00, a01, a02, a03), (_, a11, a12, a13), (_, _, a22, a23), (_, _, _, a33) = m
    a10, a20, a30, a21, a31, a32 = a01, a02, a03, a12, a13, a23
    s0 = a00 * a11 - a10 * a01
    s1 = a00 * a12 - a10 * a02
    s2 = a00 * a13 - a10 * a03
    s3 = a01 * a12 - a11 * a02
    s4 = a01 * a13 - a11 * a03
    s5 = a02 * a13 - a12 * a03
    c5 = a22 * a33 - a32 * a23
    c4 = a21 * a33 - a31 * a23
    c3 = a21 * a32 - a31 * a22
    c2 = a20 * a33 - a30 * a23
    c1 = a20 * a32 - a30 * a22
    c0 = a20 * a31 - a30 * a21
    r = 1.0 / (s0 * c5 - s1 * c4 + s2 * c3 + s3 * c2 - s4 * c1 + s5 * c0)
    b00 = (a11 * c5 - a12 * c4 + a13 * c3) * r
    b01 = (-a01 * c5 + a02 * c4 - a03 * c3) * r
    b02 = (a31 * s5 - a32 * s4 + a33 * s3) * r
    b03 = (-a21 * s5 + a22 * s4 - a23 * s3) * r
    b11 = (a00 * c5 - a02 * c2 + a03 * c1) * r
    b12 = (-a30 * s5 + a32 * s2 - a33 * s1) * r
    b13 = (a20 * s5 - a22 * s2 + a23 * s1) * r
    b22 = (a30 * s4 - a31 * s2 + a33 * s0) * r
    b23 = (-a20 * s4 + a21 * s2 - a23 * s0) * r
    b33 = (a20 * s3 - a21 * s1 + a22 * s0) * r
    return np.array(
        [[b00, b01, b02, b03], [b01, b11, b12, b13], [b02, b12, b22, b23], [b03, b13, b23, b33]]
    )


class _Buffers:
    """Work arrays allocated once per :func:`dlt_batch` call and reused by every chunk."""

    def __init__(self, B, N):
        self.F = np.empty((B, 10, N))  # monomials of Xh Xh^T per point
        self.F[:, 9] = 1.0
        self.W = np.empty((B, N, 4))  # weights 1, u, v, u^2 + v^2
        self.W[..., 0] = 1.0
        self.S = np.empty((B, 10, 4))
        self.tmp = np.empty((B, N))


def _normal_blocks(Xn, xn, buf):
    """S0, Su, Sv, Suv of A^T A, component-first (4, 4, B) each.

    ``Xn`` = (X, Y, Z) and ``xn`` = (u, v): normalised coordinates, (B, N) arrays each.
    """
    X, Y, Z = Xn
    u, v = xn
    B = X.shape[0]
    F, W, S, tmp = buf.F[:B], buf.W[:B], buf.S[:B], buf.tmp[:B]
    np.multiply(X, X, out=F[:, 0])
    np.multiply(X, Y, out=F[:, 1])
    np.multiply(X, Z, out=F[:, 2])
    F[:, 3] = X
    np.multiply(Y, Y, out=F[:, 4])
    np.multiply(Y, Z, out=F[:, 5])
    F[:, 6] = Y
    np.multiply(Z, Z, out=F[:, 7])
    F[:, 8] = Z
    W[..., 1] = u
    W[..., 2] = v
    np.multiply(u, u, out=tmp)
    tmp += v * v
    W[..., 3] = tmp
    np.matmul(F, W, out=S)  # (B,10,4)
    return tuple(np.ascontiguousarray(S[:, _MONO, j].transpose(1, 2, 0)) for j in range(4))


def _mm(a, b):
    """Product of component-first 4x4 matrices (4,4,B) x (4,4,B)."""
    return np.einsum("ijb,jkb->ikb", a, b)


def _mv(a, x):
    """Component-first matrix-vector product (4,4,B) x (4,B)."""
    return np.einsum("ijb,jb->ib", a, x)


def _factor(S0, Su, Sv, Suv, shift):
    """G = (S0 - shift)^{-1}, G Su, G Sv and R^{-1}, R = Suv - shift - Su G Su - Sv G Sv."""
    eye = np.eye(4)[:, :, None]
    G = inv4_sym(S0 - shift * eye)
    SuSv = np.concatenate([Su, Sv], axis=1)  # [Su Sv], (4, 8, B)
    GS = np.einsum("ijb,jkb->ikb", G, SuSv)  # [G Su  G Sv]
    GSu, GSv = GS[:, :4], GS[:, 4:]
    # Su G Su + Sv G Sv = [Su Sv] [G Su ; G Sv]
    R = Suv - shift * eye - np.einsum("ijb,jkb->ikb", SuSv, np.concatenate([GSu, GSv], 0))
    return G, GSu, GSv, inv4_sym(R)


def _inverse_step(x, G, GSu, GSv, Rinv):
    """One inverse-iteration step y = (A^T A - shift I)^{-1} x by Schur complement, normalised."""
    x1, x2, x3 = x[0:4], x[4:8], x[8:12]
    # Su G = (G Su)^T since G, Su are symmetric
    y3 = _mv(Rinv, x3 + np.einsum("jib,jb->ib", GSu, x1) + np.einsum("jib,jb->ib", GSv, x2))
    y1 = _mv(G, x1) + _mv(GSu, y3)
    y2 = _mv(G, x2) + _mv(GSv, y3)
    y = np.concatenate([y1, y2, y3], axis=0)
    y /= np.sqrt((y * y).sum(axis=0))
    sgn = (y * x).sum(axis=0)
    return np.where(sgn < 0, -y, y)


def _rayleigh(x, S0, Su, Sv, Suv):
    """Rayleigh quotient x^T (A^T A) x of unit vectors x (12, B)."""
    x1, x2, x3 = x[0:4], x[4:8], x[8:12]
    Mx1 = _mv(S0, x1) - _mv(Su, x3)
    Mx2 = _mv(S0, x2) - _mv(Sv, x3)
    Mx3 = -_mv(Su, x1) - _mv(Sv, x2) + _mv(Suv, x3)
    return (x1 * Mx1).sum(0) + (x2 * Mx2).sum(0) + (x3 * Mx3).sum(0)


def _smallest_eigvec(S0, Su, Sv, Suv):
    """Unit eigenvector (B, 12) of the smallest eigenvalue of the block matrix A^T A.

    Inverse iteration with a tiny shift -delta: the error shrinks by
    ``lambda_12 / lambda_11`` per step (about 1e-5 for 25 points with 0.5 px noise on
    normalised data), so 3 to 5 steps reach 1e-13. Cases still moving by more than 1e-13
    after ``_PLAIN_STEPS`` steps take Rayleigh-quotient steps (shift at the Rayleigh
    quotient, cubic convergence); any left after those are solved with numpy eigh.
    """
    B = S0.shape[-1]
    scale = 2 * (S0[0, 0] + S0[1, 1] + S0[2, 2] + S0[3, 3]) + (
        Suv[0, 0] + Suv[1, 1] + Suv[2, 2] + Suv[3, 3]
    )
    delta = 1e-13 * scale
    x = np.zeros((12, B))
    x[11] = 1.0  # start: p34 = 1 (depth of the centroid, never 0)
    fac = _factor(S0, Su, Sv, Suv, -delta)
    x = _inverse_step(x, *fac)
    x = _inverse_step(x, *fac)
    todo = np.ones(B, dtype=bool)
    for _ in range(_PLAIN_STEPS - 2):
        y = _inverse_step(x, *fac)
        todo = np.abs(y - x).max(axis=0) > _TOL
        x = y
        if not todo.any():
            break
    if todo.any():  # slow convergence: Rayleigh-quotient steps
        b = np.flatnonzero(todo)
        sub = (S0[..., b], Su[..., b], Sv[..., b], Suv[..., b])
        xs = x[:, b]
        sigma = _rayleigh(xs, *sub)
        fs = _factor(*sub, sigma - delta[b])
        xs = _inverse_step(xs, *fs)
        ys = _inverse_step(xs, *fs)
        # converged, and to the smallest eigenvalue: not above the plain-step estimate
        ok = (np.abs(ys - xs).max(axis=0) <= _TOL) & (
            _rayleigh(ys, *sub) <= sigma * (1 + 1e-9) + delta[b]
        )
        x[:, b] = ys
        todo[b] = ~ok
    x = np.ascontiguousarray(x.T)
    if todo.any():  # near-degenerate: exact solve
        b = np.flatnonzero(todo)
        blk = lambda S: np.moveaxis(S[:, :, b], -1, 0)  # noqa: E731
        Z = np.zeros((b.size, 4, 4))
        M = np.block(
            [[blk(S0), Z, -blk(Su)], [Z, blk(S0), -blk(Sv)], [-blk(Su), -blk(Sv), blk(Suv)]]
        )
        x[b] = np.linalg.eigh(M)[1][:, :, 0]
    return x


def _normalize_coords(coords, normalize):
    """Normalised coordinates (list of (B, N) arrays), scale (d, B) and offset (d, B).

    ``p' = scale * p + offset`` per axis, as :func:`normalization_transform`.
    """
    d = len(coords)
    B = coords[0].shape[0]
    if normalize == "none":
        return [np.array(c) for c in coords], np.ones((d, B)), np.zeros((d, B))
    c = np.array([q.mean(axis=1) for q in coords])  # (d, B)
    dev = [q - ck[:, None] for q, ck in zip(coords, c)]
    if normalize == "isotropic":
        r2 = dev[0] * dev[0]
        for q in dev[1:]:
            r2 += q * q
        np.sqrt(r2, out=r2)
        s = np.sqrt(d) / r2.mean(axis=1)
        scale = np.broadcast_to(s, (d, B))
    else:
        scale = np.array([1.0 / np.sqrt((q * q).mean(axis=1)) for q in dev])
    for q, sk in zip(dev, scale):
        q *= sk[:, None]
    return dev, scale, -scale * c


def _dlt_chunk(X, x, normalize, buf=None):
    return _dlt_chunk_components(
        [X[:, :, 0], X[:, :, 1], X[:, :, 2]], [x[:, :, 0], x[:, :, 1]], normalize, buf, (X, x)
    )


def _dlt_chunk_components(Xs, xs, normalize, buf=None, aos=None):
    """:func:`_dlt_chunk` of world points given as 3 and image points as 2 (B, N) arrays of
    coordinates; ``aos`` the same points as (B, N, 3) and (B, N, 2) arrays, or None (they
    are stacked from the coordinates for the few cases solved by SVD)."""
    B, N = Xs[0].shape
    if buf is None:
        buf = _Buffers(B, N)
    xn, ts, to = _normalize_coords(xs, normalize)
    Xn, us, uo = _normalize_coords(Xs, normalize)
    S0, Su, Sv, Suv = _normal_blocks(Xn, xn, buf)
    p = _smallest_eigvec(S0, Su, Sv, Suv)  # (B, 12)
    # depth sign in normalised coordinates, w_i = p~3 . [X~_i 1] (= P3 . [X_i 1] since the
    # last row of T^{-1} is [0 0 1]), from the monomial rows X (3), Y (6), Z (8), 1 (9)
    c = np.zeros((B, 1, 7))
    c[:, 0, 0], c[:, 0, 3], c[:, 0, 5], c[:, 0, 6] = p[:, 8], p[:, 9], p[:, 10], p[:, 11]
    w = np.matmul(c, buf.F[:B, 3:10])[:, 0]
    sign = np.where(2 * (w > 0).sum(axis=1) >= N, 1.0, -1.0)
    Pn = p.T.reshape(3, 4, B)
    # P = T^{-1} Pn U; Pn U scales columns 0-2 by us and adds Pn[:, :3] . uo to column 3
    P = np.empty((3, 4, B))
    P[:, :3] = Pn[:, :3] * us[None]
    P[:, 3] = Pn[:, 3] + (Pn[:, :3] * uo[None]).sum(axis=1)
    # T^{-1} = [[1/ts0, 0, -to0/ts0], [0, 1/ts1, -to1/ts1], [0, 0, 1]]
    P[0] = (P[0] - to[0] * P[2]) / ts[0]
    P[1] = (P[1] - to[1] * P[2]) / ts[1]
    # scale so that ||P[2, :3]|| = 1 with the sign that gives most points w > 0
    P *= sign / np.sqrt(P[2, 0] ** 2 + P[2, 1] ** 2 + P[2, 2] ** 2)
    P = P.transpose(2, 0, 1)
    # near-planar or near-collinear world points: the normal matrix squares an already
    # large condition number, so solve those few cases by SVD like the single case
    flatness = _flatness(S0)
    flat = flatness < _FLATNESS_SVD
    if flat.any():
        if aos is None:
            X = np.stack([q[flat] for q in Xs], axis=-1)
            x = np.stack([q[flat] for q in xs], axis=-1)
        else:
            X, x = aos[0][flat], aos[1][flat]
        P[flat] = _dlt_chunk_svd(X, x, normalize)
        P[flatness < 1e-19] = np.nan  # coplanar / collinear to rounding: degenerate
    return P


def _flatness(S0):
    """``det(S) / (tr(S) / 3)^3`` of the world scatter S = S0[:3, :3] (normalised points).

    1 for an isotropic cloud, about ``3.4 e^2`` for points within +-e of a plane (relative
    to their extent), 0 for coplanar or collinear points.
    """
    a, b, c = S0[0, 0], S0[1, 1], S0[2, 2]
    d, e, f = S0[0, 1], S0[0, 2], S0[1, 2]
    det = a * (b * c - f * f) - d * (d * c - f * e) + e * (d * f - b * e)
    return det / ((a + b + c) / 3.0) ** 3


def _dlt_chunk_svd(X, x, normalize):
    """Per-case SVD of the design matrix (used for normalize="none", whose normal matrix is
    too ill-conditioned for the eigenvector route)."""
    T = normalization_transform(x, normalize)
    U = normalization_transform(X, normalize)
    xn = linear_map(T[:, :2, :2], x) + T[:, None, :2, 2]
    Xn = linear_map(U[:, :3, :3], X) + U[:, None, :3, 3]
    p = np.linalg.svd(design_matrix(Xn, xn))[2][:, -1, :]
    P = np.linalg.inv(T) @ p.reshape(-1, 3, 4) @ U
    return _scale_positive_depth(P, X)


def _scale_positive_depth(P, X):
    """Scale so that ``||P[2, :3]|| = 1`` and most points have positive depth ``w > 0``."""
    w = np.einsum("bj,bnj->bn", P[:, 2, :3], X) + P[:, 2, 3:4]
    n_pos = (w > 0).sum(axis=1)
    sign = np.where(2 * n_pos >= w.shape[1], 1.0, -1.0)
    norm = np.sqrt((P[:, 2, :3] ** 2).sum(axis=1))
    return P * (sign / norm)[:, None, None]


def dlt_batch(points_3d, points_2d, normalize: str = "isotropic") -> np.ndarray:
    """Camera matrices of a batch of correspondence sets by the normalised DLT.

    Same numbers as :func:`pipeline.calibration.dlt` case by case (to about 1e-12 relative
    on well-conditioned data), computed through the 4x4 Schur blocks of ``A^T A`` (see the
    module docstring) instead of an SVD per case.

    Parameters
    ----------
    points_3d : array (B, N, 3)
        World points (m), N >= 6, in general position.
    points_2d : array (B, N, 2)
        Image points (px).
    normalize : {"isotropic", "per-axis", "none"}
        Conditioning before the DLT (thesis 4.2.1): Hartley's isotropic scaling (mean
        distance sqrt(2) in the image, sqrt(3) in the world), per-axis unit RMS, or none.

    Returns
    -------
    P : array (B, 3, 4)
        Scaled so that ``||P[b, 2, :3]|| = 1``, with the sign that gives the points positive
        depth ``w = P[2] . [X 1] > 0`` (the majority of them, for noisy data). NaN for a
        case whose input is not finite or whose world points are degenerate.

    Notes
    -----
    Thesis eqs. 4.13-4.22: ``A p = 0`` solved in the least-squares sense with ``||p|| = 1``
    in normalised coordinates, then ``P = T^{-1} P_n U``.
    """
    check_normalize(normalize)
    X, x = _check_batch(points_3d, points_2d)
    B = X.shape[0]
    out = np.empty((B, 3, 4))
    if normalize == "none":
        solve = _dlt_chunk_svd
    else:
        buf = _Buffers(min(B, _CHUNK), X.shape[1])
        solve = lambda X, x, n: _dlt_chunk(X, x, n, buf)  # noqa: E731
    with np.errstate(all="ignore"):
        for start in range(0, B, _CHUNK):
            sl = slice(start, start + _CHUNK)
            Xc, xc = X[sl], x[sl]
            g = np.isfinite(
                Xc.reshape(len(Xc), -1).sum(axis=1) + xc.reshape(len(xc), -1).sum(axis=1)
            )  # NaN or inf in any term (or overflow): not finite
            if g.all():
                out[sl] = solve(Xc, xc, normalize)
            else:
                out[sl] = np.nan
                if g.any():
                    out[start + np.flatnonzero(g)] = solve(Xc[g], xc[g], normalize)
    return out


def dlt_batch_components(world, image, normalize: str = "isotropic") -> np.ndarray:
    """:func:`dlt_batch` of points given coordinate-first: ``world`` (3, B, N) and ``image``
    (2, B, N) float arrays, ``world[k]`` the k-th coordinate of every point.

    The same numbers as ``dlt_batch(np.moveaxis(world, 0, -1), np.moveaxis(image, 0, -1))``:
    the same cases of the same chunks of :data:`_CHUNK` cases, solved by the same operations
    on each coordinate (read from contiguous rows instead of interleaved ones). A case is left
    out (NaN) when the sum of its coordinates is not finite, as in :func:`dlt_batch`.
    """
    check_normalize(normalize)
    world = np.asarray(world, dtype=float)
    image = np.asarray(image, dtype=float)
    if world.ndim != 3 or world.shape[0] != 3 or image.ndim != 3 or image.shape[0] != 2:
        raise InputError(
            f"expected world (3, B, N) and image (2, B, N), got {world.shape} and {image.shape}",
            key="points_3d",
        )
    if world.shape[1:] != image.shape[1:]:
        raise InputError(
            f"world {world.shape} and image {image.shape} differ in B or N", key="points_2d"
        )
    if world.shape[2] < 6:
        raise InputError(
            f"the DLT needs at least 6 correspondences, got {world.shape[2]}", key="points_3d"
        )
    B, N = world.shape[1:]
    out = np.empty((B, 3, 4))
    buf = _Buffers(min(B, _CHUNK), N) if normalize != "none" else None
    with np.errstate(all="ignore"):
        for start in range(0, B, _CHUNK):
            sl = slice(start, start + _CHUNK)
            Xc, xc = world[:, sl], image[:, sl]
            g = np.isfinite(Xc.sum(axis=(0, 2)) + xc.sum(axis=(0, 2)))
            if normalize == "none":
                idx = np.flatnonzero(g)
                out[sl] = np.nan
                if idx.size:
                    X = np.stack([q[idx] for q in Xc], axis=-1)
                    x = np.stack([q[idx] for q in xc], axis=-1)
                    out[start + idx] = _dlt_chunk_svd(X, x, normalize)
            elif g.all():
                out[sl] = _dlt_chunk_components(list(Xc), list(xc), normalize, buf)
            else:
                out[sl] = np.nan
                if g.any():
                    out[start + np.flatnonzero(g)] = _dlt_chunk_components(
                        [q[g] for q in Xc], [q[g] for q in xc], normalize, buf
                    )
    return out


def decompose_batch(P, method: str = "rq", full: bool = True) -> dict:
    """Decompose a batch of camera matrices (see :func:`pipeline.calibration.decompose`).

    Parameters
    ----------
    P : array (B, 3, 4)
    method : {"rq", "closed-form"}
        Givens RQ (Hartley & Zisserman A4.1.1) or the closed form of Faugeras / Trucco &
        Verri (thesis eq. 4.24, zero skew, orthogonality not enforced).

    Returns
    -------
    dict of arrays
        ``K`` (B,3,3), ``R`` (B,3,3), ``t`` (B,3), ``C`` (B,3) the eyepoint (m),
        ``fx, fy, skew, cx, cy`` (B,) px, ``euler_deg`` (B,3) extrinsic x-y-z
        (``R = Rz Ry Rx``), ``sign`` (B,) and ``orthogonality_error`` (B,)
        ``||R R^T - I||_F``. Sign and scale conventions as in
        :mod:`pipeline.calibration.decompose`. With ``full=False`` only ``C``, ``fx``,
        ``fy``, ``skew``, ``cx``, ``cy``, ``euler_deg`` and ``sign`` (the same numbers).
    """
    P = np.asarray(P, dtype=float)
    if P.ndim != 3 or P.shape[1:] != (3, 4):
        raise InputError(f"expected P of shape (B, 3, 4), got {P.shape}", key="P")
    B = P.shape[0]
    out = None
    with np.errstate(all="ignore"):
        for start in range(0, B, _DECOMPOSE_CHUNK):  # chunks that stay in cache
            d = decompose_arrays(P[start : start + _DECOMPOSE_CHUNK], method, full)
            if out is None:
                out = {k: np.empty((B,) + v.shape[1:]) for k, v in d.items()}
            for k, v in d.items():
                out[k][start : start + _DECOMPOSE_CHUNK] = v
    if out is None:
        out = decompose_arrays(P, method, full)
    return out


def condition_number_batch(points_3d, points_2d, normalize: str = "isotropic") -> np.ndarray:
    """Condition number ``sigma_1 / sigma_11`` of the (normalised) design matrix A.

    Thesis 4.2.1 uses the second-smallest singular value because the smallest is 0 for
    exact data. Computed from the singular values of A (not of ``A^T A``, whose condition
    number is the square), so it is slower than :func:`dlt_batch`.

    Parameters
    ----------
    points_3d : array (B, N, 3)
    points_2d : array (B, N, 2)
    normalize : {"isotropic", "per-axis", "none"}

    Returns
    -------
    array (B,)
    """
    check_normalize(normalize)
    X, x = _check_batch(points_3d, points_2d)
    T = normalization_transform(x, normalize)
    U = normalization_transform(X, normalize)
    out = np.full(X.shape[0], np.nan)
    good = np.isfinite(X).all(axis=(1, 2)) & np.isfinite(x).all(axis=(1, 2))
    work = np.empty((min(X.shape[0], _CHUNK), 12, X.shape[1], 2))  # reused by every chunk
    for start in range(0, X.shape[0], _CHUNK):
        sl = slice(start, start + _CHUNK)
        g = good[sl]
        A = _normalised_design_matrices(X[sl][g], x[sl][g], U[sl][g], T[sl][g], work)
        s = np.linalg.svd(A, compute_uv=False)
        with np.errstate(divide="ignore"):
            out[start : start + g.size][g] = s[:, 0] / s[:, 10]
    return out


def _normalised_design_matrices(X, x, U, T, work=None) -> np.ndarray:
    """``design_matrix(Xn, xn)`` (b, 2N, 12) of the points normalised by the diagonal
    transforms ``U`` (world) and ``T`` (image) of :func:`normalization_transform`, with
    ``Xn = linear_map(U[:, :3, :3], X) + U[:, None, :3, 3]`` and ``xn`` alike, for finite
    points: the same numbers, as a transposed view of (b, 12, 2N) memory.

    For a diagonal transform ``linear_map``'s sum ``((0 + s x_k) + 0 x_j) + ...`` is
    ``0 + s x_k`` (the zero products change neither a nonzero sum nor the +0 a zero one
    gives), and the SVD copies each matrix into its own buffer whatever its layout, so its
    singular values are those of the C-ordered design matrix to the bit
    (tests/test_calibration_batch.py). ``work``: memory of at least (b, 12, N, 2) to use."""
    b, N = X.shape[:2]
    At = np.empty((b, 12, N, 2)) if work is None else work[:b]
    ev, od = At[..., 0], At[..., 1]  # the columns' entries in rows 2i (u) and 2i + 1 (v)
    for k in range(3):
        q = ev[:, k]
        np.multiply(U[:, k, k, None], X[..., k], out=q)
        q += 0.0
        q += U[:, k, 3, None]
    ev[:, 3] = 1.0
    ev[:, 4:8] = 0.0
    od[:, 0:4] = 0.0
    od[:, 4:7] = ev[:, 0:3]
    od[:, 7] = 1.0
    for rows, j in ((ev, 0), (od, 1)):
        nu = T[:, j, j, None] * x[..., j]
        nu += 0.0
        nu += T[:, j, 2, None]
        np.negative(nu, out=nu)  # -u: the row's last entry, -u * 1
        for k in range(3):
            np.multiply(nu, ev[:, k], out=rows[:, 8 + k])
        rows[:, 11] = nu
    return At.reshape(b, 12, 2 * N).transpose(0, 2, 1)


def reprojection_rms_batch(P, points_3d, points_2d) -> np.ndarray:
    """Root mean square reprojection error (px) per case, ``sqrt(mean_i ||x_i - proj||^2)``.

    Parameters
    ----------
    P : array (B, 3, 4)
    points_3d : array (B, N, 3)
    points_2d : array (B, N, 2)

    Returns
    -------
    array (B,)
    """
    X, x = _check_batch(points_3d, points_2d)
    P = np.asarray(P, dtype=float)
    if P.shape != (X.shape[0], 3, 4):
        raise InputError(f"expected P of shape ({X.shape[0]}, 3, 4), got {P.shape}", key="P")
    with np.errstate(all="ignore"):
        e = reprojection_errors(P, X, x)
    return np.sqrt((e * e).mean(axis=-1))


def calibrate_batch(points_3d, points_2d, normalize: str = "isotropic", method: str = "rq") -> dict:
    """Full calibration per case: normalise, DLT, decompose, eyepoint.

    Returns the :func:`decompose_batch` dict (whose ``C`` is the eyepoint, equal to
    ``-M^{-1} p4`` of P to rounding) plus ``P`` (B, 3, 4) from :func:`dlt_batch`.
    """
    P = dlt_batch(points_3d, points_2d, normalize=normalize)
    out = decompose_batch(P, method=method)
    out["P"] = P
    return out
