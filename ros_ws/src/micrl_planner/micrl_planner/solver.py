"""Constrained soft Bellman solver on the arena lattice (paper eq. (13)).

Pure torch / NumPy / SciPy; no ROS.

API summary (names other modules code against; extended, never renamed)
-----------------------------------------------------------------------
::

    lat = Lattice.build(resolution=0.1, n_headings=8)        # micrl_planner.lattice
    task = Task.build(lat, goal_box=layout.goal_box(), gamma=0.99)
    sol = soft_solve(r_sa, c_sa, task, V0=None, tol=1e-6)     # r, c: (S, A) tensors
    sol.Q (S, A), sol.V (S,), sol.log_pi (S, A), sol.pi, sol.sweeps, sol.task
    rho = occupancy(sol, task, d0)                            # (S, A), d0 (S,)
    lin = sol.linearisation()          # cached LU of (I - gamma P_pi): occupancy, tangents
    lin.occupancy(d0), lin.tangent(d0, dx), lin.value_tangent(dx)

    sol = soft_solve(r, c, task, dense=True)   # exact, differentiable (float64 advised):
    rho = occupancy(sol, task, d0)             # autograd works end to end on small lattices

Network inputs and demonstration weights: ``features.py``; the policy at continuous states:
``policy.py``.

The model (eq. (13), Appendix A.2)
----------------------------------
With x(s, a) = r(s, a) - c(s, a) on the lattice of ``lattice.py``::

    Q(s, a) = x(s, a) + gamma * (1 - term(s, a)) * sum_k w[s, a, k] V(idx[s, a, k])
    V(s)    = log sum_{a not blocked} exp Q(s, a),      pi(a | s) = exp(Q(s, a) - V(s))

* term(s, a): the exact next position lies in the goal box; the episode ends there, so the
  goal is absorbing with V = 0 (lattice states inside the goal box also hold V = 0 and have
  no successors). ``goal_box=None`` gives a task without a goal.
* blocked(s, a): moves into a wall are removed from the action set (pi = 0), see lattice.py.
* Discounted state-action occupancy from d0 (S,): rho(s, a) = d(s) pi(a | s) with
  (I - gamma P_pi^T) d = d0, P_pi[s, s'] = sum_a pi(a|s) P(s'|s, a); rho = 0 on goal states.
  sum rho = expected discounted episode length (1 / (1 - gamma) when nothing terminates),
  and rho = dPhi/dx for Phi(x) = d0 . V(x), so its tangent map is a symmetric Hessian.

Solving
-------
``method='newton'`` (default): Newton steps on V - T(V) = 0 (soft policy iteration),
V <- V + (I - gamma P_pi)^-1 (T(V) - V), each one sparse LU (SciPy SuperLU, float64). It
converges quadratically. Once a fresh step has cut the residual 10x, chord steps reuse the
last LU (undone if they do not halve the residual). A cold solve on a big lattice starts from
the solution on the 2h lattice (then 5 sweeps), which saves fine-lattice LUs. A warm start
(``warm=`` the previous solution) reuses its LU: chord steps, then the occupancy by GMRES
preconditioned with that LU, no factorisation at all for small changes. ``method='vi'``:
plain soft value iteration in torch (input dtype; ``bench/solver.py`` counts its sweeps).
Both stop on the relative residual max|T(V) - V| <= tol * max(1, max|V|); float32 results
are computed in float64 and rounded (log pi = Q - V cancels).
The fast path is not differentiable (use
``gradients.py``); ``dense=True`` is: it converges with dense Newton steps under no_grad and
then takes two differentiable Newton steps from the detached fixed point, so first to third
derivatives of V, Q, log pi (and of the dense occupancy) are those of the exact fixed point.

Discretisation error and speed: ``bench/solver.py``, figures in the README ("Solver").
Pass ``warm=`` (the previous solution), not only ``V0``, in inner loops: its LU is then
reused.

(Over ~300 lines, on purpose: one numerical object, the fixed point with its Newton, chord and
value-iteration paths, the differentiable dense path and the cached linearisation that the
occupancy and the tangents reuse.)
"""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
import torch

from micrl_planner.lattice import Lattice

log = logging.getLogger(__name__)

__all__ = ['Task', 'SoftSolution', 'Linearisation', 'soft_solve', 'occupancy']


