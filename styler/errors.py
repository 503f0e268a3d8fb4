"""The one error type for bad input: it names the file, the field and the problem."""

from __future__ import annotations


class InputError(ValueError):
    """Bad input from a user: printed as one line by the CLI, exit status 2.

    `source` is the file (or argument) the value came from, `field` the item inside it.
    """

    def __init__(self, problem: str, *, source: str | None = None, field: str | None = None):
        self.problem = problem
        self.source = source
        self.field = field
        super().__init__(self.message)

    @property
    def message(self) -> str:
        where = ": ".join(p for p in (self.source, self.field) if p)
        return f"{where}: {self.problem}" if where else self.problem

    def at(self, source: str | None = None, field: str | None = None) -> InputError:
        """The same problem with the file and field filled in where they were not known."""
        return InputError(self.problem, source=self.source or source, field=self.field or field)
