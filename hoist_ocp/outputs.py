"""Output files and directories: one rule for every command and function that writes.

* An output file or directory is created in a directory that must already exist and be writable;
  missing parent directories are never created.
* An existing output is replaced only when asked (``force``); a file is replaced atomically
  (written to a temporary name beside it, then renamed), so no half-written file is left.
* An output *directory* (the C export, the reproduction's figures) is replaced file by file: with
  ``force`` only the files the package writes there are replaced, and a directory that holds
  anything else is refused — nothing the package did not write is ever deleted or overwritten.
* Everything is checked before the work starts (:func:`check_file`, :func:`check_directory`), and
  several outputs of one command are committed together (:func:`commit`): a command that fails
  leaves no output behind.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from pathlib import Path


class OutputError(ValueError):
    """An output path cannot be used: wrong suffix, missing or read-only directory, an existing
    output without ``force`` (then ``needs_force`` is True), or a directory holding files the
    package did not write."""

    def __init__(self, message, needs_force=False):
        super().__init__(message)
        self.needs_force = needs_force


def _check_parent(path: Path, what: str):
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise OutputError(f"{what} {str(path)!r}: directory {str(parent)!r} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {str(path)!r}: directory {str(parent)!r} is not writable")
    # os.access trusts the permission bits; a file system such as /sys or /proc refuses all the
    # same, so a file is created there and removed: the output is known to be writable up front
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=parent)
    except OSError as exc:
        raise OutputError(f"{what} {str(path)!r}: no file can be created in directory {str(parent)!r} "
                          f"({exc.strerror or type(exc).__name__})") from None
    os.close(fd)
    os.unlink(probe)


def check_file(path, suffixes=None, force: bool = False, what: str = "output") -> Path:
    """Validate an output file before any work: its suffix (one of ``suffixes``), an existing
    writable directory, not a directory itself, and not existing unless ``force``."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {str(path)!r} is a directory; give a file name")
    if suffixes and path.suffix not in suffixes:
        raise OutputError(f"{what} {str(path)!r}: the suffix must be {' or '.join(suffixes)}")
    _check_parent(path, what)
    # lexists: a symbolic link is an existing output even when what it points to is not
    if os.path.lexists(path) and not force:
        raise OutputError(f"{what} {str(path)!r} exists; it is replaced only when forced", needs_force=True)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{what} {str(path)!r} exists and is read-only")
    return path


def same_file(a, b) -> bool:
    """Whether the paths ``a`` and ``b`` name one file (through links, ``..`` and hard links)."""
    a, b = Path(a), Path(b)
    try:
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    except OSError:
        pass
    return a.resolve() == b.resolve()


def check_outputs(outputs: dict, inputs: dict):
    """Refuse, whatever ``force`` says, an output that is another output or one of the inputs.

    ``outputs`` and ``inputs`` map a name (an option, ``"--out"``) to a path or None (not given);
    an input is never overwritten, since the result would replace what it was computed from."""
    given = [(name, Path(path)) for name, path in outputs.items() if path is not None]
    for name, path in given:
        for in_name, in_path in inputs.items():
            if in_path is not None and same_file(path, in_path):
                raise OutputError(f"{name} {str(path)!r} is the input {in_name}: an input is never overwritten; "
                                  "choose another output name")
    for i, (name, path) in enumerate(given):
        for other, other_path in given[i + 1:]:
            if same_file(path, other_path):
                raise OutputError(f"{name} and {other} are the same file {str(path)!r}: the outputs must differ")


def check_directory(path, own_files, force: bool = False, what: str = "output directory") -> Path:
    """Validate an output directory before any work.

    A missing directory is created later (its parent must exist); an empty one is used as it is;
    a non-empty one only with ``force`` and only if every entry in it is a regular file named in
    ``own_files`` (what the package writes there, build products included).
    """
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{what} {str(path)!r} exists and is not a directory")
    if not path.exists():
        _check_parent(path.resolve(), what)
        return path
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"{what} {str(path)!r} is not writable")
    entries = sorted(os.listdir(path))
    if not entries:
        return path
    if not force:
        raise OutputError(f"{what} {str(path)!r} is not empty; the files the package writes there are replaced "
                          "only when forced", needs_force=True)
    foreign = [e for e in entries if e not in own_files or not (path / e).is_file() or (path / e).is_symlink()]
    if foreign:
        shown = ", ".join(foreign[:5]) + (", ..." if len(foreign) > 5 else "")
        raise OutputError(f"{what} {str(path)!r} holds {len(foreign)} entr{'y' if len(foreign) == 1 else 'ies'} "
                          f"the package did not write ({shown}); choose an empty or new directory")
    return path


def file_mode(path: Path) -> int:
    """The permission bits an output file gets: an existing file's own (replacing it keeps them),
    otherwise those a new file gets under the process's umask (0666 less the umask)."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask


def _temporary_beside(path: Path, mode: str):
    directory = path.parent if str(path.parent) else Path(".")
    if not directory.is_dir():
        raise OutputError(f"output directory {str(directory)!r} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    os.fchmod(fd, file_mode(path))  # mkstemp makes 0600 files: give the output its usual mode
    return os.fdopen(fd, mode, **({"newline": ""} if "b" not in mode else {})), tmp


def _stage(path: Path, writer, mode: str) -> str:
    fh, tmp = _temporary_beside(path, mode)
    try:
        with fh:
            writer(fh)
    except BaseException:
        os.unlink(tmp)
        raise
    return tmp


def atomic_write(path, writer, mode="wb"):
    """Call ``writer(fileobj)`` on a temporary file beside ``path``, then rename it to ``path``."""
    commit([(path, writer, mode)])


def commit(outputs):
    """Write several outputs together: ``outputs`` is a list of ``(path, writer, mode)``; each
    writer is called on a temporary file beside its path, and only when all have succeeded are
    they renamed into place. On any failure no output is written (the temporaries are removed)."""
    staged = []
    try:
        for path, writer, mode in outputs:
            staged.append((_stage(Path(path), writer, mode), Path(path)))
    except BaseException:
        for tmp, _ in staged:
            os.unlink(tmp)
        raise
    for tmp, path in staged:
        os.replace(tmp, path)


@contextlib.contextmanager
def staged_directory(outdir, prefix: str):
    """Write an output directory validated by :func:`check_directory`: yields a temporary directory
    inside ``outdir`` (created if missing) to write the files into; when the block succeeds they
    replace the files of the same name in ``outdir``. On any failure the temporary directory is
    removed, and ``outdir`` too if this call created it: nothing is left behind."""
    outdir = Path(outdir)
    created = not outdir.exists()
    outdir.mkdir(exist_ok=True)
    stage = Path(tempfile.mkdtemp(prefix=prefix, dir=outdir))
    try:
        yield stage
        for f in sorted(stage.iterdir()):
            os.replace(f, outdir / f.name)
        stage.rmdir()
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        if created:
            shutil.rmtree(outdir, ignore_errors=True)
        raise
