//! THE SPEC: pure scalar functions with their derivatives. Every kernel (CPU, and WGSL later) mirrors
//! these by name and is tested against them. All functions are generic over [`Real`] so the same code
//! runs in f32 (speed) and f64 (finite-difference gradient checks).

pub mod activation;
pub mod composite;
pub mod ray_box;
pub mod sh;
pub mod srgb;
pub mod trilinear;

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
