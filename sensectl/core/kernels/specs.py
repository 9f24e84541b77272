"""The fixed data of a planning problem as the compiled kernels read it: three NamedTuples.

numba compiles a NamedTuple argument as a record whose fields are read by name inside the
kernels (``spline.knots``, ``settings.gain_energy``), so a kernel's signature stays short however
many constants the method has.

Passing convention: the kernels called from Python take each spec as the *plain tuple* of its
fields (``tuple(spec)``) and re-name it on entry (``SplineSpec(*spline)``; a NamedTuple instance
is accepted too). numba's dispatcher types a plain tuple in C (~0.05 us) but a NamedTuple through
Python (~0.6 us each, measured): with two specs per kernel and two kernels per planner update
that would add ~5 % to an update. :class:`sensectl.planners.PlanningProblem` packs them once.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from sensectl.core.types import FloatArray

IntArray = NDArray[np.int64]


class SplineSpec(NamedTuple):
    """The path's fixed structure: clamped knots (N + degree + 1,) on s in [0, 1], the degree."""

    knots: FloatArray
    degree: int


class InformationSpec(NamedTuple):
    """What the information kernels (eqs. 3-4, 7, 9) need besides the control points.

    markers (m, 2) [m]; models (m,), each marker's sensor model (codes of
    ``sensectl.core.sensors.NAMES``); R_inv (m, m), the inverse measurement-noise intensity;
    W (2, 2) = T V T^T, the actuation-noise intensity on (v, omega); speed v [m/s]; n_steps, the
    fixed RK4 steps over [s_t, 1]; mu, the criterion's exponent (eq. 9; 0 is det^(1/3));
    growth (m, 2), each row's noise growth (d0 [m], k): R_a(q) = R_a (1 + d_a^2 / d0^2)^k
    with d_a the distance to its marker (k = 0: constant, the paper's).
    """

    markers: FloatArray
    models: IntArray
    R_inv: FloatArray
    W: FloatArray
    speed: float
    n_steps: int
    mu: float
    growth: FloatArray


class LawSettings(NamedTuple):
    """The task law's constants (Sec. IV): every field of one update but the state it acts on.

    T_inv (2, 2) and M (2, 2) of the energy integrand (eq. 6); the regularity band delta_min <
    delta_max [m] (eqs. 15-16); gl_x, gl_w, the Gauss-Legendre rule of one knot span; the gains
    K1, K2, K3 [1/s] and K4 [m^2/s]; the update period [s]; step_cap [m], the largest move of
    the information task per update with the whole budget left (it shrinks in proportion to the
    budget left); regularity_speed_cap [m/s], the saturation of the regularity task's rate
    (see :func:`sensectl.core.kernels.law`); energy_budget, E_bar; keep_out [m], the radius r
    of the keep-out barrier added to the regularity potential, and avoid (k, 2) [m], the markers
    it keeps the remaining path away from (those whose measurement is singular at the marker,
    ``sensors.singular_markers``; k = 0, no barrier, with squared ranges or keep_out = 0).
    """

    T_inv: FloatArray
    M: FloatArray
    delta_min: float
    delta_max: float
    gl_x: FloatArray
    gl_w: FloatArray
    gain_coherency: float
    gain_regularity: float
    gain_energy: float
    period: float
    gain_information: float
    step_cap: float
    regularity_speed_cap: float
    energy_budget: float
    keep_out: float
    avoid: FloatArray


#: A spec as the kernels called from Python take it: the NamedTuple or its plain tuple.
SplineArg = SplineSpec | tuple[Any, ...]
InformationArg = InformationSpec | tuple[Any, ...]
LawSettingsArg = LawSettings | tuple[Any, ...]
