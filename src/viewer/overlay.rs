//! Wireframes the page draws over the frame, in world space: the scene box, every region of an
//! edit script (box, oriented box, sphere as three great circles; the bounding box of `All`,
//! `Density` and of unions, intersections and differences), and every placement as the region's
//! image under its transform, with the transformed axes at the placed pivot.

use crate::dataset::Aabb;
use crate::edit::plan::{default_pivot, edit_box, Plan};
use crate::edit::{Operation, Region};
use crate::volume::Similarity;
use glam::Vec3;
use serde::Serialize;

/// What a wire stands for (the page colours by it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum WireKind {
    SceneBox,
    /// The exact shape of a region.
    Region,
    /// The bounding box of a region whose shape is not drawn (density, algebra).
    RegionBounds,
    Placement,
    /// Axes of a placement: x, y, z, in that order of its segments.
    Axes,
}

/// Line segments `[x0, y0, z0, x1, y1, z1]` with a label.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Wire {
    pub kind: WireKind,
    pub label: String,
    pub segments: Vec<[f32; 6]>,
}

fn seg(a: Vec3, b: Vec3) -> [f32; 6] {
    [a.x, a.y, a.z, b.x, b.y, b.z]
}

/// The 12 edges of a box given by its 8 corners in [`Aabb::corner`] order (bit 0: x, 1: y, 2: z).
fn box_edges(corner: impl Fn(usize) -> Vec3) -> Vec<[f32; 6]> {
    let mut out = vec![];
    for k in 0..8usize {
        for bit in [1usize, 2, 4] {
            if k & bit == 0 {
                out.push(seg(corner(k), corner(k | bit)));
            }
        }
    }
    out
}

/// The segments of an axis-aligned box.
pub fn aabb_segments(b: Aabb) -> Vec<[f32; 6]> {
    box_edges(|k| Vec3::new([b.min.x, b.max.x][k & 1], [b.min.y, b.max.y][(k >> 1) & 1], [b.min.z, b.max.z][k >> 2]))
}

/// Segments of `region` (within `volume_box`, for bounds) mapped by `sim`, and whether they draw
/// the exact shape.
pub fn region_segments(region: &Region, volume_box: Aabb, sim: &Similarity) -> (Vec<[f32; 6]>, bool) {
    let map = |s: Vec<[f32; 6]>| -> Vec<[f32; 6]> { s.into_iter().map(|q| seg(sim.apply(Vec3::new(q[0], q[1], q[2])), sim.apply(Vec3::new(q[3], q[4], q[5])))).collect() };
    match region {
        Region::Box { min, max } => (map(aabb_segments(Aabb::new(Vec3::from(*min), Vec3::from(*max)))), true),
        Region::OrientedBox { center, half_extents, rotate } => {
            let (c, h, q) = (Vec3::from(*center), Vec3::from(*half_extents), rotate.quat());
            let corner = |k: usize| c + q * Vec3::new(if k & 1 == 1 { h.x } else { -h.x }, if k & 2 == 2 { h.y } else { -h.y }, if k & 4 == 4 { h.z } else { -h.z });
            (map(box_edges(corner)), true)
        }
        Region::Sphere { center, radius } => {
            let c = Vec3::from(*center);
            let n = 48;
            let mut s = vec![];
            for (a, b) in [(Vec3::X, Vec3::Y), (Vec3::Y, Vec3::Z), (Vec3::Z, Vec3::X)] {
                for i in 0..n {
                    let (t0, t1) = (std::f32::consts::TAU * i as f32 / n as f32, std::f32::consts::TAU * (i + 1) as f32 / n as f32);
                    s.push(seg(c + *radius * (t0.cos() * a + t0.sin() * b), c + *radius * (t1.cos() * a + t1.sin() * b)));
                }
            }
            (map(s), true)
        }
        _ => match region.bounds(volume_box) {
            Some(b) => (map(aabb_segments(b)), false),
            None => (vec![], false),
        },
    }
}

/// The region, source volume name and placements of one operation.
fn op_parts(op: &Operation) -> (&Region, &str, Vec<&crate::edit::Transform>) {
    match op {
        Operation::Insert { from, region, transform, .. } => (region, from, vec![transform]),
        Operation::Copy { volume, region, to, .. } => (region, volume, to.iter().collect()),
        Operation::Move { volume, region, transform, .. } => (region, volume, vec![transform]),
        Operation::Remove { volume, region } | Operation::Crop { volume, region } | Operation::Deform { volume, region, .. } => (region, volume, vec![]),
    }
}