# --------------------------------------------------------------------------------------------
# Task
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class Task:
    """One navigation task on a lattice: discount, absorbing goal, transition table.

    goal (S,) bool: lattice states inside the goal box (absorbing, V = 0).
    term (S, A) bool: moves whose exact next position is inside the goal box (episode ends).
    w_eff (S, A, 4): bilinear weights, zero on terminating and blocked moves.
    P (S * A, S) scipy CSR: P[s * A + a, s'] = w_eff summed per successor.
    """

    lattice: Lattice
    gamma: float
    goal_box: tuple[float, float, float, float] | None
    goal: np.ndarray
    term: np.ndarray
    w_eff: np.ndarray
    P: sp.csr_matrix
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    @classmethod
    def build(cls, lat: Lattice, goal_box=None, gamma: float = 0.99) -> 'Task':
        g = float(gamma)
        if not (0.0 < g < 1.0):
            raise ValueError(f'discount gamma must lie in (0, 1), got {gamma}')
        S, A = lat.n_states, lat.n_actions
        if goal_box is None:
            goal = np.zeros(S, dtype=bool)
            term = np.zeros((S, A), dtype=bool)
            box = None
        else:
            box = tuple(float(v) for v in goal_box)
            if len(box) != 4 or not (box[0] < box[1] and box[2] < box[3]):
                raise ValueError(f'goal_box must be (x0, x1, y0, y1) with x0 < x1, y0 < y1, '
                                 f'got {goal_box}')
            goal = lat.in_box(box)
            term = lat.in_box(box, lat.next_pos)
        w_eff = lat.next_w * (~(term | lat.blocked))[..., None]
        w_eff[goal] = 0.0
        rows = np.repeat(np.arange(S * A), 4)
        P = sp.csr_matrix((w_eff.ravel(), (rows, lat.next_idx.ravel())), shape=(S * A, S))
        P.sum_duplicates()
        return cls(lattice=lat, gamma=g, goal_box=box, goal=goal, term=term, w_eff=w_eff, P=P)

    @property
    def n_states(self) -> int:
        return self.lattice.n_states

    @property
    def n_actions(self) -> int:
        return self.lattice.n_actions

    def torch_tables(self, dtype: torch.dtype, device=None):
        """(idx (S, A, 4) long, w_eff (S, A, 4), blocked (S, A), goal (S,)) as tensors."""
        key = ('tables', dtype, str(device))
        if key not in self._cache:
            lat = self.lattice
            self._cache[key] = (torch.as_tensor(lat.next_idx, device=device),
                                torch.as_tensor(self.w_eff, dtype=dtype, device=device),
                                torch.as_tensor(lat.blocked, device=device),
                                torch.as_tensor(self.goal, device=device))
        return self._cache[key]

    def dense_P(self, dtype: torch.dtype, device=None) -> torch.Tensor:
        """Dense transition tensor P[s, a, s'] (S, A, S) for the exact path (small lattices)."""
        key = ('denseP', dtype, str(device))
        if key not in self._cache:
            S, A = self.n_states, self.n_actions
            dense = torch.as_tensor(self.P.toarray(), dtype=dtype, device=device)
            self._cache[key] = dense.reshape(S, A, S)
        return self._cache[key]


# --------------------------------------------------------------------------------------------
# Solution and its linearisation
# --------------------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True, eq=False)
class SoftSolution:
    """Soft values of eq. (13). Q (S, A) (-inf on blocked moves), V (S,), log_pi (S, A).

    sweeps: value-iteration sweeps + Newton steps used; residual: final max|T(V) - V|;
    dense: True when produced by the exact differentiable path.
    """

    Q: torch.Tensor
    V: torch.Tensor
    log_pi: torch.Tensor
    sweeps: int
    task: Task
    residual: float = 0.0
    dense: bool = False
    _cache: dict = dataclasses.field(default_factory=dict, repr=False)

    @property
    def pi(self) -> torch.Tensor:
        """pi(a | s), shape (S, A); rows sum to 1."""
        return self.log_pi.exp()

    def linearisation(self) -> 'Linearisation':
        """The (cached) sparse LU of I - gamma P_pi for occupancies and tangents."""
        if 'lin' not in self._cache:
            self._cache['lin'] = Linearisation(self)
        return self._cache['lin']


