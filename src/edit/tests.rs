//! Properties of the edit operations on small volumes with a seeded random renderer.

use super::apply::{clear, paste, vertex_position, EditContext};
use crate::renderer::empty::{empty_feature, raw_density_leaky};
use super::*;
use crate::camera::{Camera, Intrinsics};
use crate::dataset::Aabb;
use crate::render::load::render_occupancy;
use crate::render::multi::{render_image_multi, PlacedVolume};
use crate::render::{render_image, RenderOptions};
use crate::renderer::mlp::Weights;
use crate::renderer::{Layout, Renderer, RendererSpec, FEATURES};
use crate::volume::{vertex_index, DenseVolume, Similarity};
use glam::Vec3;
use proptest::prelude::*;

fn renderer() -> Renderer<f32> {
    Renderer::init(RendererSpec::default(), 3)
}

/// A feature of density about `target` (ascent on the raw density from the empty feature).
fn dense_feature(r: &Renderer<f32>, from: [f32; FEATURES], target: f64) -> [f32; FEATURES] {
    let l = Layout::new();
    let mut e = from.map(|v| v as f64);
    for _ in 0..20000 {
        let (g0, grad) = raw_density_leaky(&r.params, &l, &e, 0.1);
        if g0 >= target.ln() {
            break;
        }
        let n = grad.iter().map(|g| g * g).sum::<f64>().sqrt().max(1e-12);
        for c in 0..FEATURES {
            e[c] += 0.01 * grad[c] / n;
        }
    }
    e.map(|v| v as f32)
}

/// Features that are an affine function of the world position (reproduced exactly by trilinear
/// interpolation).
fn affine_volume(res: usize, b: Aabb) -> DenseVolume {
    let mut v = DenseVolume::filled(res, FEATURES, b, 0.0);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                let p = vertex_position(&v, x, y, z);
                for c in 0..FEATURES {
                    v.data[vertex_index(res, FEATURES, x, y, z, c)] = 0.1 * c as f32 + p.x * (1.0 + c as f32 * 0.1) - 0.5 * p.y + 0.25 * p.z * (c % 3) as f32;
                }
            }
        }
    }
    v
}

fn ctx<'a>(w: &'a Weights<f32>, r: &Renderer<f32>) -> EditContext<'a> {
    EditContext { weights: w, empty: empty_feature(r).feature, occupied_density: 1.0 }
}

fn arb_point() -> impl Strategy<Value = [f32; 3]> {
    [-0.8f32..0.8, -0.8f32..0.8, -0.8f32..0.8]
}

