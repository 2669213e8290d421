"""The project's exceptions: one base, one subclass per kind of failure.

The CLI maps every `MboreplayError` to exit code 2 and prints its message as one line.
"""


class MboreplayError(Exception):
    """Base of every error the user can cause with bad input or bad usage."""


class LogFormatError(MboreplayError):
    """A file is not a log, is corrupt, or is of an unsupported format."""


class TruncatedLogError(LogFormatError):
    """A log ends in the middle of a record; the whole messages before the cut are readable."""

    def __init__(self, message: str, *, offset: int, messages_read: int) -> None:
        super().__init__(message)
        self.offset = offset
        self.messages_read = messages_read


class MessageTypeError(MboreplayError):
    """A message type has no definition, embedded or registered."""


class ProfileError(MboreplayError):
    """No profile fits a log, or a profile file is invalid."""


class ModelError(MboreplayError):
    """A robot model cannot be loaded."""


class ModelMismatchError(ModelError):
    """The log's joint names do not match the model's."""


class ConfigError(MboreplayError):
    """A configuration file or option is invalid."""


class PhaseError(MboreplayError):
    """Phases cannot be had from this log with the requested source."""


class ObserverError(MboreplayError):
    """The observer cannot run with these options on this log."""


class ReplayError(MboreplayError):
    """The replay's inputs or outputs are unusable (missing truth, unwritable output, ...)."""


class ReportError(MboreplayError):
    """A report cannot be made (no usable log, an output it must not replace)."""
