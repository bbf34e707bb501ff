"""Public names of a package that load on first use (PEP 562 module ``__getattr__``).

``import rehearse`` must cost nothing (``rehearse --help`` never loads numpy, mido or Qt), yet
``rehearse.TempoMap`` should simply work.  A package lists its public names and where each lives;
the first access imports that module and caches the value on the package, so later accesses are
plain attribute reads.  The package also imports the same names under ``TYPE_CHECKING`` so type
checkers and IDEs see them (tests/test_api.py checks that both lists agree).
"""

from __future__ import annotations

import importlib
import sys

TYPE_CHECKING = False  # type checkers read it as True; typing itself would cost ~6 ms at import
if TYPE_CHECKING:
    from collections.abc import Callable, Mapping
    from typing import Any


def lazy_exports(package: str, exports: Mapping[str, str]) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """``(__getattr__, __dir__)`` for ``package`` (its ``__name__``) whose ``exports`` load on first use.

    ``exports`` maps a public name to the module holding it, relative to ``package``
    (``".music.timeline"``); ``".stage.plan:evaluate"`` exports that module's ``evaluate``
    under the public name.
    """

    def __getattr__(name: str) -> Any:
        try:
            target = exports[name]
        except KeyError:
            raise AttributeError(f"module {package!r} has no attribute {name!r}") from None
        module, _, attribute = target.partition(":")
        value = getattr(importlib.import_module(module, package), attribute or name)
        setattr(sys.modules[package], name, value)  # later reads are plain attribute reads
        return value

    def __dir__() -> list[str]:
        return sorted(set(vars(sys.modules[package])) | set(exports))

    return __getattr__, __dir__