fn arb_region() -> impl Strategy<Value = Region> {
    let leaf = prop_oneof![
        (arb_point(), 0.05f32..0.6).prop_map(|(c, r)| Region::Sphere { center: c, radius: r }),
        (arb_point(), [0.05f32..0.5, 0.05f32..0.5, 0.05f32..0.5]).prop_map(|(c, h)| Region::Box { min: [c[0] - h[0], c[1] - h[1], c[2] - h[2]], max: [c[0] + h[0], c[1] + h[1], c[2] + h[2]] }),
        (arb_point(), [0.05f32..0.5, 0.05f32..0.5, 0.05f32..0.5], 0.0f32..180.0)
            .prop_map(|(c, h, d)| Region::OrientedBox { center: c, half_extents: h, rotate: Rotation { axis: [0.3, -0.5, 1.0], degrees: d } }),
        (0.01f32..5.0).prop_map(|a| Region::Density { above: a }),
    ];
    leaf.prop_recursive(2, 6, 3, |inner| {
        prop_oneof![
            prop::collection::vec(inner.clone(), 1..3).prop_map(Region::Union),
            prop::collection::vec(inner.clone(), 1..3).prop_map(Region::Intersection),
            (inner.clone(), inner).prop_map(|(a, b)| Region::Difference(Box::new(a), Box::new(b))),
        ]
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn identity_edit_is_a_no_op(region in arb_region(), blend in prop_oneof![Just(Blend::Replace), Just(Blend::Over), Just(Blend::Max)], seed in 0u64..100) {
        let r = renderer();
        let w = Weights::new(&r);
        let v = DenseVolume::random(9, FEATURES, Aabb::cube(1.0), 1.0, seed);
        let mut out = v.clone();
        paste(&mut out, &v, &region, &Similarity::IDENTITY, blend, &ctx(&w, &r));
        prop_assert_eq!(out, v);
    }

    #[test]
    fn move_then_inverse_move_restores_the_interior(c in [-0.1f32..0.1, -0.1f32..0.1, -0.1f32..0.1], radius in 0.3f32..0.4,
                                                     t in [-0.15f32..0.15, -0.15f32..0.15, -0.15f32..0.15], deg in -90.0f32..90.0, scale in 0.8f32..1.2) {
        let r = renderer();
        let w = Weights::new(&r);
        let res = 33;
        let v = affine_volume(res, Aabb::cube(1.0));
        let cx = ctx(&w, &r);
        let rot = Rotation { axis: [0.2, 1.0, 0.5], degrees: deg };
        let fwd = Transform { translate: t, rotate: Some(rot), scale, pivot: Some(c), deform: None };
        let region = Region::Sphere { center: c, radius };
        let s = fwd.similarity(Vec3::ZERO);
        let moved_c = s.apply(Vec3::from(c));
        let back = Transform { translate: (Vec3::from(c) - moved_c).to_array(), rotate: Some(Rotation { degrees: -deg, ..rot }), scale: 1.0 / scale, pivot: Some(moved_c.to_array()), deform: None };
        let mut out = v.clone();
        let snap = out.clone();
        clear(&mut out, &region, true, &cx);
        paste(&mut out, &snap, &region, &s, Blend::Replace, &cx);
        let region2 = Region::Sphere { center: moved_c.to_array(), radius: radius * scale };
        let snap = out.clone();
        clear(&mut out, &region2, true, &cx);
        paste(&mut out, &snap, &region2, &back.similarity(Vec3::ZERO), Blend::Replace, &cx);
        // interior: two voxels (scaled) inside the sphere
        let margin = 2.0 * out.voxel_size() * scale.max(1.0 / scale);
        let mut checked = 0;
        for z in 0..res { for y in 0..res { for x in 0..res {
            let p = vertex_position(&v, x, y, z);
            if (p - Vec3::from(c)).length() < radius - margin {
                checked += 1;
                for ch in 0..FEATURES {
                    let i = vertex_index(res, FEATURES, x, y, z, ch);
                    prop_assert!((out.data[i] - v.data[i]).abs() < 2e-3, "vertex {:?} channel {}: {} vs {}", (x, y, z), ch, out.data[i], v.data[i]);
                }
                // the turn and its inverse compose to the identity frame
                if let Some(fr) = &out.frames {
                    let q = fr[(z * res + y) * res + x];
                    let d = crate::math::frame::rotate_by_frame(q, Vec3::new(0.6, -0.3, 0.74).normalize()) - Vec3::new(0.6, -0.3, 0.74).normalize();
                    prop_assert!(d.length() < 1e-4, "vertex {:?}: frame {:?} after a turn and its inverse", (x, y, z), q);
                }
            }
        }}}
        prop_assert!(checked > 0);
        prop_assert_eq!(out.frames.is_some(), deg != 0.0, "frames exactly when the move turns");
    }

    #[test]
    fn remove_is_idempotent(region in arb_region(), seed in 0u64..100) {
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let mut once = DenseVolume::random(9, FEATURES, Aabb::cube(1.0), 1.5, seed);
        clear(&mut once, &region, true, &cx);
        let mut twice = once.clone();
        clear(&mut twice, &region, true, &cx);
        prop_assert_eq!(once, twice);
    }

    #[test]
    fn max_is_commutative(seed in 0u64..1000) {
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let a = DenseVolume::random(7, FEATURES, Aabb::cube(1.0), 1.5, seed);
        let b = DenseVolume::random(7, FEATURES, Aabb::cube(1.0), 1.5, seed + 7919);
        let mut ab = b.clone();
        paste(&mut ab, &a, &Region::All, &Similarity::IDENTITY, Blend::Max, &cx);
        let mut ba = a.clone();
        paste(&mut ba, &b, &Region::All, &Similarity::IDENTITY, Blend::Max, &cx);
        prop_assert_eq!(ab, ba);
    }

    #[test]
    fn union_contains_its_parts_and_intersection_lies_in_them(a in arb_region(), b in arb_region(), p in arb_point(), sigma in 0.0f32..6.0) {
        let p = Vec3::from(p);
        let u = Region::Union(vec![a.clone(), b.clone()]);
        let i = Region::Intersection(vec![a.clone(), b.clone()]);
        let d = Region::Difference(Box::new(a.clone()), Box::new(b.clone()));
        prop_assert!(!a.contains(p, sigma) || u.contains(p, sigma));
        prop_assert!(!b.contains(p, sigma) || u.contains(p, sigma));
        prop_assert!(!i.contains(p, sigma) || (a.contains(p, sigma) && b.contains(p, sigma)));
        prop_assert!(!d.contains(p, sigma) || (a.contains(p, sigma) && !b.contains(p, sigma)));
        let vb = Aabb::cube(1.0);
        // bounds are conservative: a point in the region lies in its bounds
        for r in [&a, &b, &u, &i, &d] {
            if r.contains(p, sigma) {
                let bb = r.bounds(vb);
                prop_assert!(bb.is_some_and(|bb| bb.contains(p) || (p - p.clamp(bb.min, bb.max)).length() < 1e-5), "{:?} not in {:?}", p, bb);
            }
        }
    }
}

fn camera() -> Camera {
    Camera::look_at(Intrinsics::from_fov_x(64, 64, 0.7), Vec3::new(0.5, -3.2, 1.2), Vec3::ZERO, Vec3::Z)
}

/// A volume of empty features with a ball of dense features (varying a little per vertex) whose
/// surface blends from dense to empty over `EDGE` world units, as trained volumes do.
fn ball_volume(r: &Renderer<f32>, res: usize, b: Aabb, centre: Vec3, radius: f32, dense: [f32; FEATURES]) -> DenseVolume {
    const EDGE: f32 = 0.15;
    let e = empty_feature(r).feature;
    let mut v = DenseVolume::filled(res, FEATURES, b, 0.0);
    for z in 0..res {
        for y in 0..res {
            for x in 0..res {
                let p = vertex_position(&v, x, y, z);
                let u = ((radius - (p - centre).length()) / EDGE + 0.5).clamp(0.0, 1.0);
                let k = u * u * (3.0 - 2.0 * u);
                for c in 0..FEATURES {
                    v.data[vertex_index(res, FEATURES, x, y, z, c)] = k * (dense[c] + 0.05 * (p.x * c as f32).sin()) + (1.0 - k) * e[c];
                }
            }
        }
    }
    v
}

fn max_abs_diff(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |k| (x[k] - y[k]).abs())).fold(0.0, f32::max)
}

