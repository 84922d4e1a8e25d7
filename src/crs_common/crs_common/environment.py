"""The process environment ROS 2 from PyPI wheels needs: the Python environment's prefix on AMENT_PREFIX_PATH.

The wheels install every package's ``share/`` (message definitions, type hashes, the ament resource index)
under ``sys.prefix``; ``ament_index_python`` only searches ``AMENT_PREFIX_PATH``. On a full ROS 2 install the
sourced setup script sets it; here every entry point adds the environment's own prefix (never removing what
the user set), so a node, the bag tools and the command line work from a plain activated virtual environment.
"""

from __future__ import annotations

import os
import sys
from collections.abc import MutableMapping


def with_environment_prefix(env: MutableMapping[str, str]) -> MutableMapping[str, str]:
    """``env`` with ``sys.prefix`` first on ``AMENT_PREFIX_PATH`` if it is not on it yet (changed in place)."""
    prefixes = [p for p in env.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        env["AMENT_PREFIX_PATH"] = os.pathsep.join([sys.prefix, *prefixes])
    return env


def ensure_environment_prefix() -> None:
    """Put ``sys.prefix`` on this process's ``AMENT_PREFIX_PATH`` (see the module docstring)."""
    with_environment_prefix(os.environ)
