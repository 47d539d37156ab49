"""Exceptions raised by the simulator."""

from __future__ import annotations


class SimulationError(RuntimeError):
    """A run that went wrong numerically (blow-up, NaN, collapsed film).

    Attributes
    ----------
    t : float
        Dimensionless time at which the problem was detected.
    quantity : str
        Name of the offending quantity (e.g. ``"vertex speed"``, ``"Gamma"``).
    value : float
        Its value at that time.
    """

    def __init__(self, message: str, *, t: float, quantity: str, value: float):
        super().__init__(f"{message} (t = {t:.6g}, {quantity} = {value!r})")
        self.t = float(t)
        self.quantity = quantity
        self.value = value
