//! Real spherical harmonics up to degree 3 (16 coefficients) of a unit direction, the view-direction
//! encoding of the colour head. Constants as in the graphics literature (Sloan, "Stupid SH tricks").

use super::Real;

/// Number of SH coefficients used (degree 0..=3).
pub const SH_COEFFS: usize = 16;

/// `Y_lm(d)` for `l = 0..=3`, `d` a unit vector (x, y, z).
#[inline]
pub fn sh_encode<T: Real>(d: [T; 3]) -> [T; SH_COEFFS] {
    let (x, y, z) = (d[0], d[1], d[2]);
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let c = T::c;
    [
        c(0.28209479177387814),
        c(-0.48860251190291987) * y,
        c(0.48860251190291987) * z,
        c(-0.48860251190291987) * x,
        c(1.0925484305920792) * x * y,
        c(-1.0925484305920792) * y * z,
        c(0.946_174_695_757_56) * zz - c(0.315_391_565_252_52),
        c(-1.0925484305920792) * x * z,
        c(0.546_274_215_296_039_6) * (xx - yy),
        c(0.590_043_589_926_643_5) * y * (c(-3.0) * xx + yy),
        c(2.890_611_442_640_554) * x * y * z,
        c(0.457_045_799_464_465_7) * y * (c(1.0) - c(5.0) * zz),
        c(0.3731763325901154) * z * (c(5.0) * zz - c(3.0)),
        c(0.457_045_799_464_465_7) * x * (c(1.0) - c(5.0) * zz),
        c(1.445_305_721_320_277) * z * (xx - yy),
        c(0.590_043_589_926_643_5) * x * (c(3.0) * yy - xx),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Orthonormality on the sphere, by Monte Carlo-free quadrature (Fibonacci lattice).
    #[test]
    fn orthonormal_on_sphere() {
        let n = 20000;
        let mut g = [[0.0f64; SH_COEFFS]; SH_COEFFS];
        let ga = std::f64::consts::PI * (3.0 - 5f64.sqrt());
        for i in 0..n {
            let z = 1.0 - 2.0 * (i as f64 + 0.5) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let ph = ga * i as f64;
            let y = sh_encode([r * ph.cos(), r * ph.sin(), z]);
            for a in 0..SH_COEFFS {
                for b in 0..SH_COEFFS {
                    g[a][b] += y[a] * y[b] * 4.0 * std::f64::consts::PI / n as f64;
                }
            }
        }
        for a in 0..SH_COEFFS {
            for b in 0..SH_COEFFS {
                let e = if a == b { 1.0 } else { 0.0 };
                assert!((g[a][b] - e).abs() < 2e-3, "({a},{b}) = {}", g[a][b]);
            }
        }
    }
}