#[test]
fn cleared_volume_renders_nothing() {
    let r = renderer();
    let w = Weights::new(&r);
    let mut v = DenseVolume::random(17, FEATURES, Aabb::cube(1.0), 1.0, 5);
    clear(&mut v, &Region::All, true, &ctx(&w, &r));
    let occ = crate::volume::Occupancy::full(8, v.scene_box);
    let out = render_image(&camera(), &w, &v.view(), &occ, &RenderOptions::default());
    let max_op = out.opacity.iter().copied().fold(0.0, f32::max);
    // at most EMPTY_DENSITY_MAX over the box diagonal
    assert!(max_op <= 1.0 - (-EMPTY_DENSITY_MAX * 2.0 * 3f32.sqrt()).exp() + 1e-6, "opacity {max_op}");
}

#[test]
fn one_placed_volume_renders_like_the_single_volume_path() {
    let r = renderer();
    let w = Weights::new(&r);
    let e = empty_feature(&r).feature;
    let v = ball_volume(&r, 21, Aabb::cube(1.0), Vec3::new(0.1, 0.0, 0.0), 0.5, dense_feature(&r, e, 50.0));
    let occ = render_occupancy(&v.view(), &w);
    let opts = RenderOptions::default();
    let single = render_image(&camera(), &w, &v.view(), &occ, &opts);
    let multi = render_image_multi(&camera(), &w, &[PlacedVolume { volume: v.view(), occupancy: &occ, world_from_volume: Similarity::IDENTITY }], &opts);
    assert!(single.opacity.iter().any(|&a| a > 0.9), "the ball must be visible");
    assert!(max_abs_diff(&single.premultiplied, &multi.premultiplied) < 1e-4);
    assert!(single.opacity.iter().zip(&multi.opacity).all(|(a, b)| (a - b).abs() < 1e-4));
}

/// Rendering two disjoint volumes together equals rendering the volume made by inserting one into
/// the other: within 2e-3 (max abs, linear colour) on one grid; PSNR above 30 dB when the inserted
/// volume has its own, unaligned grid (resampling).
#[test]
fn rendering_together_matches_inserting() {
    let r = renderer();
    let w = Weights::new(&r);
    let e = empty_feature(&r).feature;
    let cx = EditContext { weights: &w, empty: e, occupied_density: 1.0 };
    let b = ball_volume(&r, 33, Aabb::cube(1.0), Vec3::new(-0.45, 0.0, 0.0), 0.3, dense_feature(&r, e, 30.0));
    let opts = RenderOptions::default();
    let psnr = |a: &[[f32; 3]], b: &[[f32; 3]]| {
        let mse: f64 = a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |k| ((x[k] - y[k]) as f64).powi(2))).sum::<f64>() / (3 * a.len()) as f64;
        -10.0 * mse.max(1e-20).log10()
    };
    for (aligned, a_box, a_res) in [(true, Aabb::cube(1.0), 33), (false, Aabb::new(Vec3::new(0.02, -0.48, -0.46), Vec3::new(0.02 + 0.9375, -0.48 + 0.9375, -0.46 + 0.9375)), 16)] {
        let a = ball_volume(&r, a_res, a_box, Vec3::new(0.45, 0.0, 0.05), 0.3, dense_feature(&r, e, 80.0));
        let (oa, ob) = (render_occupancy(&a.view(), &w), render_occupancy(&b.view(), &w));
        let placed = [PlacedVolume { volume: b.view(), occupancy: &ob, world_from_volume: Similarity::IDENTITY }, PlacedVolume { volume: a.view(), occupancy: &oa, world_from_volume: Similarity::IDENTITY }];
        let together = render_image_multi(&camera(), &w, &placed, &opts);
        let mut merged = b.clone();
        paste(&mut merged, &a, &Region::All, &Similarity::IDENTITY, Blend::Over, &cx);
        let om = render_occupancy(&merged.view(), &w);
        let inserted = render_image(&camera(), &w, &merged.view(), &om, &opts);
        assert!(together.opacity.iter().filter(|&&o| o > 0.9).count() > 100, "both balls visible");
        let (d, p) = (max_abs_diff(&together.premultiplied, &inserted.premultiplied), psnr(&together.premultiplied, &inserted.premultiplied));
        if aligned {
            assert!(d < 2e-3, "aligned: max abs diff {d}");
        } else {
            assert!(p > 30.0, "unaligned: PSNR {p:.2} dB (max abs {d})");
        }
        eprintln!("together vs inserted ({}): max abs {d:.2e}, PSNR {p:.1} dB", if aligned { "one grid" } else { "resampled" });
    }
}

