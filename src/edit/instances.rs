//! Placements kept as instances: an `Insert`, `Copy` or `Move` does not resample its region into
//! the destination's grid at once. It is kept as an instance (the source snapshot, the region, the
//! placement, the blend) over the destination, and rendered from the source's own grid, composited
//! by sample depth (`render::multi`). So a region scaled by 0.45 keeps the source's voxels instead
//! of 2.2 of them falling into one destination voxel.
//!
//! An instance is **baked** (pasted into the destination grid, exactly as the operation does
//! without instances) when:
//! - a later operation reads or changes its destination: `Insert` from it, `Copy` (unless the copy
//!   carries them, [`EditedVolumes::copy_can_carry`]: then each copy keeps every instance as an
//!   instance of its own source, placed by the copy after the instance and clipped to the copied
//!   region with [`Region::Placed`]), `Move`, `Remove` or `Crop` of it, or a `Replace` insert into it;
//! - the destination is written to a volume file (`.safetensors`); an instance file (`.ron`)
//!   keeps the instances ([`crate::volume::instance_file`]).
//!
//! `Replace` clears, at the time of the operation, the destination vertices the paste would
//! write, so baking later gives the same volume as pasting at once. Baking every destination
//! after the last operation gives exactly the volumes of applying the operations without
//! instances (tested), except that a carried copy resamples an object once instead of twice
//! (equal where resampling is exact, tested).

use super::apply::{clear, clear_placed, paste, Blend, EditContext};
use super::region::Region;
use super::transform::Similarity;
use crate::volume::DenseVolume;
use std::collections::BTreeMap;
use std::sync::Arc;

/// A placement kept over a destination volume.
#[derive(Clone, Debug)]
pub struct Instance {
    /// The source as it was when the operation ran (shared by the placements of one `Copy`).
    pub source: Arc<DenseVolume>,
    pub region: Region,
    pub placement: Similarity,
    pub blend: Blend,
}

impl Instance {
    /// The instance's own volume: the source with everything outside the region emptied.
    pub fn cropped(&self, ctx: &EditContext) -> DenseVolume {
        let mut v = (*self.source).clone();
        if self.region != Region::All {
            clear(&mut v, &self.region, false, ctx);
        }
        v
    }

    /// Paste the instance into `dst` (what the operation does without instances).
    pub fn bake_into(&self, dst: &mut DenseVolume, ctx: &EditContext) -> usize {
        paste(dst, &self.source, &self.region, &self.placement, self.blend, ctx)
    }
}

/// The volumes of an edit in progress and the instances kept over them.
#[derive(Clone, Debug, Default)]
pub struct EditedVolumes {
    pub volumes: BTreeMap<String, DenseVolume>,
    pub instances: BTreeMap<String, Vec<Instance>>,
}

impl EditedVolumes {
    pub fn new(volumes: BTreeMap<String, DenseVolume>) -> Self {
        Self { volumes, instances: BTreeMap::new() }
    }

    /// Bake the instances kept over `name` into it; returns the vertices written.
    pub fn bake(&mut self, name: &str, ctx: &EditContext) -> usize {
        let Some(list) = self.instances.remove(name) else { return 0 };
        let v = self.volumes.get_mut(name).expect("planned volume");
        list.iter().map(|i| i.bake_into(v, ctx)).sum()
    }

    /// Bake every volume's instances.
    pub fn bake_all(&mut self, ctx: &EditContext) {
        let names: Vec<String> = self.instances.keys().cloned().collect();
        for n in names {
            self.bake(&n, ctx);
        }
    }

    /// `name` with its instances baked, leaving the state as it is.
    pub fn baked(&self, name: &str, ctx: &EditContext) -> DenseVolume {
        let mut v = self.volumes[name].clone();
        for i in self.instances.get(name).into_iter().flatten() {
            i.bake_into(&mut v, ctx);
        }
        v
    }

    /// Keep `region` of `source` placed over `into` by `placement`; a `Replace` clears beneath it
    /// now. Returns the vertices cleared.
    pub fn place(&mut self, into: &str, source: Arc<DenseVolume>, region: &Region, placement: Similarity, blend: Blend, ctx: &EditContext) -> usize {
        let cleared = if blend == Blend::Replace {
            clear_placed(self.volumes.get_mut(into).expect("planned volume"), &source, region, &placement, ctx)
        } else {
            0
        };
        self.instances.entry(into.to_string()).or_default().push(Instance { source, region: region.clone(), placement, blend });
        cleared
    }

