"""Checks shared by the subcommands, done before any work starts.

* one rule for outputs: an existing ``--out`` is refused unless ``--force`` is given
  (:func:`claim_output`);
* a truncated bag (a killed recording) is said to be so, with how much of it is readable
  and how to repair it (:func:`warn_if_truncated`);
* a bag recorded from another plant is named as such (:func:`check_plant_topics`).

Every problem is raised as an exception with a one-line message; :mod:`fdi_monitor.cli`
prints it and exits 2.
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path
from typing import Iterable

__all__ = ["OutputExistsError", "claim_output", "warn_if_truncated", "plant_of_topics",
           "check_plant_topics", "input_topics", "check_bag_for_evaluation"]


class OutputExistsError(FileExistsError):
    """An output given by the user exists and ``--force`` was not given."""


def claim_output(path: str | Path, force: bool, option: str = "--out",
                 ours: Iterable[str] | None = None) -> Path:
    """Make ``path`` usable as a new output, or refuse.

    Parameters
    ----------
    path : path
        The output directory the user named.
    force : bool
        Replace an existing output.
    option : str
        The option's name, for the message.
    ours : iterable of str, optional
        For an output *directory* the command fills: the names (globs) of the entries it
        writes; with ``force`` only those are removed (anything else in the directory is
        left alone).  None: ``path`` itself is the output and is removed as a whole with
        ``force`` (only if it is a bag: an ``.mcap`` file or a directory with one).

    Returns
    -------
    Path
        ``path`` (not existing, or an empty/emptied directory when ``ours`` is given).

    Raises
    ------
    OutputExistsError
        ``path`` exists (non-empty) and ``force`` is false, or ``force`` would have to delete
        something that is not a bag.
    """
    p = Path(path)
    if not p.exists() or (p.is_dir() and not any(p.iterdir())):
        return p
    if not force:
        raise OutputExistsError(f"{option} {p} exists already; choose another path or add "
                                f"--force to replace it")
    if ours is not None:
        for pattern in ours:
            for entry in p.glob(pattern):
                shutil.rmtree(entry) if entry.is_dir() else entry.unlink()
        return p
    is_bag = p.suffix == ".mcap" or (p.is_dir() and any(p.glob("*.mcap")))
    if not is_bag:
        raise OutputExistsError(f"{option} {p} exists and is not a bag: --force replaces only "
                                f"bags; remove it yourself")
    shutil.rmtree(p) if p.is_dir() else p.unlink()
    return p


def warn_if_truncated(bag: str | Path):
    """Open ``bag``; when it is truncated, say so on stderr (how much is readable, how to
    repair it).  Returns the :class:`~fdi_monitor.bag.BagReader`.

    Raises
    ------
    BagError
        ``bag`` is not a bag (not found, not MCAP).
    """
    from fdi_monitor.bag import BagReader

    reader = BagReader(bag)
    if reader.truncated:
        print(f"warning: {reader.truncation_message()}; using what is readable",
              file=sys.stderr, flush=True)
    return reader


def input_topics(plant: str) -> list[str]:
    """The observer input topics of a registered plant's preset."""
    from fdi_monitor.pipeline.config import preset_parameters

    o = preset_parameters(plant)
    return list(dict.fromkeys([o["measurement_topic"], o["input_topic"]]))


def plant_of_topics(topics: Iterable[str]) -> list[str]:
    """The registered plants whose observer inputs are all among ``topics``."""
    from fdi_monitor.plants import plant_names

    have = set(topics)
    return [name for name in plant_names() if set(input_topics(name)) <= have]


def check_plant_topics(topics: Iterable[str], plant: str | None, bag: str | Path,
                       needed: Iterable[str] | None = None) -> None:
    """Raise a one-line ``ValueError`` when the bag lacks ``needed`` topics of ``plant``
    (default: its observer inputs), naming the plant the topics belong to (``use --plant
    satellite``) if there is one.  ``plant`` None (generic parameters) is not checked."""
    if plant is None:
        return
    topics = sorted(set(topics))
    needed = list(needed) if needed is not None else input_topics(plant)
    missing = [t for t in needed if t not in topics]
    if not missing:
        return
    others = [p for p in plant_of_topics(topics) if p != plant]
    hint = (f"; this looks like a {others[0]} bag: use --plant {others[0]}" if others else
            f"; its topics: {', '.join(topics) or 'none'}")
    raise ValueError(f"bag {bag} has no {' or '.join(missing)} of plant {plant}{hint}")


def check_bag_for_evaluation(bag: str | Path, plant: str, outputs: str | Path | None = None) -> None:
    """Before ``evaluate``/``report``: warn about truncated bags and name the right plant
    when the bag lacks ``plant``'s truth topics."""
    from fdi_monitor.pipeline.simulation import preset_parameters

    reader = warn_if_truncated(bag)
    truth = preset_parameters(plant)["truth_fault_topic"]
    check_plant_topics(reader.topics, plant, bag, needed=[truth])
    if outputs is not None:
        warn_if_truncated(outputs)
