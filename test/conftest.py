"""Test session set-up: the source tree is imported (``src/`` first on ``sys.path``), and ``support``
(shared helpers) is importable from every test module."""

from __future__ import annotations

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
for p in (HERE.parent / "src", HERE):
    if str(p) not in sys.path:
        sys.path.insert(0, str(p))