    /// Whether a `Copy` of `region` of `name` with `blend` may carry the instances over `name` as
    /// instances (clipped to the region) instead of baking them first, with the same result once
    /// baked (up to resampling once instead of twice): every instance and the copy blend `Over`
    /// (or every one `Max`), since those compose in either order; and the region does not read
    /// the density (which the instances' own grids would not see). A deformed placement in the
    /// copy still bakes the volume first.
    pub fn copy_can_carry(&self, name: &str, region: &Region, blend: Blend) -> bool {
        let list = self.instances_of(name);
        !list.is_empty() && matches!(blend, Blend::Over | Blend::Max) && !region.needs_density() && list.iter().all(|i| i.blend == blend)
    }

    pub fn instances_of(&self, name: &str) -> &[Instance] {
        self.instances.get(name).map(|v| v.as_slice()).unwrap_or(&[])
    }
}

/// Read an instance file and bake it into its first volume (which must sit at the identity): every
/// further volume pasted over it whole with `Blend::Over` (instances hold only their region; a
/// `Replace` cleared beneath itself when the file was written). Returns the volume and the
/// renderer id the file names.
pub fn bake_instance_file(path: &std::path::Path, ctx: &EditContext) -> Result<(DenseVolume, String), String> {
    use crate::volume::instance_file::read_instance_file;
    let (id, entries) = read_instance_file(path).map_err(|e| e.to_string())?;
    let mut parts = vec![];
    for (vf, sim) in &entries {
        let (v, meta) = crate::volume::load_volume(vf).map_err(|e| e.to_string())?;
        if meta.renderer_id != id {
            return Err(format!("{}: volume {} was trained for renderer id {}, the instance file names {id}", path.display(), vf.display(), meta.renderer_id));
        }
        parts.push((v, *sim));
    }
    let (mut base, at) = parts.remove(0);
    if !at.is_identity() {
        return Err(format!("{}: instances[0] must sit at the identity to be baked into (it is the destination grid)", path.display()));
    }
    for (v, sim) in &parts {
        paste(&mut base, v, &Region::All, sim, Blend::Over, ctx);
    }
    Ok((base, id))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dataset::Aabb;
    use crate::renderer::mlp::Weights;
    use crate::renderer::{Renderer, RendererSpec, FEATURES};
    use glam::{Quat, Vec3};
    use proptest::prelude::*;

    /// A volume whose density rises along x (so Over and Max see occupied and empty parts).
    fn ramp(res: usize, seed: u64) -> DenseVolume {
        let mut v = DenseVolume::random(res, FEATURES, Aabb::cube(1.0), 1.0, seed);
        for z in 0..res {
            for y in 0..res {
                for x in 0..res {
                    v.data[crate::volume::vertex_index(res, FEATURES, x, y, z, 0)] += 4.0 * (x as f32 / (res - 1) as f32 - 0.5);
                }
            }
        }
        v
    }

    fn arb_blend() -> impl Strategy<Value = Blend> {
        prop_oneof![Just(Blend::Replace), Just(Blend::Over), Just(Blend::Max)]
    }

    fn ctx_parts() -> (Renderer<f32>, Weights<f32>, [f32; FEATURES]) {
        let r: Renderer<f32> = Renderer::init(RendererSpec::default(), 3);
        let w = Weights::new(&r);
        let empty = crate::renderer::empty::empty_feature(&r).feature;
        (r, w, empty)
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
        /// Keeping placements as instances, then baking everything, gives exactly the volumes of
        /// pasting at once: random scripts of Insert / Copy / Move / Remove through the run's own
        /// per-operation functions.
        #[test]
        fn instances_then_bake_equal_pasting_at_once(
            ops in proptest::collection::vec((0usize..4, arb_blend(), -0.4f32..0.4, 0.3f32..1.4, -60.0f32..60.0, 0.2f32..0.8), 1..5),
            seed in 0u64..50,
        ) {
            use crate::edit::run::{apply_op_direct, apply_op_instanced};
            use crate::edit::{Operation, Rotation, Transform};
            let (_r, w, empty) = ctx_parts();
            let ctx = EditContext { weights: &w, empty, occupied_density: 1.0 };
            let vols: BTreeMap<String, DenseVolume> = [("a".to_string(), ramp(9, seed)), ("b".to_string(), ramp(11, seed + 1))].into_iter().collect();
            let mut direct = vols.clone();
            let mut state = EditedVolumes::new(vols);
            for (kind, blend, t, s, deg, radius) in ops {
                let region = Region::Sphere { center: [0.1, -0.1, 0.0], radius };
                let transform = Transform { translate: [t, -t, 0.5 * t], rotate: Some(Rotation { axis: [0.3, 1.0, 0.2], degrees: deg }), scale: s, pivot: Some([0.0; 3]), deform: None };
                // a Copy that carries instances resamples them once instead of twice, so it is
                // not equal to pasting at once (`carried_copy_then_bake_equals_pasting_at_once`
                // checks it where resampling is exact): here such a copy replaces
                let copy_blend = if state.copy_can_carry("b", &region, blend) { Blend::Replace } else { blend };
                let op = match kind {
                    0 => Operation::Insert { from: "a".into(), region, into: "b".into(), transform, blend },
                    1 => Operation::Copy { volume: "b".into(), region, to: vec![transform.clone(), Transform { translate: [-t, t, 0.0], ..transform }], blend: copy_blend },
                    2 => Operation::Move { volume: "b".into(), region, transform, blend },
                    _ => Operation::Remove { volume: "b".into(), region },
                };
                apply_op_direct(&op, &mut direct, &ctx).unwrap();
                apply_op_instanced(&op, &mut state, &ctx).unwrap();
            }
            let baked = state.baked("b", &ctx);
            state.bake_all(&ctx);
            prop_assert!(state.volumes["b"].data == direct["b"].data, "bake_all differs from pasting at once");
            prop_assert!(baked.data == direct["b"].data, "baked() differs from pasting at once");
            prop_assert!(state.volumes["a"].data == direct["a"].data);
            // and the view frames the turns wrote
            prop_assert!(state.volumes["b"].frames == direct["b"].frames, "bake_all's view frames differ from pasting at once");
            prop_assert!(baked.frames == direct["b"].frames, "baked()'s view frames differ from pasting at once");
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]
        /// A `Copy` over instances carries them as instances of their own sources, clipped to the
        /// copied region; where resampling is exact (both volumes on one grid, whole-voxel
        /// translations) baking that gives exactly the volumes of pasting at once.
        #[test]
        fn carried_copy_then_bake_equals_pasting_at_once(
            inserts in proptest::collection::vec((-3i32..4, -3i32..4, -2i32..3), 1..3),
            copies in proptest::collection::vec((-4i32..5, -4i32..5, -2i32..3), 1..3),
            max in proptest::bool::ANY,
            radius in 0.2f32..0.9,
            seed in 0u64..50,
        ) {
            use crate::edit::run::{apply_op_direct, apply_op_instanced};
            use crate::edit::{Operation, Transform};
            let (_r, w, empty) = ctx_parts();
            let ctx = EditContext { weights: &w, empty, occupied_density: 1.0 };
            let blend = if max { Blend::Max } else { Blend::Over };
            let voxel = 2.0 / 10.0; // an 11^3 grid over [-1, 1]^3
            let shift = |(x, y, z): (i32, i32, i32)| Transform { translate: [x as f32 * voxel, y as f32 * voxel, z as f32 * voxel], pivot: Some([0.0; 3]), ..Transform::default() };
            let vols: BTreeMap<String, DenseVolume> = [("a".to_string(), ramp(11, seed)), ("b".to_string(), ramp(11, seed + 1))].into_iter().collect();
            let mut direct = vols.clone();
            let mut state = EditedVolumes::new(vols);
            let mut ops: Vec<Operation> = inserts.iter().map(|&s| Operation::Insert { from: "a".into(), region: Region::Sphere { center: [0.1, -0.2, 0.0], radius }, into: "b".into(), transform: shift(s), blend }).collect();
            ops.push(Operation::Copy { volume: "b".into(), region: Region::Box { min: [-0.7, -0.5, -0.6], max: [0.3, 0.6, 0.5] }, to: copies.iter().map(|&s| shift(s)).collect(), blend });
            for op in &ops {
                apply_op_direct(op, &mut direct, &ctx).unwrap();
                apply_op_instanced(op, &mut state, &ctx).unwrap();
            }
            let n = state.instances_of("b").len();
            prop_assert_eq!(n, inserts.len() + copies.len() * (1 + inserts.len()), "the copy keeps its base part and each instance as instances");
            state.bake_all(&ctx);
            prop_assert!(state.volumes["b"].data == direct["b"].data, "baked carried copy differs from pasting at once");
        }
    }

    /// A copy over a scaled-down instance reads the instance's own grid: the copied placement is
    /// the copy's transform after the instance's, and the clip keeps only what lay in the region.
    #[test]
    fn carried_copy_keeps_the_source_grid_and_clips_to_the_region() {
        use crate::edit::run::apply_op_instanced;
        use crate::edit::{Operation, Transform};
        let (_r, w, empty) = ctx_parts();
        let ctx = EditContext { weights: &w, empty, occupied_density: 1.0 };
        let vols: BTreeMap<String, DenseVolume> = [("a".to_string(), ramp(9, 3)), ("b".to_string(), ramp(11, 4))].into_iter().collect();
        let mut state = EditedVolumes::new(vols);
        let insert = Operation::Insert { from: "a".into(), region: Region::All, into: "b".into(), transform: Transform { translate: [-0.5, 0.0, 0.0], scale: 0.4, ..Transform::default() }, blend: Blend::Over };
        apply_op_instanced(&insert, &mut state, &ctx).unwrap();
        // the region holds the left half of the placed instance only
        let region = Region::Box { min: [-1.0, -1.0, -1.0], max: [-0.5, 1.0, 1.0] };
        let copy = Operation::Copy { volume: "b".into(), region, to: vec![Transform { translate: [1.0, 0.0, 0.0], ..Transform::default() }], blend: Blend::Over };
        apply_op_instanced(&copy, &mut state, &ctx).unwrap();
        let list = state.instances_of("b");
        assert_eq!(list.len(), 3);
        let (orig, carried) = (&list[0], &list[2]);
        assert!(Arc::ptr_eq(&orig.source, &carried.source), "the carried copy shares the instance's source grid");
        assert!((carried.placement.scale - 0.4).abs() < 1e-6);
        let p = Vec3::new(0.3, 0.1, -0.2);
        assert!((carried.placement.apply(p) - (orig.placement.apply(p) + Vec3::X)).length() < 1e-5);
        // a source point placed left of x = -0.5 is kept, one placed right of it is clipped
        let left = orig.placement.apply_inverse(Vec3::new(-0.6, 0.0, 0.0));
        let right = orig.placement.apply_inverse(Vec3::new(-0.4, 0.0, 0.0));
        assert!(carried.region.contains(left, 0.0) && !carried.region.contains(right, 0.0));
        let b = carried.region.bounds(crate::edit::plan::edit_box(&orig.source)).expect("not empty");
        assert!(b.max.x.abs() < 1e-4, "the clip bounds the region at the source's x = 0 (placed at -0.5): {b:?}");
    }

    /// A `Replace` kept as an instance leaves the empty feature under itself, exactly where the
    /// paste would write (so the base does not show through the instance).
    #[test]
    fn replace_instance_clears_what_the_paste_writes() {
        let (_r, w, empty) = ctx_parts();
        let ctx = EditContext { weights: &w, empty, occupied_density: 1.0 };
        let (a, b) = (ramp(9, 1), ramp(11, 2));
        let region = Region::Sphere { center: [0.0; 3], radius: 0.6 };
        let sim = Similarity { scale: 0.5, rotation: Quat::from_rotation_z(0.4), translation: Vec3::new(0.2, 0.0, 0.1) };
        let mut pasted = b.clone();
        let written = paste(&mut pasted, &a, &region, &sim, Blend::Replace, &ctx);
        let mut state = EditedVolumes::new([("b".to_string(), b.clone())].into_iter().collect());
        let cleared = state.place("b", Arc::new(a), &region, sim, Blend::Replace, &ctx);
        assert!(written > 10 && cleared == written, "{cleared} vs {written}");
        let base = &state.volumes["b"];
        for (i, (p, q)) in pasted.data.chunks(FEATURES).zip(b.data.chunks(FEATURES)).enumerate() {
            let under = base.data[i * FEATURES..(i + 1) * FEATURES].to_vec();
            if p != q {
                assert_eq!(under, empty.to_vec(), "vertex {i}: written by the paste, so cleared beneath the instance");
            } else {
                assert_eq!(under, q.to_vec(), "vertex {i}: not written, so untouched");
            }
        }
    }
}
