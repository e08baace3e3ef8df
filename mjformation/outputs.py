"""A run's output files: checked before the run, written under temporary names, replaced as a set.

:class:`OutputSet` reserves, for every output, a temporary file (or folder) next to its final
name before anything is simulated, which checks the path at once (a directory where a file is
wanted, a file where a directory is wanted, a folder that cannot be created or written all
fail with :class:`OutputError` naming the option). Writers fill the temporaries;
:meth:`OutputSet.commit` then renames each complete one onto its final name (``os.replace``,
atomic within a file system) and removes the old file of every output that has no complete
new one. So a final name never holds a partial file, and after a run every final name holds
this run's output or nothing: never a mix of an old run's files and a new run's.

Old outputs are replaced at the end, not removed at the start: a run that dies before its
commit (a crash, a second Ctrl-C, a killed process) leaves the previous run's set complete.
"""

from __future__ import annotations

import logging
import os
import shutil
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

logger = logging.getLogger(__name__)

TEMP_PREFIX = ".mjformation-"
"""Name prefix of the temporaries (hidden files next to the final names)."""


_FILE_MODE = 0o666
"""Mode of a new file before the umask, as ``open`` gives it."""


def _umask() -> int:
    """The process's umask (read by setting it and setting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


class OutputError(Exception):
    """An output path cannot be used; the message names the option, the path and the fix."""


@dataclass
class _Pending:
    """One output: where it goes, where it is being written, whether it is complete."""

    option: str
    final: Path
    temp: Path
    is_dir: bool
    complete: bool = False
    files: list[str] = field(default_factory=list)


class OutputSet:
    """The outputs of one run (see the module docstring)."""

    def __init__(self) -> None:
        self._pending: dict[Path, _Pending] = {}

    def file(self, path: Path, option: str) -> Path:
        """Check ``path`` as an output file and reserve its temporary; returns the temporary.

        Missing parent folders are created. Raises :class:`OutputError` when ``path`` is a
        directory, is already an output of this set, or its folder cannot be created or
        written.
        """
        if path.is_dir():
            raise OutputError(f"{option} {path}: is a directory; give a file name")
        for other in self._pending.values():
            if not other.is_dir and other.final.resolve() == path.resolve():
                raise OutputError(f"{option} {path}: also given to {other.option}; use another")
        folder = self._folder(path.parent, option, path)
        try:
            fd, name = tempfile.mkstemp(prefix=f"{TEMP_PREFIX}{path.name}.", dir=folder)
        except OSError as err:
            raise OutputError(
                f"{option} {path}: cannot write in {folder} ({err.strerror})"
            ) from err
        os.close(fd)
        temp = Path(name)
        self._pending[temp] = _Pending(option, path, temp, is_dir=False)
        return temp

    def directory(self, path: Path, option: str) -> Path:
        """Check ``path`` as an output folder, create it, and reserve a temporary folder in it
        for its files; returns the temporary folder."""
        if path.exists() and not path.is_dir():
            raise OutputError(f"{option} {path}: is a file, not a directory; give a folder")
        folder = self._folder(path, option, path)
        try:
            temp = Path(tempfile.mkdtemp(prefix=TEMP_PREFIX, dir=folder))
        except OSError as err:
            raise OutputError(f"{option} {path}: cannot write in it ({err.strerror})") from err
        self._pending[temp] = _Pending(option, path, temp, is_dir=True)
        return temp

    def complete(self, temp: Path) -> None:
        """Mark the output being written at ``temp`` as complete (its writer has finished)."""
        pending = self._pending[temp]
        pending.complete = True
        if pending.is_dir:
            pending.files = sorted(p.name for p in temp.iterdir())

    def commit(self) -> list[tuple[str, Path]]:
        """Move every complete output onto its final name, remove the old file of every
        incomplete one, delete the temporaries; returns the (option, path) written."""
        written: list[tuple[str, Path]] = []
        for pending in self._pending.values():
            if pending.complete and pending.is_dir:
                for name in pending.files:
                    os.replace(pending.temp / name, pending.final / name)
                    written.append((pending.option, pending.final / name))
            elif pending.complete:
                os.chmod(pending.temp, _FILE_MODE & ~_umask())  # mkstemp made it private
                os.replace(pending.temp, pending.final)
                written.append((pending.option, pending.final))
            elif not pending.is_dir and pending.final.is_file():
                logger.info("removing %s of an earlier run (no new one)", pending.final)
                pending.final.unlink()
        self.discard()
        return written

    def discard(self) -> None:
        """Delete every temporary still present (final names untouched); may be called twice."""
        for pending in self._pending.values():
            if pending.is_dir:
                shutil.rmtree(pending.temp, ignore_errors=True)
            else:
                pending.temp.unlink(missing_ok=True)
        self._pending.clear()

    @staticmethod
    def _folder(folder: Path, option: str, path: Path) -> Path:
        """``folder``, created when missing; OutputError when it cannot be."""
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except FileExistsError as err:
            raise OutputError(f"{option} {path}: {err.filename} is a file, not a folder") from err
        except OSError as err:
            raise OutputError(
                f"{option} {path}: cannot create the folder {folder} ({err.strerror}); "
                "give a path in a writable folder"
            ) from err
        return folder
