//! Training configuration (RON, every field optional with a default; unknown fields are errors).

use serde::{Deserialize, Serialize};
use std::path::Path;

/// How long a coarse-to-fine stage lasts.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum Until {
    /// A fixed number of steps.
    Steps(u64),
    /// Wall-clock training seconds.
    Seconds(f64),
    /// This fraction of the run's budget (`--seconds` or `--steps`).
    Share(f64),
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stage {
    /// Vertices per axis.
    pub resolution: usize,
    pub until: Until,
    /// This stage's march step in voxels of its grid (left out: the run's `step_per_voxel`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub step_per_voxel: Option<f32>,
}

impl Stage {
    /// A stage at the run's march step.
    pub fn new(resolution: usize, until: Until) -> Self {
        Self { resolution, until, step_per_voxel: None }
    }
}

/// Rays per step that grow with the number of steps taken: `rays_per_batch` until step
/// `after_steps`, then doubled every `every_steps` steps, up to `max_rays`. A fast machine or a
/// long budget then takes fewer, larger steps late in the run instead of ever more small ones,
/// which fit the training views' noise (README, Known limits: the 600 s plateau).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BatchGrowth {
    pub after_steps: u64,
    pub every_steps: u64,
    pub max_rays: usize,
}

/// What to do with Adam's moments when a stage upsamples the volume.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum OptimizerAtStage {
    /// Start the moments from zero at the new resolution.
    Reset,
    /// Resample the moments trilinearly with the features.
    Carry,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum Loss {
    Mse,
    /// Huber with threshold `delta` (in display units) would be configurable; fixed at 0.1.
    Huber,
}

/// Sparse training: which upsamplings keep only the bricks near occupied space.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Sparsity {
    /// Upsampling to a stage of at least this many vertices per axis keeps only the bricks under
    /// occupied occupancy cells; the others read the renderer's empty feature from then on and
    /// cost no memory, gradient or optimiser work. Coarser stages stay dense (their occupancy is
    /// still being learnt).
    pub from_resolution: usize,
    /// Bricks kept around each occupied one, per direction.
    pub dilation: usize,
}

impl Default for Sparsity {
    fn default() -> Self {
        Self { from_resolution: 64, dilation: 1 }
    }
}

/// The background a training ray's target and prediction are blended onto, for datasets with
/// alpha (opaque data has no background: every pixel is content). With `x = p_disp - c a_gt` and
/// `y = a_gt - a` per channel (display values, sRGB blend), a ray on background `b` has the error
/// `x + b y`; over backgrounds of mean `m` and variance `v`, `E[(x + b y)^2] = (x + m y)^2 + v y^2`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub enum TrainBackground {
    /// A colour drawn uniformly in `[0, 1]^3` per ray: empty space is learnt as empty, through
    /// Monte Carlo noise in every gradient.
    Random,
    /// The dataset's background (white for Blender data) on every ray: what a white-background
    /// benchmark scores, but opacity is not held where the surface is as bright as the background.
    Dataset,
    /// The loss over backgrounds of per-channel `mean` and `variance`, in closed form: every ray on
    /// the grey `mean`, plus `variance (a - a_gt)^2`. `(mean: 0.5, variance: 1/12)` is `Random`'s loss
    /// in expectation, without its noise. Exact for `Loss::Mse` and the sRGB blend; under `Huber` or
    /// `--blend linear` the same two terms are used as an approximation.
    Expected { mean: f32, variance: f32 },
}

impl TrainBackground {
    /// `Random`'s expectation: uniform on [0, 1] has mean 1/2 and variance 1/12.
    pub const RANDOM_EXPECTED: Self = Self::Expected { mean: 0.5, variance: 1.0 / 12.0 };
}

/// Where in its pixel a training ray passes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum PixelSampling {
    /// A uniform random point of the pixel: learns the unfiltered scene.
    Jitter,
    /// The pixel centre, as views are rendered: learns what a centre ray must return for a
    /// box-filtered (anti-aliased) image, so edges match the ground truth's filtering.
    Centre,
}

