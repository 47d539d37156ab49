"""Errors raised at the pipeline's boundaries: what is wrong, where, and how to fix it."""

from __future__ import annotations


class InputError(ValueError):
    """Bad user input. ``str(err)`` reads ``<where>: <what>. <fix>``.

    Parameters
    ----------
    what : str
        What is wrong ("column 'l1_m' missing").
    where : str, optional
        File, frame or option concerned ("runs/sds_3.csv", "frame 120").
    fix : str, optional
        What to try ("the header must include t_s and l1_m").
    """

    def __init__(self, what: str, where: str | None = None, fix: str | None = None):
        self.what, self.where, self.fix = what, where, fix
        msg = f"{where}: {what}" if where else what
        if fix:
            msg = f"{msg}. {fix}"
        super().__init__(msg)


class QualityWarning(UserWarning):
    """A result that is valid but suspicious (few frames, poorly determined parameter, ...)."""


def interrupted(exc: BaseException) -> bool:
    """True if ``exc`` is, or was caused by, a KeyboardInterrupt (Ctrl-C or SIGTERM, see
    :mod:`pipeline.cli`) — e.g. the SystemError a numba kernel raises when the interrupt
    arrives while it runs. A batch that goes on after one bad input must stop for these."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
