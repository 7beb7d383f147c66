"""numba's cache locator for qlambda's own functions (qlambda/_cache.py says where and why)."""

import pathlib

from numba.core import caching

from . import _cache


class PackageLocator(caching._SourceFileBackedLocatorMixin, caching._CacheLocator):
    """numba's locator for qlambda's functions: the source version's folder, then the
    module's path inside the package (numba's mixin supplies the content stamp)."""

    def __init__(self, py_func, py_file, inside):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        self._cache_path = str(_cache.folder() / "qlambda" / inside)

    def get_cache_path(self):
        return self._cache_path

    @classmethod
    def from_function(cls, py_func, py_file):
        try:
            inside = pathlib.Path(py_file).resolve().parent.relative_to(_cache.PACKAGE)
        except ValueError:
            return None  # not ours
        locator = cls(py_func, py_file, inside)
        try:
            locator.ensure_cache_path()
        except OSError:  # unwritable: numba's other locators take it
            return None
        return locator