/// Dense and sparse storage render alike: a ball with faint noise in the empty space around it,
/// pruned to the bricks near density (the rest becomes the empty feature).
#[test]
fn sparse_volume_renders_like_the_dense_one() {
    use crate::render::prune::prune;
    let r = renderer();
    let w = Weights::new(&r);
    let e = empty_feature(&r).feature;
    let mut v = ball_volume(&r, 49, Aabb::cube(1.0), Vec3::new(0.2, -0.1, 0.0), 0.3, dense_feature(&r, e, 40.0));
    for (i, x) in v.data.iter_mut().enumerate() {
        *x += 0.02 * ((i * 7919 % 1000) as f32 / 500.0 - 1.0);
    }
    let s = prune(&v, &r, &w);
    assert!(s.kept_fraction() < 0.6, "most bricks are empty: kept {}", s.kept_fraction());
    let d = s.to_dense();
    let opts = RenderOptions::default();
    let a = render_image(&camera(), &w, &v.view(), &render_occupancy(&v.view(), &w), &opts);
    let b = render_image(&camera(), &w, &d.view(), &render_occupancy(&d.view(), &w), &opts);
    assert!(a.opacity.iter().filter(|&&o| o > 0.9).count() > 50, "the ball is visible");
    let diff = max_abs_diff(&a.premultiplied, &b.premultiplied);
    assert!(diff < 2e-3, "dense vs sparse: max abs {diff}");
    eprintln!("sparse kept {:.1}% of bricks; render max abs diff {diff:.2e}", s.kept_fraction() * 100.0);
}

/// View frames: what rotating and deforming edits write, and what renders read.
mod frames {
    use super::*;
    use crate::math::frame::{is_identity_frame, IDENTITY_FRAME};
    use glam::Quat;

    fn psnr(a: &[[f32; 3]], b: &[[f32; 3]]) -> f64 {
        let mse: f64 = a.iter().zip(b).flat_map(|(x, y)| (0..3).map(move |k| ((x[k] - y[k]) as f64).powi(2))).sum::<f64>() / (3 * a.len()) as f64;
        -10.0 * mse.max(1e-20).log10()
    }

    /// A ball whose features vary around it (so a turn shows), on `res`³ over the unit cube.
    fn textured_ball(r: &Renderer<f32>, res: usize) -> DenseVolume {
        let e = empty_feature(r).feature;
        let mut v = ball_volume(r, res, Aabb::cube(1.0), Vec3::ZERO, 0.5, dense_feature(r, e, 60.0));
        for z in 0..res {
            for y in 0..res {
                for x in 0..res {
                    let p = vertex_position(&v, x, y, z);
                    for c in 0..FEATURES {
                        v.data[vertex_index(res, FEATURES, x, y, z, c)] += 0.3 * (3.0 * p.x + c as f32).sin() * (2.0 * p.y - p.z).cos();
                    }
                }
            }
        }
        v
    }

