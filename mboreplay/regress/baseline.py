"""The baseline file: human-diffable JSON, fit for code review.

One stable form: keys sorted at every level, two-space indentation, floats as the summaries
hold them (10 significant digits, mboreplay.regress.stages), small flat items (an event, a
retraction interval, a quantile set) on one line each, so that a changed decision is a changed
line in a diff. The top level records the file format, its schema version, the tool version
that wrote it and the configuration it was computed with:

    {"config": {...}, "format": "mboreplay-regress-baseline", "logs": {PATH: summary},
     "schema": 1, "tool": "mboreplay", "version": "0.1.0"}

A baseline of a schema this tool reads (`READABLE_SCHEMAS`) is read whatever tool version wrote
it; another schema is refused with a BaselineError naming the file, its schema and version, and
what this tool reads.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mboreplay import __version__
from mboreplay.atomic import write_atomically
from mboreplay.errors import MboreplayError

FORMAT = "mboreplay-regress-baseline"
#: The schema this tool writes; bump it when a summary's layout changes incompatibly.
SCHEMA = 1
READABLE_SCHEMAS = frozenset({1})
#: A flat list or mapping (scalars only) this short or shorter stays on one line.
INLINE_CHARS = 100


class BaselineError(MboreplayError):
    """A baseline file is missing, not one, or of a schema this tool does not read."""


class NoBaselineError(BaselineError):
    """The baseline file does not exist (`--update` writes it)."""


class BaselineSchemaError(BaselineError):
    """A baseline of a schema this tool does not read (`--update` replaces it)."""


@dataclass
class Baseline:
    """Per log (by its path as given), the summary; with the configuration and tool version."""

    logs: dict[str, Any]
    config: dict[str, Any] = field(default_factory=dict)
    version: str = __version__
    schema: int = SCHEMA

    def to_json(self) -> str:
        """The file's text (see the module docstring)."""
        return dumps({"config": self.config, "format": FORMAT, "logs": self.logs,
                      "schema": self.schema, "tool": "mboreplay",
                      "version": self.version}) + "\n"

    def write(self, path: str | Path) -> Path:
        """Write the file atomically."""
        text = self.to_json()
        return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))

    @classmethod
    def read(cls, path: str | Path) -> Baseline:
        """Read a baseline file; BaselineError when it is missing, damaged or unreadable."""
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise NoBaselineError(f"{path}: no such baseline; write it with --update") from None
        except (OSError, UnicodeDecodeError) as err:
            raise BaselineError(f"{path}: cannot read the baseline ({err})") from None
        try:
            data = json.loads(text)
        except json.JSONDecodeError as err:
            raise BaselineError(f"{path}: not a regress baseline (invalid JSON: {err})") from None
        if not isinstance(data, dict) or data.get("format") != FORMAT:
            found = (f"format {data.get('format')!r}" if isinstance(data, dict)
                     else f"a JSON {type(data).__name__}")
            raise BaselineError(f"{path}: not a regress baseline (no format {FORMAT!r}; found "
                                f"{found})")
        schema, version = data.get("schema"), data.get("version", "unknown")
        if schema not in READABLE_SCHEMAS:
            readable = ", ".join(str(s) for s in sorted(READABLE_SCHEMAS))
            raise BaselineSchemaError(
                f"{path}: baseline schema {schema} written by mboreplay {version}; this "
                f"mboreplay {__version__} reads schema {readable}: write a new baseline with "
                "--update")
        logs = data.get("logs")
        if not isinstance(logs, dict):
            raise BaselineError(f"{path}: a baseline without its 'logs' mapping")
        return cls(logs, data.get("config") or {}, str(version), int(schema))


def dumps(value: Any, indent: int = 0) -> str:
    """Stable JSON: sorted keys, floats as given, flat short items inline (module docstring)."""
    if not isinstance(value, (dict, list, tuple)):
        return _scalar(value)
    brackets = "{}" if isinstance(value, dict) else "[]"
    if not value:
        return brackets
    inline = _inline(value)
    if inline is not None:
        return inline
    if isinstance(value, dict):
        items = [f"{json.dumps(k)}: {dumps(value[k], indent + 2)}" for k in sorted(value)]
    else:
        items = [dumps(v, indent + 2) for v in value]
    pad = " " * (indent + 2)
    return (brackets[0] + "\n" + ",\n".join(pad + item for item in items) + "\n" + " " * indent
            + brackets[1])


def _scalar(value: Any) -> str:
    if isinstance(value, float) and not math.isfinite(value):
        return "null"  # summaries hold None for these; never write NaN into JSON
    return json.dumps(value)


def _inline(value: dict[str, Any] | list[Any] | tuple[Any, ...]) -> str | None:
    """One line for a flat container of scalars when it is short; else None."""
    items = list(value.values()) if isinstance(value, dict) else list(value)
    if any(isinstance(v, (dict, list, tuple)) for v in items):
        return None
    if isinstance(value, dict):
        text = "{" + ", ".join(f"{json.dumps(k)}: {_scalar(value[k])}"
                               for k in sorted(value)) + "}"
    else:
        text = "[" + ", ".join(_scalar(v) for v in items) + "]"
    return text if len(text) <= INLINE_CHARS else None
