"""Exceptions shared by the library and the command line."""


class InputError(ValueError):
    """Unusable user input (a file, a recording, an argument).

    The message names the input and what was expected; the command line prints it on one line
    and exits with status 2.
    """


class RecordingError(InputError):
    """A recording (rosbag2 directory) that does not follow docs/recordings.md."""
