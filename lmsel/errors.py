"""Errors that are the user's to fix: the CLI prints them on one line and exits with status 2."""


class UserError(Exception):
    """Bad input from the user (a file, a value, a flag); never a bug in lmsel."""


class ConfigError(UserError):
    """A configuration value or file is invalid; the message names the field or the file."""


class InputError(UserError):
    """A measurement, command or other run-time input is invalid (NaN, out of range, ...)."""


class CapacityFullError(InputError):
    """The filter has no free landmark slot left."""


def clipped(text: str, limit: int = 100) -> str:
    """``text`` (a library's message quoted in ours) on one line of at most about ``limit``
    characters, cut at a word's end with "..." if longer."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    cut = text.rfind(" ", 0, limit)
    return text[: cut if cut > limit // 2 else limit].rstrip(" ,;:") + " ..."


def shown(value) -> str:
    """A value as an error line quotes it: its repr, cut short (a value of 100,000
    characters, or a list of 50,000, is quoted by its start, not whole)."""
    return clipped(repr(value), 80)
