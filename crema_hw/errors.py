"""User-facing errors and the command-line wrapper every CREMA-HW tool uses.

A :class:`CremaError` is a problem with the user's input (a missing file, a mesh that is
not a mesh, a scene that does not fit). Command-line entry points print it as one line on
stderr and exit with status 2, without a traceback and without leaving half-written files
(outputs are written through :func:`atomic_write`).
"""

import os
import sys
import tempfile
from contextlib import contextmanager

__all__ = ["CremaError", "run_cli", "atomic_write", "progress", "check_outputs"]


class CremaError(Exception):
    """An error in what the user asked for, reported as a single line."""


def run_cli(main, argv=None):
    """Run ``main(argv)`` and turn :class:`CremaError` into one stderr line and exit 2."""
    try:
        code = main(argv)
        sys.stdout.flush()
    except CremaError as exc:
        print(f"error: {exc}", file=sys.stderr)
        sys.exit(2)
    except KeyboardInterrupt:
        print("error: interrupted", file=sys.stderr)
        sys.exit(130)
    except BrokenPipeError:
        # the reader of stdout went away (``| head``): stop quietly, as a shell tool would
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        sys.exit(141)
    except OSError as exc:
        where = f" ({exc.filename})" if getattr(exc, "filename", None) else ""
        print(f"error: {exc.strerror or exc}{where}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code or 0)


def _new_file_mode(path):
    """The mode ``open(path, "w")`` would give: an existing file's own, else 0666 less
    the umask."""
    try:
        return os.stat(path).st_mode & 0o7777
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def check_outputs(*outputs):
    """Check every output before any work: ``outputs`` are ``(option, path, suffixes)``
    (``suffixes`` a tuple of accepted endings, or None). Refuses an empty path, a folder,
    a missing or unwritable directory, a wrong ending and one file named twice, with one
    line each; nothing is created."""
    seen = {}
    for option, path, suffixes in outputs:
        if path is None:
            continue
        path = os.fspath(path)
        if not path:
            raise CremaError(f"{option} is an empty path")
        if os.path.isdir(path):
            raise CremaError(f"{option} {path}: is a folder, not a file")
        if suffixes and not path.lower().endswith(tuple(suffixes)):
            raise CremaError(f"{option} {path}: must end in {' or '.join(suffixes)}")
        real = os.path.realpath(path)
        if real in seen:
            raise CremaError(f"{option} {path}: the same file as {seen[real]}")
        seen[real] = option
        directory = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(directory):
            raise CremaError(f"{option} {path}: folder {directory} does not exist")
        try:
            fd, probe = tempfile.mkstemp(dir=directory, prefix=".probe-")
            os.close(fd)
            os.unlink(probe)
        except OSError as exc:
            raise CremaError(f"{option} {path}: cannot write in {directory} "
                             f"({exc.strerror})") from None


@contextmanager
def atomic_write(path, mode="wb"):
    """Open a temporary file beside ``path`` and move it into place only on success."""
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise CremaError(f"output directory {directory!r} does not exist")
    if os.path.isdir(path):
        raise CremaError(f"{path}: is a folder, not a file")
    try:
        fd, tmp = tempfile.mkstemp(dir=directory, prefix=".tmp-",
                                   suffix=os.path.basename(path))
    except OSError as exc:
        raise CremaError(f"{path}: cannot write in {directory} ({exc.strerror})") from None
    try:
        os.chmod(tmp, _new_file_mode(path))
        with os.fdopen(fd, mode) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def progress(message, *, file=None):
    """Print a progress line on stderr (kept off stdout so summaries stay parseable)."""
    print(message, file=file or sys.stderr, flush=True)
