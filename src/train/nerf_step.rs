//! One training step of a NeRF-baseline scene ([`crate::volume::nerf`]): the rays as for a volume
//! ([`super::step`]), then each task back-propagates its samples' feature gradients through the
//! scene's MLP into its own buffer, the buffers are summed in task order (deterministic), and dense
//! Adam updates the MLP.

use super::adam::{AdamParams, AdamState};
use super::config::TrainConfig;
use super::scene::SceneState;
use super::step::{finish_step, ray_phase, StepPhases, StepStats, TaskWork, TASKS};
use crate::renderer::mlp::Weights;
use crate::renderer::GradMode;
use crate::volume::nerf::{NerfField, NerfLookup};
use rayon::prelude::*;

/// A NeRF-baseline scene being trained: its MLP and Adam's moments.
pub struct NerfState {
    pub field: NerfField,
    pub adam: AdamState,
}

impl NerfState {
    pub fn new(field: NerfField) -> Self {
        let n = field.params.len();
        Self { field, adam: AdamState::new(n) }
    }

    /// Bytes held: the parameters and Adam's two moments.
    pub fn training_bytes(&self) -> usize {
        12 * self.field.params.len()
    }
}

/// The per-task buffers of NeRF steps and their gradients, kept between steps.
pub struct NerfWork {
    works: Vec<TaskWork<NerfLookup<f32>>>,
    grads: Vec<Vec<f32>>,
}

impl Default for NerfWork {
    fn default() -> Self {
        Self { works: (0..TASKS).map(|_| TaskWork::default()).collect(), grads: vec![Vec::new(); TASKS] }
    }
}

/// Run one step of `scene` (which must hold a NeRF MLP).
#[allow(clippy::too_many_arguments)]
pub fn train_step_nerf(scene: &mut SceneState, weights: &Weights<f32>, cfg: &TrainConfig, lr: f32, seed: u64, nw: &mut NerfWork, renderer_grad: &mut [f32], frozen: bool) -> StepStats {
    let res = scene.volume.res;
    let marcher = scene.marcher(cfg);
    let mode = if frozen { GradMode::Skip } else { GradMode::Accumulate };
    let mut phases = StepPhases::default();
    let t0 = std::time::Instant::now();
    let nerf = scene.nerf.as_ref().expect("a NeRF scene");
    let view = nerf.field.view(res);
    ray_phase(scene, &view, &marcher, weights, cfg, seed, &mut nw.works, renderer_grad.len(), mode, &[], |_| Some((0, 0)));
    let t1 = std::time::Instant::now();
    phases.rays = (t1 - t0).as_secs_f64();
    let n = nerf.field.params.len();
    nw.works.par_iter().zip(nw.grads.par_iter_mut()).for_each(|(w, g)| {
        g.clear();
        g.resize(n, 0.0);
        let mut acts = Vec::new();
        for (rec, d) in w.recs.iter().zip(&w.dfeat) {
            view.backward(rec, d, g, &mut acts);
        }
    });
    let mut grad = vec![0.0f32; n];
    for g in &nw.grads {
        for (a, b) in grad.iter_mut().zip(g) {
            *a += b;
        }
    }
    phases.scatter = t1.elapsed().as_secs_f64();
    let t2 = std::time::Instant::now();
    let st = scene.nerf.as_mut().expect("a NeRF scene");
    // the MLP's own rate, decayed as the volume's (`lr` is `lr_volume` times the decay)
    st.adam.update_dense(&AdamParams::default(), cfg.lr_nerf * lr / cfg.lr_volume, &mut st.field.params, &grad);
    let out_of_range = crate::math::first_out_of_range(&st.field.params).is_some();
    phases.adam = t2.elapsed().as_secs_f64();
    finish_step(scene, cfg, lr, &nw.works, renderer_grad, frozen, phases, n, out_of_range)
}
