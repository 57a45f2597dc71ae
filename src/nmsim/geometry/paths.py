"""Musculotendon paths: lengths lmt(q) and moment arms R(q) = -d lmt / dq.

Two path forms exist in model files (``[muscles.path]``):

- ``constant``: the paper's (14)-(15), ``lmt = lmt_rest - sum_j r_j (q_j - q_rest_j)``
  with constant moment arms ``r_j`` (m);
- ``polynomial``: ``lmt = sum_k c_k prod_j q_j^e_kj`` (m) over the coordinates
  the muscle crosses.

Both are stored in one compiled form, a sparse polynomial per muscle
(:class:`PathTable`): a constant path is the polynomial of degree 1 with
``c_0 = lmt_rest + sum_j r_j q_rest_j`` and ``c_j = -r_j``. The moment arms are
the exact derivative of the same polynomial, so the path and ``tau = R(q) F``
agree by construction (virtual work: ``tau . dq = -F . dlmt``).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["PathTable", "build_path_table", "path_eval", "path_lengths", "musculotendon_lengths",
           "moment_arms"]


class PathTable(NamedTuple):
    """All muscles' paths as one sparse polynomial table (T terms).

    ``muscle[t]`` (int64) is the muscle of term ``t``; ``coef[t]`` its
    coefficient (m, per rad^degree, or per m for a translation); ``exps[t, j]`` (int64) the exponent of
    joint ``j``'s coordinate. ``max_degree`` is a 1-element int64 array (the
    largest exponent, for the table of powers). The same exponents, sparse, for
    :func:`path_eval`: ``nz_count[t]`` joints of term ``t`` have one, ``nz_joint[t, :nz_count[t]]``
    (increasing) with exponents ``nz_exp[t, :nz_count[t]]``; a gait muscle crosses 1-4 of
    the model's 10 coordinates, so the dense loops spent most of their time on zeros.
    """

    muscle: np.ndarray
    coef: np.ndarray
    exps: np.ndarray
    max_degree: np.ndarray
    nz_count: np.ndarray
    nz_joint: np.ndarray
    nz_exp: np.ndarray


def build_path_table(n_joints, terms):
    """A :class:`PathTable` from ``terms``: an iterable of ``(muscle, coef,
    {joint_index: exponent})``.

    >>> t = build_path_table(2, [(0, 0.13, {}), (0, -0.025, {0: 1})])
    >>> path_lengths(t, 1, np.array([0.5, 0.0])).round(4).tolist()
    [0.1175]
    """
    muscle, coef, exps = [], [], []
    for i, c, e in terms:
        row = np.zeros(n_joints, dtype=np.int64)
        for j, p in e.items():
            row[int(j)] = int(p)
        muscle.append(int(i))
        coef.append(float(c))
        exps.append(row)
    exps = np.array(exps, dtype=np.int64).reshape(len(muscle), n_joints)
    deg = int(exps.max()) if exps.size else 0
    count = (exps > 0).sum(axis=1).astype(np.int64)
    width = max(1, int(count.max()) if count.size else 1)
    nz_joint = np.zeros((len(muscle), width), dtype=np.int64)
    nz_exp = np.zeros((len(muscle), width), dtype=np.int64)
    for t, row in enumerate(exps):
        js = np.flatnonzero(row > 0)
        nz_joint[t, :js.size] = js
        nz_exp[t, :js.size] = row[js]
    return PathTable(np.array(muscle, dtype=np.int64), np.array(coef, dtype=float),
                     np.ascontiguousarray(exps), np.array([deg], dtype=np.int64), count, nz_joint, nz_exp)


@njit(inline="always", cache=True, _nrt=False)
def lengthening_speed(R, qd, i):
    """``dlmt_i/dt = -sum_j R[j, i] qd[j]`` (m/s): muscle ``i``'s path lengthening speed from
    the moment arms ``R`` (n_joints, m_muscles), m, and the coordinates' speeds ``qd``."""
    s = 0.0
    for j in range(qd.shape[0]):
        s -= R[j, i] * qd[j]
    return s


@njit(cache=True, _nrt=False)
def path_eval(paths, q, lmt_out, R_out, powers):
    """Musculotendon lengths ``lmt_out`` (m_muscles,), m, and moment arms
    ``R_out = -d lmt / d q`` (n_joints, m_muscles), m, at posture ``q`` (rad).

    ``powers`` is a workspace of at least ``n_joints * (max_degree + 1)``
    float64. Allocation-free; each term costs O(k^2) for its k coordinates
    (``paths.nz_*``), its products taken in the order of the joints, as the dense
    form of the exponents ``paths.exps`` would take them.
    """
    nj = q.shape[0]
    deg = paths.max_degree[0]
    stride = deg + 1
    for j in range(nj):
        p = 1.0
        for d in range(stride):
            powers[j * stride + d] = p
            p *= q[j]
    for i in range(lmt_out.shape[0]):
        lmt_out[i] = 0.0
    for j in range(nj):
        for i in range(lmt_out.shape[0]):
            R_out[j, i] = 0.0
    for t in range(paths.coef.shape[0]):
        i = paths.muscle[t]
        c = paths.coef[t]
        nz = paths.nz_count[t]
        val = c
        for s in range(nz):
            val *= powers[paths.nz_joint[t, s] * stride + paths.nz_exp[t, s]]
        lmt_out[i] += val
        # d/dq_j of c prod q^e: c e_j q_j^(e_j - 1) prod_{k != j} q_k^e_k
        for s in range(nz):
            j = paths.nz_joint[t, s]
            e = paths.nz_exp[t, s]
            d = c * e * powers[j * stride + e - 1]
            for s2 in range(nz):
                if s2 != s:
                    d *= powers[paths.nz_joint[t, s2] * stride + paths.nz_exp[t, s2]]
            R_out[j, i] -= d


def _workspace(paths, n_joints):
    return np.empty(n_joints * (int(paths.max_degree[0]) + 1))


def path_lengths(paths, n_muscles, q):
    """Musculotendon lengths at ``q`` (rad), m: shape (n_muscles,)."""
    q = np.ascontiguousarray(q, dtype=float)
    out = np.empty(n_muscles)
    path_eval(paths, q, out, np.empty((q.shape[0], n_muscles)), _workspace(paths, q.shape[0]))
    return out


def musculotendon_lengths(model, q):
    """``lmt(q)`` of every muscle of ``model`` (m), (15) or the polynomial path;
    ``q`` (rad) of shape (n_joints,) or (..., n_joints)."""
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, model.n_joints)
    out = np.stack([path_lengths(model.path_table, model.n_muscles, row) for row in flat])
    return out.reshape(q.shape[:-1] + (model.n_muscles,))


def moment_arms(model, q):
    """Moment arms ``R(q) = -d lmt/dq`` (m), shape (n_joints, n_muscles) for one
    posture or (..., n_joints, n_muscles); (14) for constant paths."""
    q = np.asarray(q, dtype=float)
    flat = q.reshape(-1, model.n_joints)
    nj, nm = model.n_joints, model.n_muscles
    work = _workspace(model.path_table, nj)
    lmt = np.empty(nm)
    out = np.empty((flat.shape[0], nj, nm))
    for k, row in enumerate(flat):
        path_eval(model.path_table, np.ascontiguousarray(row), lmt, out[k], work)
    return out.reshape(q.shape[:-1] + (nj, nm))
