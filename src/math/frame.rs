//! View frames: the rotation that takes a world direction at a point of an edited volume to the
//! direction its features were trained for. An edit that rotates or deforms content stores one per
//! vertex (a unit quaternion `[x, y, z, w]`), and renders read the colour head's view direction
//! through it, so a turned surface point is shaded for the directions it was seen from in training
//! rather than for directions the renderer never fitted it to.
//!
//! A placement `y = P(x)` with backward map `B = P^-1` has direction map `d_src ∝ J_B d`; its frame
//! is the orthogonal factor `U` of the polar decomposition `J_B = U S` (`S` symmetric positive
//! definite): the local rotation, the stretch left out (a stretch turns directions only slightly,
//! and the colour head's input is a unit direction).

use glam::{DMat3, DQuat, Quat, Vec3};

/// The frame that changes nothing.
pub const IDENTITY_FRAME: [f32; 4] = [0.0, 0.0, 0.0, 1.0];

/// The orthogonal factor `U` of `j = U S` (`det j > 0`), by Higham's iteration
/// `U <- (U + U^-T) / 2` until it moves by less than 1e-9 (frames are stored in f32) (quadratic convergence; at most 30
/// steps). `None` for a singular or orientation-reversing `j`.
pub fn polar_rotation(j: DMat3) -> Option<DMat3> {
    if !(j.determinant() > 0.0) {
        return None;
    }
    let mut u = j;
    for _ in 0..30 {
        let next = (u + u.inverse().transpose()) * 0.5;
        let moved = (next - u).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        u = next;
        if moved < 1e-9 {
            break;
        }
    }
    Some(u)
}

/// The frame of unit quaternion `q`, in the sign with `w >= 0` (`q` and `-q` are one rotation).
pub fn frame_from_quat(q: Quat) -> [f32; 4] {
    (if q.w < 0.0 { -q } else { q }).to_array()
}

/// The unit quaternion `[x, y, z, w]` of rotation matrix `r`, with `w >= 0`.
pub fn frame_of(r: DMat3) -> [f32; 4] {
    frame_from_quat(DQuat::from_mat3(&r).normalize().as_quat())
}

/// The frame applying `first`, then `then` (`then ∘ first`).
pub fn compose_frames(then: [f32; 4], first: [f32; 4]) -> [f32; 4] {
    frame_from_quat((Quat::from_array(then) * Quat::from_array(first)).normalize())
}

/// Whether `q` is the identity rotation (to f32 precision).
#[inline]
pub fn is_identity_frame(q: [f32; 4]) -> bool {
    q[0] == 0.0 && q[1] == 0.0 && q[2] == 0.0
}

/// `q` where it turns, `None` for the identity (what an edit stores nothing for).
#[inline]
pub fn turning(q: [f32; 4]) -> Option<[f32; 4]> {
    (!is_identity_frame(q)).then_some(q)
}

/// `d` rotated by frame `q` (normalised here: trilinear blends of unit quaternions are not unit).
#[inline]
pub fn rotate_by_frame(q: [f32; 4], d: Vec3) -> Vec3 {
    Quat::from_array(q).normalize() * d
}

/// The trilinear blend `sum_k w_k q_k` of 8 corner frames, each turned into the hemisphere of the
/// first (`q` and `-q` are the same rotation, and the blend of a pair of opposite signs would
/// cancel), not normalised.
#[inline]
pub fn blend_frames(q: &[[f32; 4]; 8], w: &[f32; 8]) -> [f32; 4] {
    let mut out = [0.0f32; 4];
    let q0 = q[0];
    for k in 0..8 {
        let dot = q0[0] * q[k][0] + q0[1] * q[k][1] + q0[2] * q[k][2] + q0[3] * q[k][3];
        let s = if dot < 0.0 { -w[k] } else { w[k] };
        for c in 0..4 {
            out[c] = s.mul_add(q[k][c], out[c]);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    #[test]
    fn polar_rotation_recovers_the_rotation_of_a_rotated_stretch() {
        let r = DMat3::from_axis_angle(DVec3::new(0.3, -0.8, 0.5).normalize(), 1.1);
        // a symmetric positive definite stretch
        let a = DMat3::from_cols(DVec3::new(1.4, 0.2, -0.1), DVec3::new(0.2, 0.7, 0.3), DVec3::new(-0.1, 0.3, 1.1));
        let u = polar_rotation(r * a).unwrap();
        assert!((u - r).to_cols_array().iter().all(|v| v.abs() < 1e-10), "{u:?} vs {r:?}");
        assert!(polar_rotation(DMat3::from_diagonal(DVec3::new(1.0, 1.0, -1.0))).is_none(), "a reflection has no rotation factor");
        assert!(polar_rotation(DMat3::ZERO).is_none());
    }

    #[test]
    fn frames_rotate_compose_and_blend() {
        let r = DMat3::from_axis_angle(DVec3::Z, std::f64::consts::FRAC_PI_2);
        let q = frame_of(r);
        let d = rotate_by_frame(q, Vec3::X);
        assert!((d - Vec3::Y).length() < 1e-6, "{d}");
        // two quarter turns about z: a half turn
        let h = compose_frames(q, q);
        assert!((rotate_by_frame(h, Vec3::X) + Vec3::X).length() < 1e-6);
        assert!(is_identity_frame(frame_of(DMat3::IDENTITY)));
        // a blend of one frame with itself at opposite signs is that frame, not zero
        let neg = q.map(|v| -v);
        let b = blend_frames(&[q, neg, q, neg, q, neg, q, neg], &[0.125; 8]);
        assert!((rotate_by_frame(b, Vec3::X) - Vec3::Y).length() < 1e-6, "{b:?}");
    }
}
