"""An output folder checked for writing before a command does its work.

``falcon-eval out=/etc/passwd/x`` must fail at once with one line, not after
the whole evaluation with a traceback; and a disk that fills up while the
results are written must give one line too.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from falcon.atomic import probe_write
from falcon.errors import FalconInputError


def check_writable(folder: Path, field: str = "out") -> list[Path]:
    """Create ``folder`` (with its parents) and write and remove a probe file in it.

    Returns the folders this call created, deepest first. Raises
    :class:`FalconInputError` naming the folder and the OS reason when it cannot be written.
    """
    folder = Path(folder)
    created = [p for p in (folder, *folder.parents) if not p.exists()]
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FalconInputError(f"cannot create the folder ({os_reason(err)})", path=folder, field=field) from None
    try:
        probe_write(folder)
    except OSError as err:
        remove_empty(created)
        raise FalconInputError(f"cannot write in the folder ({os_reason(err)})", path=folder, field=field) from None
    return created


@contextmanager
def writable_folder(folder: Path, field: str = "out") -> Iterator[Path]:
    """Check ``folder`` for writing (see :func:`check_writable`), then run the block.

    When the block fails, the folders made here are removed again if still
    empty: a run that never wrote leaves nothing behind.
    """
    folder = Path(folder)
    created = check_writable(folder, field)
    try:
        yield folder
    except BaseException:
        remove_empty(created)
        raise


def write_failed(err: OSError, folder: Path, field: str = "out") -> FalconInputError:
    """The one-line error of a write into ``folder`` that failed (a full disk, a folder gone read-only)."""
    return FalconInputError(f"writing the results failed ({os_reason(err)})", path=folder, field=field)


def os_reason(err: OSError) -> str:
    """The OS's words for ``err`` (``No space left on device``), with the file when it names one."""
    reason = err.strerror or str(err) or type(err).__name__
    return f"{reason}: {err.filename}" if err.filename else reason


def remove_empty(folders: list[Path]) -> None:
    """Remove ``folders`` (deepest first) while they are empty."""
    for p in folders:
        try:
            p.rmdir()
        except OSError:
            return

