"""``pb``: the pybullet module, imported with its C-level "pybullet build time" banner kept off
stderr (file descriptor 2 points at /dev/null during the import; Python's own stderr and any
import error are untouched)."""

from __future__ import annotations

import os
import sys


def _quiet_import():
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):  # no usable fd 2: import as is
        import pybullet

        return pybullet
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            import pybullet
    finally:
        os.dup2(saved, 2)
        os.close(saved)
    return pybullet


pb = _quiet_import()

__all__ = ["pb"]
