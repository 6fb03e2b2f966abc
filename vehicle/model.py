"""Nonlinear 6-DoF vehicle model (Fossen 2021, Handbook of Marine Craft Hydrodynamics, ch. 3-8).

Equations
---------
Kinematics         eta_dot = J(eta) nu,  J = blockdiag(R_zyx(phi, theta, psi), T_zyx(phi, theta))
Kinetics           M_RB nu_dot + C_RB(nu) nu + M_A nu_r_dot + C_A(nu_r) nu_r + D(nu_r) nu_r + g(eta) = tau
                   nu_r = nu - nu_c,  nu_c = [R^T v_c ; 0]  (irrotational NED current v_c)
                   nu_c_dot = [v_c_b x omega ; 0]       (v_c constant in NED, seen from the body)
Mass               M = M_RB + M_A;  M_RB = H(r_g)^T diag(m I3, I_g) H(r_g),  H(r) = [[I, S(r)^T], [0, I]]
Coriolis           C(nu) from M by the skew-symmetric form (for M_RB and for M_A):
                   a1 = M11 v1 + M12 v2,  a2 = M21 v1 + M22 v2
                   C(nu) = [[0, -S(a1)], [-S(a1), -S(a2)]]   so  C = -C^T,  nu^T C(nu) nu = 0
Damping            D(nu_r) = D_lin + diag(D_quad |nu_r|)
Restoring          g(eta) from W = m g, B = rho g V, r_g, r_b (Fossen eq. 4.6); near the surface
                   B is scaled by the submerged fraction clip(1/2 + z/height, 0, 1) of the hull
                   (z = depth of CO), so a buoyant vehicle floats instead of flying
Thrusters          tau = T f,  T[:, i] = [d_i ; r_i x d_i]  (computed from the geometry)
                   f_dot = (sat(f_cmd) - f) / t_thr       (first-order lag)

State vector x = [eta (6), nu (6), f (n_thr)].  The single-vehicle hot path is the numba kernel
in :mod:`vehicle.fastdyn`; this module is the reference it is tested against, and the vectorised
batch form.
"""

from __future__ import annotations

import math
from functools import cached_property

import numpy as np

from vehicle.params import Vehicle
from vehicle.thrusters import ThrusterMap


def skew(a: np.ndarray) -> np.ndarray:
    """S(a) with S(a) b = a x b."""
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def H(r: np.ndarray) -> np.ndarray:
    out = np.eye(6)
    out[0:3, 3:6] = skew(r).T
    return out


