"""Errors that are the user's to fix: the CLI prints them on one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user (a file, a value, a flag); never a bug in lmsel."""


class ConfigError(UserError):
    """A configuration value or file is invalid; the message names the field or the file."""


class InputError(UserError):
    """A measurement, command or other run-time input is invalid (NaN, out of range, ...)."""


class CapacityFullError(InputError):
    """The filter has no free landmark slot left."""
