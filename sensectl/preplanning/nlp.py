"""Pre-planning as a nonlinear program: the planner's own measure maximised over the path.

Before the robot moves (s = 0, nothing spent, belief (q_hat(t0), P0)), find the control points
x_c that maximise log J(x_c), J = the planner's information measure (``Planner.objective``:
CRE's ||P^-1(t_f)||_mu, OG's ||P0^-1 + G_o||_mu), subject to what the task law keeps at s = 0:

* **coherency** with q_hat(t0) (task 1): gamma(0) = (x_hat, y_hat) and the heading of
  gamma'(0) equal to theta_hat. A clamped spline starts at its first control point, tangent to
  the second, so the first is fixed at q_hat and the second moves on the heading's ray:
  x_c,2 = q_hat + a (cos theta_hat, sin theta_hat), a >= 0. The variables are
  z = (a, x_3 .. x_N, y_3 .. y_N), 2N - 3 of them;
* **energy** (task 3): E(x_c, 0, 1) = E_bar (eq. 6 with dt/ds, the law's quadrature);
* **flatness regularity** (task 2): the law drives U to zero, i.e. |gamma'(s)| >= delta_max
  where the potential vanishes; imposed at ``regularity_samples`` points of [0, 1] as
  |gamma'(s_i)|^2 / delta_max^2 - 1 >= 0;
* **keep-out** of the markers whose measurement is singular there (ranges and bearings, not
  the paper's squared ranges): |gamma(s_i) - m|^2 / r_k^2 - 1 >= 0 at the same samples, r_k
  = ``[markers] keep_out``. Their information grows without bound at the marker, and without
  this the optimum runs the path through one. Online the law keeps the same radius with a
  barrier in its regularity task (``tasks.keep_out``); both take the markers from
  ``sensors.singular_markers``.

The gradients are exact (the compiled kernels'); the solver is scipy's SLSQP (measured against
trust-constr on Table I: SLSQP reaches a higher J with ~150 evaluations in ~30 ms,
trust-constr a lower one after 4,000 evaluations and 3.5 s). The solver's equality tolerance
is then closed by a few Newton steps along grad E, so the energy holds to rounding.
:func:`solve` is the one SLSQP set-up (the constraints above, the bound a >= 0, the options,
one BLAS thread); a variant of the problem adds its own constraints to it (the endpoint
optimum's fixed end, :func:`sensectl.preplanning.optimum.endpoint_optimum`) rather than
setting SLSQP up again.

The problem has several local optima. :func:`nlp_preplan` solves it from the run's initial
guess and, when that is not the straight guess, from the straight guess too
(``[planner] preplan_straight_start``), and keeps the better optimum: on the Fig. 2 set-up the
median gap to the best of 8 starts is 1.04 % from the random guess alone and 0.76 % with the
straight start (CRE; OG 0.06 % and 0 %), at one more solve (~20 ms).

A solve that does not succeed (the solver's own verdict, a non-finite value, or a result that
violates the constraints) is reported as such; when no solve succeeds, :func:`nlp_preplan`
falls back to the law's pre-planning and says why in ``Preplan.note``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from sensectl.core import bspline, kernels, sensors
from sensectl.core.angles import wrap
from sensectl.core.types import FloatArray
from sensectl.planners import Objective, Planner, PlanningProblem
from sensectl.preplanning.law import law_preplan
from sensectl.preplanning.result import Preplan

#: A feasible result spends the budget within this relative error (the tests' bound too).
ENERGY_RTOL = 1e-6
#: ... and keeps |gamma'| >= (1 - BETWEEN_SAMPLES_RTOL) delta_max on a grid CHECK_DENSITY times
#: finer than the constraint's samples. A path that dips far between the samples hides a tight
#: turn whose energy the quadrature misses (seen with 60 samples: |gamma'| = 0.45 between them,
#: and the robot spent 20 budgets in the turn); dips of a few per cent are harmless.
BETWEEN_SAMPLES_RTOL = 0.25
CHECK_DENSITY = 10
#: Newton steps along grad E that close the solver's equality tolerance.
ENERGY_NEWTON_STEPS = 4
#: What the objective returns at a point where J is not a finite positive number (a degenerate
#: path the line search stepped onto): large, so that the search backs off.
INFEASIBLE_OBJECTIVE = 1e3

#: A constraint in scipy's form: {"type": "eq" | "ineq", "fun": z -> values, "jac": z -> rows}.
Constraint = dict[str, Any]


@dataclass
class PreplanningNLP:
    """The NLP of one run's pre-planning (module docstring), with memoised evaluations.

    ``objective_at`` keeps J and the information matrix of every point evaluated, so that the
    iterates' plan rows cost no second evaluation.
    """

    problem: PlanningProblem
    planner: Planner
    q_hat: FloatArray  # (3,) q_hat(t0)
    info: FloatArray  # (n, n) P0^{-1} (n = 3 + 2 estimated markers)
    regularity_samples: int
    keep_out: float = 0.0  # [m] radius around markers whose measurement is singular there
    _D0: FloatArray = field(init=False, repr=False)  # (samples, N): gamma(s_i) = D0 x_c
    _avoid: FloatArray = field(init=False, repr=False)  # (k, 2) the markers kept out of
    _dp_dz: FloatArray = field(init=False, repr=False)  # (2N, 2N - 3), constant
    _D1: FloatArray = field(init=False, repr=False)  # (samples, N): gamma'(s_i) = D1 x_c
    _seen: dict[bytes, Objective | None] = field(init=False, repr=False, default_factory=dict)

    def __post_init__(self) -> None:
        n = self.problem.n_ctrl
        c, s = math.cos(self.q_hat[2]), math.sin(self.q_hat[2])
        dp = np.zeros((2 * n, 2 * n - 3))
        dp[1, 0] = c  # x_2 = x_hat + a cos(theta_hat)
        dp[n + 1, 0] = s  # y_2 = y_hat + a sin(theta_hat)
        for j in range(2, n):
            dp[j, j - 1] = 1.0  # x_{j+1} = z[j - 1]
            dp[n + j, n + j - 3] = 1.0  # y_{j+1} = z[n + j - 3]
        self._dp_dz = dp
        grid = np.linspace(0.0, 1.0, self.regularity_samples)
        basis = bspline.dense_basis(self.problem.knots, self.problem.degree, grid, 1)
        self._D0 = basis[0]
        self._D1 = basis[1]
        info = self.problem.information
        self._avoid = (sensors.singular_markers(info.markers, info.models)
                       if self.keep_out > 0.0 else np.zeros((0, 2)))

    @classmethod
    def of(
        cls, problem: PlanningProblem, planner: Planner, q_hat: FloatArray, info: FloatArray
    ) -> PreplanningNLP:
        """The run's NLP as the configuration sets it up (``[planner] nlp_regularity_samples``,
        ``[markers] keep_out``), for the belief (q_hat (3,), the pose; info = P0^{-1} (n, n))."""
        return cls(problem, planner, np.asarray(q_hat, dtype=float), info,
                   problem.cfg.nlp_regularity_samples, problem.keep_out)

    @property
    def dp_dz(self) -> FloatArray:
        """d p / d z (2N, 2N - 3), p = (x_1 .. x_N, y_1 .. y_N): constant."""
        return self._dp_dz

    @property
    def heading(self) -> FloatArray:
        return np.array([math.cos(self.q_hat[2]), math.sin(self.q_hat[2])])

    # ---- variables -------------------------------------------------------------------------

    def ctrl_of(self, z: FloatArray) -> FloatArray:
        """Control points (N, 2) of the variables z (2N - 3,)."""
        n = self.problem.n_ctrl
        ctrl = np.empty((n, 2))
        ctrl[0] = self.q_hat[:2]
        ctrl[1] = self.q_hat[:2] + z[0] * self.heading
        ctrl[2:, 0] = z[1 : n - 1]
        ctrl[2:, 1] = z[n - 1 :]
        return ctrl

    def z_of(self, ctrl: FloatArray) -> FloatArray:
        """The variables of control points (N, 2); the first two are projected on the
        coherency constraints (the first onto q_hat, the second onto the heading's ray)."""
        a = max(0.0, float((ctrl[1] - self.q_hat[:2]) @ self.heading))
        return np.concatenate([[a], ctrl[2:, 0], ctrl[2:, 1]])

    # ---- objective and constraints ---------------------------------------------------------

    def objective_at(self, ctrl: FloatArray) -> Objective | None:
        """The planner's measure at ``ctrl`` (None where it is not a finite positive J)."""
        key = ctrl.tobytes()
        if key not in self._seen:
            try:
                obj = self.planner.objective(self.problem, ctrl, 0.0, self.info)
            except np.linalg.LinAlgError:  # a degenerate path: eigh of a non-finite matrix
                obj = None
            if obj is not None and not (
                math.isfinite(obj.value) and obj.value > 0.0 and np.isfinite(obj.gradient).all()
            ):
                obj = None
            self._seen[key] = obj
        return self._seen[key]

    def cost(self, z: FloatArray) -> tuple[float, FloatArray]:
        """-log J and its gradient in z."""
        obj = self.objective_at(self.ctrl_of(z))
        if obj is None:
            return INFEASIBLE_OBJECTIVE, np.zeros_like(z)
        return -math.log(obj.value), -(self._dp_dz.T @ obj.gradient) / obj.value

    def _energy(self, ctrl: FloatArray) -> tuple[float, FloatArray]:
        p = self.problem
        return kernels.energy(ctrl, p.knots, p.degree, 0.0, p.T_inv, p.M, p.nodes_per_span)

    def energy_residual(self, z: FloatArray) -> float:
        """(E(x_c, 0, 1) - E_bar) / E_bar."""
        return (self._energy(self.ctrl_of(z))[0] - self.problem.energy_budget) / (
            self.problem.energy_budget
        )

    def energy_jacobian(self, z: FloatArray) -> FloatArray:
        return (self._dp_dz.T @ self._energy(self.ctrl_of(z))[1]) / self.problem.energy_budget

    def regularity(self, z: FloatArray) -> FloatArray:
        """|gamma'(s_i)|^2 / delta_max^2 - 1 at the samples, shape (samples,)."""
        d = self._D1 @ self.ctrl_of(z)
        return np.asarray((d[:, 0] ** 2 + d[:, 1] ** 2) / self._delta2 - 1.0)

    def regularity_jacobian(self, z: FloatArray) -> FloatArray:
        d = self._D1 @ self.ctrl_of(z)
        dp = np.hstack([2.0 * d[:, [0]] * self._D1, 2.0 * d[:, [1]] * self._D1]) / self._delta2
        return np.asarray(dp @ self._dp_dz)

    @property
    def has_keep_out(self) -> bool:
        return bool(self._avoid.shape[0] > 0)

    def keep_out_margin(self, z: FloatArray) -> FloatArray:
        """|gamma(s_i) - m_k|^2 / r^2 - 1 at the samples, for each marker kept out, (k*S,)."""
        g = self._D0 @ self.ctrl_of(z)  # (S, 2)
        d = g[None, :, :] - self._avoid[:, None, :]  # (k, S, 2)
        return np.asarray(((d**2).sum(axis=2) / self.keep_out**2 - 1.0).ravel())

    def keep_out_jacobian(self, z: FloatArray) -> FloatArray:
        g = self._D0 @ self.ctrl_of(z)
        d = g[None, :, :] - self._avoid[:, None, :]  # (k, S, 2)
        scale = 2.0 / self.keep_out**2
        rows = [np.hstack([scale * dk[:, [0]] * self._D0, scale * dk[:, [1]] * self._D0])
                for dk in d]
        return np.asarray(np.vstack(rows) @ self._dp_dz)

    def constraints(self) -> list[Constraint]:
        """The NLP's constraints (module docstring): the energy, the regularity and, where a
        marker is kept out of, the keep-out margin."""
        out = [
            {"type": "eq", "fun": self.energy_residual, "jac": self.energy_jacobian},
            {"type": "ineq", "fun": self.regularity, "jac": self.regularity_jacobian},
        ]
        if self.has_keep_out:
            out.append({"type": "ineq", "fun": self.keep_out_margin, "jac": self.keep_out_jacobian})
        return out

    @property
    def _delta2(self) -> float:
        return float(self.problem.cfg.delta_max) ** 2

    def slowest(self, ctrl: FloatArray) -> float:
        """min |gamma'(s)| on a grid :data:`CHECK_DENSITY` times finer than the constraint's."""
        grid = np.linspace(0.0, 1.0, CHECK_DENSITY * (self.regularity_samples - 1) + 1)
        d = bspline.evaluate(ctrl, self.problem.knots, self.problem.degree, grid, 1)
        return float(np.hypot(d[:, 0], d[:, 1]).min())

    def violation(self, ctrl: FloatArray) -> str:
        """Why ``ctrl`` is not a feasible pre-plan ("" when it is)."""
        z = self.z_of(ctrl)
        if not np.allclose(self.ctrl_of(z), ctrl, rtol=0.0, atol=1e-9):
            return "the path does not start at q_hat(t0) along its heading"
        energy = self.energy_residual(z)
        if not abs(energy) <= ENERGY_RTOL:
            return f"energy off the budget by {energy:.2e} (relative)"
        delta_max = self.problem.cfg.delta_max
        slowest = self.slowest(ctrl)
        if not slowest >= (1.0 - BETWEEN_SAMPLES_RTOL) * delta_max:
            return f"min |gamma'| = {slowest:.3g} < delta_max = {delta_max:g} between the samples"
        if self.has_keep_out and not self.keep_out_margin(z).min() >= -2.0 * ENERGY_RTOL:
            return f"the path enters the keep-out radius ({self.keep_out:g} m) of a marker"
        if self.objective_at(ctrl) is None:
            return "J is not finite and positive"
        return ""

    def close_energy(self, z: FloatArray) -> FloatArray:
        """A few Newton steps on E(z) = E_bar along grad E (the solver's equality tolerance is
        ~1e-8; these leave rounding)."""
        for _ in range(ENERGY_NEWTON_STEPS):
            r = self.energy_residual(z)
            if r == 0.0:
                break
            g = self.energy_jacobian(z)
            z = z - r * g / float(g @ g)
        return z


@dataclass(frozen=True)
class Solve:
    """One run of the solver from one start."""

    ctrl: FloatArray  # (N, 2) the result (the start, projected, when the solver failed early)
    iterates: FloatArray  # (k + 1, N, 2): the start, then every solver iterate
    value: float  # J at ``ctrl`` (NaN when not finite)
    success: bool  # the solver succeeded and the result is feasible
    message: str  # the solver's message, or the constraint the result violates
    evaluations: int


def _one_blas_thread() -> Any:
    """A context in which BLAS runs on one thread. SLSQP's iterates depend, at the rounding
    level, on how many threads scipy's BLAS uses (its reductions split differently), and the
    closed loop amplifies that: seen as different Table I digits in a process that had limited
    its threads. One thread everywhere makes the pre-plan the same in every process."""
    from threadpoolctl import threadpool_limits

    return threadpool_limits(limits=1, user_api="blas")


def solve(
    nlp: PreplanningNLP,
    start: FloatArray,
    max_iterations: int,
    tolerance: float,
    extra: Sequence[Constraint] = (),
) -> Solve:
    """SLSQP on ``nlp`` from the control points ``start`` (N, 2), under the NLP's constraints
    and the ``extra`` ones of a variant of the problem (module docstring).

    Every solve of the pre-planning NLP goes through here, so that each keeps the same
    constraints, bound, options and BLAS thread. ``success`` covers the NLP's own constraints
    (:meth:`PreplanningNLP.violation`); whoever adds ``extra`` constraints checks them.
    """
    from scipy.optimize import minimize  # imported here: ~0.2 s that most commands never need

    z0 = nlp.z_of(np.asarray(start, dtype=float))
    iterates = [nlp.ctrl_of(z0)]
    evaluations = 0

    def cost(z: FloatArray) -> tuple[float, FloatArray]:
        nonlocal evaluations
        evaluations += 1
        return nlp.cost(z)

    def record(zk: FloatArray) -> None:
        iterates.append(nlp.ctrl_of(zk))

    bounds = [(0.0, None)] + [(None, None)] * (z0.size - 1)  # a >= 0: along the heading
    with _one_blas_thread():
        res: Any = minimize(
            cost, z0, jac=True, method="SLSQP", bounds=bounds,
            constraints=[*nlp.constraints(), *extra],
            callback=record, options={"maxiter": max_iterations, "ftol": tolerance},
        )  # fmt: skip
    z = np.asarray(res.x, dtype=float)
    if np.isfinite(z).all():
        z = nlp.close_energy(z)
    ctrl = nlp.ctrl_of(z)
    if not np.allclose(iterates[-1], ctrl, rtol=0.0, atol=0.0):
        iterates.append(ctrl)
    obj = nlp.objective_at(ctrl) if np.isfinite(ctrl).all() else None
    if not res.success:
        message, ok = f"SLSQP: {res.message}", False
    else:
        message = nlp.violation(ctrl) if obj is not None else "J is not finite and positive"
        ok = not message
        message = message or str(res.message)
    return Solve(
        ctrl=ctrl,
        iterates=np.asarray(iterates),
        value=obj.value if obj is not None else math.nan,
        success=ok,
        message=message,
        evaluations=evaluations,
    )


def nlp_preplan(
    problem: PlanningProblem,
    planner: Planner,
    starts: list[FloatArray],
    q_hat: FloatArray,
    info: FloatArray,
) -> Preplan:
    """Pre-planning by the NLP from each of ``starts`` ((N, 2) each; the first is the run's
    initial guess), the best local optimum kept; the law's from ``starts[0]`` when no solve
    succeeds (module docstring).

    The plan rows are the best solve's iterates (its start first, its result last), each with
    the planner's J and matrix there.
    """
    cfg = problem.cfg
    nlp = PreplanningNLP.of(problem, planner, q_hat, info)
    solves = [solve(nlp, start, cfg.nlp_max_iterations, cfg.nlp_tolerance) for start in starts]
    good = [r for r in solves if r.success]
    if not good:
        law = law_preplan(problem, planner, starts[0], q_hat, info, cfg.preplan_iterations)
        reasons = "; ".join(dict.fromkeys(r.message for r in solves))
        note = f"NLP failed ({reasons}); the law's pre-plan is used"
        return Preplan(law.done, law.diverged, law.ctrls, law.values, law.matrices,
                       law.coherency_error, method="law", note=note)
    result = max(good, key=lambda r: r.value)
    rows = result.iterates[:-1]
    values = np.full(len(rows), np.nan)
    matrices = np.full((len(rows), *info.shape), np.nan)
    for k, row in enumerate(rows):
        obj = nlp.objective_at(row)
        if obj is not None:
            values[k] = obj.value
            matrices[k] = obj.matrix
    q_gamma, _ = kernels.coherency(result.ctrl, problem.knots, problem.degree, 0.0)
    coherency = q_gamma - np.asarray(q_hat, dtype=float)
    coherency[2] = float(wrap(coherency[2]))
    return Preplan(
        done=len(rows),
        diverged=False,
        ctrls=result.iterates,
        values=values,
        matrices=matrices,
        coherency_error=coherency,
        method="nlp",
    )
