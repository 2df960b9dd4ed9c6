"""The one exception type that means "the user gave bad input".

Front ends print ``str(error)`` as a single line and exit with code 2; any
other exception is a bug and keeps its traceback.
"""


class UserError(Exception):
    """Bad input from the user: a one-line message naming the file and the fix."""

    exit_code = 2

    def __init__(self, message: str):
        super().__init__(" ".join(str(message).split()))
