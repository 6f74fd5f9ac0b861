"""Interface classes from their package, namespace and name, without rclpy.

The generated Python module of an interface package (``pkg.msg``, ``pkg.srv``) is imported
directly. The fallback ``ros2`` command and the bag tools both find types this way; each turns
the error into its own message.
"""
from __future__ import annotations

import importlib
from types import ModuleType


class InterfaceImportError(LookupError):
    """An interface this installation does not have.

    Attributes:
        missing_package: True if the module ``pkg.ns`` is not installed, False if it is but has
            no such type.
        module: the imported module when only the type is missing, else None.
    """

    def __init__(self, message: str, missing_package: bool, module: ModuleType | None = None) -> None:
        super().__init__(message)
        self.missing_package = missing_package
        self.module = module


def import_interface(pkg: str, ns: str, name: str) -> type:
    """The class ``name`` of ``pkg.ns`` (``ns`` is ``msg`` or ``srv``).

    Raises:
        InterfaceImportError: if the package's module or the type is not there.
        ImportError: if the module exists but fails to import (a broken build): not hidden.
    """
    try:
        module = importlib.import_module(f"{pkg}.{ns}")
    except ModuleNotFoundError as exc:
        if exc.name not in (pkg, f"{pkg}.{ns}"):
            raise
        raise InterfaceImportError(f"no interface package {pkg}.{ns}", True) from None
    cls = getattr(module, name, None)
    if not isinstance(cls, type):
        raise InterfaceImportError(f"{pkg}/{ns} has no {name}", False, module)
    return cls
