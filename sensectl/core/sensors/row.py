"""What a sensor model module provides, and the row type its compiled ``row`` returns.

A model is one module of :mod:`sensectl.core.sensors` with

* ``NAME`` (the name scenario files use), ``ANGLE`` (its innovation is wrapped),
  ``NOISE_UNITS`` (of its entry of R, a continuous-time intensity), ``DEPENDS_ON_HEADING``
  (h depends on theta: H_theta may be non-zero, and the information is not confined to the
  position block) and ``SINGULAR_AT_MARKER`` (its measurement is singular at the marker: the
  pre-planning NLP and the law's keep-out barrier keep paths ``[markers] keep_out`` from such
  markers);
* ``row(x, y, theta, mx, my) -> Row``, compiled (``jit_inline``): whether the measurement is
  defined there, h, the row H = dh/dq (3,) and its Jacobian dH/dq (3, 3, row by row) at
  q = (x, y, theta) for the marker (mx, my);
* ``reference(q, markers) -> (h (m,), H (m, 3), dH (m, 3, 3))``: the same in numpy, the
  readable reference the tests compare the compiled row with.

Everything the EKF and the information kernels need follows from H and dH/dq: the filter's
update, and along a planned path the measurement information c H^T R^-1 H (eq. 7) with its
derivative with respect to the path sample (``sensors.information``). Registering a model is
one entry of ``sensors.MODELS`` and one branch of ``sensors.measurement_row`` (the compiled
dispatch; ``tests/unit/test_sensors.py`` checks that every registered code reaches its own
module's row, and each declared flag against the rows); the codes, the flags the kernels read,
the scenario schema's choices and the units in its help all derive from ``MODELS``; no kernel
changes.
"""

from __future__ import annotations

#: ``(ok, h, H_x, H_y, H_theta, dH_x/dx, dH_x/dy, dH_x/dtheta, dH_y/dx, dH_y/dy, dH_y/dtheta,
#: dH_theta/dx, dH_theta/dy, dH_theta/dtheta)``
Row = tuple[bool, float, float, float, float, float, float, float, float, float, float, float,
            float, float]
