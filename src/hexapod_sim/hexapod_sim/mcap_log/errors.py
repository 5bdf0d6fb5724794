"""The errors and warnings of the MCAP logs."""


class LogError(ValueError):
    """A log cannot be written or read; the text names the file and the problem."""


class LogTruncatedWarning(UserWarning):
    """A log has no summary section (its writer was killed): messages come from a sequential
    read of its complete chunks."""
