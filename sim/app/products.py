"""A command's products in a folder: never a silent overwrite, never a mix of two runs.

- :func:`earlier` lists what an earlier run or study left in the folder (by the product names
  the command writes);
- :func:`clear_or_refuse`: a study (sweep, campaign) into a folder holding an earlier study's
  products is refused (exit 2, naming them) unless ``--force``; with it, the earlier products
  are removed before the study starts, so the folder never holds a mix of the two;
- :func:`written_together` writes a set of products into a hidden subfolder and moves them
  into place only when every one of them is written: a product that fails (a plot, a full disk)
  leaves the folder as it was.
A single run's products (its log, table, recording) are replaced by its next run and the run
says so (the summary's ``replaced``): a run folder is named by its configuration, so the same
folder means the same run again.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path
from typing import Iterator

from fsw.errors import ConfigError


def earlier(folder: Path, patterns: tuple[str, ...]) -> list[Path]:
    """The files in ``folder`` matching ``patterns`` (glob patterns), sorted."""
    if not folder.is_dir():
        return []
    return sorted({p for pattern in patterns for p in folder.glob(pattern) if p.is_file()})


def clear_or_refuse(folder: Path, patterns: tuple[str, ...], force: bool, what: str) -> list[str]:
    """Refuse (ConfigError) when ``folder`` holds products matching ``patterns`` and not
    ``force``; with ``force`` remove them. Returns the names removed."""
    found = earlier(folder, patterns)
    if not found:
        return []
    names = [p.name for p in found]
    if not force:
        shown = ", ".join(names[:6]) + (f" and {len(names) - 6} more" if len(names) > 6 else "")
        raise ConfigError(f"'{folder}' holds an earlier {what} ({shown}); give --force to replace "
                          f"it, or another --out")
    for p in found:
        p.unlink()
    return names


@contextlib.contextmanager
def written_together(folder: Path) -> Iterator[Path]:
    """A hidden subfolder of ``folder`` to write products into; on leaving without an error each file
    in it is moved into ``folder`` (replacing one of the same name), else it is removed."""
    folder.mkdir(parents=True, exist_ok=True)
    staging = folder / f".products-{os.getpid()}"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    try:
        yield staging
        for item in sorted(staging.iterdir()):
            os.replace(item, folder / item.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
