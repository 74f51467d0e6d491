"""Import MuJoCo MJX without its notice about the optional Warp backend.

``mujoco.mjx`` tries to import NVIDIA Warp at import time and *prints* (to stdout) "Failed to
import warp: No module named 'warp'" and the same for ``mujoco_warp`` when it is not
installed. graspd_jax never uses the Warp backend, so exactly those two lines are dropped;
anything else printed during the import (e.g. Warp installed but broken) is passed through.
"""

from __future__ import annotations

import contextlib
import io
import re
import sys

_WARP_MISSING = re.compile(r"^Failed to import (warp|mujoco_warp): No module named '?warp")


def import_mjx() -> None:
    """Imports ``mujoco.mjx`` once, dropping only the "Warp not installed" notices."""
    if "mujoco.mjx" in sys.modules:
        return
    buf = io.StringIO()
    try:
        with contextlib.redirect_stdout(buf):
            import mujoco.mjx  # noqa: F401
    finally:
        kept = [line for line in buf.getvalue().splitlines() if not _WARP_MISSING.match(line)]
        if kept:
            print("\n".join(kept), flush=True)
