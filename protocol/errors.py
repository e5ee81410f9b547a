"""One root error for the whole project, with named subclasses.

Every layer raises a subclass of :class:`ReformError`; the CLI turns a
``ScenarioError`` into exit status 2 with the message and no traceback.
"""


class ReformError(Exception):
    """Root of every error reformation raises on purpose."""


class ScenarioError(ReformError):
    """A scenario file or spec is invalid; the message names file, field and reason."""

    def __init__(self, source: str, field: str, reason: str):
        self.source = source
        self.field = field
        self.reason = reason
        super().__init__(f"{source}: {field}: {reason}")


class PlanningError(ReformError):
    """The planner cannot produce a plan (for example an unreachable target)."""


class ValidationError(ReformError):
    """A plan or an executed run breaks an invariant; the message says which robot, where and why."""


class ProtocolError(ReformError):
    """A bus payload could not be decoded, has an unknown version or belongs to another run."""


class RecordingError(ReformError):
    """An MCAP file is not readable as a reformation recording."""


class BusError(ReformError):
    """A Zenoh session could not be opened or configured."""


class SigningError(ReformError):
    """A signing or verifying key could not be read or generated; the message names the file or value."""
