//! The CPU backend: the reference implementation (`src/render`, `src/renderer`, `src/train`), on all
//! cores through rayon. Nothing to set up; listed for symmetry with the wgpu backend.

/// What `cnerf info --backends` prints for the CPU backend.
pub fn describe() -> String {
    format!("cpu: {} threads (reference implementation)", rayon::current_num_threads())
}
