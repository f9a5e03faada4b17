"""String entry points (``"package.module:attribute"``): how the registries name what they hold.

The registries of the package (the named policies of :func:`cartpole_lab.load_policy`, the
saved-model loaders, the study trainers) are static tables of such strings, resolved on first
use, the way Gymnasium's ``entry_point`` works. So a registry imports nothing of what it lists,
and nothing has to be imported for its side effects before a name is known.
"""

from __future__ import annotations

import importlib
from typing import Any

from cartpole_lab.errors import ConfigError


def is_entry_point(text: str) -> bool:
    """Whether ``text`` has the ``module:attribute`` form."""
    module, sep, attr = text.partition(":")
    return bool(sep and module and attr)


def resolve(entry_point: str) -> Any:
    """The object at ``"package.module:attribute"`` (``attribute`` may be dotted).

    Raises
    ------
    ValueError
        ``entry_point`` is not of that form.
    ImportError, AttributeError
        The module does not import, or has no such attribute.
    """
    if not is_entry_point(entry_point):
        raise ConfigError(f"expected 'package.module:attribute', got {entry_point!r}")
    module_name, _, attr = entry_point.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj
