//! The WGSL kernels (one per file in `shaders/`, entry point `main`) and how each module is
//! composed: a prelude generated from the Rust constants (widths, the parameter [`Layout`],
//! `T_MIN`, ...) + the `shaders/lib/` helpers the kernel uses + the kernel itself.

use super::layout::act;
use crate::math::activation::DENSITY_X_MAX;
use crate::math::composite::T_MIN;
use crate::math::sh::SH_COEFFS;
use crate::renderer::{Layout, COLOR_HIDDEN, FEATURES, GEO, HIDDEN};

/// Invocations per workgroup of the per-ray / per-sample kernels.
pub const WG: u32 = 64;
/// Invocations per workgroup of the scan and weight-gradient kernels.
pub const REDUCE_WG: u32 = 256;

/// A per-ray count marking a march loop the adapter cut short (see `shaders/lib/mlp.wgsl`).
pub const CUT_COUNT: u32 = 0x4000_0000;

/// The vec4 code in shaders/lib/{mlp,grid}.wgsl is written for these MLP widths and any feature
/// width that is a multiple of 4 (`FEAT4` vec4s, the `Feature` type).
pub const WIDTHS_SUPPORTED: bool = FEATURES.is_multiple_of(4) && HIDDEN == 32 && GEO == 16 && COLOR_HIDDEN == 64 && SH_COEFFS == 16;

/// Every kernel (closed set).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Kernel {
    Render,
    MarchCount,
    ScanOffsets,
    MarchFill,
    MlpForward,
    CompositeLoss,
    MlpBackward,
    WeightGradPartial,
    WeightGradReduce,
    /// Gradient scatter with native `atomic<f32>` adds (needs SHADER_FLOAT32_ATOMIC).
    ScatterAddNative,
    /// Gradient scatter with a compare-and-swap loop.
    ScatterAddCas,
    Adam,
    Upsample,
    DensityAtPoints,
}

const ALL_LIBS: &[(&str, &str)] = &[
    ("params", include_str!("../../../shaders/lib/params.wgsl")),
    ("activation", include_str!("../../../shaders/lib/activation.wgsl")),
    ("composite", include_str!("../../../shaders/lib/composite.wgsl")),
    ("trilinear", include_str!("../../../shaders/lib/trilinear.wgsl")),
    ("ray_box", include_str!("../../../shaders/lib/ray_box.wgsl")),
    ("sh", include_str!("../../../shaders/lib/sh.wgsl")),
    ("srgb", include_str!("../../../shaders/lib/srgb.wgsl")),
    ("blend", include_str!("../../../shaders/lib/blend.wgsl")),
    ("colour", include_str!("../../../shaders/lib/colour.wgsl")),
    ("grid", include_str!("../../../shaders/lib/grid.wgsl")),
    ("contract", include_str!("../../../shaders/lib/contract.wgsl")),
    ("march", include_str!("../../../shaders/lib/march.wgsl")),
    ("mlp", include_str!("../../../shaders/lib/mlp.wgsl")),
    ("atomic_add_native", include_str!("../../../shaders/lib/atomic_add_native.wgsl")),
    ("atomic_add_cas", include_str!("../../../shaders/lib/atomic_add_cas.wgsl")),
];

impl Kernel {
    pub const ALL: [Kernel; 14] = [
        Kernel::Render,
        Kernel::MarchCount,
        Kernel::ScanOffsets,
        Kernel::MarchFill,
        Kernel::MlpForward,
        Kernel::CompositeLoss,
        Kernel::MlpBackward,
        Kernel::WeightGradPartial,
        Kernel::WeightGradReduce,
        Kernel::ScatterAddNative,
        Kernel::ScatterAddCas,
        Kernel::Adam,
        Kernel::Upsample,
        Kernel::DensityAtPoints,
    ];

