"""Bad input: one clear line naming the file, the field and what to do (exit status 2)."""

from __future__ import annotations


class InputError(Exception):
    """A user's input is unusable; the CLI prints ``str(err)`` and exits with status 2."""

    def __init__(self, source: str, field: str | None, message: str) -> None:
        self.source = source
        self.field = field
        self.message = message
        where = f"{source}: field '{field}'" if field else source
        super().__init__(f"{where}: {message}")

    def __reduce__(self) -> tuple[type[InputError], tuple[str, str | None, str]]:
        """Pickled with its three fields: raised in a worker process, it reaches the CLI."""
        return (InputError, (self.source, self.field, self.message))