    #[test]
    fn a_turning_paste_writes_the_inverse_turn_and_a_translation_writes_none() {
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let v = textured_ball(&r, 17);
        let mut moved = DenseVolume::filled(17, FEATURES, v.scene_box, 0.0);
        paste(&mut moved, &v, &Region::All, &Similarity { translation: Vec3::new(0.125, 0.0, 0.0), ..Similarity::IDENTITY }, Blend::Replace, &cx);
        assert!(moved.frames.is_none(), "a translation turns nothing: no frames");
        let rot = Quat::from_axis_angle(Vec3::new(0.2, 0.3, 1.0).normalize(), 0.6);
        let mut turned = DenseVolume::filled(17, FEATURES, v.scene_box, 0.0);
        let n = paste(&mut turned, &v, &Region::All, &Similarity { rotation: rot, ..Similarity::IDENTITY }, Blend::Replace, &cx);
        let fr = turned.frames.as_ref().expect("a turn writes frames");
        let written: Vec<_> = fr.iter().filter(|q| !is_identity_frame(**q)).collect();
        assert!(written.len() * 2 > n, "{} of {n} written vertices carry the turn", written.len());
        for q in written {
            let d = crate::math::frame::rotate_by_frame(*q, Vec3::X);
            assert!((d - rot.inverse() * Vec3::X).length() < 1e-5, "frame {q:?}");
        }
        // identity frames change no pixel
        let occ = render_occupancy(&v.view(), &w);
        let plain = render_image(&camera(), &w, &v.view(), &occ, &RenderOptions::default());
        let with = DenseVolume { frames: Some(vec![IDENTITY_FRAME; 17 * 17 * 17]), ..v.clone() };
        let same = render_image(&camera(), &w, &with.view(), &occ, &RenderOptions::default());
        assert_eq!(plain.premultiplied, same.premultiplied);
    }

    /// A ball turned by an edit renders from a camera as the original does from the camera turned
    /// back: with view frames the view-dependent colour follows the turn; without them it does not.
    #[test]
    fn view_frames_keep_a_turned_objects_view_dependent_look() {
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let v = textured_ball(&r, 33);
        let rot = Quat::from_axis_angle(Vec3::new(0.3, -0.2, 1.0).normalize(), 1.0);
        let mut turned = DenseVolume::filled(33, FEATURES, v.scene_box, 0.0);
        clear(&mut turned, &Region::All, true, &cx);
        paste(&mut turned, &v, &Region::All, &Similarity { rotation: rot, ..Similarity::IDENTITY }, Blend::Replace, &cx);
        let no_frames = DenseVolume { frames: None, ..turned.clone() };
        let (eye, up) = (Vec3::new(0.5, -3.2, 1.2), Vec3::Z);
        let cam = Camera::look_at(Intrinsics::from_fov_x(64, 64, 0.7), eye, Vec3::ZERO, up);
        let back = Camera::look_at(Intrinsics::from_fov_x(64, 64, 0.7), rot.inverse() * eye, Vec3::ZERO, rot.inverse() * up);
        let opts = RenderOptions::default();
        let want = render_image(&back, &w, &v.view(), &render_occupancy(&v.view(), &w), &opts);
        let occ = render_occupancy(&turned.view(), &w);
        let with = render_image(&cam, &w, &turned.view(), &occ, &opts);
        let without = render_image(&cam, &w, &no_frames.view(), &occ, &opts);
        assert!(want.opacity.iter().filter(|&&a| a > 0.9).count() > 300, "the ball is in view");
        let (pw, po) = (psnr(&with.premultiplied, &want.premultiplied), psnr(&without.premultiplied, &want.premultiplied));
        eprintln!("turned ball against the original seen from the turned-back camera: with frames {pw:.1} dB, without {po:.1} dB");
        assert!(pw > po + 6.0 && pw > 30.0, "with frames {pw:.1} dB, without {po:.1} dB");
        // the multi-volume path reads them too: the turned volume placed by a translation, seen
        // from a camera moved along, renders as the single path does
        let t = Vec3::new(0.3, -0.2, 0.1);
        let moved_cam = Camera::look_at(Intrinsics::from_fov_x(64, 64, 0.7), eye + t, t, up);
        let placed = [PlacedVolume { volume: turned.view(), occupancy: &occ, world_from_volume: Similarity { translation: t, ..Similarity::IDENTITY } }];
        let multi = render_image_multi(&moved_cam, &w, &placed, &opts);
        let pm = psnr(&multi.premultiplied, &with.premultiplied);
        assert!(pm > 50.0, "multi-volume path with frames: {pm:.1} dB against the single path");
    }
}

/// Deformations through the destination-driven resampler.
mod deform {
    use super::*;
    use crate::deform::{ControlMove, Deformation, Map};
    use crate::edit::apply::{paste_deformed, DeformedPlacement};
    use crate::math::frame::rotate_by_frame;

