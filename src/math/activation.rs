//! Activations and their derivatives.
//!
//! Density uses a **truncated exponential**: `sigma = exp(min(x, DENSITY_X_MAX))`, so the forward
//! never overflows (sigma <= e^15 ~ 3.3e6 per unit length) and underflows gracefully to 0 for very
//! negative inputs. Its gradient is `exp(min(x, DENSITY_X_MAX))` everywhere (straight-through beyond
//! the clamp), so a saturated sample can still be pulled back down. Tested at +-1e4.

use super::Real;

/// Inputs above this are clamped before the exponential: `e^15 ~ 3.27e6`.
pub const DENSITY_X_MAX: f64 = 15.0;

/// `sigma = exp(min(x, X_MAX))`.
#[inline(always)]
pub fn density_activation<T: Real>(x: T) -> T {
    x.min(T::c(DENSITY_X_MAX)).exp()
}

/// d sigma / d x, clamped: `exp(min(x, X_MAX))`.
#[inline(always)]
pub fn density_activation_grad<T: Real>(x: T) -> T {
    x.min(T::c(DENSITY_X_MAX)).exp()
}

/// Logistic sigmoid, stable for any finite input.
#[inline(always)]
pub fn sigmoid<T: Real>(x: T) -> T {
    if x >= T::zero() {
        T::one() / (T::one() + (-x).exp())
    } else {
        let e = x.exp();
        e / (T::one() + e)
    }
}

/// d sigmoid / dx expressed through the output `s = sigmoid(x)`: `s (1 - s)`.
#[inline(always)]
pub fn sigmoid_grad_from_output<T: Real>(s: T) -> T {
    s * (T::one() - s)
}

/// `max(x, 0)`.
#[inline(always)]
pub fn relu<T: Real>(x: T) -> T {
    x.max(T::zero())
}

/// d relu / dx expressed through the output `y = relu(x)`: 1 where `y > 0`, else 0.
#[inline(always)]
pub fn relu_grad_from_output<T: Real>(y: T) -> T {
    if y > T::zero() { T::one() } else { T::zero() }
}

/// Softplus `ln(1 + e^x)`, stable: `max(x,0) + ln1p(e^-|x|)`.
#[inline(always)]
pub fn softplus<T: Real>(x: T) -> T {
    x.max(T::zero()) + (-x.abs()).exp().ln_1p()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fd(f: impl Fn(f64) -> f64, x: f64) -> f64 {
        let h = 1e-6 * (1.0 + x.abs());
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    #[test]
    fn density_is_finite_at_extremes() {
        for x in [-1e4f32, -100.0, -1.0, 0.0, 1.0, 14.9, 15.0, 100.0, 1e4, f32::MAX, -f32::MAX] {
            let s = density_activation(x);
            let g = density_activation_grad(x);
            assert!(s.is_finite() && s >= 0.0, "sigma({x}) = {s}");
            assert!(g.is_finite() && g >= 0.0, "grad({x}) = {g}");
        }
        assert_eq!(density_activation(1e4f32), (15.0f32).exp());
        assert_eq!(density_activation(-1e4f32), 0.0);
    }

    #[test]
    fn density_gradient_matches_fd_below_clamp() {
        for x in [-5.0, -1.0, 0.0, 0.5, 3.0, 14.0] {
            let g = density_activation_grad(x);
            let n = fd(density_activation::<f64>, x);
            assert!((g - n).abs() <= 1e-6 * g.abs().max(1.0), "x={x}: {g} vs {n}");
        }
    }

    #[test]
    fn sigmoid_and_softplus_are_stable() {
        for x in [-1e4f32, -50.0, 0.0, 50.0, 1e4] {
            assert!(sigmoid(x).is_finite());
            assert!(softplus(x).is_finite());
        }
        assert_eq!(sigmoid(0.0f64), 0.5);
        assert!((softplus(0.0f64) - 2f64.ln()).abs() < 1e-15);
        for x in [-3.0, -0.2, 0.0, 1.7] {
            let s = sigmoid(x);
            assert!((sigmoid_grad_from_output(s) - fd(sigmoid::<f64>, x)).abs() < 1e-8);
        }
    }
}
