//! The analytic deformations in closed form, in f64: forward map `D(p)`, its Jacobian
//! `J = dD/dp` (3x3, column `k` = `dD/dp_k`) and the backward map `D^-1(q)`.
//!
//! Each forward map is written `D(p) = p + delta(p)` with `delta` computed so that it is exactly
//! zero for a zero amount (identity matrix, zero angle, zero rate): a zero deformation returns its
//! input bit for bit.
//!
//! Frames: `a` the unit axis, `c` the pivot, `v = p - c`, `t = a.v` (signed distance along the
//! axis), `v_perp = v - t a`.

use glam::{DMat3, DVec3};

/// `p + (M - I)(p - c) + translate`; backward `c + M^-1 (q - c - translate)`; `J = M`.
#[derive(Clone, Debug, PartialEq)]
pub struct Affine {
    pub m: DMat3,
    pub m_minus_i: DMat3,
    pub m_inv: DMat3,
    pub c: DVec3,
    pub translate: DVec3,
}

impl Affine {
    pub fn new(m: DMat3, translate: DVec3, c: DVec3) -> Self {
        Self { m, m_minus_i: m - DMat3::IDENTITY, m_inv: m.inverse(), c, translate }
    }
    pub fn forward(&self, p: DVec3) -> DVec3 {
        p + (self.m_minus_i * (p - self.c) + self.translate)
    }
    pub fn backward(&self, q: DVec3) -> DVec3 {
        self.c + self.m_inv * (q - self.c - self.translate)
    }
    pub fn jacobian(&self, _p: DVec3) -> DMat3 {
        self.m
    }
}

/// Rotation about the axis line by `phi = k t` (`k` radians per unit):
/// `D(p) = p + (cos phi - 1) v_perp + sin phi (a x v)` (Rodrigues); `J = R + k (a x R v) a^T`,
/// `det J = 1`; `t` is preserved, so `D^-1` is the twist by `-k`.
#[derive(Clone, Debug, PartialEq)]
pub struct Twist {
    pub a: DVec3,
    pub c: DVec3,
    pub k: f64,
}

impl Twist {
    fn rotate(&self, p: DVec3, k: f64) -> DVec3 {
        let v = p - self.c;
        let t = self.a.dot(v);
        let (s, co) = (k * t).sin_cos();
        p + ((co - 1.0) * (v - t * self.a) + s * self.a.cross(v))
    }
    pub fn forward(&self, p: DVec3) -> DVec3 {
        self.rotate(p, self.k)
    }
    pub fn backward(&self, q: DVec3) -> DVec3 {
        self.rotate(q, -self.k)
    }
    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        let v = p - self.c;
        let phi = self.k * self.a.dot(v);
        let r = DMat3::from_axis_angle(self.a, phi);
        r + outer(self.k * self.a.cross(r * v), self.a)
    }
}

/// `sin(x) / x` (1 at 0).
fn sinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        1.0 - x * x / 6.0
    } else {
        x.sin() / x
    }
}

/// `(1 - cos x) / x = 2 sin^2(x/2) / x` (0 at 0).
fn versinc(x: f64) -> f64 {
    if x.abs() < 1e-4 {
        0.5 * x
    } else {
        let h = (0.5 * x).sin();
        2.0 * h * h / x
    }
}

/// `u v^T`.
fn outer(u: DVec3, v: DVec3) -> DMat3 {
    DMat3::from_cols(u * v.x, u * v.y, u * v.z)
}

/// Barr's bend of the span `0 <= t <= length` by the angle `theta >= 0` (radians) towards the unit
/// `d` (perpendicular to `a`), curvature `kappa = theta / length`, radius `R = 1 / kappa`. With
/// `u = d.v`, `t_c = clamp(t, 0, length)`, `e = t - t_c` and `phi = kappa t_c`:
///
/// `t' = t_c sinc(phi) - u sin(phi) + e cos(phi)`, `u' = t_c versinc(phi) + u cos(phi) + e sin(phi)`
///
/// (`sinc(phi) t_c = sin(phi) / kappa`, `versinc(phi) t_c = (1 - cos phi) / kappa`): the span goes
/// onto arcs about the centre of curvature `C = c + R d`, what lies before it stays put, what lies
/// after it follows the end tangent rigidly. Continuous everywhere (its Jacobian jumps at the span's
/// ends off the axis line); `det J = 1 - kappa u` in the span (it folds at `u >= R`), 1 outside.
#[derive(Clone, Debug, PartialEq)]
pub struct Bend {
    pub a: DVec3,
    pub d: DVec3,
    pub c: DVec3,
    pub theta: f64,
    pub length: f64,
}

