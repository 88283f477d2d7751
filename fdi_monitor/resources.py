"""Locate the package's shipped data (``config/`` presets, ``launch/`` files).

The same files are reachable in every way the package is used:

1. ``FDI_MONITOR_SHARE`` environment variable (a directory holding ``config/``);
2. a ROS 2 install (``ament_index_python`` share directory of ``fdi_monitor``);
3. a pip install (``<sys.prefix>/share/fdi_monitor``, where ``data_files`` go);
4. a source checkout or editable install (the repository root next to this package).

A file the user names (:func:`user_file`) is a path relative to the current directory;
only a bare file name (no directory part) that is not there falls back to ``config/``.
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


def is_bare_name(name: str) -> bool:
    """True for a file name without any directory part (``dfim_monitor.yaml``, not
    ``./dfim_monitor.yaml`` nor ``~/x.yaml``): only such names may mean a shipped file."""
    text = str(name)
    seps = [os.sep] + ([os.altsep] if os.altsep else [])
    return bool(text) and not any(s in text for s in seps) and not text.startswith("~") \
        and text not in (".", "..")


def user_file(name: str | os.PathLike, what: str = "file") -> Path:
    """Resolve a file the user named: relative to the current directory first; a bare name
    that is not there is looked up in the shipped ``config/`` directory.

    Parameters
    ----------
    name : str or path
        As the user typed it (``./x.yaml``, ``/abs/x.yaml``, ``dfim_monitor.yaml``).
    what : str
        What the file is, for the message (``"parameter `monitor_file`"``, ``"--config"``).

    Returns
    -------
    Path
        The absolute path of an existing file.

    Raises
    ------
    FileNotFoundError
        Not found; the one-line message names every place tried.
    """
    text = str(name)
    local = Path(text).expanduser()
    if local.is_file():
        return local.resolve()
    tried = [str(local.absolute())]
    if is_bare_name(text):
        try:
            shipped = share_dir() / "config" / text
        except FileNotFoundError:
            shipped = None
        if shipped is not None and shipped.is_file():
            return shipped
        if shipped is not None:
            tried.append(f"the shipped {shipped}")
    elif local.is_dir():
        raise FileNotFoundError(f"{what} {text!r} is a directory, not a file")
    hint = "" if is_bare_name(text) else " (a path with a directory part is not looked up in the shipped config/)"
    raise FileNotFoundError(f"{what} {text!r} not found: tried {' and '.join(tried)}{hint}")
