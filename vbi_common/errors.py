"""Errors the user sees as one clear line (the CLI maps them to exit status 2)."""


class VbiError(Exception):
    """Base of every error the project reports to the user without a traceback."""


class ScenarioError(VbiError, ValueError):
    """A scenario file or value is invalid: the message names the file, the field and what is allowed."""


class InputError(VbiError, ValueError):
    """A command-line or ROS parameter value is invalid: the message names it and the allowed range."""