impl Bend {
    /// From a user's numbers: `toward` made perpendicular to the axis; a negative angle bends
    /// towards `-toward`.
    pub fn new(a: DVec3, toward: DVec3, c: DVec3, degrees: f64, length: f64) -> Self {
        let a = a.normalize();
        let d = (toward - a * a.dot(toward)).normalize();
        let (d, theta) = if degrees < 0.0 { (-d, -degrees.to_radians()) } else { (d, degrees.to_radians()) };
        Self { a, d, c, theta, length }
    }

    fn kappa(&self) -> f64 {
        self.theta / self.length
    }

    pub fn forward(&self, p: DVec3) -> DVec3 {
        let v = p - self.c;
        let (t, u) = (self.a.dot(v), self.d.dot(v));
        let tc = t.clamp(0.0, self.length);
        let e = t - tc;
        let phi = self.kappa() * tc;
        let (s, co) = phi.sin_cos();
        let da = tc * (sinc(phi) - 1.0) - u * s + e * (co - 1.0);
        let dd = tc * versinc(phi) + u * (co - 1.0) + e * s;
        p + (da * self.a + dd * self.d)
    }

    /// `det J` at `p`: `1 - kappa u` in the span, 1 outside.
    pub fn det(&self, p: DVec3) -> f64 {
        let v = p - self.c;
        let t = self.a.dot(v);
        if (0.0..=self.length).contains(&t) { 1.0 - self.kappa() * self.d.dot(v) } else { 1.0 }
    }

    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        let v = p - self.c;
        let (t, u) = (self.a.dot(v), self.d.dot(v));
        let k = self.kappa();
        let phi = k * t.clamp(0.0, self.length);
        let (s, co) = phi.sin_cos();
        let g = if (0.0..=self.length).contains(&t) { 1.0 - k * u } else { 1.0 };
        // d(t', u') / d(t, u)
        let (at, au, dt, du) = (g * co, -s, g * s, co);
        DMat3::IDENTITY + outer(self.a, self.a) * (at - 1.0) + outer(self.a, self.d) * au + outer(self.d, self.a) * dt + outer(self.d, self.d) * (du - 1.0)
    }

    /// The preimage of `q`, classified by its angle `psi` about the centre of curvature in the
    /// `(a, d)` plane: `psi < 0` before the span, `0 <= psi <= theta` in it, beyond it after.
    pub fn backward(&self, q: DVec3) -> DVec3 {
        if self.theta == 0.0 {
            return q;
        }
        let r = 1.0 / self.kappa();
        let v = q - self.c;
        let (tq, uq) = (self.a.dot(v), self.d.dot(v));
        let psi = tq.atan2(r - uq);
        let (t, u) = if psi < 0.0 {
            (tq, uq)
        } else if psi <= self.theta {
            (psi * r, r - tq.hypot(r - uq))
        } else {
            let (s, co) = self.theta.sin_cos();
            let (ot, ou) = (r * s, r * (1.0 - co));
            let (rt, ru) = (tq - ot, uq - ou);
            (self.length + rt * co + ru * s, -rt * s + ru * co)
        };
        q + ((t - tq) * self.a + (u - uq) * self.d)
    }
}

/// The cross-section scaled by `s(t) = 1 + rate t`: `D(p) = p + rate t v_perp`;
/// `J = I + rate (v_perp a^T + t (I - a a^T))`, `det J = s^2`; `D^-1(q) = q + (1/s - 1) q_perp`
/// (`t` is preserved), defined where `s > 0`.
#[derive(Clone, Debug, PartialEq)]
pub struct Taper {
    pub a: DVec3,
    pub c: DVec3,
    pub rate: f64,
}

impl Taper {
    pub fn scale_at(&self, p: DVec3) -> f64 {
        1.0 + self.rate * self.a.dot(p - self.c)
    }
    pub fn forward(&self, p: DVec3) -> DVec3 {
        let v = p - self.c;
        let t = self.a.dot(v);
        p + self.rate * t * (v - t * self.a)
    }
    /// `None` where `s(t) <= 0` (no point maps there).
    pub fn backward(&self, q: DVec3) -> Option<DVec3> {
        let v = q - self.c;
        let t = self.a.dot(v);
        let s = 1.0 + self.rate * t;
        (s > 0.0).then(|| q + (1.0 / s - 1.0) * (v - t * self.a))
    }
    pub fn jacobian(&self, p: DVec3) -> DMat3 {
        let v = p - self.c;
        let t = self.a.dot(v);
        let perp = v - t * self.a;
        DMat3::IDENTITY + (outer(perp, self.a) + (DMat3::IDENTITY - outer(self.a, self.a)) * t) * self.rate
    }
}
