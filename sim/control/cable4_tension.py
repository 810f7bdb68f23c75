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

The fast path is evaluated on Python floats for the two module shapes (n = 1 and n = 3,
``_closed_form_line``): f0 = A^T G^-1 b with the Gram matrix G = A A^T by its adjugate, v from
the cofactors of A. At this size one numpy call costs more than the arithmetic, and an SVD of a
3 x 4 matrix costs several. It is taken only when a cheap lower bound on G's smallest eigenvalue
proves that the SVD route below would keep every singular value and that the normal equations
lose at most a few digits (``_GRAM_RATIO_FLOOR``); anything else (near-singular, non-finite,
infeasible, other shapes) goes through the SVD route as before, which stays the reference form
(tested against it).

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
from collections.abc import Sequence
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

_GRAM_RATIO_FLOOR = 1e-4
"""The closed-form line is used only if lambda_min(G) >= this * trace(G): the normal equations
then lose at most cond(A)^2 <= 1e4 times the rounding error (about 1e-12 relative), far below
the 1e-9 N the SVD route is compared to. For the shoulder's cuff Jacobians the bound used is
typically 0.05 (2e-4 at worst 0.3 rad outside Table II, where the SVD route takes over)."""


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
        self._closed_form = n_cables == n_joints + 1 and n_joints in (1, 3)
        self._reach = self.f_max_n * math.sqrt(n_cables)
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
        if self._closed_form:
            fast = self._closed_form_line(jac.tolist(), t.tolist())
            if fast is not None:
                return fast
        return self._solve_general(jac, t)

    def _solve_general(self, jac: np.ndarray, t: np.ndarray) -> TensionResult:
        """``solve`` by the SVD route, for checked shapes: the reference form of the fast path."""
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
        line = _line_optimum(f0.tolist(), vt[n].tolist(), self.f_min_n, self.f_max_n)
        if line is None:
            return None
        f = np.array(line)
        r = a @ f - b
        residual = math.sqrt(float(r @ r))
        if residual > tol:
            return None
        return TensionResult(f, True, None, residual, 0)

    def _closed_form_line(self, jac: list[list[float]], tau: list[float]) -> TensionResult | None:
        """``_solve_on_line`` on Python floats for n = 1 or 3, m = n + 1; None: take the SVD route.

        Args:
            jac: J [m/rad] as m rows of n floats. tau: [N m], n floats.
        """
        line = _line_of_three(jac, tau) if self.n_joints == 3 else _line_of_one(jac, tau)
        if line is None:
            return None
        f0, null, trace, lam_min = line
        norm_b = math.hypot(*tau)
        # Written so that NaN fails every test (the SVD route then reports it).
        if not (lam_min >= _GRAM_RATIO_FLOOR * trace and norm_b < math.inf):
            return None
        tol = self.residual_tol_nm + 1e-9 * norm_b
        # sigma_min >= sqrt(lam_min) and sigma_max <= sqrt(trace): the SVD route keeps them all.
        floor = max(self.rank_rtol * math.sqrt(trace), tol / self._reach, 1e-300)
        if not math.sqrt(lam_min) > floor:
            return None
        scale = math.hypot(*null)
        f = _line_optimum(f0, [x / scale for x in null], self.f_min_n, self.f_max_n)
        if f is None:
            return None
        residual = _statics_residual(jac, f, tau)
        if not residual <= tol:
            return None
        return TensionResult(np.array(f), True, None, residual, 0)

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


_Line = tuple[list[float], list[float], float, float]
"""(f0 [N], null vector of A (not normalised), trace(G) [m^2], lower bound on lambda_min(G))."""


def _line_of_one(jac: list[list[float]], tau: list[float]) -> _Line | None:
    """The solution line of one joint, two cables: A = [p q], G = p^2 + q^2 = lambda_min."""
    (p,), (q,) = jac
    gram = p * p + q * q
    if not 0.0 < gram < math.inf:
        return None
    y = -tau[0] / gram
    return [p * y, q * y], [q, -p], gram, gram


