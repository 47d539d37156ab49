r"""Every conversion between SI and the simulator's dimensionless units, in one place.

Conventions (SI inside the pipeline, dimensionless inside the simulator)
-----------------------------------------------------------------------
* length: :math:`\tilde l = l/d_1` (d1 = fixed-pin spacing, m)
* tension: :math:`\tilde\gamma = \gamma/\gamma_{eq}` (N/m)
* concentration: :math:`\tilde\Gamma = \Gamma/\Gamma_{eq}`
* time: :math:`\tilde t = t/T_\lambda`,
  :math:`T_\lambda = \lambda d_1^2/\gamma_{eq}` (s), Eq. (TimeLam)
* plate drag :math:`\lambda` from :math:`\lambda v_n = -\gamma K`: units **Pa·s/m** (N s m^-3)
* surface drag :math:`\mu = \hat\mu\lambda` from :math:`\mu v_t = \partial\gamma/\partial s`:
  units **Pa·s/m** too
* Gibbs elasticity :math:`E = \hat E\gamma_{eq}` (N/m)

Mapping onto the paper's Table I labels
---------------------------------------
Table I prints λ in "Pa s", μ in "mPa m s" and E in "mN/m". The first two labels are not
dimensionally consistent with the model's equations (both λ and μ must carry Pa·s/m when
μ̂ = μ/λ is dimensionless). The reading under which the paper's numbers come out is:

* λ_paper [the number printed] = λ in Pa·s/m (the label drops the 1/m);
* μ_paper [mPa m s, the number printed] = μ̂ · λ · d1 · 1e3, i.e. μ̂ λ d1 expressed in mPa·s.
  With d1 = 0.04 m this gives μ̂ = 9.96/(0.74·0.04·1e3) = 0.336 for SDS and
  212/(3.80·0.04·1e3) = 1.39 for BLG, inside the paper's explored range 0.1–1(+).
* E_paper [mN/m] = E · 1e3, i.e. Ê = E_paper/γ_eq[mN/m].
"""

from __future__ import annotations

import math


def _positive(name: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")
    return v


def t_lambda(lam: float, d1_m: float, gamma_eq: float) -> float:
    """Time scale T_lambda = lambda d1^2 / gamma_eq in seconds (lam in Pa·s/m, gamma_eq in N/m)."""
    return _positive("lambda", lam) * _positive("d1", d1_m) ** 2 / _positive("gamma_eq", gamma_eq)


def lam_from_t_lambda(T_lambda_s: float, d1_m: float, gamma_eq: float) -> float:
    """Plate drag lambda (Pa·s/m) from T_lambda (s): lambda = T_lambda gamma_eq / d1^2."""
    return _positive("T_lambda", T_lambda_s) * _positive("gamma_eq", gamma_eq) / _positive(
        "d1", d1_m
    ) ** 2


def mu_from_hat(mu_hat: float, lam: float) -> float:
    """Surface drag mu = mu_hat * lambda (Pa·s/m)."""
    return float(mu_hat) * float(lam)


def E_from_hat(E_hat: float, gamma_eq: float) -> float:
    """Gibbs elasticity E = E_hat * gamma_eq (N/m)."""
    return float(E_hat) * float(gamma_eq)


def mu_paper_label(mu_hat: float, lam: float, d1_m: float) -> float:
    """The number the paper's Table I prints for mu, in its 'mPa m s' column: mu_hat*lam*d1*1e3."""
    return float(mu_hat) * float(lam) * float(d1_m) * 1e3


def mu_hat_from_paper_label(mu_label: float, lam: float, d1_m: float) -> float:
    """Inverse of :func:`mu_paper_label`."""
    return float(mu_label) / (float(lam) * float(d1_m) * 1e3)


def E_hat_from_paper_label(E_label_mN_per_m: float, gamma_eq: float) -> float:
    """Ê from Table I's E (mN/m) and gamma_eq (N/m)."""
    return float(E_label_mN_per_m) * 1e-3 / _positive("gamma_eq", gamma_eq)


#: Table I of the paper, as printed, plus gamma_eq (N/m) and d1 (m) from its text.
PAPER_TABLE_I = {
    "SDS": {"lambda": 0.74, "mu_label": 9.96, "E_label": 42.8, "gamma_eq": 0.038, "d1": 0.04,
            "lambda_vf": 1.0, "criterion": 0.99},
    "BLG": {"lambda": 3.80, "mu_label": 212.0, "E_label": 156.0, "gamma_eq": 0.048, "d1": 0.04,
            "lambda_vf": 11.0, "criterion": 0.85},
}


def paper_dimensionless(solution: str) -> dict:
    """(mu_hat, E_hat, lam, gamma_eq, d1) implied by Table I for ``"SDS"`` or ``"BLG"``."""
    row = PAPER_TABLE_I[solution]
    return {
        "mu_hat": mu_hat_from_paper_label(row["mu_label"], row["lambda"], row["d1"]),
        "E_hat": E_hat_from_paper_label(row["E_label"], row["gamma_eq"]),
        "lam": row["lambda"],
        "gamma_eq": row["gamma_eq"],
        "d1": row["d1"],
    }


def ds_mu_star_from_time_scale(T_s: float, gamma_eq: float) -> float:
    """DS model: combined surface viscosity mu* (Pa·s·m = N·s/m) from its time unit (s).

    The reconstructed DS model (:mod:`simulator.ds`) is written in time units of
    ``mu*/gamma_eq`` (no d1), so ``mu* = T gamma_eq``.
    """
    return _positive("T", T_s) * _positive("gamma_eq", gamma_eq)


def E_paper_label(E_hat: float, gamma_eq: float) -> float:
    """The number Table I prints for E, in mN/m: ``E_hat * gamma_eq * 1e3``."""
    return float(E_hat) * float(gamma_eq) * 1e3
