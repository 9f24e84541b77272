"""Pure numerical core: numpy/scipy/numba only, no I/O, no global state."""
