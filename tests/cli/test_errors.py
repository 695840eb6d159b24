"""The one error path: messages cleaned of reprs, operating-system errors named."""

from __future__ import annotations

import errno

from nrmm.cli.errors import CliError, clean_numbers, describe


def test_numbers_and_exception_reprs_are_cleaned():
    assert clean_numbers("got np.float64(0.1) and np.int64(3), np.True_") == "got 0.1 and 3, True"
    assert clean_numbers("malformed (KeyError('current_delay'))") == (
        "malformed (missing field 'current_delay')"
    )
    assert clean_numbers("bad (ValueError('x'))") == "bad ('x')"


def test_os_errors_name_the_path_and_the_expectation():
    text = describe(OSError(errno.EROFS, "Read-only file system", "/mnt/out.csv"))
    assert text == "/mnt/out.csv: read-only file system; expected a writable file system"
    assert describe(PermissionError(errno.EACCES, "Permission denied", "x")).startswith(
        "x: permission denied; expected"
    )


def test_cli_error_has_subject_problem_expectation():
    error = CliError("--out a.csv", "is the input a.csv", "expected another path")
    assert str(error) == "--out a.csv: is the input a.csv; expected another path"
    assert describe(KeyError("dt_s")) == "missing field 'dt_s'"
