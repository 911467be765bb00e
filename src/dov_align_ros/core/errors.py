"""The project's errors: one root, :class:`DovAlignError`, and one typed subclass per kind of problem.

Each message is one clear sentence (the CLI shows it as ``dov-align: error: <message>``); the cause, when
there is one, is kept as ``__cause__`` (``raise ... from exc``). The CDR decoders' error,
:class:`~dov_align_ros.core.cdr.CdrError`, is one too (kept in :mod:`.cdr`; a ``ValueError`` as well).
The simulator keeps its own ``imu_sim_ros.config.ConfigError`` (it imports nothing of the alignment).
"""

from __future__ import annotations

__all__ = ["BagError", "CliError", "ConfigError", "DovAlignError", "StartupError", "UsageError"]


class DovAlignError(Exception):
    """Root of every error the alignment and its tools raise on purpose."""


class ConfigError(DovAlignError, ValueError):
    """An alignment parameter is unknown or out of range (a ``ValueError`` too, for numeric callers)."""


class UsageError(DovAlignError):
    """The command line or a parameters file asks for something impossible."""


class BagError(DovAlignError):
    """A bag cannot be read, written or used (missing, corrupt, wrong topics or types)."""


class CliError(DovAlignError):
    """A ``dov-align`` command cannot be carried out as asked (existing output, missing folder...)."""


class StartupError(DovAlignError):
    """A configuration a node refuses at start-up: one line on stderr, exit status 2."""