class Linearisation:
    """Sparse LU of (I - gamma P_pi) at a solution (float64 NumPy/SciPy).

    Gives the occupancy (one transposed solve), the value tangent dV = (I - gamma P_pi)^-1
    (pi . dx) and the occupancy tangent drho for a change dx = dr - dc of the (S, A) map
    (two solves): the forward-mode derivative of the MDP solve used by the HVPs.
    """

    def __init__(self, sol: SoftSolution, factor: '_Factor | None' = None):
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


def _system_pattern(task: Task):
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


def _system(task: Task, pi: np.ndarray) -> sp.csc_matrix:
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


def _splu(M: sp.csc_matrix):
    """SuperLU of a strictly diagonally dominant M: symmetric ordering, diagonal pivots."""
    return spla.splu(M, permc_spec='MMD_AT_PLUS_A', diag_pivot_thresh=0.0,
                     options=dict(SymmetricMode=True))


# --------------------------------------------------------------------------------------------
# Solvers
# --------------------------------------------------------------------------------------------
def _check_map(name: str, m, task: Task) -> torch.Tensor:
    t = torch.as_tensor(m)
    if t.shape != (task.n_states, task.n_actions):
        raise ValueError(f'{name} must be (S, A) = ({task.n_states}, {task.n_actions}), '
                         f'got {tuple(t.shape)}')
    return t


def _bellman(x: torch.Tensor, V: torch.Tensor, task: Task):
    """One soft Bellman backup: (Q (S, A), T(V) (S,)) for x = r - c (S, A) and V (S,)."""
    idx, w, blocked, goal = task.torch_tables(x.dtype, x.device)
    EV = (w * V[idx]).sum(-1)
    Q = (x + task.gamma * EV).masked_fill(blocked, -math.inf)
    TV = torch.logsumexp(Q, dim=1).masked_fill(goal, 0.0)
    return Q, TV


def _finish(x: torch.Tensor, V: torch.Tensor, task: Task, sweeps: int, residual: float,
            dense: bool = False) -> SoftSolution:
    _, _, blocked, goal = task.torch_tables(x.dtype, x.device)
    Q, TV = _bellman(x, V, task)
    # goal states: absorbing, V = 0; log_pi uniform over their legal moves (never used)
    n_free = (~blocked).sum(1, keepdim=True).to(x.dtype)
    q_goal = (-n_free.log()).expand_as(Q).masked_fill(blocked, -math.inf)
    Q = torch.where(goal[:, None], q_goal, Q)
    log_pi = Q - TV[:, None]
    log_pi = log_pi.masked_fill(blocked, -math.inf)
    return SoftSolution(Q=Q, V=TV, log_pi=log_pi, sweeps=sweeps, task=task,
                        residual=float(residual), dense=dense)


def _rel(res: float, V) -> float:
    return res / max(1.0, float(abs(V).max()))


def soft_solve(r_sa, c_sa, task: Task, V0=None, tol: float = 1e-6, max_sweeps: int = 5000,
               method: str = 'newton', dense: bool = False, warm: SoftSolution | None = None,
               coarse: bool = True) -> SoftSolution:
    """Solve eq. (13) for reward r (S, A) and cost c (S, A); see the module docstring.

    V0 (S,) warm-starts the iteration (e.g. the previous inner-loop solution's V).
    warm: a previous solution of the same task: its V (unless V0 is given) and its LU
    (Newton chord steps and the occupancy solves reuse it until it goes stale).
    coarse: a cold Newton solve on a big lattice (>= 3,000 states) starts from the solution
    on the lattice of twice the cell size (x and V moved across by bilinear interpolation):
    with 5 sweeps after it, fewer LU factorisations on the fine lattice (bench/solver.py).
    tol: relative residual max|T(V) - V| / max(1, max|V|). max_sweeps bounds VI sweeps (and
    Newton steps). dense=True gives the exact differentiable path (small lattices).
    Returns tensors of the dtype of r - c (float32 or float64).
    """
    r = _check_map('r_sa', r_sa, task)
    c = _check_map('c_sa', c_sa, task)
    x = r - c
    if dense:
        return _solve_dense(x, task, V0, tol, max_sweeps)
    with torch.no_grad():
        x = x.detach()
        if V0 is None and warm is not None:
            V0 = warm.V
        V = (torch.zeros(task.n_states, dtype=x.dtype, device=x.device) if V0 is None
             else torch.as_tensor(V0).detach().to(x.dtype).reshape(task.n_states).clone())
        if method == 'vi':
            return _solve_vi(x, V, task, tol, max_sweeps)
        if method != 'newton':
            raise ValueError(f"method must be 'newton' or 'vi', got {method!r}")
        fac = None if warm is None else warm.linearisation().factor
        warmup = 0
        if V0 is None and coarse and task.n_states >= _COARSE_MIN_STATES:
            V = torch.from_numpy(_coarse_guess(x.to(torch.float64).cpu().numpy(), task))
            warmup = 5          # smooths the coarse error at the goal edge: one LU fewer
        return _solve_newton(x, V, task, tol, max_sweeps, warmup, fac)


