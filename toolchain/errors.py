"""Errors a user can act on: the CLI prints them as one line and exits non-zero."""


class ToolchainError(ValueError):
    """Bad toolchain input: unknown model, foreign checkpoint, data that does not fit the model."""
