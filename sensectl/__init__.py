"""sensectl: optimal active sensing with process and measurement noise (ICRA 2018)."""

__version__ = "0.1.0"
