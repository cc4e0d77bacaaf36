"""The run folder's writes: checked before any work; a write that fails (full disk, permissions) stops the run cleanly.

:func:`check_writable` writes and removes a probe file in the run folder (and
its ``checkpoints/``) before anything is built. During training every write of
a checkpoint, a metrics row or the summary runs inside :func:`writing`, which
turns an ``OSError`` of a full disk, a missing permission or a read-only file
system into :class:`RunWriteError`: ``falcon-train`` prints it on one line and
exits 2. Checkpoints and the summary are written atomically, so a failed write
leaves the previous files as they were and ``resume=true`` continues from the
newest full checkpoint once there is room.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from falcon.atomic import probe_write
from falcon.errors import FalconInputError

#: errno values of writes that fail for the file system's sake (not the program's)
WRITE_ERRNOS = frozenset({errno.ENOSPC, errno.EDQUOT, errno.EACCES, errno.EPERM, errno.EROFS, errno.EFBIG})


class RunWriteError(Exception):
    """A file of the run could not be written (``errno`` as the OSError's)."""

    def __init__(self, message: str, errno_: int | None = None):
        super().__init__(message)
        self.errno = errno_


def check_writable(run_dir: str | os.PathLike) -> None:
    """Raises one :class:`FalconInputError` line unless files can be created in ``run_dir`` and its ``checkpoints/``."""
    run_dir = Path(run_dir)
    for folder in (run_dir, run_dir / "checkpoints"):
        if folder != run_dir and not folder.exists():
            continue  # created on the first checkpoint, in a folder just shown writable
        try:
            folder.mkdir(parents=True, exist_ok=True)
            probe_write(folder)
        except OSError as err:
            raise FalconInputError(f"the run folder cannot be written ({err.strerror or err}); free space, fix its "
                                   "permissions or choose another hydra.run.dir", path=folder) from None


@contextmanager
def writing(what: str, path: str | os.PathLike, hint: Callable[[], str] = str) -> Iterator[None]:
    """Within: an OSError of :data:`WRITE_ERRNOS` becomes :class:`RunWriteError` naming ``what``, ``path`` and ``hint()``."""
    try:
        yield
    except OSError as err:
        if err.errno not in WRITE_ERRNOS:
            raise
        raise RunWriteError(f"cannot write the {what} {path} ({err.strerror or err}){hint()}", err.errno) from None
