"""A constant-velocity Kalman filter in the mosaic's local ENU frame, with innovation (Mahalanobis) gating.

State ``x = [east_m, north_m, vel_east_mps, vel_north_mps]`` (metres and m/s in the map's local ENU frame, the one
:class:`maps.Mosaic` ``frame.to_enu`` uses); covariance ``P`` (4 x 4, m^2, m^2/s, m^2/s^2). Time is the autopilot's
clock in microseconds.

Process model, per axis: the velocity is an Ornstein-Uhlenbeck process, ``dv = -v / tau dt + dW`` with white noise of
spectral density ``accel_psd`` (``q``, m^2/s^3) and decorrelation time ``vel_tau_s`` (``tau``): over ``dt`` seconds,
with ``phi = exp(-dt / tau)``, the velocity decays to ``phi v``, the position moves ``tau (1 - phi) v``, and the
process noise is ``Q_vv = q tau / 2 (1 - phi^2)``, ``Q_pv = q tau^2 / 2 (1 - phi)^2``, ``Q_pp = q tau^3 / 2
(2 dt / tau - 3 + 4 phi - phi^2)``. For ``dt << tau`` this is the constant-velocity model (``Q = q [[dt^3/3, dt^2/2],
[dt^2/2, dt]]``, what ``vel_tau_s = inf`` gives exactly); across a gap much longer than ``tau`` the velocity is
forgotten instead of flown on: the prediction moves at most ``tau |v|``, the velocity's variance tends to
``q tau / 2`` and the position's grows linearly, ``q tau^2 dt``, not as ``dt^3``.
Measurement: a position fix ``z = [east_m, north_m]`` with
its 2 x 2 covariance ``R`` (m^2). A fix is gated on its squared Mahalanobis distance ``d2 = v^T S^-1 v`` with the
innovation ``v = z - H x`` and ``S = H P H^T + R``; under the model ``d2`` is chi-square with 2 degrees of freedom
(``CHI2_2DOF_999`` is its 99.9 % point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import ConfigError

#: chi-square, 2 degrees of freedom: 99 % and 99.9 % points
CHI2_2DOF_99 = 9.210
CHI2_2DOF_999 = 13.816

_H = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0]])


@dataclass(frozen=True)
class FilterState:
    """A snapshot: state ``x`` (4,) and covariance ``P`` (4 x 4) at autopilot time ``t_us``."""

    t_us: int
    x: np.ndarray
    P: np.ndarray

    @property
    def east_m(self) -> float:
        return float(self.x[0])

    @property
    def north_m(self) -> float:
        return float(self.x[1])

    @property
    def pos_cov(self) -> np.ndarray:
        """2 x 2 position covariance (east, north), m^2."""
        return self.P[:2, :2]

    @property
    def vel_cov(self) -> np.ndarray:
        """2 x 2 velocity covariance (east, north), m^2/s^2."""
        return self.P[2:, 2:]

    @property
    def sigma_m(self) -> float:
        """Horizontal 1-sigma error as the radial RMS (DRMS): ``sqrt(var_e + var_n)``, metres."""
        return float(math.sqrt(max(0.0, self.P[0, 0] + self.P[1, 1])))

    @property
    def sigma_max_m(self) -> float:
        """Square root of the largest eigenvalue of the position covariance (worst-axis 1-sigma), metres."""
        return float(math.sqrt(max(0.0, float(np.linalg.eigvalsh(self.pos_cov).max()))))


@dataclass(frozen=True)
class GateResult:
    """Outcome of :meth:`ConstantVelocityFilter.update`: the squared Mahalanobis distance and whether it passed."""

    accepted: bool
    d2: float


#: below this ``dt / tau`` the constant-velocity formulas are used (the OU ones lose precision to cancellation)
_CV_LIMIT = 1e-4


def cv_process_noise(dt_s: float, accel_psd: float, vel_tau_s: float = math.inf) -> np.ndarray:
    """The 4 x 4 process noise over ``dt_s`` seconds (``accel_psd`` in m^2/s^3, velocity decorrelation time
    ``vel_tau_s``; ``inf``: the constant-velocity model)."""
    q, tau = accel_psd, vel_tau_s
    x = dt_s / tau if math.isfinite(tau) else 0.0
    if x < _CV_LIMIT:
        a, b, c = q * dt_s ** 3 / 3.0, q * dt_s ** 2 / 2.0, q * dt_s
    else:
        phi = math.exp(-x)
        a = q * tau ** 3 / 2.0 * (2.0 * x - 3.0 + 4.0 * phi - phi * phi)
        b = q * tau ** 2 / 2.0 * (1.0 - phi) ** 2
        c = q * tau / 2.0 * (1.0 - phi * phi)
    return np.array([[a, 0, b, 0], [0, a, 0, b], [b, 0, c, 0], [0, b, 0, c]], dtype=np.float64)


def transition(dt_s: float, vel_tau_s: float = math.inf) -> np.ndarray:
    """The 4 x 4 transition over ``dt_s`` seconds: position += ``tau (1 - phi)`` x velocity, velocity x ``phi``
    (``phi = exp(-dt / tau)``; ``vel_tau_s = inf``: constant velocity)."""
    x = dt_s / vel_tau_s if math.isfinite(vel_tau_s) else 0.0
    if x < _CV_LIMIT:
        k, phi = dt_s, 1.0
    else:
        phi = math.exp(-x)
        k = vel_tau_s * (1.0 - phi)
    return np.array([[1, 0, k, 0], [0, 1, 0, k], [0, 0, phi, 0], [0, 0, 0, phi]], dtype=np.float64)


def unknown_vel_var(accel_psd: float, vel_tau_s: float, floor_var: float) -> float:
    """The velocity variance (m^2/s^2 per axis) of a track restarted without one: the motion model's stationary
    ``accel_psd x vel_tau_s / 2``, at least ``floor_var``."""
    return max(float(floor_var), accel_psd * vel_tau_s / 2.0 if math.isfinite(vel_tau_s) else 0.0)


class ConstantVelocityFilter:
    """Constant-velocity Kalman filter (the velocity decorrelating over ``vel_tau_s``); see the module docstring for
    frames and units.

    ``accel_psd``: acceleration spectral density, m^2/s^3; ``gate_d2``: squared Mahalanobis distance above which a
    fix is rejected; ``max_speed_mps``: the velocity estimate is clipped to this speed after every update;
    ``vel_tau_s``: the velocity's decorrelation time, s (``inf``: constant velocity however long the gap).
    """

    def __init__(self, accel_psd: float = 2.0, gate_d2: float = CHI2_2DOF_999, max_speed_mps: float = 25.0,
                 vel_tau_s: float = math.inf):
        if not (math.isfinite(accel_psd) and accel_psd > 0):
            raise ConfigError(f"accel_psd must be a positive number of m^2/s^3, got {accel_psd!r}")
        if not (vel_tau_s > 0) or math.isnan(vel_tau_s):
            raise ConfigError(f"vel_tau_s must be > 0 s (inf: constant velocity), got {vel_tau_s!r}")
        if not (math.isfinite(gate_d2) and gate_d2 > 0):
            raise ConfigError(f"gate_d2 must be positive, got {gate_d2!r}")
        self.accel_psd = float(accel_psd)
        self.gate_d2 = float(gate_d2)
        self.max_speed_mps = float(max_speed_mps)
        self.vel_tau_s = float(vel_tau_s)
        self._state: FilterState | None = None

    @property
    def initialised(self) -> bool:
        return self._state is not None

    @property
    def state(self) -> FilterState:
        if self._state is None:
            raise ConfigError("filter has no initial state")
        return self._state

    def reset(self, t_us: int, east_m: float, north_m: float, pos_cov: np.ndarray,
              vel_east_mps: float = 0.0, vel_north_mps: float = 0.0, vel_var: float = 25.0) -> None:
        """(Re)start at a position with 2 x 2 covariance ``pos_cov`` (m^2) and a velocity of variance ``vel_var``."""
        pos_cov = np.asarray(pos_cov, dtype=np.float64).reshape(2, 2)
        if not np.all(np.isfinite(pos_cov)) or np.linalg.eigvalsh(pos_cov).min() <= 0:
            raise ConfigError(f"initial position covariance must be positive definite, got {pos_cov.tolist()}")
        P = np.zeros((4, 4))
        P[:2, :2] = pos_cov
        P[2, 2] = P[3, 3] = float(vel_var)
        x = np.array([east_m, north_m, vel_east_mps, vel_north_mps], dtype=np.float64)
        self._state = FilterState(int(t_us), x, P)

    def shift_clock(self, delta_us: int) -> None:
        """Re-express the state's time on a clock ``delta_us`` ahead of the old one (the autopilot's boot clock
        started again); position, velocity and covariance are unchanged."""
        s = self.state
        self._state = FilterState(s.t_us + int(delta_us), s.x, s.P)

    def predict(self, t_us: int) -> FilterState:
        """The state propagated to ``t_us`` (the filter itself is unchanged; a time before it is not propagated)."""
        s = self.state
        dt = max(0.0, (int(t_us) - s.t_us) / 1e6)
        if dt == 0.0:
            return FilterState(int(max(t_us, s.t_us)), s.x.copy(), s.P.copy())
        F = transition(dt, self.vel_tau_s)
        return FilterState(int(t_us), F @ s.x, F @ s.P @ F.T + cv_process_noise(dt, self.accel_psd, self.vel_tau_s))

    def mahalanobis2(self, t_us: int, z_en: tuple[float, float], R: np.ndarray) -> float:
        """Squared Mahalanobis distance of a fix ``z_en`` (east_m, north_m) with covariance ``R`` at ``t_us``."""
        prior = self.predict(t_us)
        v = np.asarray(z_en, dtype=np.float64) - prior.x[:2]
        S = prior.pos_cov + np.asarray(R, dtype=np.float64)
        return float(v @ np.linalg.solve(S, v))

    def update(self, t_us: int, z_en: tuple[float, float], R: np.ndarray, gate: bool = True) -> GateResult:
        """Fuse a position fix at ``t_us``; with ``gate`` a fix beyond ``gate_d2`` is rejected (state unchanged)."""
        prior = self.predict(t_us)
        R = np.asarray(R, dtype=np.float64).reshape(2, 2)
        v = np.asarray(z_en, dtype=np.float64) - prior.x[:2]
        S = prior.pos_cov + R
        d2 = float(v @ np.linalg.solve(S, v))
        if gate and not d2 <= self.gate_d2:
            return GateResult(False, d2)
        K = prior.P @ _H.T @ np.linalg.inv(S)
        x = prior.x + K @ v
        IKH = np.eye(4) - K @ _H
        P = IKH @ prior.P @ IKH.T + K @ R @ K.T  # Joseph form: stays symmetric positive definite
        P = 0.5 * (P + P.T)
        speed = math.hypot(x[2], x[3])
        if speed > self.max_speed_mps:
            x[2:] *= self.max_speed_mps / speed
        self._state = FilterState(prior.t_us, x, P)
        return GateResult(True, d2)
