"""One help layout for every command.

Each option's default is shown, unless the help already says it in words, or the default
carries no information (unset, or a flag). A default of ``0`` is information: it is shown
(``0 == False`` in Python, so the test for "no information" is by identity).
"""

from __future__ import annotations

import argparse

__all__ = ["DefaultsHelpFormatter"]


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``ArgumentDefaultsHelpFormatter`` without the defaults that say nothing.

    No ``(default: None)`` or ``(default: False)`` after options whose help explains what
    happens when they are not given, nor a second default where the help states one.
    """

    def _get_help_string(self, action: argparse.Action) -> str | None:
        text = action.help or ""
        says_nothing = (
            action.default is None or action.default is False or action.default is argparse.SUPPRESS
        )
        if "default" in text or says_nothing or action.nargs == 0:
            return text
        return super()._get_help_string(action)