    /// The kernel's file under `shaders/`.
    pub fn file(self) -> &'static str {
        match self {
            Kernel::Render => "render.wgsl",
            Kernel::MarchCount => "march_count.wgsl",
            Kernel::ScanOffsets => "scan_offsets.wgsl",
            Kernel::MarchFill => "march_fill.wgsl",
            Kernel::MlpForward => "mlp_forward.wgsl",
            Kernel::CompositeLoss => "composite_loss.wgsl",
            Kernel::MlpBackward => "mlp_backward.wgsl",
            Kernel::WeightGradPartial => "weight_grad_partial.wgsl",
            Kernel::WeightGradReduce => "weight_grad_reduce.wgsl",
            Kernel::ScatterAddNative | Kernel::ScatterAddCas => "scatter_add.wgsl",
            Kernel::Adam => "adam.wgsl",
            Kernel::Upsample => "upsample.wgsl",
            Kernel::DensityAtPoints => "density_at_points.wgsl",
        }
    }

    fn source(self) -> &'static str {
        match self {
            Kernel::Render => include_str!("../../../shaders/render.wgsl"),
            Kernel::MarchCount => include_str!("../../../shaders/march_count.wgsl"),
            Kernel::ScanOffsets => include_str!("../../../shaders/scan_offsets.wgsl"),
            Kernel::MarchFill => include_str!("../../../shaders/march_fill.wgsl"),
            Kernel::MlpForward => include_str!("../../../shaders/mlp_forward.wgsl"),
            Kernel::CompositeLoss => include_str!("../../../shaders/composite_loss.wgsl"),
            Kernel::MlpBackward => include_str!("../../../shaders/mlp_backward.wgsl"),
            Kernel::WeightGradPartial => include_str!("../../../shaders/weight_grad_partial.wgsl"),
            Kernel::WeightGradReduce => include_str!("../../../shaders/weight_grad_reduce.wgsl"),
            Kernel::ScatterAddNative | Kernel::ScatterAddCas => include_str!("../../../shaders/scatter_add.wgsl"),
            Kernel::Adam => include_str!("../../../shaders/adam.wgsl"),
            Kernel::Upsample => include_str!("../../../shaders/upsample.wgsl"),
            Kernel::DensityAtPoints => include_str!("../../../shaders/density_at_points.wgsl"),
        }
    }

    /// The `shaders/lib/` helpers the kernel uses.
    pub fn libs(self) -> &'static [&'static str] {
        const MARCH: &[&str] = &["params", "activation", "composite", "trilinear", "ray_box", "sh", "grid", "contract", "march", "mlp"];
        match self {
            Kernel::Render | Kernel::MarchCount | Kernel::MarchFill => MARCH,
            Kernel::MlpForward => &["params", "activation", "trilinear", "sh", "grid", "mlp"],
            Kernel::CompositeLoss => &["params", "composite", "srgb", "blend", "colour"],
            Kernel::MlpBackward => &["params", "activation", "mlp"],
            Kernel::ScanOffsets | Kernel::WeightGradPartial | Kernel::WeightGradReduce | Kernel::Adam => &["params"],
            Kernel::ScatterAddNative => &["params", "trilinear", "atomic_add_native"],
            Kernel::ScatterAddCas => &["params", "trilinear", "atomic_add_cas"],
            Kernel::Upsample => &["params", "trilinear", "grid"],
            Kernel::DensityAtPoints => &["params", "activation", "trilinear", "grid", "mlp"],
        }
    }

    /// Whether the module needs `atomic<f32>` (SHADER_FLOAT32_ATOMIC).
    pub fn needs_float_atomics(self) -> bool {
        self == Kernel::ScatterAddNative
    }
}

/// Constants shared by every module, generated from the Rust definitions.
pub fn prelude() -> String {
    let l = Layout::new();
    let mut s = String::from("// generated by src/backend/wgpu/shaders.rs from the Rust constants\n");
    let u = |s: &mut String, name: &str, v: usize| s.push_str(&format!("const {name}: u32 = {v}u;\n"));
    u(&mut s, "FEATURES", FEATURES);
    u(&mut s, "FEAT4", FEATURES / 4);
    s.push_str("alias Feature = array<vec4<f32>, FEAT4>;\n");
    u(&mut s, "HIDDEN", HIDDEN);
    u(&mut s, "GEO", GEO);
    u(&mut s, "COLOR_HIDDEN", COLOR_HIDDEN);
    u(&mut s, "SH_COEFFS", SH_COEFFS);
    u(&mut s, "N_PARAMS", l.total);
    for (name, range, _) in l.blocks() {
        u(&mut s, &format!("OFF_{}", name.to_ascii_uppercase()), range.start);
    }
    // WT4 (lib/mlp.wgsl): the flat layout as vec4s, then W4 with rows padded to vec4
    for (name, range, _) in l.blocks() {
        assert!(range.start % 4 == 0, "parameter block {name} must start on a multiple of 4 for the vec4 weight layout");
        u(&mut s, &format!("V_{}", name.to_ascii_uppercase()), range.start / 4);
    }
    let w4p = l.total.div_ceil(4);
    u(&mut s, "V_W4P", w4p);
    u(&mut s, "WT4_LEN", w4p + COLOR_HIDDEN);
    u(&mut s, "CUT_COUNT", CUT_COUNT as usize);
    u(&mut s, "WG", WG as usize);
    u(&mut s, "REDUCE_WG", REDUCE_WG as usize);
    u(&mut s, "OCC_COARSE", super::layout::OCC_COARSE);
    for (name, v) in [("FEAT", act::FEAT), ("H1", act::H1), ("G", act::G), ("SH", act::SH), ("H3", act::H3), ("DZ4", act::DZ4), ("DH3", act::DH3), ("DG", act::DG), ("DH1", act::DH1), ("STRIDE", act::STRIDE)] {
        u(&mut s, &format!("ACT_{name}"), v);
    }
    s.push_str(&format!("const T_MIN: f32 = {:?};\n", T_MIN as f32));
    s.push_str(&format!("const DENSITY_X_MAX: f32 = {:?};\n", DENSITY_X_MAX as f32));
    s
}

/// The full WGSL source of a kernel's module.
pub fn compose(k: Kernel) -> String {
    let mut s = prelude();
    for lib in k.libs() {
        let src = ALL_LIBS.iter().find(|(n, _)| n == lib).map(|(_, s)| *s).expect("every listed lib exists");
        s.push_str(&format!("\n// ---- shaders/lib/{lib}.wgsl\n"));
        s.push_str(src);
    }
    s.push_str(&format!("\n// ---- shaders/{}\n", k.file()));
    s.push_str(k.source());
    s
}