    /// Analytic and lattice deformations of moderate amount about the origin.
    fn arb_deformation() -> impl Strategy<Value = Deformation> {
        prop_oneof![
            (0.7f32..1.4, -0.3f32..0.3).prop_map(|(s, sh)| Deformation::Affine { matrix: [[s, sh, 0.0], [0.0, 1.0, 0.0], [0.1, 0.0, 1.0 / s]], translate: [0.05, 0.0, -0.05], pivot: Some([0.0; 3]) }),
            (-150.0f32..150.0).prop_map(|k| Deformation::Twist { axis: [0.2, 0.1, 1.0], pivot: Some([0.0; 3]), degrees_per_unit: k }),
            (-60.0f32..60.0).prop_map(|d| Deformation::Bend { axis: [0.0, 0.0, 1.0], toward: [1.0, 0.3, 0.0], pivot: Some([0.0, 0.0, -0.3]), degrees: d, length: 0.6 }),
            (-0.6f32..0.6).prop_map(|r| Deformation::Taper { axis: [0.0, 1.0, 0.0], pivot: Some([0.0; 3]), rate: r }),
            (-0.12f32..0.12, -0.12f32..0.12).prop_map(|(a, b)| Deformation::Lattice {
                min: [-0.7; 3],
                max: [0.7; 3],
                points: [4, 3, 4],
                moves: vec![ControlMove { at: [1, 1, 1], by: [a, b, 0.0] }, ControlMove { at: [2, 1, 2], by: [b, 0.0, a] }, ControlMove { at: [1, 1, 2], by: [0.0, a, b] }],
            }),
        ]
    }

    fn placement(map: Map, v: &DenseVolume) -> DeformedPlacement {
        DeformedPlacement::new(map, Similarity::IDENTITY, v)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

        /// `D` then `D^-1`, each resampled through the grid: an affine feature field comes back on
        /// the interior `|p| <= 0.35` within 1.5e-3 (features of size up to 2.6; voxel h = 1/32).
        /// The first resampling is exact up to the vertex snap (1e-3 voxels) and the Newton
        /// tolerance (1e-3 voxels), since trilinear interpolation reproduces an affine field; the
        /// intermediate field `f(D^-1(q))` is not affine, so reading it back trilinearly errs by
        /// about `h^2 / 8 |grad f| |D''|`, up to 8e-4 for the amounts drawn here. A bend's Jacobian
        /// jumps at its span's ends (off the axis line), where trilinear reading errs to first
        /// order; vertices within two voxels of those planes are left out.
        #[test]
        fn deformation_then_inverse_restores_an_affine_field(d in arb_deformation()) {
            let r = renderer();
            let w = Weights::new(&r);
            let cx = ctx(&w, &r);
            let b = Aabb::cube(1.0);
            let v = affine_volume(65, b);
            let region = Region::Sphere { center: [0.0; 3], radius: 0.5 };
            let map = Map::compile(&d, Vec3::ZERO);
            let mut there = DenseVolume::filled(65, FEATURES, b, 0.0);
            paste_deformed(&mut there, &v, &region, &placement(map.clone(), &v), Blend::Replace, &cx).unwrap();
            let mut back = DenseVolume::filled(65, FEATURES, b, 0.0);
            let grown = Region::Sphere { center: [0.0; 3], radius: 0.9 };
            paste_deformed(&mut back, &there, &grown, &placement(Map::Inverse(Box::new(map.clone())), &there), Blend::Replace, &cx).unwrap();
            let tol = 1.5e-3;
            let mut checked = 0;
            let mut worst_turn = 0.0f32;
            for z in 0..65 {
                for y in 0..65 {
                    for x in 0..65 {
                        let p = vertex_position(&v, x, y, z);
                        if p.length() > 0.35 {
                            continue;
                        }
                        if let Deformation::Bend { axis, pivot, length, .. } = &d {
                            let t = Vec3::from(*axis).normalize().dot(p - Vec3::from(pivot.unwrap_or_default()));
                            if t.abs() < 2.0 * 2.0 / 64.0 || (t - length).abs() < 2.0 * 2.0 / 64.0 {
                                continue;
                            }
                        }
                        checked += 1;
                        for c in 0..FEATURES {
                            let i = vertex_index(65, FEATURES, x, y, z, c);
                            prop_assert!((back.data[i] - v.data[i]).abs() < tol, "{} at {p} channel {c}: {} vs {} (tolerance {tol})", d.kind(), back.data[i], v.data[i]);
                        }
                        // the view frames compose back to the identity (the source's frames after the inverse map's)
                        if let Some(fr) = &back.frames {
                            let q = fr[(z * 65 + y) * 65 + x];
                            let turn = (rotate_by_frame(q, Vec3::X) - Vec3::X).length().max((rotate_by_frame(q, Vec3::Y) - Vec3::Y).length());
                            worst_turn = worst_turn.max(turn);
                        }
                    }
                }
            }
            prop_assert!(checked > 3000, "{checked} vertices checked");
            prop_assert!(worst_turn < 0.02, "{}: there and back, frames turn directions by up to {worst_turn} rad", d.kind());
        }
    }

