//! Ray / axis-aligned box intersection by the slab test.
//!
//! For `p(t) = o + t d`, each axis gives `t = (b - o) / d`; IEEE division makes a zero component of `d`
//! yield `+-inf`. A zero component is handled by the slab's own definition: the axis constrains
//! nothing when the origin lies in the closed slab `[min, max]`, and the ray misses otherwise; this
//! also covers an origin exactly on a face plane (where `0 * inf` would give NaN).

use super::Real;

/// Interval `[t_enter, t_exit]` of the ray inside the box, clipped to `t >= t_min`; `None` if it misses.
#[inline]
pub fn ray_box_interval<T: Real>(origin: [T; 3], dir: [T; 3], box_min: [T; 3], box_max: [T; 3], t_min: T) -> Option<(T, T)> {
    let mut t0 = t_min;
    let mut t1 = T::infinity();
    for a in 0..3 {
        if dir[a] == T::zero() {
            if origin[a] < box_min[a] || origin[a] > box_max[a] {
                return None;
            }
            continue;
        }
        let inv = T::one() / dir[a];
        let ta = (box_min[a] - origin[a]) * inv;
        let tb = (box_max[a] - origin[a]) * inv;
        let (lo, hi) = if ta <= tb { (ta, tb) } else { (tb, ta) };
        t0 = t0.max(lo);
        t1 = t1.min(hi);
    }
    if t0 <= t1 && t1.is_finite() {
        Some((t0, t1))
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    const LO: [f64; 3] = [-1.0; 3];
    const HI: [f64; 3] = [1.0; 3];

    #[test]
    fn hits_misses_and_inside() {
        assert_eq!(ray_box_interval([0.0, 0.0, 5.0], [0.0, 0.0, -1.0], LO, HI, 0.0), Some((4.0, 6.0)));
        assert_eq!(ray_box_interval([0.0, 3.0, 5.0], [0.0, 0.0, -1.0], LO, HI, 0.0), None);
        assert_eq!(ray_box_interval([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], LO, HI, 0.0), Some((0.0, 1.0)));
        // pointing away
        assert_eq!(ray_box_interval([0.0, 0.0, 5.0], [0.0, 0.0, 1.0], LO, HI, 0.0), None);
    }

    #[test]
    fn parallel_on_face_plane_is_finite() {
        // origin on the plane y = 1, moving along x: grazes the face
        let r = ray_box_interval([-5.0, 1.0, 0.0], [1.0, 0.0, 0.0], LO, HI, 0.0);
        assert_eq!(r, Some((4.0, 6.0)));
        // corner graze
        let r = ray_box_interval([-2.0, -2.0, 1.0], [1.0, 1.0, 0.0], LO, HI, 0.0).unwrap();
        assert!((r.0 - 1.0).abs() < 1e-12 && (r.1 - 3.0).abs() < 1e-12);
    }
}
