//! One training step of a hash-grid scene ([`crate::volume::hash`]): the rays as for a volume
//! ([`super::step`]), then the scatter and sparse Adam per level, levels in parallel.
//!
//! Each level's worker walks every task's records in order (so sums are deterministic), adds
//! `w_k dfeat[l P + c]` into its level's dense gradient at the 8 corner entries, lists the entries
//! it touched, then runs Adam (LazyAdam: the global step's bias correction) on those entries only
//! and zeroes their gradient again.

use super::adam::{adam_one, AdamParams, AdamState};
use super::config::TrainConfig;
use super::scene::{SceneState, UNTOUCHED};
use super::step::{finish_step, ray_phase, StepPhases, StepStats, TaskWork, TASKS};
use crate::prefetch::RECORDS_AHEAD;
use crate::renderer::mlp::Weights;
use crate::renderer::GradMode;
use crate::volume::hash::{HashGrid, HashLookup};
use rayon::prelude::*;

/// A hash grid being trained: the table, Adam's moments (same layout), and the step's gradient
/// (zero outside a step) with its touched marks.
pub struct HashState {
    pub grid: HashGrid,
    pub adam: AdamState,
    grad: Vec<f32>,
    touched: Vec<u32>,
}

impl HashState {
    pub fn new(grid: HashGrid) -> Self {
        let n = grid.data.len();
        let entries = n / grid.spec.features_per_level;
        Self { grid, adam: AdamState::new(n), grad: vec![0.0; n], touched: vec![UNTOUCHED; entries] }
    }

    /// Bytes held: the table, Adam's two moments, the gradient and the touched marks.
    pub fn training_bytes(&self) -> usize {
        4 * (self.grid.data.len() * 4 + self.touched.len())
    }
}

/// The per-task buffers of hash steps, and each level's touched-entry list, kept between steps.
pub struct HashWork {
    works: Vec<TaskWork<HashLookup<f32>>>,
    /// Per level: the entries the step touched, and its scatter's corners of one task's records
    /// (kept across steps, so the scatter allocates nothing).
    levels: Vec<LevelWork>,
}

/// One level's share of [`HashWork`].
#[derive(Default)]
struct LevelWork {
    list: Vec<u32>,
    corners: Vec<([u32; 8], [f32; 8])>,
}

impl Default for HashWork {
    fn default() -> Self {
        Self { works: (0..TASKS).map(|_| TaskWork::default()).collect(), levels: Vec::new() }
    }
}

/// A level whose step touched at least `1 / SWEEP_SHARE` of its entries is updated in table order.
const SWEEP_SHARE: usize = 8;

/// `buf` cut into one slice per level (`len(l)` values each, in order).
fn per_level<T>(mut buf: &mut [T], lens: impl Iterator<Item = usize>) -> Vec<&mut [T]> {
    lens.map(|n| {
        let (a, b) = std::mem::take(&mut buf).split_at_mut(n);
        buf = b;
        a
    })
    .collect()
}

/// Run one step of `scene` (which must hold a hash grid).
#[allow(clippy::too_many_arguments)]
pub fn train_step_hash(scene: &mut SceneState, weights: &Weights<f32>, cfg: &TrainConfig, lr: f32, seed: u64, hw: &mut HashWork, renderer_grad: &mut [f32], frozen: bool) -> StepStats {
    let res = scene.volume.res;
    let marcher = scene.marcher(cfg);
    let mode = if frozen { GradMode::Skip } else { GradMode::Accumulate };
    let mut phases = StepPhases::default();
    let t0 = std::time::Instant::now();
    {
        let hash = scene.hash.as_ref().expect("a hash scene");
        ray_phase(scene, &hash.grid.view(res), &marcher, weights, cfg, seed, &mut hw.works, renderer_grad.len(), mode, &[], |_| Some((0, 0)));
    }
    let t1 = std::time::Instant::now();
    phases.rays = (t1 - t0).as_secs_f64();
    let h = scene.hash.as_mut().expect("a hash scene");
    h.adam.step += 1;
    let (hp, step) = (AdamParams::default(), h.adam.step);
    let t = step.max(1) as i32;
    let (a, c2) = (lr / (1.0 - hp.beta1.powi(t)), 1.0 / (1.0 - hp.beta2.powi(t)));
    let p = h.grid.spec.features_per_level;
    let levels = h.grid.levels.clone();
    let active = h.grid.active;
    hw.levels.resize_with(levels.len(), LevelWork::default);
    // the levels' geometry, for the corners (the values are borrowed per level below)
    let view_grid = HashGrid { data: Vec::new(), levels: levels.clone(), spec: h.grid.spec, scene_box: h.grid.scene_box, space: h.grid.space, active };
    let lens = || levels.iter().map(|l| l.entries * p);
    let datas = per_level(&mut h.grid.data[..], lens());
    let ms = per_level(&mut h.adam.m[..], lens());
    let vs = per_level(&mut h.adam.v[..], lens());
    let grads = per_level(&mut h.grad[..], lens());
    let touched = per_level(&mut h.touched[..], levels.iter().map(|l| l.entries));
    let works = &hw.works;
    let out_of_range = std::sync::atomic::AtomicBool::new(false);
    let view = view_grid.view(res);
    datas.into_par_iter().zip(ms).zip(vs).zip(grads).zip(touched).zip(hw.levels.par_iter_mut()).enumerate().for_each(|(l, (((((data, m), v), grad), slot), lw))| {
        let LevelWork { list, corners } = lw;
        list.clear();
        if l >= active {
            return;
        }
        let off = levels[l].offset as u32;
        // the level's corners of every record first, then the scatter with the slots and gradient
        // entries of the record RECORDS_AHEAD ahead prefetched (a fine level's table is far larger
        // than the caches and its corners are hashed apart: the loop waited on those loads)
        for w in works {
            corners.clear();
            corners.extend(w.recs.iter().map(|rec| view.level_corners(l, &rec.x)));
            for (j, (&(idx, wt), d)) in corners.iter().zip(&w.dfeat).enumerate() {
                if let Some((ahead, _)) = corners.get(j + RECORDS_AHEAD) {
                    for &i in ahead {
                        let e = (i as usize).wrapping_sub(off as usize);
                        crate::prefetch::prefetch(slot.as_ptr().wrapping_add(e));
                        crate::prefetch::prefetch(grad.as_ptr().wrapping_add(e.wrapping_mul(p)));
                    }
                }
                for k in 0..8 {
                    let e = (idx[k] - off) as usize;
                    if slot[e] == UNTOUCHED {
                        slot[e] = list.len() as u32;
                        list.push(e as u32);
                    }
                    for c in 0..p {
                        grad[e * p + c] = wt[k].mul_add(d[l * p + c], grad[e * p + c]);
                    }
                }
            }
        }
        if update_level(&hp, a, c2, p, list, slot, data, m, v, grad, list.len() * SWEEP_SHARE >= slot.len()) {
            out_of_range.store(true, std::sync::atomic::Ordering::Relaxed);
        }
    });
    phases.adam = t1.elapsed().as_secs_f64();
    let touched_rows = hw.levels.iter().map(|l| l.list.len()).sum();
    finish_step(scene, cfg, lr, &hw.works, renderer_grad, frozen, phases, touched_rows, out_of_range.load(std::sync::atomic::Ordering::Relaxed))
}

