"""Invalidate numba's on-disk kernels that compiled in code from other files.

numba's cache (``cache=True``) checks only the timestamp of the file that defines a
kernel. A kernel that inlines functions or constants of other files keeps their old
code after those change: the render kernels compile in the tracer
(``camval/trace/fused.py``), the tracer kernels the Newton constants of
``camval/trace/tracer.py``. Seen in issue 18: a render kernel cached before a tracer
change ran the old tracer (the same bits, 20 % slower). :func:`drop_stale_kernels`,
called where such a module is imported, deletes its cache index files that are older
than the files it depends on, so numba compiles them again.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

__all__ = ["drop_stale_kernels"]


def drop_stale_kernels(module_file: str | Path, depends_on: Iterable[str | Path]) -> list[Path]:
    """Delete numba's cache indexes of ``module_file`` older than any of ``depends_on``.

    Parameters
    ----------
    module_file : path
        The ``.py`` file that defines the cached kernels.
    depends_on : paths
        The files whose code those kernels compile in.

    Returns
    -------
    list of Path
        The index files deleted (numba rebuilds them at the next call).

    Notes
    -----
    Only the cache beside the module (``__pycache__/<stem>.*.nbi``, numba's default
    where the package folder is writable) is looked at; a cache placed elsewhere with
    ``NUMBA_CACHE_DIR`` is not. A file that cannot be read or deleted (a read-only
    install) is left as it is.
    """
    module = Path(module_file)
    try:
        newest = max(Path(p).stat().st_mtime for p in depends_on)
    except (OSError, ValueError):
        return []
    dropped = []
    for index in sorted((module.parent / "__pycache__").glob(f"{module.stem}.*.nbi")):
        try:
            if index.stat().st_mtime < newest:
                index.unlink()
                dropped.append(index)
        except OSError:
            continue
    return dropped
