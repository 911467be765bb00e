"""Errors of the bag tools: one clear sentence each, shown as ``dov-align: error: <message>``."""

from __future__ import annotations


class BagError(Exception):
    """A bag cannot be read, written or used (missing, corrupt, wrong topics or types)."""


class UsageError(BagError):
    """The command line or a parameters file asks for something impossible."""
