"""Where a result comes from: the commit of the software and a hash of the parameters that shaped it, so
that a survey table says which runs are comparable and a resumed survey knows what it has done.

* :func:`software_commit`: ``git describe``-like ``<12 hex>`` (``+dirty`` with local changes) of the
  source tree the package runs from; for an installed package the commit ``setup.py`` recorded at build
  time (:mod:`.build_info`); else ``unknown``.
* :func:`params_hash`: 12 hex digits of SHA-256 over the alignment parameters (``config/alignment.yaml``'s
  names, canonical JSON) without the site, which is data of the station, not a parameter: the node and
  ``dov-align replay``/``survey`` with the same parameters file give the same hash.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import subprocess
from pathlib import Path

from . import build_info
from .config import AlignmentConfig

__all__ = ["SITE_PARAMS", "params_hash", "software_commit"]

SITE_PARAMS = ("latitude_deg", "longitude_deg", "height_m")


def _canonical(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return repr(value)  # nan, inf: JSON has neither
    return value


def params_hash(cfg: AlignmentConfig, turntable_joint: str = "turntable") -> str:
    """12 hex digits identifying the alignment parameters (the site excluded)."""
    params = {k: _canonical(v) for k, v in cfg.to_params().items() if k not in SITE_PARAMS}
    params["turntable_joint"] = turntable_joint
    text = json.dumps(params, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:12]


@functools.lru_cache(maxsize=1)
def software_commit() -> str:
    """The commit of the running software (cached for the process)."""
    here = Path(__file__).resolve().parent
    try:
        head = subprocess.run(["git", "-C", str(here), "rev-parse", "--short=12", "HEAD"],
                              capture_output=True, text=True, timeout=10)
        if head.returncode == 0 and head.stdout.strip():
            dirty = subprocess.run(["git", "-C", str(here), "status", "--porcelain", "--untracked-files=no"],
                                   capture_output=True, text=True, timeout=10)
            return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        pass
    return build_info.COMMIT or "unknown"
