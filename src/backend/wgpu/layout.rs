//! Rust mirrors of the WGSL structs in `shaders/lib/params.wgsl`, byte for byte (`#[repr(C)]`, only
//! 4-byte scalars and `vec4`s, so WGSL's uniform and storage layouts equal C's). The test
//! `gpu_shaders::uniform_layouts_match_naga` compares every field offset and the size with naga's
//! layout of the composed shaders.

use bytemuck::{Pod, Zeroable};

/// Cells per axis of one coarse block of the WGSL march's two-level skip (`OCC_COARSE`).
pub const OCC_COARSE: usize = 8;

/// The uniform block of every kernel (`struct Params`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuParams {
    pub box_min: [f32; 4],
    pub box_max: [f32; 4],
    pub box_size: [f32; 4],
    pub grid_per_world: [f32; 4],
    /// Occupancy cells per world unit (`Occupancy::cell_scale`); the coarse block is the cell / `OCC_COARSE`.
    pub occ_scale_fine: [f32; 4],
    pub res: u32,
    pub occ_cells: u32,
    pub occ_coarse: u32,
    pub new_res: u32,
    pub n_rays: u32,
    pub n_items: u32,
    pub max_samples: u32,
    pub view_dependent: u32,
    pub dt: f32,
    pub loss_kind: u32,
    pub inv_rays: f32,
    pub upsample_scale: f32,
    pub row_width: u32,
    pub sparse: u32,
    pub n_tiles: u32,
    pub tile: u32,
    pub lr_c1: f32,
    pub c2: f32,
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    pub ray_base: u32,
    pub accumulate: u32,
    /// `AlphaBlend` of the loss: 0 Srgb, 1 Linear.
    pub blend: u32,
    /// A contracted volume's inner box (`Contraction`), `w` the shell thickness `k`.
    pub inner_min: [f32; 4],
    /// `w`: the far shell's normalised contracted radius (`Marcher::far_radius`).
    pub inner_max: [f32; 4],
    /// 1 for a contracted volume.
    pub contracted: u32,
    /// 1: end each contracted ray with the sky sample.
    pub sky: u32,
    /// Contracted marches leave out shell samples beyond this normalised radius.
    pub within: f32,
    /// Training: the shell penalty's weight (`shell_opacity / rays`), 0 for a bounded volume.
    pub shell_penalty: f32,
    /// Training: 1 when each ray carries its image's colour correction (`targets`: the target,
    /// then the 12 values in 3 vec4s) and `composite_loss` writes the correction's gradient
    /// (`ray_out[2 n + 3 r ..]`, 3 vec4s per ray).
    pub colour: u32,
    /// Training: the distortion loss's weight over the batch's rays (`distortion / rays`, 0: off),
    /// and its units (`render::pipeline::DistortionLoss`): `s` per grid unit and each sample's span.
    pub distortion: f32,
    pub dist_s_per_grid: f32,
    pub dist_ds: f32,
    /// Renders: 1 when the volume carries view frames (`GridView::frames`, binding 7 of the render kernel).
    pub frames: u32,
    /// Training: the opacity term's weight `v` (`TrainBackground::Expected`; 0: off).
    pub opacity_weight: f32,
    /// Training: the shell penalty's sky gate `f + (1 - f) T_sky^p` (`render::pipeline::ChunkWork`):
    /// the power `p` (0: no gate) and the floor `f`.
    pub shell_sky_power: f32,
    pub shell_sky_floor: f32,
    /// Training: 1 when the distortion loss takes the sky sample into its pair sums (`DistortionLoss::sky`).
    pub dist_sky: u32,
    pub pad1: u32,
    pub pad2: u32,
    pub pad3: u32,
}

/// A ray as uploaded (`struct Ray`): `origin.w` = jitter, `dir.w` = camera z per unit t, `bg.xyz`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuRay {
    pub origin: [f32; 4],
    pub dir: [f32; 4],
    pub bg: [f32; 4],
}

/// `(field name, byte offset)` of every field of a mirror, in declaration order, and its size.
pub fn params_fields() -> (Vec<(&'static str, usize)>, usize) {
    macro_rules! fields {
        ($t:ty; $($f:ident),*) => { vec![$((stringify!($f), std::mem::offset_of!($t, $f))),*] };
    }
    (
        fields!(GpuParams; box_min, box_max, box_size, grid_per_world, occ_scale_fine, res, occ_cells, occ_coarse, new_res, n_rays, n_items, max_samples, view_dependent, dt, loss_kind, inv_rays, upsample_scale, row_width, sparse, n_tiles, tile, lr_c1, c2, beta1, beta2, eps, ray_base, accumulate, blend, inner_min, inner_max, contracted, sky, within, shell_penalty, colour, distortion, dist_s_per_grid, dist_ds, frames, opacity_weight, shell_sky_power, shell_sky_floor, dist_sky, pad1, pad2, pad3),
        std::mem::size_of::<GpuParams>(),
    )
}

/// As [`params_fields`] for [`GpuRay`].
pub fn ray_fields() -> (Vec<(&'static str, usize)>, usize) {
    (
        vec![("origin", std::mem::offset_of!(GpuRay, origin)), ("dir", std::mem::offset_of!(GpuRay, dir)), ("bg", std::mem::offset_of!(GpuRay, bg))],
        std::mem::size_of::<GpuRay>(),
    )
}

/// Offsets (in f32) of one sample's record in the training activation buffer `act`: the layer
/// inputs and output deltas the weight-gradient kernels read.
pub mod act {
    use crate::math::sh::SH_COEFFS;
    use crate::renderer::{COLOR_HIDDEN, FEATURES, GEO, HIDDEN};
    pub const FEAT: usize = 0;
    pub const H1: usize = FEAT + FEATURES;
    pub const G: usize = H1 + HIDDEN;
    pub const SH: usize = G + GEO;
    pub const H3: usize = SH + SH_COEFFS;
    pub const DZ4: usize = H3 + COLOR_HIDDEN;
    pub const DH3: usize = DZ4 + 4;
    pub const DG: usize = DH3 + COLOR_HIDDEN;
    pub const DH1: usize = DG + GEO;
    pub const STRIDE: usize = DH1 + HIDDEN;
    // the weight-gradient kernel reads deltas and records as vec4s
    const _: () = assert!(DZ4.is_multiple_of(4) && DH3.is_multiple_of(4) && DG.is_multiple_of(4) && DH1.is_multiple_of(4) && STRIDE.is_multiple_of(4));
}