    /// A deformation's view frame is the inverse of its local rotation (a twist turns directions
    /// back by about its angle at that height), and a twist, a bend and a lattice all write frames
    /// (there and back again they return to the identity:
    /// `deformation_then_inverse_restores_an_affine_field`).
    #[test]
    fn deformation_frames_undo_the_local_turn() {
        use crate::edit::apply::BackwardMap;
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let b = Aabb::cube(1.0);
        let v = affine_volume(33, b);
        let twist = Map::compile(&Deformation::Twist { axis: [0.0, 0.0, 1.0], pivot: Some([0.0; 3]), degrees_per_unit: 90.0 }, Vec3::ZERO);
        let p = Vec3::new(0.2, -0.1, 0.4);
        let q = placement(twist, &v).frame_at(p).expect("a twist turns");
        let want = glam::Quat::from_rotation_z(-(90.0f32 * 0.4).to_radians()) * Vec3::X;
        let got = rotate_by_frame(q, Vec3::X);
        // the polar factor of a twist's Jacobian (the rotation plus a shear k r along the axis,
        // here 0.35) tilts slightly off the twist angle's rotation
        assert!((got - want).length() < 0.05, "twist frame: {got} vs {want}");
        let region = Region::Sphere { center: [0.0; 3], radius: 0.5 };
        for d in [
            Deformation::Twist { axis: [0.2, 0.1, 1.0], pivot: Some([0.0; 3]), degrees_per_unit: 120.0 },
            Deformation::Bend { axis: [0.0, 0.0, 1.0], toward: [1.0, 0.3, 0.0], pivot: Some([0.0, 0.0, -0.3]), degrees: 50.0, length: 0.6 },
            Deformation::Lattice { min: [-0.7; 3], max: [0.7; 3], points: [4, 3, 4], moves: vec![ControlMove { at: [1, 1, 1], by: [0.1, -0.08, 0.0] }, ControlMove { at: [2, 1, 2], by: [-0.08, 0.0, 0.1] }] },
        ] {
            let mut there = DenseVolume::filled(33, FEATURES, b, 0.0);
            paste_deformed(&mut there, &v, &region, &placement(Map::compile(&d, Vec3::ZERO), &v), Blend::Replace, &cx).unwrap();
            assert!(there.frames.as_ref().is_some_and(|f| f.iter().any(|q| !crate::math::frame::is_identity_frame(*q))), "{}: frames written", d.kind());
        }
    }

    /// Deformed placements in `Insert`, `Copy` (beside a similarity one) and `Move`: the
    /// instanced path (which bakes before a deformed paste) gives exactly the volumes of pasting
    /// at once.
    #[test]
    fn deformed_placements_bake_like_pasting_at_once() {
        use crate::edit::instances::EditedVolumes;
        use crate::edit::run::{apply_op_direct, apply_op_instanced};
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let vols: std::collections::BTreeMap<String, DenseVolume> =
            [("a".to_string(), DenseVolume::random(13, FEATURES, Aabb::cube(1.0), 1.0, 3)), ("b".to_string(), DenseVolume::random(17, FEATURES, Aabb::cube(1.0), 1.0, 4))].into_iter().collect();
        let twist = Transform { translate: [0.1, 0.0, 0.0], deform: Some(Deformation::Twist { axis: [0.0, 0.0, 1.0], pivot: None, degrees_per_unit: 90.0 }), ..Transform::default() };
        let lattice = Transform { deform: Some(Deformation::Lattice { min: [-0.6; 3], max: [0.6; 3], points: [3, 3, 3], moves: vec![ControlMove { at: [1, 1, 1], by: [0.1, 0.05, 0.0] }] }), ..Transform::default() };
        let region = Region::Sphere { center: [0.0; 3], radius: 0.4 };
        let ops = [
            Operation::Insert { from: "a".into(), region: region.clone(), into: "b".into(), transform: Transform::translation(Vec3::new(-0.3, 0.0, 0.0)), blend: Blend::Over },
            Operation::Insert { from: "a".into(), region: region.clone(), into: "b".into(), transform: twist, blend: Blend::Over },
            Operation::Copy { volume: "b".into(), region: region.clone(), to: vec![Transform::translation(Vec3::new(0.0, 0.4, 0.0)), lattice.clone()], blend: Blend::Max },
            Operation::Move { volume: "b".into(), region: Region::Sphere { center: [0.1; 3], radius: 0.3 }, transform: lattice, blend: Blend::Replace },
        ];
        let mut direct = vols.clone();
        let mut state = EditedVolumes::new(vols);
        let mut newton = 0;
        for op in &ops {
            let d = apply_op_direct(op, &mut direct, &cx).unwrap();
            let i = apply_op_instanced(op, &mut state, &cx).unwrap();
            assert_eq!(d.newton, i.newton, "{}", op.kind());
            newton += d.newton.solves;
        }
        assert!(newton > 0, "the lattice placements were solved by Newton");
        state.bake_all(&cx);
        assert!(state.volumes["b"].data == direct["b"].data, "instanced and direct differ");
        assert!(state.volumes["b"].frames.is_some() && state.volumes["b"].frames == direct["b"].frames, "instanced and direct view frames differ");
    }

