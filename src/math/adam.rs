//! Adam's hyperparameters (Kingma & Ba), shared by the CPU optimiser (`train::adam`) and the WGSL
//! kernel (`shaders/adam.wgsl`): `m <- b1 m + (1-b1) g`, `v <- b2 v + (1-b2) g^2`,
//! `p <- p - lr * (m / (1-b1^t)) / (sqrt(v / (1-b2^t)) + eps)`.

/// The moments' decay rates and the denominator's floor.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdamParams {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
}

impl Default for AdamParams {
    fn default() -> Self {
        Self { beta1: 0.9, beta2: 0.99, eps: 1e-10 }
    }
}
