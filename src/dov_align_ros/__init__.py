"""Alignment of a single-axis rotating SINS and deflection-of-the-vertical estimation (Hao et al. 2022)."""

__version__ = "0.1.0"