/// How each scene is encoded: a feature volume (dense, then sparse bricks), or a multiresolution
/// hash grid (Instant-NGP) whose concatenated levels give the renderer its `F` features.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub enum EncodingChoice {
    #[default]
    Volume,
    /// `Hash(levels: 8, table_size_log2: 16, features_per_level: 2, base_resolution: 16, max_resolution: 128)`.
    Hash { levels: usize, table_size_log2: u32, features_per_level: usize, base_resolution: usize, max_resolution: usize },
    /// `Nerf(frequencies: 10, width: 64, depth: 3)`: NeRF's positional-encoding MLP per scene, a
    /// baseline for error against time (not editable, not fitted).
    Nerf { frequencies: usize, width: usize, depth: usize },
}

impl EncodingChoice {
    /// The hash grid's spec (`None` for a volume).
    pub fn hash_spec(&self) -> Option<crate::volume::hash::HashSpec> {
        match *self {
            EncodingChoice::Volume | EncodingChoice::Nerf { .. } => None,
            EncodingChoice::Hash { levels, table_size_log2, features_per_level, base_resolution, max_resolution } => Some(crate::volume::hash::HashSpec { levels, table_size_log2, features_per_level, base_resolution, max_resolution }),
        }
    }

    /// The NeRF baseline's spec (`None` otherwise).
    pub fn nerf_spec(&self) -> Option<crate::volume::nerf::NerfSpec> {
        match *self {
            EncodingChoice::Nerf { frequencies, width, depth } => Some(crate::volume::nerf::NerfSpec { frequencies, width, depth }),
            _ => None,
        }
    }

    /// `Nerf` with the default spec ([`crate::volume::nerf::NerfSpec::default`]).
    pub fn default_nerf() -> Self {
        let s = crate::volume::nerf::NerfSpec::default();
        EncodingChoice::Nerf { frequencies: s.frequencies, width: s.width, depth: s.depth }
    }

    /// `Hash` with the default spec ([`crate::volume::hash::HashSpec::default`]), its finest level
    /// at `finest_stage` (the resolution of the schedule's finest stage, which sets the march's
    /// sample spacing) when given.
    pub fn default_hash(finest_stage: Option<usize>) -> Self {
        let s = crate::volume::hash::HashSpec::default();
        let max_resolution = finest_stage.map_or(s.max_resolution, |r| r.max(s.base_resolution));
        EncodingChoice::Hash { levels: s.levels, table_size_log2: s.table_size_log2, features_per_level: s.features_per_level, base_resolution: s.base_resolution, max_resolution }
    }
}

/// What a scene's volume spans.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub enum SpaceChoice {
    /// `Contract(shell: 1.0)` (mip-NeRF 360's contraction) for an opaque dataset (its photos see beyond the box), `Box` for a
    /// masked one.
    Auto,
    /// The scene box only: what lies outside it is not modelled.
    Box,
    /// The scene box plus a contracted shell holding everything beyond it
    /// ([`crate::math::contract`]); `shell` is its thickness in half box sizes.
    Contract { shell: f32 },
}

/// Shell thickness of [`SpaceChoice::Auto`] for opaque datasets.
pub const AUTO_SHELL: f32 = 1.0;

impl SpaceChoice {
    /// The volume space for a dataset whose images have alpha (`has_alpha`) or not.
    pub fn resolve(self, has_alpha: bool) -> crate::volume::VolumeSpace {
        use crate::volume::VolumeSpace;
        match self {
            SpaceChoice::Auto if has_alpha => VolumeSpace::Box,
            SpaceChoice::Auto => VolumeSpace::Contracted { shell: AUTO_SHELL },
            SpaceChoice::Box => VolumeSpace::Box,
            SpaceChoice::Contract { shell } => VolumeSpace::Contracted { shell },
        }
    }

    /// Parse `auto`, `box` or `contract[:K]`.
    pub fn parse(text: &str) -> Result<Self, String> {
        let bad = || format!("`{text}`: expected auto, box, or contract[:K] with a shell thickness K in (0, 4]");
        match text.split_once(':') {
            None if text == "auto" => Ok(SpaceChoice::Auto),
            None if text == "box" => Ok(SpaceChoice::Box),
            None if text == "contract" => Ok(SpaceChoice::Contract { shell: AUTO_SHELL }),
            Some(("contract", k)) => match k.parse::<f32>() {
                Ok(shell) if shell > 0.0 && shell <= 4.0 => Ok(SpaceChoice::Contract { shell }),
                _ => Err(bad()),
            },
            _ => Err(bad()),
        }
    }
}

