"""Compiled (numba) production versions of everything one planner update evaluates.

Each module is the compiled twin of a readable numpy reference that the tests trust (same
discretisation; the numbers agree up to rounding, and the gradients also agree with central
differences):

=================  ==========================================  ================================
module             what                                        reference
=================  ==========================================  ================================
:mod:`.specs`      the problem's constants as NamedTuples      --
:mod:`.spline`     B-spline samples on grids (the one degree   ``bspline``
                   dispatch), projection on control points
:mod:`.horizon`    RK4 nodes over [s_t, 1]: path samples,      ``information.path_samples``,
                   measurement information, noise term         ``measurement_information``,
                                                               ``noise_term``
:mod:`.schatten`   ||M||_mu (eq. 9) and its cotangent          ``information.schatten_gradient``
:mod:`.riccati`    CRE: eq. (7) in s, RK4, discrete adjoint    ``information.cre_information``
:mod:`.gramian`    OG: eqs. (3)-(4) in s, RK4, adjoint         ``information.observability_gramian``
:mod:`.quadrature` tasks 1-3: coherency, regularity, energy    ``tasks.coherency``,
                   (+ keep-out barrier)                        ``regularity``, ``keep_out``,
                                                               ``energy``
:mod:`.state`      the augmented state (pose + k landmarks):   ``information.state_rows``,
                   its spec, c I over n = 3 + 2k per node,     ``measurement_information``
                   the cotangents of the node terms
:mod:`.marginal`   ||S||_mu of a block's marginal information  ``information.marginal``,
                   S = (P_bb)^-1 and dJ/dM, any n              ``marginal_gradient``
:mod:`.riccati_n`  CRE (and CG, W = 0) over any n, adjoint     ``information.cre_information``
:mod:`.gramian_n`  OG over any n, adjoint                      ``information.observability_gramian``
:mod:`.composition` strict-priority composition                ``tasks.prioritized_velocity``
:mod:`.law`        one whole update of the task law            ``planners.law_step`` composed of
                                                               the references
=================  ==========================================  ================================

Every function is compiled with the options of ``sensectl.core._jit`` (cached on disk, numpy
error model, fused multiply-adds only).

Degree
------
Two compiled bodies are specialised for the cubic path (Table I's degree): the samples of the
RK4 horizon (:func:`.spline.sample_basis`) and the quadrature of tasks 2-3
(:func:`.quadrature.quadrature_terms`), each calling its degree-generic body with the constant 3
when the degree is 3, so that the loops over the basis unroll. Both are kept because the
rounding of their results depends on it (the fused multiply-adds LLVM picks differ): dropping
either moves the closed loop's numbers at the rounding level. Every other kernel loops over the
basis with the runtime degree. The information gradients are the exact derivatives of
the discrete RK4 solutions (forward sensitivities in the reference, a discrete adjoint here: one
forward and one backward sweep, see :mod:`.riccati`).

The state
---------
:mod:`.riccati` and :mod:`.gramian` keep the 3 x 3 pose information as six scalars (the paper's
problem, every shipped scenario). :mod:`.riccati_n` and :mod:`.gramian_n` take the augmented
state q = (x, y, theta, l_1 .. l_k) of estimated landmarks and measure any block of it by its
marginal information; they use its structure (static landmarks: A_s touches the heading's row
and column only; process noise on the pose only, of rank 2) so that a stage costs O(n) and the
landmark block O(k^2) per step, not O(n^3): on 200 steps, n = 9 costs about 5x and n = 13
about 8x the paper's kernel at n = 3 (``benchmarks/run.py``: ``cre_cost_grad_ratio_n9``,
``_n13``). At n = 3 they agree with the paper's kernels to rounding, which stay the ones the
runs call.
"""

from __future__ import annotations

from sensectl.core.kernels.composition import prioritized_velocity
from sensectl.core.kernels.gramian import og_cost_grad
from sensectl.core.kernels.law import law
from sensectl.core.kernels.quadrature import (
    coherency,
    energy,
    gauss_legendre,
    keep_out,
    regularity,
)
from sensectl.core.kernels.riccati import cre_cost_grad
from sensectl.core.kernels.specs import InformationSpec, LawSettings, SplineSpec

__all__ = (
    "InformationSpec",
    "LawSettings",
    "SplineSpec",
    "coherency",
    "cre_cost_grad",
    "energy",
    "gauss_legendre",
    "keep_out",
    "law",
    "og_cost_grad",
    "prioritized_velocity",
    "regularity",
)
