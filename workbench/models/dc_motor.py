"""Geared DC motor driving the reaction wheel (Free 2019, §4.3.1, Eqs. 4.37–4.43).

``tau_m = K_tau i``, ``e = K_e Omega`` (4.37); neglecting inductance
``V = i R + K_e Omega`` (4.38); the gearbox gives ``u = K_g tau_m`` and
``psi' = Omega / K_g``.  Hence

    u   = C1 V - C2 psi',    C1 = K_tau K_g / R,  C2 = K_tau K_e K_g^2 / R   (4.41)
    V   = V_max PWM / 255                                                    (4.42)
    PWM = 255 R / (K_tau K_g V_max) (u + C2 psi')                            (4.43)

The 8-bit driver saturates at ``|PWM| <= 255`` and only takes integers.

Defaults: ``K_tau = 0.01 N m/A``, ``K_e = 0.01 V s``, ``K_g = 20.4`` (§4.3.1);
``R = 4 ohm`` from the stated stall current of 3 A at the rated 12 V, which
reproduces the stated ``C1 = 0.05 N m/V`` and ``C2 = 0.01 N m s``;
``V_max = 11.1 V``, the LiPo battery of §4.3.2.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np

from workbench.params import check_positive

__all__ = ["DCMotorParams", "PWM_MAX", "motor_torque_function"]

#: Full-scale 8-bit PWM command (Eq. 4.42).
PWM_MAX = 255


@dataclass(frozen=True)
class DCMotorParams:
    """Motor, gearbox and driver constants (SI).

    Parameters
    ----------
    K_tau : float
        Torque constant [N m/A] (§4.3.1: 0.01).
    K_e : float
        Back-EMF constant [V s/rad] (§4.3.1: 0.01).
    K_g : float
        Gear ratio (§4.3.1, §4.3.2: 20.4).
    R : float
        Winding resistance [ohm] (12 V / 3 A stall, §4.3.1: 4.0).
    V_max : float
        Supply voltage at full PWM [V] (11.1 V LiPo, §4.3.2).
    """

    K_tau: float = 0.01
    K_e: float = 0.01
    K_g: float = 20.4
    R: float = 4.0
    V_max: float = 11.1

    def __post_init__(self) -> None:
        check_positive("K_tau", self.K_tau, what="the motor torque constant in N m/A, Eq. 4.37")
        check_positive("K_e", self.K_e, what="the back-EMF constant in V s, Eq. 4.37")
        check_positive("K_g", self.K_g, what="the gear ratio, §4.3.1")
        check_positive("R", self.R, what="the winding resistance in ohm, Eq. 4.38")
        check_positive("V_max", self.V_max, what="the supply voltage in V, Eq. 4.42")

    @property
    def C1(self) -> float:
        """``K_tau K_g / R`` [N m/V] (Eq. 4.41)."""
        return self.K_tau * self.K_g / self.R

    @property
    def C2(self) -> float:
        """``K_tau K_e K_g^2 / R`` [N m s] (Eq. 4.41)."""
        return self.K_tau * self.K_e * self.K_g**2 / self.R

    def torque_from_pwm(self, pwm, psi_dot):
        """Wheel torque ``u`` [N m] for a PWM command and wheel rate (Eq. 4.42)."""
        return self.C1 * (self.V_max * np.asarray(pwm) / PWM_MAX) - self.C2 * np.asarray(psi_dot)

    def pwm_from_torque(self, u, psi_dot):
        """Unsaturated, real-valued PWM for a desired torque (Eq. 4.43)."""
        return (
            PWM_MAX
            * self.R
            / (self.K_tau * self.K_g * self.V_max)
            * (np.asarray(u) + self.C2 * np.asarray(psi_dot))
        )

    def pwm_command(self, u, psi_dot) -> tuple[np.ndarray, np.ndarray]:
        """The integer command the driver receives and whether it saturated.

        Returns
        -------
        (pwm, saturated)
            ``pwm = clip(round(Eq. 4.43), -255, 255)`` (the hardware's
            limit, reported through ``saturated``).
        """
        raw = self.pwm_from_torque(u, psi_dot)
        sat = np.abs(raw) > PWM_MAX
        return np.clip(np.rint(raw), -PWM_MAX, PWM_MAX), sat


@functools.lru_cache(maxsize=None)
def motor_torque_function() -> ca.Function:
    """``dc_motor_torque(V, psi_dot, C1, C2) -> (u)``: Eq. 4.41 for use inside ODEs."""
    V, psi_dot, C1, C2 = (ca.SX.sym(n) for n in ("V", "psi_dot", "C1", "C2"))
    return ca.Function(
        "dc_motor_torque",
        [V, psi_dot, C1, C2],
        [C1 * V - C2 * psi_dot],
        ["V", "psi_dot", "C1", "C2"],
        ["u"],
    )
