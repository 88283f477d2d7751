"""Locate the package's shipped data (``config/`` presets, ``launch/`` files).

The same files are reachable in every way the package is used:

1. ``FDI_MONITOR_SHARE`` environment variable (a directory holding ``config/``);
2. a ROS 2 install (``ament_index_python`` share directory of ``fdi_monitor``);
3. a pip install (``<sys.prefix>/share/fdi_monitor``, where ``data_files`` go);
4. a source checkout or editable install (the repository root next to this package).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "fdi_monitor"


def _candidates() -> list[Path]:
    roots: list[Path] = []
    env = os.environ.get("FDI_MONITOR_SHARE")
    if env:
        roots.append(Path(env))
    try:  # ROS 2 install space; optional by design
        from ament_index_python.packages import get_package_share_directory

        roots.append(Path(get_package_share_directory(PACKAGE)))
    except Exception:  # noqa: BLE001 - absent or package not in the index
        pass
    roots.append(Path(sys.prefix) / "share" / PACKAGE)
    roots.append(Path(__file__).resolve().parent.parent)
    return roots


def share_dir() -> Path:
    """Return the first directory that holds ``config/``."""
    tried = _candidates()
    for root in tried:
        if (root / "config").is_dir():
            return root
    raise FileNotFoundError(
        "fdi_monitor share directory not found (looked for config/ in: "
        + ", ".join(str(p) for p in tried) + "); set FDI_MONITOR_SHARE")


def config_path(name: str) -> Path:
    """Path of a shipped file in ``config/``, e.g. ``config_path('dfim_multimodel.yaml')``."""
    path = share_dir() / "config" / name
    if not path.is_file():
        raise FileNotFoundError(f"shipped config file {name!r} not found at {path}")
    return path
