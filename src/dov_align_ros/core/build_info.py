"""Facts recorded when the package is built (``setup.py`` rewrites this file in the build tree with the
git commit of the source it was built from); in the source tree the commit is read from git at run time
(:func:`dov_align_ros.core.provenance.software_commit`)."""

__all__ = ["COMMIT"]

COMMIT: str | None = None