#: lattices at least this big start a cold Newton solve from the coarser lattice's solution
_COARSE_MIN_STATES = 3000


def _coarse_guess(x: np.ndarray, task: Task) -> np.ndarray:
    """V (S,) float64: soft values on the 2h lattice, interpolated to this lattice."""
    if 'coarse' not in task._cache:
        lat = task.lattice
        latc = Lattice.build(2.0 * lat.resolution, lat.n_headings)
        taskc = Task.build(latc, task.goal_box, task.gamma)
        fc = lat.interp(latc.centres)                     # fine -> coarse
        cf = latc.interp(lat.centres)                     # coarse -> fine
        task._cache['coarse'] = (taskc, fc + cf)
    taskc, (i_fc, w_fc, i_cf, w_cf) = task._cache['coarse']
    xc = np.einsum('sk,ska->sa', w_fc, x[i_fc])         # (Sc, A)
    if taskc.n_states >= _COARSE_MIN_STATES:             # recursively (0.05 -> 0.1 -> 0.2 m)
        V0c, sweeps = _coarse_guess(xc, taskc), 5
    else:
        V0c, sweeps = np.zeros(taskc.n_states), 0
    Vc = _newton_np(xc, V0c, taskc, 1e-4, 100, sweeps, None)[0]
    return (w_cf * Vc[i_cf]).sum(1)


def _solve_vi(x, V, task, tol, max_sweeps) -> SoftSolution:
    res = math.inf
    for k in range(1, max_sweeps + 1):
        _, TV = _bellman(x, V, task)
        res = float((TV - V).abs().max())
        V = TV
        if _rel(res, V) <= tol:
            return _finish(x, V, task, k, res)
    log.warning('soft value iteration stopped after %d sweeps, residual %.3g', max_sweeps, res)
    return _finish(x, V, task, max_sweeps, res)


def _bellman_np(x: np.ndarray, V: np.ndarray, task: Task):
    """``_bellman`` in NumPy float64 (faster than torch's float64 gather, and immune to
    thread oversubscription): (Q (S, A), T(V) (S,))."""
    lat = task.lattice
    EV = np.einsum('sak,sak->sa', task.w_eff, V[lat.next_idx])
    Q = x + task.gamma * EV
    Q[lat.blocked] = -np.inf
    m = Q.max(1)
    TV = m + np.log(np.exp(Q - m[:, None]).sum(1))
    TV[task.goal] = 0.0
    return Q, TV


def _newton_np(x, V, task, tol, max_steps, warmup_sweeps, warm_factor):
    """Newton / chord iteration in float64 NumPy: (V, steps, residual, last _Factor)."""
    n, res = 0, math.inf
    for _ in range(warmup_sweeps):                       # optional sweeps first
        _, TV = _bellman_np(x, V, task)
        n += 1
        res = float(np.abs(TV - V).max())
        V = TV
        if _rel(res, V) <= tol:
            break
    # Newton steps; once inside the quadratic basin (a fresh step cut the residual 10x),
    # chord steps reuse the last LU; a chord step that does not halve the residual is undone
    fac, prev, last, back = warm_factor, math.inf, 'chord', None
    while n < max_steps:
        Q, TV = _bellman_np(x, V, task)
        res = float(np.abs(TV - V).max())
        if _rel(res, V) <= tol:
            break
        if last == 'chord' and back is not None and res > 0.5 * prev:
            V, Q, TV, res = back
            last = 'fresh-needed'
        chord = fac is not None and (last == 'chord' or (last == 'fresh' and res <= 0.1 * prev))
        if chord:
            back, last = (V, Q, TV, res), 'chord'
        else:
            pi = np.exp(Q - TV[:, None])
            pi[task.goal] = 0.0
            fac, back, last = _Factor(_system(task, pi), None, pi), None, 'fresh'
        V = V + fac.lu.solve(TV - V)
        prev = res
        n += 1
    else:
        log.warning('Newton soft solve stopped after %d steps, residual %.3g', max_steps, res)
    return V, n, res, fac


def _solve_newton(x, V, task, tol, max_steps, warmup_sweeps, warm_factor) -> SoftSolution:
    x64 = x.detach().to(torch.float64).cpu().numpy()
    V64, n, res, fac = _newton_np(x64, V.detach().to(torch.float64).cpu().numpy(), task, tol,
                                  max_steps, warmup_sweeps, warm_factor)
    # log pi = Q - V cancels: finish in float64, then round to the input dtype
    Q, TV = _bellman_np(x64, V64, task)
    blocked = task.lattice.blocked
    n_free = (~blocked).sum(1, keepdims=True)
    Q[task.goal] = np.where(blocked, -np.inf, -np.log(n_free))[task.goal]
    log_pi = Q - TV[:, None]
    log_pi[blocked] = -np.inf
    sol = SoftSolution(Q=torch.from_numpy(Q).to(x), V=torch.from_numpy(TV).to(x),
                       log_pi=torch.from_numpy(log_pi).to(x), sweeps=n, task=task,
                       residual=float(res))
    if fac is not None:
        sol._cache['lin'] = Linearisation(sol, fac)
    return sol


def _newton_dense(x, V, task, P):
    """One dense Newton step V + (I - gamma P_pi)^-1 (T(V) - V) (differentiable)."""
    Q, TV = _bellman(x, V, task)
    _, _, blocked, goal = task.torch_tables(x.dtype, x.device)
    pi = (Q - TV[:, None]).exp().masked_fill(goal[:, None], 0.0)
    P_pi = torch.einsum('sa,sat->st', pi, P)
    M = torch.eye(task.n_states, dtype=x.dtype, device=x.device) - task.gamma * P_pi
    return V + torch.linalg.solve(M, TV - V), float((TV - V).detach().abs().max())


def _solve_dense(x, task, V0, tol, max_steps) -> SoftSolution:
    P = task.dense_P(x.dtype, x.device)
    with torch.no_grad():
        V = (torch.zeros(task.n_states, dtype=x.dtype, device=x.device) if V0 is None
             else torch.as_tensor(V0).detach().to(x.dtype).reshape(task.n_states).clone())
        xd = x.detach()
        for _ in range(20):                   # warm-up sweeps into Newton's basin
            V = _bellman(xd, V, task)[1]
        n, res = 20, math.inf
        while n < max_steps:
            V, res = _newton_dense(xd, V, task, P)
            n += 1
            if _rel(res, V) <= tol:
                break
    V = V.detach()
    for _ in range(2):                        # exact derivatives of the fixed point
        V, res = _newton_dense(x, V, task, P)
    return _finish(x, V, task, n + 2, res, dense=True)


# --------------------------------------------------------------------------------------------
# Occupancy
# --------------------------------------------------------------------------------------------
def occupancy(sol: SoftSolution, task: Task | None = None, d0=None) -> torch.Tensor:
    """Discounted state-action occupancy rho (S, A) from d0 (S,) (sum d0 = 1 for a start
    distribution). Fast path: one sparse LU solve of (I - gamma P_pi^T) d = d0; dense
    solutions: a differentiable dense solve. Returned in the solution's dtype.
    """
    task = sol.task if task is None else task
    if d0 is None:
        raise ValueError('occupancy needs a start distribution d0 (S,)')
    if sol.dense:
        return _occupancy_dense(sol, task, d0)
    rho = sol.linearisation().occupancy(d0)
    return torch.from_numpy(rho).to(sol.V.dtype)


def _occupancy_dense(sol: SoftSolution, task: Task, d0) -> torch.Tensor:
    dtype, dev = sol.V.dtype, sol.V.device
    P = task.dense_P(dtype, dev)
    goal = task.torch_tables(dtype, dev)[3]
    pi = sol.log_pi.exp().masked_fill(goal[:, None], 0.0)
    P_pi = torch.einsum('sa,sat->st', pi, P)
    M = torch.eye(task.n_states, dtype=dtype, device=dev) - task.gamma * P_pi
    d = torch.linalg.solve(M.T, torch.as_tensor(d0, dtype=dtype, device=dev))
    return d[:, None] * pi
