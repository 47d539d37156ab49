"""numba for the compiled kernels of stage one (:mod:`pipeline.detect`, :mod:`pipeline.calibrate`)
and of the renderer (:mod:`pipeline.synthetic`).

Each of those modules keeps its numpy code as the reference and a ``USE_COMPILED`` switch of
its own (tests turn it off to compare the two); this module only says whether numba is there
and holds the one decorator they share. numba is a dependency: without it (an unusual
install) the reference code runs, with the same results.

Cached kernels and their callees
--------------------------------
numba's cache (``cache=True``) is invalidated only by a change of the file that defines the
cached function, not of the files of the functions it calls (a documented limitation: numba
PR #8359; #8396 is the unmerged fix). :mod:`pipeline.tracked`'s kernels call
:mod:`pipeline.detect`'s: after a change of ``detect.py`` alone, they kept running the old
code from ``__pycache__``. Measured in a working tree whose ``detect.py`` had changed since
its caches were written: the 40-dust-speck audit video read RMS 0.87 px with 17 rows more
than 1.5 px off, instead of the 0.48 px and 4 rows of a fresh clone. Here every kernel's
cache stamp is its own file's (numba's) together with a hash of all the package's modules
that define kernels (:func:`kernel_sources_hash`: the modules of this folder that import
``from .compiled``; a test checks that every cached kernel is in one), so that a change to
any of them recompiles them all, once (28 s for the extraction's kernels on the 2-core
development machine; then 1 s to load them in a new process). With numba's
``NUMBA_CACHE_LOCATOR_CLASSES`` set (numba >= 0.68) numba's own stamps apply
(:data:`STAMPED_CACHE` is False).
"""

from __future__ import annotations

import functools
import hashlib
import sys
from pathlib import Path

try:
    import numba
except ImportError:  # pragma: no cover - numba is a dependency; the reference runs without it
    numba = None

#: True when numba can be imported
AVAILABLE = numba is not None

_PACKAGE = Path(__file__).resolve().parent
#: what marks a module of the package as one that defines kernels
_KERNEL_MARK = b"from .compiled import"


def kernel_sources_hash(folder: Path | str = _PACKAGE) -> str:
    """SHA-256 (hex) of this module and every ``*.py`` of ``folder`` that imports from it
    (the modules whose functions are compiled), by file name and content."""
    h = hashlib.sha256()
    for p in sorted(Path(folder).glob("*.py")):
        if p.name.startswith(".") or not p.is_file():  # editor lock files (.#detect.py)
            continue
        try:
            data = p.read_bytes()
        except OSError:  # vanished or unreadable: not importable either
            continue
        if p.name == "compiled.py" or _KERNEL_MARK in data:
            h.update(p.name.encode() + b"\0" + hashlib.sha256(data).digest())
    return h.hexdigest()


@functools.lru_cache(maxsize=1)
def _package_stamp() -> str:
    return kernel_sources_hash(_PACKAGE)


def _install_locator() -> bool:
    """Put :class:`_KernelLocator` first in numba's cache locators (True if it is there)."""
    try:
        from numba.core import caching
    except ImportError:  # pragma: no cover - a numba without this module: its own stamps
        return False
    # (numba 0.59-0.68 name them CacheImpl and _CacheLocator; the other spellings are
    # guesses at other releases, which otherwise keep numba's own stamps)
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)
    classes = getattr(impl, "_locator_classes", None)
    base_cls = (getattr(caching, "CacheLocator", None)
                or getattr(caching, "_CacheLocator", None))
    if not isinstance(classes, list) or base_cls is None:  # pragma: no cover - another layout
        return False
    if getattr(getattr(numba, "config", None), "CACHE_LOCATOR_CLASSES", ""):
        return False  # (numba >= 0.68: the user's list replaces numba's, and so this one)

    class _KernelLocator(base_cls):
        """The locator numba would choose for a kernel of this package, with a source stamp
        that also covers the other kernel modules (see the module docstring); for every other
        function: None (numba's own locators follow)."""

        def __init__(self, base):
            self._base = base

        @classmethod
        def from_function(cls, py_func, py_file):
            try:
                if Path(py_file).resolve().parent != _PACKAGE:
                    return None
            except (OSError, TypeError, ValueError):
                return None
            for other in classes:
                if other is cls:
                    continue
                base = other.from_function(py_func, py_file)
                if base is not None:
                    try:
                        return cls(base)
                    except TypeError:  # a numba whose locator API grew: its own stamps
                        return base
            return None

        def __getattr__(self, name):  # anything else a numba release asks a locator for
            base = self.__dict__.get("_base")
            if base is None:
                raise AttributeError(name)
            return getattr(base, name)

        def ensure_cache_path(self):
            return self._base.ensure_cache_path()

        def get_cache_path(self):
            return self._base.get_cache_path()

        def get_disambiguator(self):
            return self._base.get_disambiguator()

        def get_source_stamp(self):
            return (self._base.get_source_stamp(), _package_stamp())

    _KernelLocator.package = _PACKAGE
    if not any(getattr(c, "package", None) == _PACKAGE for c in classes):
        classes.insert(0, _KernelLocator)
    return True


#: whether kernel caches are stamped with :func:`kernel_sources_hash` (False: numba's own
#: stamps, with a numba whose cache machinery is laid out differently, or with
#: ``NUMBA_CACHE_LOCATOR_CLASSES`` set)
STAMPED_CACHE = _install_locator() if numba is not None else False


def _markers() -> list[Path]:
    """Where a successful extraction records that this version's kernels are cached: beside
    numba's in-tree cache, else (a read-only install) in the user's cache folder."""
    name = (f"foamt1-kernels-{_package_stamp()[:16]}-py{sys.version_info[0]}"
            f"{sys.version_info[1]}-numba{getattr(numba, '__version__', 'none')}.ok")
    out = [_PACKAGE / "__pycache__" / name]
    try:
        out.append(Path.home() / ".cache" / "foamt1" / name)
    except (RuntimeError, KeyError, OSError):  # no home folder: the first place only
        pass
    return out


def kernels_cached() -> bool:
    """Whether an extraction has already run with this version's kernels (so numba loads
    them instead of compiling, ~30 s); True without numba."""
    if numba is None:
        return True
    return any(p.exists() for p in _markers())


def mark_kernels_cached() -> None:
    """Record that this version's kernels are compiled and cached (see :func:`kernels_cached`;
    a folder that cannot be written is skipped)."""
    if numba is None:
        return
    places = _markers()
    if any(p.exists() for p in places):
        return
    for p in places:
        try:
            p.parent.mkdir(parents=True, exist_ok=True)
            p.touch()
            return
        except OSError:
            continue


def njit(fn):
    """``numba.njit(cache=True, nogil=True)`` (the function itself without numba).

    nogil: the kernels touch no Python object, and the decoding thread needs the GIL between
    frames while the detector works; cache: a new process loads the compiled code from
    ``__pycache__`` instead of compiling again (stamped with all kernel modules' sources:
    see the module docstring).
    """
    if numba is None:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)
