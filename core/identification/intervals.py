"""Covariances of least-squares estimates whose residuals are correlated within clusters (the
multiple-shooting segments): the cluster jackknife, the cluster sandwich, and each parameter's
effective number of clusters for its t quantile."""

from __future__ import annotations

import numpy as np


def cluster_covariance(
    jac: np.ndarray, r: np.ndarray, owner: np.ndarray, groups: int
) -> np.ndarray:
    """The cluster jackknife covariance of least-squares estimates: each cluster left out in
    turn, the estimate's shift one Gauss-Newton step from the full fit,
    d_g = (J'J - J_g'J_g)^-1 J_g' r_g, and V = (G - 1) / G sum_g (d_g - mean d)(d_g - mean d)'.
    Unlike the plain cluster sandwich it does not shrink where a few clusters carry most of the
    information (a segment with the log's only chirp); ``r`` is the residual (data minus
    model or model minus data: V does not depend on the sign)."""
    full = jac.T @ jac
    shifts = np.zeros((groups, jac.shape[1]))
    for g in range(groups):
        m = owner == g
        if not m.any():
            continue
        jg = jac[m]
        shifts[g] = np.linalg.lstsq(full - jg.T @ jg, jg.T @ r[m], rcond=None)[0]
    centred = shifts - shifts.mean(axis=0)
    return centred.T @ centred * (groups - 1) / max(groups, 1)


def cluster_sandwich(jac: np.ndarray, r: np.ndarray, owner: np.ndarray, groups: int) -> np.ndarray:
    """The cluster sandwich (J'J)^-1 (sum_g J_g' r_g r_g' J_g) (J'J)^-1, G / (G - 1)."""
    bread = np.linalg.pinv(jac.T @ jac)
    scores = np.zeros((groups, jac.shape[1]))
    np.add.at(scores, owner, jac * r[:, None])
    return bread @ (scores.T @ scores) @ bread * groups / max(groups - 1, 1)


def effective_clusters(jac: np.ndarray, owner: np.ndarray, groups: int) -> np.ndarray:
    """``(p,)`` each parameter's effective number of clusters, (sum_g w_g)^2 / sum_g w_g^2
    with w_g = (B J_g'J_g B)_ii, B = (J'J)^-1, the share of the parameter's variance cluster g
    carries: where a few segments hold a parameter's information (the drive's few speed
    steps), its interval's t quantile takes that few minus one degrees of freedom, not G - 1
    (after Carter, Schnepel and Steigerwald's effective number of clusters)."""
    bread = np.linalg.pinv(jac.T @ jac)
    weights = np.zeros((groups, jac.shape[1]))
    for g in range(groups):
        jg = jac[owner == g]
        if jg.size:
            weights[g] = np.einsum("ij,jk,ki->i", bread, jg.T @ jg, bread)
    total = weights.sum(axis=0)
    square = (weights**2).sum(axis=0)
    return np.where(square > 0, total**2 / np.maximum(square, 1e-300), 1.0)
