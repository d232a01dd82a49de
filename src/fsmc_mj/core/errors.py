"""The one exception type for user mistakes.

A bad scenario, override or path raises `UserError`, which carries where the
mistake is (file, key path, line). The CLI prints it as one line and exits 2;
any other exception is a bug and may show a traceback.
"""

from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input, located as precisely as known.

    ``str(err)`` is the one-line form ``file:line: key: message``, with the
    parts that are unknown left out, or ``argument: message`` for a mistake in a
    command-line argument (``--set controller.alpha=7``), which names its key itself.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        key: str | None = None,
        line: int | None = None,
        argument: str | None = None,
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.key = key
        self.line = line
        self.argument = argument

    def __str__(self) -> str:
        if self.argument is not None:
            return " ".join(f"{self.argument}: {self.message}".split())
        where = ""
        if self.file is not None:
            where = f"{self.file}:{self.line}: " if self.line is not None else f"{self.file}: "
        key = f"{self.key}: " if self.key else ""
        # One line, whatever the message holds.
        return " ".join(f"{where}{key}{self.message}".split())
