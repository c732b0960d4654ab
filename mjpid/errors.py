"""User-facing errors: the CLI prints these as one line and exits non-zero."""


class MjpidError(Exception):
    """Base class for errors caused by user input (files, configs, arguments)."""


class ModelError(MjpidError):
    """An MJCF model is missing, malformed, or lacks what mjpid needs."""


class ConfigError(MjpidError):
    """A configuration value does not fit (bad type, range or combination)."""


class CheckpointError(MjpidError):
    """A checkpoint is missing, corrupt, or does not match the configuration."""


class TrainingError(MjpidError):
    """Training cannot go on (a worker failed, a loss went non-finite)."""


class OutputError(MjpidError):
    """An output path cannot be written: a directory, under a file, not writable, disk full."""


class RenderError(MjpidError):
    """Off-screen rendering is not possible (no working GL backend, renderer failure)."""
