//! THE SPEC: pure scalar functions with their derivatives. Every kernel (CPU, and WGSL later) mirrors
//! these by name and is tested against them. All functions are generic over [`Real`] so the same code
//! runs in f32 (speed) and f64 (finite-difference gradient checks).

pub mod adam;
pub mod activation;
pub mod bernstein;
pub mod blend;
pub mod colour;
pub mod composite;
pub mod contract;
pub mod distortion;
pub mod frame;
pub mod hash;
pub mod ray_box;
pub mod sh;
pub mod srgb;
pub mod trilinear;

/// Largest magnitude a stored feature or renderer parameter may have. Within it the renderer MLP
/// cannot overflow f32 for any input (|h1| <= 1.6e9, |g| <= 5e14, |h3| <= 8e19, logits <= 5e25), so
/// rendering and its gradients stay finite. Trained values are O(1-10); files beyond it are refused
/// on read and on write, and training that drives a value past it stops as diverged.
pub const VALUE_ABS_MAX: f32 = 1e4;

/// Index and value of the first entry that is non-finite or beyond [`VALUE_ABS_MAX`].
pub fn first_out_of_range(values: &[f32]) -> Option<(usize, f32)> {
    values.iter().position(|v| !(v.abs() <= VALUE_ABS_MAX)).map(|i| (i, values[i]))
}

/// Floating-point scalar used by the math and the kernels (f32 or f64).
pub trait Real: num_traits::Float + std::iter::Sum + std::fmt::Debug + Default + Send + Sync + 'static {
    /// Lossy conversion from f64 constants.
    fn c(x: f64) -> Self;
}
impl Real for f32 {
    #[inline(always)]
    fn c(x: f64) -> Self {
        x as f32
    }
}
impl Real for f64 {
    #[inline(always)]
    fn c(x: f64) -> Self {
        x
    }
}