/// Adam on one level's touched entries (`list`, whose `slot`s are set) with `lr_c1 = lr / (1 -
/// beta1^t)` and `c2 = 1 / (1 - beta2^t)`; clears their gradients and slots. Each entry's update is
/// independent of the others', so the order is free: `sweep` walks the table in order (sequential
/// reads, for a level whose step touched a good part of it), otherwise the list's order. Returns
/// whether an updated value left the allowed range.
#[allow(clippy::too_many_arguments)]
fn update_level(hp: &AdamParams, lr_c1: f32, c2: f32, p: usize, list: &[u32], slot: &mut [u32], data: &mut [f32], m: &mut [f32], v: &mut [f32], grad: &mut [f32], sweep: bool) -> bool {
    let mut out_of_range = false;
    let mut update = |e: usize| {
        for i in e * p..(e + 1) * p {
            adam_one(hp, lr_c1, c2, &mut data[i], &mut m[i], &mut v[i], grad[i]);
            grad[i] = 0.0;
        }
        out_of_range |= crate::math::first_out_of_range(&data[e * p..(e + 1) * p]).is_some();
    };
    if sweep {
        for (e, s) in slot.iter_mut().enumerate() {
            if *s != UNTOUCHED {
                update(e);
                *s = UNTOUCHED;
            }
        }
    } else {
        for &e in list {
            update(e as usize);
            slot[e as usize] = UNTOUCHED;
        }
    }
    out_of_range
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The table-order sweep and the list-order update give the same values, moments and cleared
    /// state, bit for bit, for any set of touched entries.
    #[test]
    fn a_level_swept_in_table_order_updates_as_its_list_does() {
        let (entries, p) = (257usize, 2usize);
        let hp = AdamParams::default();
        let mut rng = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        for round in 0..4 {
            let mut slot = vec![UNTOUCHED; entries];
            let mut list = Vec::new();
            for _ in 0..(20 + 60 * round) {
                let e = (next() % entries as u64) as usize;
                if slot[e] == UNTOUCHED {
                    slot[e] = list.len() as u32;
                    list.push(e as u32);
                }
            }
            let vals = |k: u64| -> Vec<f32> { (0..entries * p).map(|i| ((i as u64 * 31 + k) % 97) as f32 / 97.0 - 0.5).collect() };
            let mut grad = vec![0.0f32; entries * p];
            for &e in &list {
                for c in 0..p {
                    grad[e as usize * p + c] = (next() % 1000) as f32 / 500.0 - 1.0;
                }
            }
            let run = |sweep: bool| {
                let (mut s, mut d, mut m, mut v, mut g) = (slot.clone(), vals(1), vals(2).iter().map(|x| x * 0.1).collect::<Vec<_>>(), vals(3).iter().map(|x| x * x).collect::<Vec<_>>(), grad.clone());
                let bad = update_level(&hp, 0.01, 1.5, p, &list, &mut s, &mut d, &mut m, &mut v, &mut g, sweep);
                (bad, s, d, m, v, g)
            };
            let (a, b) = (run(true), run(false));
            assert!(a.1.iter().all(|&s| s == UNTOUCHED), "every slot cleared");
            assert!(a.5.iter().all(|&g| g == 0.0), "every gradient cleared");
            assert_eq!(a, b, "round {round}: sweep and list differ");
            // the touched entries moved, the others did not
            let d0 = vals(1);
            for e in 0..entries {
                let moved = a.2[e * p] != d0[e * p] || a.2[e * p + 1] != d0[e * p + 1];
                assert_eq!(moved, slot[e] != UNTOUCHED, "entry {e}");
            }
        }
    }
}
