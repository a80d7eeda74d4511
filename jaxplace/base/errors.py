"""Input errors that name the file, the scenario and the field."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input. ``str(err)`` is one line: ``FILE: line L: scenario N: FIELD: what``
    (each part only where known; ``line``: a line of a text input such as a CSV file).

    The CLI prints it and exits with status 2, without a traceback.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        scenario: int | None = None,
        field: str | None = None,
        line: int | None = None,
    ):
        self.message = message
        self.file = file
        self.line = line
        self.scenario = scenario
        self.field = field
        super().__init__(self._format())

    def _format(self) -> str:
        parts = []
        if self.file is not None:
            parts.append(str(self.file))
        if self.line is not None:
            parts.append(f"line {self.line}")
        if self.scenario is not None:
            parts.append(f"scenario {self.scenario}")
        if self.field is not None:
            parts.append(f"field '{self.field}'")
        parts.append(self.message)
        return ": ".join(parts)


class Where:
    """Where in the input we are, for error messages: file, line, scenario index, field path."""

    def __init__(
        self, file: str | None = None, scenario: int | None = None, field: str | None = None, line: int | None = None
    ):
        self.file, self.scenario, self.field, self.line = file, scenario, field, line

    def at(self, field: str | int) -> Where:
        if isinstance(field, int):
            f = f"{self.field}[{field}]" if self.field else f"[{field}]"
        else:
            f = f"{self.field}.{field}" if self.field else field
        return Where(self.file, self.scenario, f, self.line)

    def error(self, message: str) -> InputError:
        return InputError(message, file=self.file, scenario=self.scenario, field=self.field, line=self.line)
