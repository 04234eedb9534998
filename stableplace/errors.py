"""User-facing errors.

Every problem with a user's input (a file, a name, a mesh) is raised as a
:class:`StableplaceError` whose message fits on one line; the CLI prints it as
``error: <message>`` and exits with status 2. Bugs stay ordinary exceptions.
"""


class StableplaceError(Exception):
    """A problem with the input that the user can fix; the message is one line."""


class MeshError(StableplaceError):
    """A mesh that cannot be used: unreadable, empty, degenerate or in the wrong unit."""


class UnknownNameError(StableplaceError):
    """A category, object or method name that does not exist."""


class DatasetError(StableplaceError):
    """A dataset file or folder that is missing, corrupt or of another format version."""


def one_line(message: object) -> str:
    """``message`` (an exception's text, often several lines) as one line; an exception
    with no text gives its type's name."""
    text = " ".join(str(message).split())
    return text or (type(message).__name__ if isinstance(message, BaseException) else "")