def _line_of_three(jac: list[list[float]], tau: list[float]) -> _Line | None:
    """The solution line of three joints, four cables (A = J^T, 3 x 4), None if G is singular.

    lambda_min(G) >= 4 det(G) / trace(G)^2 (AM-GM on the two larger eigenvalues).
    """
    (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = jac
    gram = gram_of_rows(jac)
    gxx, gxy, gxz, gyy, gyz, gzz = gram
    trace = gxx + gyy + gzz
    # Adjugate of the symmetric G.
    kxx, kxy, kxz = gyy * gzz - gyz * gyz, gxz * gyz - gxy * gzz, gxy * gyz - gxz * gyy
    kyy, kyz, kzz = gxx * gzz - gxz * gxz, gxy * gxz - gxx * gyz, gxx * gyy - gxy * gxy
    det = gxx * kxx + gxy * kxy + gxz * kxz
    if not (0.0 < trace < math.inf and det > 0.0):
        return None
    # y = G^-1 b with b = -tau; f0 = A^T y.
    bx_, by_, bz_ = -tau[0] / det, -tau[1] / det, -tau[2] / det
    yx = kxx * bx_ + kxy * by_ + kxz * bz_
    yy = kxy * bx_ + kyy * by_ + kyz * bz_
    yz = kxz * bx_ + kyz * by_ + kzz * bz_
    f0 = [
        ax * yx + ay * yy + az * yz,
        bx * yx + by * yy + bz * yz,
        cx * yx + cy * yy + cz * yz,
        dx * yx + dy * yy + dz * yz,
    ]
    return f0, cofactor_null_vector(jac), trace, 4.0 * det / (trace * trace)


def gram_of_rows(
    rows: Sequence[Sequence[float]],
) -> tuple[float, float, float, float, float, float]:
    """Upper triangle (xx, xy, xz, yy, yz, zz) of G = A A^T for A = J^T, J as rows of 3."""
    gxx = gxy = gxz = gyy = gyz = gzz = 0.0
    for x, y, z in rows:
        gxx += x * x
        gxy += x * y
        gxz += x * z
        gyy += y * y
        gyz += y * z
        gzz += z * z
    return gxx, gxy, gxz, gyy, gyz, gzz


def cofactor_null_vector(rows: Sequence[Sequence[float]]) -> list[float]:
    """A null vector (not normalised) of A = J^T (3 x 4), J given as four rows of three.

    Component i is (-1)^i det(A without column i), so that A v is the cofactor expansion of a
    matrix with a repeated row, zero. Exact up to rounding when A has rank 3; the zero vector
    when it has less.
    """
    (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = rows
    # Cross products of the rows c x d, b x d, b x c for the 3 x 3 minors.
    cdx, cdy, cdz = cy * dz - cz * dy, cz * dx - cx * dz, cx * dy - cy * dx
    bdx, bdy, bdz = by * dz - bz * dy, bz * dx - bx * dz, bx * dy - by * dx
    bcx, bcy, bcz = by * cz - bz * cy, bz * cx - bx * cz, bx * cy - by * cx
    return [
        bx * cdx + by * cdy + bz * cdz,
        -(ax * cdx + ay * cdy + az * cdz),
        ax * bdx + ay * bdy + az * bdz,
        -(ax * bcx + ay * bcy + az * bcz),
    ]


def _line_optimum(
    f0: list[float], v: list[float], f_min_n: float, f_max_n: float
) -> list[float] | None:
    """Minimum-norm point of f0 + lam v (f0 . v = 0, |v| = 1) within [f_min, f_max] [N].

    ||f||^2 = ||f0||^2 + lam^2, so the optimum is lam = 0 clipped into the interval the bounds
    allow. None if that interval is empty.
    """
    lam_lo, lam_hi = -math.inf, math.inf
    # Comparisons instead of max()/min(): a builtin call per bound costs more than this.
    for f0i, vi in zip(f0, v, strict=True):
        if vi > 1e-12:
            lo, hi = (f_min_n - f0i) / vi, (f_max_n - f0i) / vi
        elif vi < -1e-12:
            lo, hi = (f_max_n - f0i) / vi, (f_min_n - f0i) / vi
        elif f_min_n - f0i > 1e-9 or f_max_n - f0i < -1e-9:
            return None
        else:
            continue
        if lo > lam_lo:
            lam_lo = lo
        if hi < lam_hi:
            lam_hi = hi
    if lam_lo > lam_hi:
        return None
    lam = 0.0 if lam_lo <= 0.0 <= lam_hi else (lam_lo if lam_lo > 0.0 else lam_hi)
    out = []
    for f0i, vi in zip(f0, v, strict=True):
        x = f0i + lam * vi
        out.append(f_min_n if x < f_min_n else (f_max_n if x > f_max_n else x))
    return out


def _statics_residual(jac: list[list[float]], f: list[float], tau: list[float]) -> float:
    """||J^T f + tau|| [N m] for the closed-form shapes (n = 1 or 3), J as rows."""
    if len(tau) == 1:
        (p,), (q,) = jac
        return abs(tau[0] + (p * f[0] + q * f[1]))
    (ax, ay, az), (bx, by, bz), (cx, cy, cz), (dx, dy, dz) = jac
    f0, f1, f2, f3 = f
    return math.hypot(
        tau[0] + (ax * f0 + bx * f1 + cx * f2 + dx * f3),
        tau[1] + (ay * f0 + by * f1 + cy * f2 + dy * f3),
        tau[2] + (az * f0 + bz * f1 + cz * f2 + dz * f3),
    )
