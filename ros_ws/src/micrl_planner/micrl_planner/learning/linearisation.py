"""The linearisation of a soft Bellman fixed point: the cached sparse LU of (I − γ P_π), and
what it gives without a new factorisation (the occupancy from d0, its tangent under a change
dx of r − c, the tangent of V). ``SoftSolution.linearisation()`` of
micrl_planner.learning.solver builds one; warm solves reuse its factor (``_Factor``).
Pure NumPy / SciPy; no ROS.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from drone_sim.errors import MicrlError

log = logging.getLogger(__name__)


class Linearisation:
    """Sparse LU of (I - gamma P_pi) at a solution (float64 NumPy/SciPy).

    Gives the occupancy (one transposed solve), the value tangent dV = (I - gamma P_pi)^-1
    (pi . dx) and the occupancy tangent drho for a change dx = dr - dc of the (S, A) map
    (two solves): the forward-mode derivative of the MDP solve used by the HVPs.
    """

    def __init__(self, sol, factor: '_Factor | None' = None):
        task = sol.task
        self.task = task
        self.gamma = task.gamma
        S, A = task.n_states, task.n_actions
        pi = sol.log_pi.detach().exp().to(torch.float64).cpu().numpy()
        pi[task.goal] = 0.0
        self.pi = pi
        self.nongoal = (~task.goal).astype(float)
        M = _system(task, pi)
        # an LU made at a nearby policy preconditions the first solves; else a new one
        gap = (math.inf if factor is None or factor.lu_pi is None
               else float(np.abs(factor.lu_pi - pi).max()))
        near = gap <= _REUSE_PI_TOL
        self.factor = _Factor(M, factor.lu if near else None, pi,
                              factor.lu_pi if near else None)
        if gap <= 1e-12:
            self.factor.fresh = True                     # the very same policy
        self.S, self.A = S, A

    def solve(self, b, trans: str = 'N') -> np.ndarray:
        """x with (I - gamma P_pi) x = b (trans='N') or its transpose (trans='T')."""
        return self.factor.solve(np.ascontiguousarray(b, dtype=float), trans)

    def _d(self, d0) -> np.ndarray:
        d0 = _np(d0)
        if d0.shape[0] != self.S:
            raise ValueError(f'd0 must have {self.S} rows, got {d0.shape}')
        return self.solve(d0, 'T')

    def occupancy(self, d0) -> np.ndarray:
        """rho (S, A) (or (k, S, A) for d0 (S, k)) = d(s) pi(a | s), zero on goal states."""
        d = self._d(d0) * self.nongoal.reshape((-1,) + (1,) * (np.ndim(d0) - 1))
        if d.ndim == 1:
            return d[:, None] * self.pi
        return np.einsum('sk,sa->ksa', d, self.pi)

    def value_tangent(self, dx) -> np.ndarray:
        """dV (S,) = (I - gamma P_pi)^-1 sum_a pi(a|s) dx(s, a), dV = 0 on goal states."""
        u = (self.pi * _finite(dx)).sum(1)
        return self.solve(u)

    def tangent(self, d0, dx) -> np.ndarray:
        """drho (S, A): derivative of occupancy(d0) along dx (S, A) = dr - dc.

        dV = (I - gP)^-1 pi.dx;  dQ = dx + g P dV;  dpi = pi (dQ - dV);
        dd = (I - gP^T)^-1 g P^T (d dpi);  drho = dd pi + d dpi.
        """
        dx = _finite(dx)
        d = self._d(d0)
        dV = self.value_tangent(dx)
        dQ = dx + self.gamma * (self.task.P @ dV).reshape(self.S, self.A)
        dpi = self.pi * (dQ - dV[:, None])
        z = self.gamma * (self.task.P.T @ (d[:, None] * dpi).ravel())
        dd = self.solve(z, 'T')
        return (dd[:, None] * self.pi + d[:, None] * dpi) * self.nongoal[:, None]


def _np(a) -> np.ndarray:
    if isinstance(a, torch.Tensor):
        return a.detach().to(torch.float64).cpu().numpy()
    return np.asarray(a, dtype=float)


def _finite(dx) -> np.ndarray:
    out = _np(dx).copy()
    out[~np.isfinite(out)] = 0.0
    return out


def _system_pattern(task):
    """Fixed CSC sparsity of I - gamma P_pi (the policy only changes values): (indptr,
    indices, position of each stored entry of P, position of each diagonal entry)."""
    if 'pattern' not in task._cache:
        S, A = task.n_states, task.n_actions
        P = task.P
        rows = np.repeat(np.arange(S * A), np.diff(P.indptr)) // A        # source state s
        diag = np.arange(S)
        key = np.concatenate([P.indices.astype(np.int64) * S + rows, diag * S + diag])
        uniq, inv = np.unique(key, return_inverse=True)
        cols = uniq // S
        indptr = np.concatenate([[0], np.cumsum(np.bincount(cols, minlength=S))])
        n = P.indices.size
        task._cache['pattern'] = (indptr, (uniq % S).astype(np.int32), inv[:n], inv[n:],
                                  uniq.size)
    return task._cache['pattern']


def _system(task, pi: np.ndarray) -> sp.csc_matrix:
    """I - gamma P_pi (S, S), CSC, for pi (S, A) (goal rows: pi = 0 there)."""
    S = task.n_states
    indptr, indices, pos_p, pos_d, nnz = _system_pattern(task)
    P = task.P
    w = P.data * np.repeat(pi.ravel(), np.diff(P.indptr))
    data = -task.gamma * np.bincount(pos_p, weights=w, minlength=nnz)
    data[pos_d] += 1.0
    return sp.csc_matrix((data, indices, indptr), shape=(S, S))


#: max |pi' - pi| at which an LU made at pi' still preconditions solves for pi
_REUSE_PI_TOL = 0.2


class _Factor:
    """A sparse LU of some I - gamma P_pi', used for the system M of the current pi.

    With lu=None the LU of M itself is computed (exact solves). With an older LU (a nearby
    policy: warm starts, chord steps), solves run GMRES on M preconditioned by that LU
    (a few iterations, each one LU solve); after ``_STALE_SOLVES`` such solves, or when GMRES
    does not converge, M gets its own LU (repeated solves, e.g. HVPs, then cost one each).
    """

    def __init__(self, M: sp.csc_matrix, lu=None, pi: np.ndarray | None = None,
                 lu_pi: np.ndarray | None = None):
        self.M = M
        self.pi = pi                                   # the policy of M
        self.fresh = lu is None
        self.lu = _splu(M) if lu is None else lu
        self.lu_pi = pi if lu is None else lu_pi       # the policy the LU was made at
        self.stale_solves = 0

    def refactor(self) -> None:
        self.lu, self.fresh, self.lu_pi = _splu(self.M), True, self.pi

    def solve(self, b: np.ndarray, trans: str = 'N', rtol: float = 1e-12) -> np.ndarray:
        if not self.fresh and (self.stale_solves >= _STALE_SOLVES or b.ndim > 1):
            self.refactor()
        if self.fresh:
            return self.lu.solve(b, trans=trans)
        self.stale_solves += 1
        A = self.M if trans == 'N' else self.M.T.tocsr()
        lu = self.lu
        prec = spla.LinearOperator(A.shape, dtype=float,
                                   matvec=lambda v: lu.solve(np.ascontiguousarray(v),
                                                             trans=trans))
        x0 = lu.solve(b, trans=trans)
        x, info = spla.gmres(A, b, x0=x0, M=prec, rtol=rtol, atol=0.0, restart=20,
                             maxiter=1)
        if info != 0:
            self.refactor()
            return self.lu.solve(b, trans=trans)
        return x


#: solves a stale LU serves (by preconditioned GMRES) before the system gets its own LU
_STALE_SOLVES = 2


class SolverError(MicrlError):
    """The soft Bellman system cannot be solved (its matrix is singular or not finite): a
    reward or cost so large that the policy's exponentials overflow."""


def _splu(M: sp.csc_matrix):
    """SuperLU of a strictly diagonally dominant M: symmetric ordering, diagonal pivots;
    SolverError (one line) when M is not finite or is singular."""
    if not np.isfinite(M.data).all():
        raise SolverError('the soft Bellman system is not finite (the reward or cost '
                          'overflowed)')
    try:
        return spla.splu(M, permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0,
                         options=dict(SymmetricMode=True))
    except RuntimeError as err:
        raise SolverError(f'the soft Bellman system is singular ({err}): the reward or cost '
                          'overflowed') from None