/// Per-image colour correction ([`crate::math::colour`]), learnt with the volume: one affine map
/// in linear light per training image, for photos whose exposure and white balance vary.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ColourCorrection {
    /// Weight of `mean over images |c - identity|^2` added to the loss (keeps the scene's own
    /// colours from drifting into the corrections).
    pub regularisation: f32,
    /// Adam's learning rate for the corrections (decays with the volume's).
    pub lr: f32,
}

impl Default for ColourCorrection {
    fn default() -> Self {
        Self { regularisation: 1e-2, lr: 5e-3 }
    }
}

/// Which levels of a hash grid the coarse-to-fine stages read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum HashLevels {
    /// Levels coarser than the stage's voxels (`N_l < R`, at least one); every level in the last stage.
    ByStage,
    /// Every level at every stage.
    All,
}

/// The whole training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrainConfig {
    pub stages: Vec<Stage>,
    pub optimizer_at_stage: OptimizerAtStage,
    pub rays_per_batch: usize,
    /// Grow the rays per step late in long runs (`None`: `rays_per_batch` throughout). By default
    /// doubled at 100 000 steps and again at 150 000, to 8192 rays (session 23: spheres alone for
    /// 600 s 41.21 / 33.35 dB against 41.03 / 33.16 without; runs of up to 120 s never reach it).
    pub batch_growth: Option<BatchGrowth>,
    pub lr_volume: f32,
    /// The shared renderer's learning rate (1e-2 since session 11: against 3e-3, +0.3 to +0.5 dB on
    /// spheres at 60 and 120 s and +0.4 dB on cornell at 60 s, side by side).
    pub lr_renderer: f32,
    /// Learning rates decay exponentially to this factor at the end of the budget.
    pub lr_final_factor: f32,
    /// Runs longer than this many steps end lower: at `lr_final_factor * lr_final_steps / steps`
    /// (`None`: always at `lr_final_factor`; [`super::schedule::Schedule::lr_decay`]). 40 000 by
    /// default since session 25: a fast machine or a long budget takes many more steps at each
    /// rate and over-fits the training views (spheres alone at 600 s, two pairs side by side:
    /// 41.67 and 41.62 dB against 41.38 and 41.10 without, README Performance); runs of up to
    /// 40 000 steps are unchanged.
    pub lr_final_steps: Option<u64>,
    /// Polyak averaging (CPU backend): the run keeps the exponential moving average of each
    /// volume's values and of the renderer's parameters, `e <- d e + (1 - d) p` every step with
    /// this decay `d` (the volume's restarted at each stage), instead of the last step's values
    /// (`None`, the default: the last values). Evaluations during the run read the live values.
    pub ema_decay: Option<f32>,
    pub loss: Loss,
    /// Weight of the total-variation regulariser on the features touched by a batch (0 = off).
    pub tv_weight: f32,
    /// Marching step in voxels of the current resolution (1.0 since session 16; renders take the
    /// same default: [`crate::render::DEFAULT_STEP_PER_VOXEL`]). Against 0.5, alternating at equal
    /// time: spheres 120 s +0.16 dB, garden 60 s +0.73 dB, cornell (≈ 60 s) +1.6 dB, and half
    /// the samples per rendered frame.
    pub step_per_voxel: f32,
    /// How each scene is encoded (`Volume`, or `Hash(..)`).
    pub encoding: EncodingChoice,
    /// The NeRF baseline's MLP learning rate (NeRF's 5e-4; decays like `lr_volume`).
    pub lr_nerf: f32,
    /// Hash grids: table entries start uniform in `[-hash_init_scale, hash_init_scale]`.
    pub hash_init_scale: f32,
    /// Hash grids: which levels the coarse stages read (`ByStage`: those coarser than the stage's
    /// voxels, every level in the last stage; `All`: every level from the first step, as
    /// Instant-NGP trains; the stages then set only the march's step and occupancy).
    pub hash_levels: HashLevels,
    /// What each scene's volume spans: its box, or the box and a contracted shell beyond it.
    pub space: SpaceChoice,
    /// Contracted volumes: weight of a penalty on the opacity of each ray's shell samples (per
    /// ray, beside the photometric loss): what the photos leave ambiguous, such as a uniform sky,
    /// goes onto the sky sample instead of hanging in the shell as floaters. 0: off.
    pub shell_opacity: f32,
    /// Weight the shell penalty by how few training cameras see each shell sample: the sample's
    /// penalty is `shell_opacity * max(1, K / n)`, `n` the cameras whose frustum holds its nearest
    /// vertex (counted up to `K`; none counts as one). What only a few photos see can be fitted by
    /// a haze in front of the sky as well as by the sky itself; this pushes it to the sky harder.
    /// Default 8 (README, Unbounded scenes: on garden a third to a half of the floaters at the same
    /// PSNR or better); 0: a uniform penalty.
    pub shell_opacity_cameras: usize,
    /// Gate each ray's shell penalty by `f + (1 - f) T_sky^p` with this power `p` and the floor
    /// `f` below (`T_sky` the transmittance in front of its sky sample, 0 when the ray ends before
    /// it, held constant in the gradient): rays that reach the sky push what they hold in the shell
    /// onto it, rays that end on a surface in the shell (far ground) are pushed only by the floor.
    /// The coverage weighting's excess is not gated: a shell sample's penalty is
    /// `shell_opacity (gate + max(1, K / n) - 1)`, so what only a few photos see is pushed as
    /// before, gate or not. `p = 0`: no gate (the default until session 30, which left the ground
    /// painted on the sky sample: garden 29.0 against 31.1 dB at 8 000 steps, and haze; README,
    /// Unbounded scenes). Default `p = 8`, `f = 0.1`.
    pub shell_opacity_sky_power: f32,
    /// The sky gate's floor `f` (see `shell_opacity_sky_power`).
    pub shell_opacity_sky_floor: f32,
    /// Weight of mip-NeRF 360's distortion loss on each ray's weights
    /// (`sum_ij w_i w_j |s_i - s_j| + 1/3 sum_i w_i^2 ds_i`, `s` the path length through the grid
    /// over `R - 1`): it gathers
    /// what a ray holds into one place. 0.001 by default since session 22 (README, Performance: at
    /// equal time cornell +0.8 dB, garden +0.16 dB with half the hazy rays, spheres level, and
    /// renders 1.3-4x fewer samples); 0: off.
    pub distortion: f32,
    /// Contracted volumes: the distortion loss takes each ray's sky sample into its pair sums, at
    /// the far shell, with no span of its own (`false`: the sky sample is left out of it). On by
    /// default since session 30: a surface split between its place and the sky sample behind it
    /// pays `w_i w_sky |s_sky - s_i|`, so the ground is not half painted on the sky (README,
    /// Unbounded scenes).
    pub distortion_sky: bool,
    /// At the end of training, vertices whose trilinear support fewer than this many training
    /// cameras see (frustums, no occlusion: [`crate::volume::coverage`]) are set to the empty
    /// feature: the photos cannot place anything there (one view gives no depth), so what the volume
    /// holds there shows as floaters from new views. 2 (the default): on garden at 60 s +0.36 dB on
    /// the test views and fewer floaters; spheres and the other orbits see every vertex from at
    /// least 2 cameras, so nothing changes there. 0: off.
    pub coverage_min_cameras: usize,
    /// The same before each upsampling to the next stage, with its own threshold (0, the default:
    /// off): what a coarse stage put where few cameras look is not carried into the finer grid, and
    /// the photos grow back what they need. At 4 on garden (60 s, two pairs of runs) the floaters'
    /// mean opacity fell by a quarter to two fifths, but PSNR and the share of hazy rays moved
    /// either way within the runs' spread, so it stays off.
    pub coverage_min_cameras_stages: usize,
    /// Before each upsampling to the next stage, empty the groups of this many vertices per axis
    /// that the training photos do not need ([`crate::render::needed`], every 4th pixel traced),
    /// on the CPU backend (0, the default: off).
    pub clean_at_stages: usize,
    /// Per-image colour correction (`None`: off, the default).
    pub colour_correction: Option<ColourCorrection>,
    /// The background of training rays for datasets with alpha (`TrainBackground`). The default,
    /// `Expected(mean: 0.5, variance: 1/12)`, is `Random`'s loss without its noise.
    pub background: TrainBackground,
    /// How straight alpha is blended onto the background, for the targets and the predictions
    /// alike: `Srgb` (on the stored values, the field's convention) or `Linear` (in linear light).
    pub blend: crate::math::blend::AlphaBlend,
    /// Where in its pixel a training ray passes.
    pub pixel_sampling: PixelSampling,
    /// Colour depends on view direction.
    pub view_dependent: bool,
    /// Occupancy: cells per axis at most, refresh interval (steps), warm-up (steps), decay, and the
    /// alpha a cell must reach over half a voxel to count as occupied (half a voxel whatever
    /// `step_per_voxel` is, as renders measure it: [`crate::render::occupancy::OCCUPANCY_STEP_PER_VOXEL`]).
    pub occupancy_cells_max: usize,
    pub occupancy_every: u64,
    pub occupancy_warmup: u64,
    pub occupancy_decay: f32,
    pub occupancy_alpha: f32,
    /// Sparse training (`None`: every brick at every stage, the dense volume in brick layout).
    pub sparse: Option<Sparsity>,
    /// Multi-scene: steps on one scene before drawing the next.
    pub steps_per_round: u64,
    /// Evaluation: every this many training seconds, and additionally at these seconds.
    pub eval_every_seconds: f64,
    pub eval_at_seconds: Vec<f64>,
    /// Number of test views (evenly spaced) used for the PSNR curve.
    pub eval_views: usize,
    /// Checkpoint every this many training seconds (0 = only at the end).
    pub checkpoint_every_seconds: f64,
    /// Initial feature scale (uniform in [-s, s]).
    pub init_scale: f32,
    pub seed: u64,
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            stages: vec![
                Stage::new(16, Until::Share(0.05)),
                Stage::new(32, Until::Share(0.15)),
                Stage::new(64, Until::Share(0.50)),
                Stage::new(128, Until::Share(0.30)),
            ],
            optimizer_at_stage: OptimizerAtStage::Reset,
            rays_per_batch: 2048,
            batch_growth: Some(BatchGrowth { after_steps: 100_000, every_steps: 50_000, max_rays: 8192 }),
            lr_volume: 0.05,
            lr_renderer: 1e-2,
            lr_final_factor: 0.02,
            lr_final_steps: Some(40_000),
            ema_decay: None,
            loss: Loss::Mse,
            tv_weight: 0.0,
            step_per_voxel: crate::render::DEFAULT_STEP_PER_VOXEL,
            encoding: EncodingChoice::Volume,
            hash_init_scale: 1e-4,
            hash_levels: HashLevels::ByStage,
            lr_nerf: 5e-4,
            space: SpaceChoice::Auto,
            colour_correction: None,
            shell_opacity: 0.003,
            shell_opacity_cameras: 8,
            shell_opacity_sky_power: 8.0,
            shell_opacity_sky_floor: 0.1,
            distortion: 0.001,
            distortion_sky: true,
            coverage_min_cameras: 2,
            coverage_min_cameras_stages: 0,
            clean_at_stages: 0,
            background: TrainBackground::RANDOM_EXPECTED,
            blend: crate::math::blend::AlphaBlend::Srgb,
            pixel_sampling: PixelSampling::Centre,
            view_dependent: true,
            occupancy_cells_max: 64,
            occupancy_every: 16,
            occupancy_warmup: 64,
            occupancy_decay: 0.9,
            occupancy_alpha: 0.005,
            sparse: Some(Sparsity::default()),
            steps_per_round: 32,
            eval_every_seconds: 10.0,
            eval_at_seconds: vec![15.0, 60.0, 120.0, 300.0, 600.0],
            eval_views: 5,
            checkpoint_every_seconds: 60.0,
            init_scale: 0.1,
            seed: 0,
        }
    }
}

