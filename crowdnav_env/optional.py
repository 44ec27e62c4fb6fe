"""Optional dependencies, imported when first needed: a missing one raises an ImportError that says
what needs it and which extra of the package to install."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["require"]


def require(module: str, needed_for: str, extra: str | None) -> ModuleType:
    """``importlib.import_module(module)``, or ImportError: ``"<needed_for> needs <module>: pip
    install 'crowdnav-rgl[<extra>]'"`` (with the original error). ``extra=None``: a dependency of
    the full package that ``crowdnav_env`` alone does not import (``pip install crowdnav-rgl``)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        target = "crowdnav-rgl" if extra is None else f"'crowdnav-rgl[{extra}]'"
        raise ImportError(f"{needed_for} needs {module.split('.')[0]}: pip install {target} ({exc})") from None
