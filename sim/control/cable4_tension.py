"""Optimal tension distribution of one cable module, paper 002 eq. 7-8.

Per module (shoulder: 4 cables, 3 joints; elbow: 2 cables, 1 joint)::

    minimise    sum_i f_i^2
    subject to  J^T f + tau = 0         (eq. 5-6, J = dl/dq, tau = torque the cables deliver)
                f_min <= f_i <= f_max   (2 N preload, 60 N cable safety limit)

Solver: DAQP, a dual active-set QP solver for small dense problems. It fits because the problem
is tiny and dense (m <= 4 unknowns, n <= 3 equalities, 2m bounds), where a dual active-set
method ends in a handful of iterations on the exact solution of the final active set's KKT
system (interior-point or first-order methods would iterate to a tolerance and cost far more
per solve at this size); it takes simple bounds and equality
constraints natively (no need to stack the bounds as general rows); and it accepts the previous
solution's active set as a warm start, which along a smooth trajectory is usually the optimal
one, so most control ticks finish in one iteration.

Fast path: with m = n + 1 cables and independent equalities (always so for the elbow, and for
the shoulder in cuff-moment coordinates inside the force-closure workspace) the statics leave a
line of solutions, f = f0 + lam v (f0 the minimum-norm solution, v the null vector, f0 . v = 0),
and eq. 7 on that line is ||f0||^2 + lam^2: the exact optimum is lam = 0 clipped into the
interval the bounds allow, with no QP call (``TensionResult.iterations`` = 0). An empty interval
is the infeasible case and goes to the fallback below. DAQP solves everything else (rank-reduced
equalities, more redundant cables).

Equalities are rank-reduced and rescaled first (SVD of J^T = U S V^T, rows v_k . f =
u_k . (-tau) / s_k): the shoulder's Table I parametrisation is singular at q2 = 0, where J_s^T
has rank 2 and any physically generated torque has tau1 = tau3, and nearly singular around it.
Directions along which the cables cannot move the torque by more than the tolerance are
dropped and the torque's component along them must be negligible instead. The controller
avoids the issue for the shoulder altogether by solving in cuff-moment coordinates
(``cable4_cables.cuff_jacobian``), where the same statics are well conditioned everywhere.

When the problem is infeasible (torque outside the reachable set, or a torque component the
cables cannot produce), the solver returns the nearest reachable tensions: the bounded least
squares ``min ||J^T f + tau||^2 + eps ||f||^2, f_min <= f <= f_max`` (also a DAQP QP; eps only
makes the Hessian positive definite), with ``feasible = False`` and a fault message. It never
raises for numerical reasons; it raises TensionError only for wrong shapes. If the fallback
happens to meet the statics within tolerance (a nearly degenerate equality), the result counts
as feasible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import daqp
import numpy as np

F_MIN_N = 2.0
"""Minimum preload of every cable [N] (paper sec. III)."""
F_MAX_N = 60.0
"""Maximum tension allowed by the cable [N] (paper sec. III)."""

_SENSE_FREE = 0
_SENSE_ACTIVE_UPPER = 1
_SENSE_ACTIVE_LOWER = 3
_SENSE_EQUALITY = 5


class TensionError(ValueError):
    """Solver set-up or call with the wrong dimensions or limits."""


@dataclass(frozen=True)
class TensionResult:
    """Outcome of one tension distribution.

    Attributes:
        tensions_n: cable tensions [N], (m,), always within [f_min, f_max].
        feasible: True if the statics hold within tolerance and the QP was solved.
        fault: None if feasible, else why not.
        residual_nm: ||J^T f + tau|| [N m] at the returned tensions.
        iterations: DAQP iterations of the final solve.
    """

    tensions_n: np.ndarray
    feasible: bool
    fault: str | None
    residual_nm: float
    iterations: int


class TensionSolver:
    """Eq. 7-8 for one module, warm-started from the previous call's active set.

    Args:
        n_cables: m, number of cables of the module (> n_joints).
        n_joints: n, number of joints of the module.
        f_min_n: minimum tension [N], >= 0.
        f_max_n: maximum tension [N], > f_min_n.
        residual_tol_nm: absolute tolerance on ||J^T f + tau|| for "feasible" [N m].
        rank_rtol: singular values below rank_rtol * sigma_max are treated as zero.
        regularisation: eps of the infeasible fallback [m^2].
    """

    def __init__(
        self,
        n_cables: int,
        n_joints: int,
        f_min_n: float = F_MIN_N,
        f_max_n: float = F_MAX_N,
        residual_tol_nm: float = 1e-6,
        rank_rtol: float = 1e-8,
        regularisation: float = 1e-8,
    ) -> None:
        if not (isinstance(n_joints, int) and 1 <= n_joints <= 6):
            raise TensionError(f"n_joints must be an int within 1..6, got {n_joints!r}")
        if not (isinstance(n_cables, int) and n_joints < n_cables <= 12):
            raise TensionError(
                f"n_cables must be an int within {n_joints + 1}..12, got {n_cables!r}"
            )
        if not (math.isfinite(f_min_n) and f_min_n >= 0.0):
            raise TensionError(f"f_min_n must be finite and >= 0 N, got {f_min_n}")
        if not (math.isfinite(f_max_n) and f_max_n > f_min_n):
            raise TensionError(f"f_max_n must be finite and > f_min_n = {f_min_n} N, got {f_max_n}")
        if not (math.isfinite(residual_tol_nm) and 0.0 < residual_tol_nm <= 1e-2):
            raise TensionError(
                f"residual_tol_nm must be within (0, 0.01] N m, got {residual_tol_nm}"
            )
        if not (0.0 < rank_rtol < 1e-2):
            raise TensionError(f"rank_rtol must be within (0, 0.01), got {rank_rtol}")
        if not (0.0 < regularisation <= 1e-2):
            raise TensionError(f"regularisation must be within (0, 0.01] m^2, got {regularisation}")
        self.n_cables = n_cables
        self.n_joints = n_joints
        self.f_min_n = float(f_min_n)
        self.f_max_n = float(f_max_n)
        self.residual_tol_nm = float(residual_tol_nm)
        self.rank_rtol = float(rank_rtol)
        self.regularisation = float(regularisation)
        self._lower = np.full(n_cables, self.f_min_n)
        self._upper = np.full(n_cables, self.f_max_n)
        self._hessian = np.eye(n_cables)
        self._linear = np.zeros(n_cables)
        self.reset()

    def reset(self) -> None:
        """Forget the warm-start active set (e.g. after a jump in the reference)."""
        self._bound_sense = np.full(self.n_cables, _SENSE_FREE, dtype=np.intc)

    def solve(self, jacobian: np.ndarray, tau: np.ndarray) -> TensionResult:
        """Distribute tensions for the required torque.

        Args:
            jacobian: the module's J = dl/dq [m/rad], (m, n).
            tau: torque the cables must deliver [N m], (n,).
        """
        jac = np.asarray(jacobian, dtype=float)
        t = np.asarray(tau, dtype=float)
        if jac.ndim == 1 and self.n_joints == 1:
            jac = jac[:, None]
        t = t.reshape(-1) if t.ndim <= 1 else t
        if jac.shape != (self.n_cables, self.n_joints) or t.shape != (self.n_joints,):
            raise TensionError(
                f"jacobian must be ({self.n_cables}, {self.n_joints}) and tau ({self.n_joints},), "
                f"got {np.shape(jacobian)} and {np.shape(tau)}"
            )
        # One reduction each: a NaN or inf anywhere makes the sum non-finite.
        if not math.isfinite(float(jac.sum()) + float(t.sum())):
            self.reset()
            return TensionResult(
                np.full(self.n_cables, self.f_min_n),
                False,
                "non-finite Jacobian or torque",
                math.inf,
                0,
            )
        a = jac.T  # (n, m): tensions -> minus torque
        b = -t
        u, s, vt = np.linalg.svd(a, full_matrices=True)
        tol = self.residual_tol_nm + 1e-9 * math.sqrt(float(t @ t))
        # A direction along which even f_max on every cable moves the torque by less than the
        # tolerance is one the cables cannot act on.
        reach = self.f_max_n * math.sqrt(self.n_cables)
        keep = s > max(self.rank_rtol * s[0], tol / reach, 1e-300)
        lost = float(np.linalg.norm(u[:, ~keep].T @ b)) if not keep.all() else 0.0
        if lost <= tol and keep.all() and self.n_cables == self.n_joints + 1:
            line = self._solve_on_line(a, b, u, s, vt, tol)
            if line is not None:
                return line
        elif lost <= tol:
            # Rows scaled by 1/sigma: v_k . f = (u_k . b) / sigma_k, orthonormal and so well
            # conditioned however small sigma_k is (DAQP's tolerances are absolute).
            a_eq = vt[: len(s)][keep]
            b_eq = (u[:, keep].T @ b) / s[keep]
            f, ok, iters = self._solve_equality(a_eq, b_eq)
            if ok:
                residual = float(np.linalg.norm(a @ f - b))
                if residual <= tol:
                    return TensionResult(f, True, None, residual, iters)
        return self._nearest(a, b, lost)

    def _solve_on_line(
        self,
        a: np.ndarray,
        b: np.ndarray,
        u: np.ndarray,
        s: np.ndarray,
        vt: np.ndarray,
        tol: float,
    ) -> TensionResult | None:
        """Exact eq. 7-8 for m = n + 1 cables with independent equalities, without a QP call.

        The statics leave a line of solutions, f = f0 + lam v with f0 the minimum-norm one and
        v the unit null vector (f0 . v = 0), so ||f||^2 = ||f0||^2 + lam^2 and the QP is a
        one-dimensional quadratic on the interval of lam that the bounds allow: the optimum is
        lam = 0 clipped into it. None when the interval is empty (infeasible); the caller then
        takes the nearest-tensions fallback.
        """
        n = self.n_joints
        f0 = vt[:n].T @ ((u.T @ b) / s)
        v = vt[n]
        lo_gap = (self._lower - f0).tolist()
        hi_gap = (self._upper - f0).tolist()
        lam_lo, lam_hi = -math.inf, math.inf
        for i, vi in enumerate(v.tolist()):
            if vi > 1e-12:
                lam_lo = max(lam_lo, lo_gap[i] / vi)
                lam_hi = min(lam_hi, hi_gap[i] / vi)
            elif vi < -1e-12:
                lam_lo = max(lam_lo, hi_gap[i] / vi)
                lam_hi = min(lam_hi, lo_gap[i] / vi)
            elif lo_gap[i] > 1e-9 or hi_gap[i] < -1e-9:
                return None
        if lam_lo > lam_hi:
            return None
        lam = min(max(0.0, lam_lo), lam_hi)
        f = np.clip(f0 + lam * v, self.f_min_n, self.f_max_n)
        r = a @ f - b
        residual = math.sqrt(float(r @ r))
        if residual > tol:
            return None
        return TensionResult(f, True, None, residual, 0)

    def _solve_equality(self, a_eq: np.ndarray, b_eq: np.ndarray) -> tuple[np.ndarray, bool, int]:
        k = a_eq.shape[0]
        upper = np.concatenate([self._upper, b_eq])
        lower = np.concatenate([self._lower, b_eq])
        for warm in (True, False):
            if not warm and not self._bound_sense.any():
                break
            bound_sense = self._bound_sense if warm else np.zeros(self.n_cables, dtype=np.intc)
            sense = np.concatenate([bound_sense, np.full(k, _SENSE_EQUALITY, dtype=np.intc)])
            x, _, flag, info = daqp.solve(self._hessian, self._linear, a_eq, upper, lower, sense)
            if flag == 1:
                self._remember(info["lam"][: self.n_cables])
                return np.clip(x, self.f_min_n, self.f_max_n), True, int(info["iterations"])
        self.reset()
        return np.full(self.n_cables, self.f_min_n), False, 0

    def _remember(self, lam: np.ndarray) -> None:
        sense = np.full(self.n_cables, _SENSE_FREE, dtype=np.intc)
        sense[lam > 0.0] = _SENSE_ACTIVE_UPPER
        sense[lam < 0.0] = _SENSE_ACTIVE_LOWER
        self._bound_sense = sense

    def _nearest(self, a: np.ndarray, b: np.ndarray, lost: float) -> TensionResult:
        hessian = a.T @ a + self.regularisation * np.eye(self.n_cables)
        linear = -a.T @ b
        empty = np.zeros((0, self.n_cables))
        x, _, flag, info = daqp.solve(hessian, linear, empty, self._upper, self._lower)
        self.reset()
        if flag != 1:
            f = np.full(self.n_cables, self.f_min_n)
            return TensionResult(
                f,
                False,
                f"fallback QP failed (DAQP exit flag {flag}); holding f_min",
                float(np.linalg.norm(a @ f - b)),
                0,
            )
        f = np.clip(x, self.f_min_n, self.f_max_n)
        residual = float(np.linalg.norm(a @ f - b))
        if residual <= self.residual_tol_nm + 1e-9 * float(np.linalg.norm(b)):
            return TensionResult(f, True, None, residual, int(info["iterations"]))
        if lost > 0.0:
            why = f"torque has {lost:.3g} N m along a direction the cables cannot act on"
        else:
            why = f"torque not reachable with {self.f_min_n:g}..{self.f_max_n:g} N"
        return TensionResult(
            f,
            False,
            f"{why}; nearest tensions leave {residual:.3g} N m",
            residual,
            int(info["iterations"]),
        )
