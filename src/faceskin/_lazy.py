"""Package-level public names imported on first use (PEP 562), so ``import faceskin.fit`` stays cheap.

Each package's ``__init__`` lists its public names, module by module; a name
is imported from its module when it is first read (``faceskin.fit.fit_capture``),
and ``from faceskin.fit import *`` imports them all.
"""

from __future__ import annotations

import importlib


def lazy_exports(package: str, names_by_module: dict[str, tuple[str, ...]]):
    """``(__all__, __getattr__, __dir__)`` of a package whose names live in its modules."""
    home = {name: mod for mod, names in names_by_module.items() for name in names}
    public = sorted(home)

    def __getattr__(name: str):
        mod = home.get(name)
        if mod is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(f"{package}.{mod}"), name)
        globals_ = importlib.import_module(package).__dict__
        globals_[name] = value  # later reads skip __getattr__
        return value

    def __dir__():
        return sorted(set(public) | set(importlib.import_module(package).__dict__))

    return public, __getattr__, __dir__
