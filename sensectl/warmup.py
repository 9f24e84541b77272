"""Importing this module warms the compiled code of a run (:func:`sensectl.simulate.warm_up`).

The sweep's fork server imports it once (``sensectl.forkserver.PRELOAD``): every worker it forks
then starts with the compiled functions in memory, instead of each loading numba's cache on its
first run. A failure here is ignored (the fork server must start regardless); the same failure
then surfaces, with its reason, in the first run that hits it.
"""

from __future__ import annotations

import contextlib

from sensectl.simulate import warm_up

with contextlib.suppress(Exception):
    warm_up()
