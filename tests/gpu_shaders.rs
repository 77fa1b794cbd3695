//! Every WGSL module (as composed for the device) parses and validates with naga — no GPU needed —
//! and the uniform / storage structs have the byte layout of their Rust mirrors.

use cnerf::backend::wgpu::layout::{params_fields, ray_fields};
use cnerf::backend::wgpu::shaders::{compose, Kernel};

fn parse(k: Kernel) -> naga::Module {
    let src = compose(k);
    naga::front::wgsl::parse_str(&src).unwrap_or_else(|e| panic!("{}: {}", k.file(), e.emit_to_string(&src)))
}

#[test]
fn every_kernel_parses_and_validates() {
    for k in Kernel::ALL {
        let module = parse(k);
        let caps = if k.needs_float_atomics() { naga::valid::Capabilities::SHADER_FLOAT32_ATOMIC } else { naga::valid::Capabilities::empty() };
        let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), caps);
        if let Err(e) = v.validate(&module) {
            panic!("{}: {}", k.file(), e.emit_to_string(&compose(k)));
        }
        assert!(module.entry_points.iter().any(|e| e.name == "main" && e.stage == naga::ShaderStage::Compute), "{}: no compute entry point `main`", k.file());
    }
}

#[test]
fn native_atomics_need_the_capability() {
    let module = parse(Kernel::ScatterAddNative);
    let mut v = naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::empty());
    assert!(v.validate(&module).is_err(), "atomic<f32> must be rejected without SHADER_FLOAT32_ATOMIC");
}

fn check_struct(module: &naga::Module, name: &str, (fields, size): (Vec<(&'static str, usize)>, usize)) {
    let ty = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap_or_else(|| panic!("struct {name} not found"));
    let naga::TypeInner::Struct { members, span } = &ty.1.inner else { panic!("{name} is not a struct") };
    assert_eq!(*span as usize, size, "{name}: WGSL size {span} vs Rust {size}");
    assert_eq!(members.len(), fields.len(), "{name}: member count");
    for (m, (f, off)) in members.iter().zip(&fields) {
        assert_eq!(m.name.as_deref(), Some(*f), "{name}: member order");
        assert_eq!(m.offset as usize, *off, "{name}.{f}: WGSL offset {} vs Rust {off}", m.offset);
    }
}

#[test]
fn uniform_layouts_match_naga() {
    // the layouts are the same in every module (one definition in lib/params.wgsl); check two
    for k in [Kernel::Render, Kernel::Adam] {
        let m = parse(k);
        check_struct(&m, "Params", params_fields());
    }
    check_struct(&parse(Kernel::Render), "Ray", ray_fields());
}