def m2c(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) from a 6x6 mass matrix, skew-symmetric form."""
    M = 0.5 * (M + M.T)
    a1 = M[0:3, 0:3] @ nu[0:3] + M[0:3, 3:6] @ nu[3:6]
    a2 = M[3:6, 0:3] @ nu[0:3] + M[3:6, 3:6] @ nu[3:6]
    C = np.zeros((6, 6))
    C[0:3, 3:6] = -skew(a1)
    C[3:6, 0:3] = -skew(a1)
    C[3:6, 3:6] = -skew(a2)
    return C


def coriolis_rows(M: np.ndarray, nu: np.ndarray) -> np.ndarray:
    """C(nu) nu for each row of nu (n, 6): the skew-symmetric form of :func:`m2c`, vectorised."""
    M = 0.5 * (M + M.T)
    a = nu @ M.T
    v1, v2 = nu[:, 0:3], nu[:, 3:6]
    a1, a2 = a[:, 0:3], a[:, 3:6]
    return np.column_stack([np.cross(v2, a1), np.cross(v1, a1) + np.cross(v2, a2)])


def wrap_angle(a: float) -> float:
    """Angle to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def rotation_zyx(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body -> NED rotation R_zyx."""
    # math on the three angles (numpy's ufuncs cost microseconds each on scalars: this runs
    # on every AHRS sample and control tick)
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(theta), math.sin(theta)
    cp, sp = math.cos(psi), math.sin(psi)
    return np.array([
        [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
        [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
        [-st, ct * sf, ct * cf],
    ])


def euler_zyx(R: np.ndarray) -> tuple[float, float, float]:
    """(roll, pitch, yaw) of a body->NED rotation, inverse of :func:`rotation_zyx`."""
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def t_zyx(phi: float, theta: float) -> np.ndarray:
    """Euler-angle rate transform; singular at theta = +-90 deg."""
    cf, sf = np.cos(phi), np.sin(phi)
    ct, tt = np.cos(theta), np.tan(theta)
    return np.array([[1.0, sf * tt, cf * tt], [0.0, cf, -sf], [0.0, sf / ct, cf / ct]])


def J(eta: np.ndarray) -> np.ndarray:
    out = np.zeros((6, 6))
    out[0:3, 0:3] = rotation_zyx(eta[3], eta[4], eta[5])
    out[3:6, 3:6] = t_zyx(eta[3], eta[4])
    return out


def thrust_configuration_matrix(positions: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """T (6 x n): column i = [d_i ; r_i x d_i]."""
    d = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    return np.vstack([d.T, np.cross(positions, d).T])


class VehicleModel:
    """Matrices of the 6-DoF model, derived once from a :class:`Vehicle` config."""

    def __init__(self, vehicle: Vehicle):
        self.params = vehicle
        rb, hy = vehicle.rigid_body, vehicle.hydrodynamics
        self.mass = rb.mass
        self.gravity = hy.gravity
        self.rho = hy.water_density
        self.r_g = np.array(rb.r_g, dtype=float)
        self.r_b = np.array(rb.r_b, dtype=float)
        self.I_g = np.array(rb.inertia_cg, dtype=float)
        M_cg = np.zeros((6, 6))
        M_cg[0:3, 0:3] = rb.mass * np.eye(3)
        M_cg[3:6, 3:6] = self.I_g
        Hg = H(self.r_g)
        self.M_RB = Hg.T @ M_cg @ Hg
        self.M_A = np.diag(np.array(hy.added_mass, dtype=float))
        self.M = self.M_RB + self.M_A
        self.Minv = np.linalg.inv(self.M)
        self.D_lin = np.diag(np.array(hy.linear_damping, dtype=float))
        self.D_quad = np.array(hy.quadratic_damping, dtype=float)
        self.W = rb.mass * hy.gravity
        self.B = hy.water_density * hy.gravity * rb.displaced_volume
        self.height = vehicle.vehicle.height
        pos = np.array([t.position for t in vehicle.thrusters], dtype=float)
        dirs = np.array([t.direction for t in vehicle.thrusters], dtype=float)
        self.T = thrust_configuration_matrix(pos, dirs)
        self.n_thrusters = len(vehicle.thrusters)
        self.thruster_names = tuple(t.name for t in vehicle.thrusters)
        self.thruster_map = ThrusterMap(vehicle.thruster_model)
        self.thruster_time_constant = vehicle.thruster_model.time_constant
        self.f_max_pos = vehicle.thruster_model.max_force_positive
        self.f_max_neg = vehicle.thruster_model.max_force_negative

    @cached_property
    def T_pinv(self) -> np.ndarray:
        return np.linalg.pinv(self.T)

    @property
    def n_states(self) -> int:
        return 12 + self.n_thrusters

    # ---- terms of the equation of motion (reference implementations) ----------------------

    def damping(self, nu_r: np.ndarray) -> np.ndarray:
        return self.D_lin + np.diag(self.D_quad * np.abs(nu_r))

    def submerged_fraction(self, z):
        """Share of the hull below the surface at depth ``z`` (a number or an array)."""
        return np.clip(0.5 + z / self.height, 0.0, 1.0)

    def restoring(self, eta: np.ndarray, displaced_volume: float | None = None) -> np.ndarray:
        """g(eta) for one pose (6,) or for rows of poses (n, 6); ``displaced_volume`` replaces
        the vehicle file's V (identification fits it)."""
        eta = np.asarray(eta)
        B0 = self.B if displaced_volume is None else self.rho * self.gravity * displaced_volume
        if eta.ndim == 1:
            return self._restoring_one(eta, B0)
        B = B0 * self.submerged_fraction(eta[..., 2])
        return np.stack(self._g_terms(self.W, B, np.sin(eta[..., 3]), np.cos(eta[..., 3]),
                                      np.sin(eta[..., 4]), np.cos(eta[..., 4])), axis=-1)

    def _restoring_one(self, eta: np.ndarray, B0: float) -> np.ndarray:
        """restoring() of one pose in scalar arithmetic (the controllers' feed-forward, every
        tick): the same terms."""
        B = float(B0) * min(1.0, max(0.0, 0.5 + float(eta[2]) / float(self.height)))
        return np.array(self._g_terms(float(self.W), B, math.sin(eta[3]), math.cos(eta[3]),
                                      math.sin(eta[4]), math.cos(eta[4])))

    def _g_terms(self, W, B, sf, cf, st, ct) -> tuple:
        """The six rows of g(eta) from the weight, the buoyancy and the roll / pitch sines and
        cosines (numbers or arrays alike)."""
        xg, yg, zg = (float(c) for c in self.r_g)
        xb, yb, zb = (float(c) for c in self.r_b)
        return ((W - B) * st,
                -(W - B) * ct * sf,
                -(W - B) * ct * cf,
                -(yg * W - yb * B) * ct * cf + (zg * W - zb * B) * ct * sf,
                (zg * W - zb * B) * st + (xg * W - xb * B) * ct * cf,
                -(xg * W - xb * B) * ct * sf - (yg * W - yb * B) * st)

    def heave_restoring_terms(self, eta: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(a, b) with the heave row of g(eta) = -a + V b for rows of poses (n, 6): the weight
        ``W ct cf`` and the buoyancy per displaced volume ``rho g frac ct cf``, so that V can be
        fitted as a linear unknown."""
        frac = self.submerged_fraction(eta[:, 2])
        ctcf = np.cos(eta[:, 4]) * np.cos(eta[:, 3])
        return self.W * ctcf, self.rho * self.gravity * frac * ctcf

    def kinetic_energy(self, nu: np.ndarray) -> float:
        return 0.5 * float(nu @ self.M @ nu)

    def derivative(self, x: np.ndarray, f_cmd: np.ndarray, tau_ext: np.ndarray,
                   v_current_ned: np.ndarray) -> np.ndarray:
        """x_dot for one vehicle, written the textbook way (matrices)."""
        n = self.n_thrusters
        eta, nu, f = x[0:6], x[6:12], x[12:12 + n]
        R = rotation_zyx(eta[3], eta[4], eta[5])
        vc_b = R.T @ v_current_ned
        nu_c = np.concatenate([vc_b, np.zeros(3)])
        nu_r = nu - nu_c
        nu_c_dot = np.concatenate([np.cross(vc_b, nu[3:6]), np.zeros(3)])
        tau = self.T @ f + tau_ext
        rhs = (tau - m2c(self.M_RB, nu) @ nu - m2c(self.M_A, nu_r) @ nu_r
               - self.damping(nu_r) @ nu_r - self.restoring(eta) + self.M_A @ nu_c_dot)
        f_sat = np.clip(f_cmd, -self.f_max_neg, self.f_max_pos)
        return np.concatenate([J(eta) @ nu, self.Minv @ rhs, (f_sat - f) / self.thruster_time_constant])

    def initial_state(self, eta0, nu0=None) -> np.ndarray:
        x = np.zeros(self.n_states)
        x[0:6] = eta0
        if nu0 is not None:
            x[6:12] = nu0
        return x


# ------------------------------------------------------------------------- batch (vectorised)


def cross3(a, b) -> np.ndarray:
    """a x b of two 3-vectors: np.cross's arithmetic (the same products and differences, so the
    same bits) without its per-call overhead (about 30 us, on the simulator's hot paths)."""
    a0, a1, a2 = map(float, a)
    b0, b1, b2 = map(float, b)
    return np.array((a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0))


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (3, K) arrays (np.cross is slow at this size)."""
    return np.stack([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


class BatchDynamics:
    """x_dot for N vehicles of one model at once, numpy-vectorised.

    Layout is structure-of-arrays: states ``X`` have shape (n_states, N), so every term of the
    equation of motion is one matrix product or a few elementwise operations over all vehicles.
    The current is one NED vector for the whole batch.
    """

    def __init__(self, model: VehicleModel):
        m = model
        self.model = m
        sym = lambda A: 0.5 * (A + A.T)  # noqa: E731 - as m2c symmetrises
        self.MRB = sym(m.M_RB)
        self.MA = sym(m.M_A)
        self.Minv = m.Minv
        self.MA_v = m.M_A[:, 0:3].copy()
        self.T = m.T
        self.dlin = np.diag(m.D_lin)[:, None].copy()
        self.dquad = m.D_quad[:, None].copy()
        self.inv_tau = 1.0 / m.thruster_time_constant
        self.W, self.B, self.inv_h = m.W, m.B, 1.0 / m.height
        self.rg, self.rb = m.r_g, m.r_b

    def __call__(self, X: np.ndarray, F_cmd: np.ndarray, tau_ext: np.ndarray,
                 v_current_ned: np.ndarray) -> np.ndarray:
        m = self.model
        n = m.n_thrusters
        c = np.cos(X[3:6])
        s = np.sin(X[3:6])
        cf, ct, cp = c
        sf, st, sp = s
        nu = X[6:12]
        v1, v2 = nu[0:3], nu[3:6]
        R = np.array([
            [cp * ct, -sp * cf + cp * st * sf, sp * sf + cp * cf * st],
            [sp * ct, cp * cf + sf * st * sp, -cp * sf + st * sp * cf],
            [-st, ct * sf, ct * cf],
        ])  # (3, 3, N)
        Xd = np.empty_like(X)
        Xd[0:3] = np.einsum("ijn,jn->in", R, v1)
        p, q, r = v2
        sq_cr = sf * q + cf * r
        Xd[3] = p + sq_cr * st / ct
        Xd[4] = cf * q - sf * r
        Xd[5] = sq_cr / ct
        vcb = np.einsum("jin,j->in", R, v_current_ned)  # R^T v_c
        nur = nu.copy()
        nur[0:3] -= vcb
        a = self.MRB @ nu
        b = self.MA @ nur
        # C_RB(nu) nu + C_A(nu_r) nu_r = [v2 x (a1 + b1) ; v1 x a1 + vr1 x b1 + v2 x (a2 + b2)]
        left = np.concatenate([v2, v1, nur[0:3], v2, vcb], axis=1)
        right = np.concatenate([a[0:3] + b[0:3], a[0:3], b[0:3], a[3:6] + b[3:6], v2], axis=1)
        cr = _cross_rows(left, right)
        N = X.shape[1]
        rhs = self.T @ X[12:12 + n] + tau_ext - (self.dlin + self.dquad * np.abs(nur)) * nur
        rhs[0:3] -= cr[:, 0:N]
        rhs[3:6] -= cr[:, N:2 * N] + cr[:, 2 * N:3 * N] + cr[:, 3 * N:4 * N]
        rhs += self.MA_v @ cr[:, 4 * N:5 * N]  # M_A nu_c_dot, nu_c_dot = [v_c_b x omega; 0]
        W = self.W
        B = self.B * np.clip(0.5 + X[2] * self.inv_h, 0.0, 1.0)
        WmB = W - B
        gx = self.rg[0] * W - self.rb[0] * B
        gy = self.rg[1] * W - self.rb[1] * B
        gz = self.rg[2] * W - self.rb[2] * B
        ctsf, ctcf = ct * sf, ct * cf
        rhs[0] -= WmB * st
        rhs[1] += WmB * ctsf
        rhs[2] += WmB * ctcf
        rhs[3] -= -gy * ctcf + gz * ctsf
        rhs[4] -= gz * st + gx * ctcf
        rhs[5] -= -gx * ctsf - gy * st
        Xd[6:12] = self.Minv @ rhs
        Xd[12:12 + n] = (np.clip(F_cmd, -m.f_max_neg, m.f_max_pos) - X[12:12 + n]) * self.inv_tau
        return Xd

    def rk4(self, X: np.ndarray, h: float, F_cmd: np.ndarray, tau_ext: np.ndarray,
            v_current_ned: np.ndarray) -> np.ndarray:
        """One RK4 step; X (n_states, N), F_cmd (n_thr, N), tau_ext (6, N) or (6, 1)."""
        k1 = self(X, F_cmd, tau_ext, v_current_ned)
        k2 = self(X + (0.5 * h) * k1, F_cmd, tau_ext, v_current_ned)
        k3 = self(X + (0.5 * h) * k2, F_cmd, tau_ext, v_current_ned)
        k4 = self(X + h * k3, F_cmd, tau_ext, v_current_ned)
        k2 += k3
        k2 *= 2.0
        k1 += k2
        k1 += k4
        k1 *= h / 6.0
        return X + k1