/// `segments` (in the source's space) cut into 8 pieces each and carried through the deformation
/// `d` (pivot `pivot`), then `sim`: the deformed image of a region's wireframe.
fn deformed_segments(segments: Vec<[f32; 6]>, d: &crate::deform::spec::Deformation, pivot: Vec3, sim: &Similarity) -> Vec<[f32; 6]> {
    let map = crate::deform::map::Map::compile(d, pivot);
    let carry = |p: Vec3| sim.apply(map.forward(p.as_dvec3()).as_vec3());
    let mut out = Vec::with_capacity(segments.len() * 8);
    for q in segments {
        let (a, b) = (Vec3::new(q[0], q[1], q[2]), Vec3::new(q[3], q[4], q[5]));
        for k in 0..8 {
            out.push(seg(carry(a.lerp(b, k as f32 / 8.0)), carry(a.lerp(b, (k + 1) as f32 / 8.0))));
        }
    }
    out
}

/// The wires of every operation of `plan`.
pub fn plan_wires(plan: &Plan) -> Vec<Wire> {
    let mut out = vec![];
    for (i, op) in plan.script.operations.iter().enumerate() {
        let (region, src, placements) = op_parts(op);
        let Some(v) = plan.volumes.get(src) else { continue };
        let vb = edit_box(v);
        let (segments, exact) = region_segments(region, vb, &Similarity::IDENTITY);
        let label = format!("operations[{i}] {} region of `{src}`", op.kind());
        let pivot = default_pivot(region, vb);
        if let Operation::Deform { deformation, .. } = op {
            // the region's image under the deformation, as a placement
            let image = deformed_segments(segments.clone(), deformation, pivot, &Similarity::IDENTITY);
            out.push(Wire { kind: WireKind::Placement, label: format!("operations[{i}] Deform image"), segments: image });
        }
        out.push(Wire { kind: if exact { WireKind::Region } else { WireKind::RegionBounds }, label: label.clone(), segments });
        let size = region.bounds(vb).map(|b| b.size().min_element()).unwrap_or(vb.size().min_element());
        for (k, t) in placements.iter().enumerate() {
            let sim = t.similarity(pivot);
            let segments = match &t.deform {
                None => region_segments(region, vb, &sim).0,
                Some(d) => deformed_segments(region_segments(region, vb, &Similarity::IDENTITY).0, d, pivot, &sim),
            };
            let name = match op {
                Operation::Copy { .. } => format!("operations[{i}] {} to[{k}]", op.kind()),
                _ => format!("operations[{i}] {} placement", op.kind()),
            };
            out.push(Wire { kind: WireKind::Placement, label: name.clone(), segments });
            let p = sim.apply(pivot);
            let len = 0.4 * size * sim.scale;
            let axes = [Vec3::X, Vec3::Y, Vec3::Z].map(|a| seg(p, p + len * (sim.rotation * a)));
            out.push(Wire { kind: WireKind::Axes, label: format!("{name} axes"), segments: axes.to_vec() });
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::edit::Rotation;

    #[test]
    fn shapes_have_their_segments() {
        let b = Aabb::cube(1.0);
        let (s, exact) = region_segments(&Region::Box { min: [0.0; 3], max: [1.0, 2.0, 3.0] }, b, &Similarity::IDENTITY);
        assert!(exact && s.len() == 12);
        assert!(s.iter().all(|q| q.iter().all(|v| (0.0..=3.0).contains(v))));
        let rot = Region::OrientedBox { center: [0.0; 3], half_extents: [1.0, 0.5, 0.5], rotate: Rotation { axis: [0.0, 0.0, 1.0], degrees: 90.0 } };
        let (s, _) = region_segments(&rot, b, &Similarity::IDENTITY);
        // rotated 90 degrees about z: the long side lies along y
        let ymax = s.iter().map(|q| q[1].max(q[4])).fold(f32::MIN, f32::max);
        assert!((ymax - 1.0).abs() < 1e-5, "{ymax}");
        let (s, exact) = region_segments(&Region::Sphere { center: [0.5, 0.0, 0.0], radius: 0.25 }, b, &Similarity::IDENTITY);
        assert!(exact && s.iter().all(|q| ((Vec3::new(q[0], q[1], q[2]) - Vec3::new(0.5, 0.0, 0.0)).length() - 0.25).abs() < 1e-5));
        let (s, exact) = region_segments(&Region::Density { above: 1.0 }, b, &Similarity::IDENTITY);
        assert!(!exact && s.len() == 12);
        // a placement moves the shape
        let t = crate::edit::Transform::translation(Vec3::new(0.0, 0.0, 5.0)).similarity(Vec3::ZERO);
        let (s, _) = region_segments(&Region::Box { min: [0.0; 3], max: [1.0; 3] }, Aabb::cube(10.0), &t);
        assert!(s.iter().all(|q| q[2] >= 5.0 && q[5] <= 6.0));
    }
}