    /// A zero twist (and a lattice at rest) through `Deform` leaves the volume bit for bit.
    #[test]
    fn zero_deformations_leave_the_volume_as_it_is() {
        let r = renderer();
        let w = Weights::new(&r);
        let cx = ctx(&w, &r);
        let v = DenseVolume::random(17, FEATURES, Aabb::cube(1.0), 1.0, 5);
        for d in [
            Deformation::Twist { axis: [0.0, 0.0, 1.0], pivot: None, degrees_per_unit: 0.0 },
            Deformation::Lattice { min: [-0.8; 3], max: [0.8; 3], points: [3, 3, 3], moves: vec![ControlMove { at: [1, 1, 1], by: [0.0; 3] }] },
        ] {
            let mut vols: std::collections::BTreeMap<String, DenseVolume> = [("v".to_string(), v.clone())].into_iter().collect();
            let op = Operation::Deform { volume: "v".into(), region: Region::Box { min: [-0.5; 3], max: [0.5; 3] }, deformation: d, blend: Blend::Replace };
            let rep = crate::edit::run::apply_op_direct(&op, &mut vols, &cx).unwrap();
            assert!(rep.vertices > 0);
            assert!(vols["v"].data == v.data, "{:?} changed the volume", op.kind());
        }
    }
}

/// What a deformation does to opacity (density is kept, see `crate::deform`): stretching a
/// semi-transparent ball 1.5x along x multiplies the optical depth of a ray along x by 1.5
/// (transmittance `T -> T^1.5`) and leaves a ray along y as it was; an opaque ball stays opaque.
#[test]
fn stretching_keeps_density_so_optical_depth_scales_with_the_stretch() {
    use crate::deform::Deformation;
    let r = renderer();
    let w = Weights::new(&r);
    let e = empty_feature(&r).feature;
    let cx = EditContext { weights: &w, empty: e, occupied_density: 1.0 };
    let stretch = Operation::Deform {
        volume: "v".into(),
        region: Region::Sphere { center: [0.0; 3], radius: 0.55 },
        deformation: Deformation::Affine { matrix: [[1.5, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]], translate: [0.0; 3], pivot: None },
        blend: Blend::Replace,
    };
    // the centre pixel of a 9x9 view from far along an axis: one ray through the ball's centre
    let tau = |v: &DenseVolume, from: Vec3| {
        let cam = Camera::look_at(Intrinsics::from_fov_x(9, 9, 0.02), from, Vec3::ZERO, if from.z.abs() > 0.0 { Vec3::Y } else { Vec3::Z });
        let out = render_image(&cam, &w, &v.view(), &render_occupancy(&v.view(), &w), &RenderOptions::default());
        -(1.0 - out.opacity[4 * 9 + 4] as f64).ln()
    };
    for (target, semi) in [(2.0, true), (80.0, false)] {
        let v = ball_volume(&r, 41, Aabb::cube(1.0), Vec3::ZERO, 0.3, dense_feature(&r, e, target));
        let mut vols: std::collections::BTreeMap<String, DenseVolume> = [("v".to_string(), v.clone())].into_iter().collect();
        crate::edit::run::apply_op_direct(&stretch, &mut vols, &cx).unwrap();
        let s = &vols["v"];
        let (x0, x1) = (tau(&v, Vec3::new(8.0, 0.0, 0.0)), tau(s, Vec3::new(8.0, 0.0, 0.0)));
        let (y0, y1) = (tau(&v, Vec3::new(0.0, 8.0, 0.0)), tau(s, Vec3::new(0.0, 8.0, 0.0)));
        eprintln!("density target {target}: tau along x {x0:.4} -> {x1:.4} (ratio {:.4}), along y {y0:.4} -> {y1:.4} (ratio {:.4})", x1 / x0, y1 / y0);
        if semi {
            assert!(x0 > 0.3 && x0 < 3.0, "semi-transparent: tau {x0}");
            assert!((x1 / x0 - 1.5).abs() < 0.05, "along the stretch: ratio {}", x1 / x0);
            assert!((y1 / y0 - 1.0).abs() < 0.03, "across the stretch: ratio {}", y1 / y0);
        } else {
            assert!(x0 > 7.0 && x1 > 7.0 && y1 > 7.0, "an opaque ball stays opaque: {x0} {x1} {y1}");
        }
    }
}
