"""The one error path of the ``nrmm`` command: every expected failure becomes one line.

The line reads ``nrmm: <file or option>: <what is wrong>; <what was expected>`` on standard
error. Exit status (also in ``nrmm --help``):

* ``0`` success;
* ``1`` the command ran and its verdict is negative (``data check``: a file is not usable);
* ``2`` bad input: a file, a value or an option is wrong, or the operating system refused a
  read or a write (missing, read-only or full target);
* ``70`` an internal error (a bug): still one line, the traceback with ``--debug``;
* ``130`` interrupted (Ctrl-C).

``--debug`` (anywhere on the command line, or ``NRMM_DEBUG=1``) lets the exception propagate
with its traceback instead.
"""

from __future__ import annotations

import errno
import re

__all__ = [
    "EXIT_BAD_INPUT",
    "EXIT_INTERNAL",
    "EXIT_INTERRUPTED",
    "CliError",
    "clean_numbers",
    "describe",
    "with_subject",
]

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 70  # EX_SOFTWARE of sysexits.h
EXIT_INTERRUPTED = 130  # 128 + SIGINT, what shells report for Ctrl-C

# np.float64(0.1), np.int64(3), np.True_ in messages built from numpy scalars with {!r}
_NUMPY_REPR = re.compile(r"np\.(?:float|int|uint|complex|bool)_?\d*\(([^()]*)\)")
_NUMPY_BOOL = re.compile(r"np\.(True|False)_")
# KeyError('dt_s') and the like, embedded in messages of lower layers
_KEY_ERROR = re.compile(r"KeyError\((['\"][^'\"]*['\"])\)")
_OTHER_ERROR = re.compile(r"\b[A-Z]\w*Error\((['\"][^'\"]*['\"])\)")


class CliError(ValueError):
    """A failure the user can fix, with its subject (file, option, key) and the expectation."""

    def __init__(self, subject: str, problem: str, expected: str = "") -> None:
        self.subject, self.problem, self.expected = subject, problem, expected
        text = f"{subject}: {problem}"
        super().__init__(f"{text}; {expected}" if expected else text)


def clean_numbers(text: str) -> str:
    """``np.float64(0.1)`` -> ``0.1``, ``KeyError('x')`` -> ``missing field 'x'`` (and the
    like) in a message: numbers as numbers, no exception reprs."""
    text = _NUMPY_BOOL.sub(r"\1", _NUMPY_REPR.sub(r"\1", text))
    text = _KEY_ERROR.sub(r"missing field \1", text)
    return _OTHER_ERROR.sub(r"\1", text)


def with_subject(message: str, subject: str) -> str:
    """``message`` prefixed with ``subject`` unless it already names it."""
    return message if subject in message else f"{subject}: {message}"


def describe(exc: BaseException) -> str:
    """One line (without the ``nrmm:`` prefix) for an expected failure."""
    if isinstance(exc, OSError):
        return _describe_os_error(exc)
    if isinstance(exc, KeyError):
        text = f"missing field {exc.args[0]!r}" if exc.args else "missing field"
    elif isinstance(exc, UnicodeDecodeError):
        text = (
            f"not {exc.encoding} text (byte 0x{exc.object[exc.start]:02x} at position "
            f"{exc.start}); expected a text file"
        )
    else:
        text = str(exc) or type(exc).__name__
    return " ".join(clean_numbers(text).split())


_OS_EXPECTED = {
    errno.ENOENT: "expected an existing path",
    errno.EACCES: "expected a path you may read or write",
    errno.EPERM: "expected a path you may read or write",
    errno.EROFS: "expected a writable file system",
    errno.ENOSPC: "expected free space on the device",
    errno.EEXIST: "expected a path that does not exist yet or a folder",
    errno.ENOTDIR: "expected a folder at that place in the path, found a file",
    errno.EISDIR: "expected a file where a folder was found",
    errno.ENAMETOOLONG: "expected a shorter path",
}


def _describe_os_error(exc: OSError) -> str:
    subject = exc.filename if exc.filename is not None else "the operating system"
    problem = exc.strerror or str(exc) or type(exc).__name__
    expected = _OS_EXPECTED.get(exc.errno or -1, "expected a readable input and a writable output")
    return f"{subject}: {problem.lower()}; {expected}"