#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read: {err}")]
    Read { path: String, err: std::io::Error },
    #[error("{path}:{line}:{col}: {msg}")]
    Parse { path: String, line: usize, col: usize, msg: String },
    #[error("{path}: {msg}")]
    Invalid { path: String, msg: String },
}

impl TrainConfig {
    /// Rays of the step after `steps` steps: `rays_per_batch`, grown by [`BatchGrowth`].
    pub fn rays_at(&self, steps: u64) -> usize {
        match self.batch_growth {
            Some(g) if steps >= g.after_steps => {
                let doublings = 1 + (steps - g.after_steps) / g.every_steps.max(1);
                let grown = self.rays_per_batch.saturating_mul(1usize << doublings.min(30));
                grown.min(g.max_rays.max(self.rays_per_batch))
            }
            _ => self.rays_per_batch,
        }
    }

    /// The march step (voxels) of training at grid resolution `res`: the step of the first stage at
    /// that resolution when it names one, else `step_per_voxel`.
    pub fn step_at(&self, res: usize) -> f32 {
        self.stages.iter().find(|s| s.resolution == res).and_then(|s| s.step_per_voxel).unwrap_or(self.step_per_voxel)
    }

    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let p = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError::Read { path: p.clone(), err: e })?;
        let c: TrainConfig = ron::from_str(&text).map_err(|e| ConfigError::Parse { path: p.clone(), line: e.position.line, col: e.position.col, msg: e.code.to_string() })?;
        c.validate().map_err(|msg| ConfigError::Invalid { path: p, msg })?;
        Ok(c)
    }

    /// Checks that do not fit the types.
    pub fn validate(&self) -> Result<(), String> {
        if let Some(n) = self.encoding.nerf_spec() {
            n.validate()?;
            if !(self.lr_nerf.is_finite() && self.lr_nerf > 0.0) {
                return Err("lr_nerf: expected a positive number".into());
            }
            if self.tv_weight > 0.0 {
                return Err("encoding Nerf: tv_weight applies to feature volumes only (set it to 0)".into());
            }
        }
        if let Some(h) = self.encoding.hash_spec() {
            h.validate(crate::renderer::FEATURES)?;
            if self.tv_weight > 0.0 {
                return Err("encoding Hash: tv_weight applies to feature volumes only (set it to 0)".into());
            }
        }
        if !(self.hash_init_scale.is_finite() && self.hash_init_scale >= 0.0 && self.hash_init_scale <= 1.0) {
            return Err("hash_init_scale: expected a number in [0, 1]".into());
        }
        if !(self.distortion.is_finite() && self.distortion >= 0.0) {
            return Err(format!("distortion: expected a number >= 0, got {}", self.distortion));
        }
        if self.stages.is_empty() {
            return Err("stages: at least one stage is needed".into());
        }
        for (i, s) in self.stages.iter().enumerate() {
            if !(2..=1024).contains(&s.resolution) {
                return Err(format!("stages[{i}].resolution: expected 2..=1024, got {}", s.resolution));
            }
            if i > 0 && s.resolution < self.stages[i - 1].resolution {
                return Err(format!("stages[{i}].resolution: stages must not go from fine to coarse"));
            }
            match s.until {
                Until::Share(f) if !(f > 0.0 && f.is_finite()) => return Err(format!("stages[{i}].until: Share must be positive")),
                Until::Seconds(f) if !(f > 0.0 && f.is_finite()) => return Err(format!("stages[{i}].until: Seconds must be positive")),
                _ => {}
            }
        }
        let pos = |name: &str, v: f32| if v.is_finite() && v >= 0.0 { Ok(()) } else { Err(format!("{name}: expected a finite non-negative number")) };
        pos("lr_volume", self.lr_volume)?;
        pos("lr_renderer", self.lr_renderer)?;
        pos("tv_weight", self.tv_weight)?;
        if !(self.step_per_voxel > 0.0 && self.step_per_voxel.is_finite()) {
            return Err("step_per_voxel: expected a positive number".into());
        }
        for (i, s) in self.stages.iter().enumerate() {
            if let Some(v) = s.step_per_voxel {
                if !(v > 0.0 && v.is_finite()) {
                    return Err(format!("stages[{i}].step_per_voxel: expected a positive number, got {v}"));
                }
            }
        }
        if let Some(d) = self.ema_decay {
            if !(d > 0.0 && d < 1.0) {
                return Err(format!("ema_decay: expected a decay in (0, 1), got {d}"));
            }
        }
        if self.rays_per_batch == 0 || self.eval_views == 0 || self.steps_per_round == 0 {
            return Err("rays_per_batch, eval_views and steps_per_round must be at least 1".into());
        }
        if let Some(g) = self.batch_growth {
            if g.every_steps == 0 || g.max_rays > 1 << 22 {
                return Err(format!("batch_growth: every_steps must be at least 1 and max_rays at most {} (got {} and {})", 1 << 22, g.every_steps, g.max_rays));
            }
        }
        if self.rays_per_batch > 1 << 22 {
            return Err(format!("rays_per_batch: at most {} (got {})", 1 << 22, self.rays_per_batch));
        }
        if !(self.lr_final_factor.is_finite() && self.lr_final_factor >= 0.0) {
            return Err("lr_final_factor: expected a finite number >= 0".into());
        }
        if self.lr_final_steps == Some(0) {
            return Err("lr_final_steps: expected a number of steps >= 1 (or None)".into());
        }
        if !(self.init_scale.is_finite() && self.init_scale >= 0.0 && self.init_scale <= crate::math::VALUE_ABS_MAX) {
            return Err(format!("init_scale: expected a number in [0, {}]", crate::math::VALUE_ABS_MAX));
        }
        if self.occupancy_every == 0 || self.occupancy_cells_max == 0 {
            return Err("occupancy_every and occupancy_cells_max must be at least 1".into());
        }
        if !(0.0..=1.0).contains(&self.occupancy_decay) {
            return Err("occupancy_decay: expected a number in [0, 1]".into());
        }
        if !(self.occupancy_alpha > 0.0 && self.occupancy_alpha < 1.0) {
            return Err("occupancy_alpha: expected a number in (0, 1)".into());
        }
        if !(self.eval_every_seconds.is_finite() && self.eval_every_seconds >= 1e-3) {
            return Err("eval_every_seconds: expected a finite number >= 0.001".into());
        }
        if let Some(t) = self.eval_at_seconds.iter().find(|t| !(t.is_finite() && **t >= 0.0)) {
            return Err(format!("eval_at_seconds: expected finite non-negative seconds, got {t}"));
        }
        if !(self.checkpoint_every_seconds.is_finite() && self.checkpoint_every_seconds >= 0.0) {
            return Err("checkpoint_every_seconds: expected a finite number >= 0 (0: only at the end)".into());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `TrainConfig::load` of `text` written to a file `t.ron`.
    fn load(text: &str) -> Result<TrainConfig, ConfigError> {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.ron");
        std::fs::write(&p, text).unwrap();
        TrainConfig::load(&p)
    }

    #[test]
    fn parses_partial_config_and_reports_position() {
        let c = load("(rays_per_batch: 1024, stages: [(resolution: 16, until: Steps(10))])").unwrap();
        assert_eq!(c.rays_per_batch, 1024);
        assert_eq!(c.stages.len(), 1);
        let e = load("(\n  rays_per_batch: 1024,\n  rays_per_bach: 3,\n)").unwrap_err().to_string();
        assert!(e.contains("t.ron:3:") && e.contains("rays_per_bach"), "{e}");
        assert!(load("(stages: [(resolution: 64, until: Steps(1)), (resolution: 16, until: Steps(1))])").unwrap_err().to_string().contains("stages[1]"));
    }

    #[test]
    fn batch_growth_doubles_the_rays_on_schedule_up_to_the_cap() {
        let c = load("(rays_per_batch: 1000, batch_growth: Some((after_steps: 100, every_steps: 50, max_rays: 5000)))").unwrap();
        let at: Vec<usize> = [0, 99, 100, 149, 150, 199, 200, 10_000].iter().map(|&s| c.rays_at(s)).collect();
        assert_eq!(at, [1000, 1000, 2000, 2000, 4000, 4000, 5000, 5000]);
        let d = TrainConfig::default();
        assert_eq!((d.rays_at(99_999), d.rays_at(100_000), d.rays_at(150_000), d.rays_at(1 << 40)), (2048, 4096, 8192, 8192));
        assert_eq!(TrainConfig { batch_growth: None, ..d }.rays_at(1 << 40), 2048);
        assert!(load("(batch_growth: Some((after_steps: 1, every_steps: 0, max_rays: 8)))").unwrap_err().to_string().contains("batch_growth"));
    }

    #[test]
    fn ema_decay_must_lie_between_0_and_1() {
        assert_eq!(load("(ema_decay: Some(0.999))").unwrap().ema_decay, Some(0.999));
        for bad in ["0.0", "1.0", "1.5", "-0.1"] {
            let e = load(&format!("(ema_decay: Some({bad}))")).unwrap_err().to_string();
            assert!(e.contains("ema_decay"), "{bad}: {e}");
        }
        assert_eq!(TrainConfig::default().ema_decay, None);
    }

    #[test]
    fn a_stage_may_name_its_own_march_step() {
        let c = load("(step_per_voxel: 1.0, stages: [(resolution: 16, until: Share(0.5)), (resolution: 32, until: Share(0.5), step_per_voxel: Some(0.5))])").unwrap();
        assert_eq!((c.step_at(16), c.step_at(32)), (1.0, 0.5));
        // a stage without a step writes none (configs written before the field read the same)
        assert!(!ron::to_string(&c.stages[0]).unwrap().contains("step_per_voxel"));
        let e = load("(stages: [(resolution: 16, until: Share(1.0), step_per_voxel: Some(0.0))])").unwrap_err().to_string();
        assert!(e.contains("stages[0].step_per_voxel"), "{e}");
    }
}
