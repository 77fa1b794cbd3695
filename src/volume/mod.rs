//! Feature volumes: a dense grid of `F` floats per vertex over the scene box, read trilinearly.
//!
//! Layout (one function defines it, [`vertex_index`]): channels-last, x fastest,
//! `index = ((z R + y) R + x) F + c`. Vertex 0 is on the box minimum, vertex `R-1` on the maximum.

pub mod coverage;
mod field;
mod file;
mod grid;
pub mod hash;
pub mod nerf;
pub mod instance_file;
mod occupancy;
mod similarity;
mod sparse;
mod view;

pub use file::{check_volume, is_hash_grid_file, load_hash_grid, load_volume, load_volume_any, load_volume_with_format, save_hash_grid, save_nerf_field, load_nerf_field, NERF_FORMAT, save_sparse_volume, save_volume, VolumeFileError, VolumeMeta, VolumeStorage, HASH_FORMAT};
pub use grid::{gather, resample, scatter_add, vertex_index};
pub use occupancy::{cell_scale as occupancy_cell_scale, Occupancy, COARSE_BLOCK};
pub use similarity::Similarity;
pub use sparse::{dilate_bricks, in_empty_slot, resample_rows, SparseVolume, BRICK, BRICK3, EMPTY_SLOT};
pub use field::FeatureField;
pub use view::{Corners, GridView};

use crate::dataset::Aabb;
use glam::Vec3;

/// What the grid of a volume spans.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub enum VolumeSpace {
    /// The scene box, linearly: nothing outside it exists.
    #[default]
    Box,
    /// An unbounded scene: the grid spans the outer box of a contraction
    /// ([`crate::math::contract`]) with shell thickness `shell`; the inner box (the scene box) is
    /// the central `1 / (1 + shell)` of each axis, where contracted and world coordinates agree.
    Contracted { shell: f32 },
}

impl VolumeSpace {
    /// The contraction of a grid spanning `grid_box`, if any.
    pub fn contraction(self, grid_box: Aabb) -> Option<crate::math::contract::Contraction> {
        match self {
            VolumeSpace::Box => None,
            VolumeSpace::Contracted { shell } => Some(crate::math::contract::Contraction::from_outer(grid_box.min, grid_box.max, shell)),
        }
    }

    /// The box of world space a volume holds objects in: the grid box, or the inner box of a
    /// contraction (edits must stay inside it).
    pub fn inner_box(self, grid_box: Aabb) -> Aabb {
        match self.contraction(grid_box) {
            None => grid_box,
            Some(c) => Aabb::new(c.inner_min, c.inner_max),
        }
    }

    /// The grid box for objects in `inner`: `inner` itself, or the contraction's outer box.
    pub fn grid_box(self, inner: Aabb) -> Aabb {
        match self {
            VolumeSpace::Box => inner,
            VolumeSpace::Contracted { shell } => {
                let (c, h) = (inner.centre(), inner.size() * 0.5 * (1.0 + shell));
                Aabb::new(c - h, c + h)
            }
        }
    }
}

/// A dense feature volume (f32).
#[derive(Clone, Debug, PartialEq)]
pub struct DenseVolume {
    /// Vertices per axis.
    pub res: usize,
    /// Channels per vertex (`F`).
    pub channels: usize,
    /// The world-space box the grid spans (in contracted coordinates for a contracted space).
    pub scene_box: Aabb,
    pub space: VolumeSpace,
    /// `res^3 * channels` values, layout of [`vertex_index`].
    pub data: Vec<f32>,
    /// View frames per vertex (dense order, [`crate::math::frame`]): set by edits that rotate or
    /// deform content; `None` (every vertex the identity) for trained volumes.
    pub frames: Option<Vec<[f32; 4]>>,
}

impl DenseVolume {
    /// A volume filled with `value`.
    pub fn filled(res: usize, channels: usize, scene_box: Aabb, value: f32) -> Self {
        assert!(res >= 2, "a grid needs at least 2 vertices per axis");
        Self { res, channels, scene_box, space: VolumeSpace::Box, data: vec![value; res * res * res * channels], frames: None }
    }

    /// Seeded uniform initialisation in `[-scale, scale]`.
    pub fn random(res: usize, channels: usize, scene_box: Aabb, scale: f32, seed: u64) -> Self {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut v = Self::filled(res, channels, scene_box, 0.0);
        for x in &mut v.data {
            *x = rng.random_range(-scale..=scale);
        }
        v
    }

    pub fn vertex_count(&self) -> usize {
        self.res * self.res * self.res
    }

    /// World point -> continuous grid units in `[0, R-1]^3` (unclamped).
    #[inline]
    pub fn grid_from_world(&self, p_in_world: Vec3) -> Vec3 {
        self.view().grid_from_world(p_in_world)
    }

    /// World-space edge length of one voxel (the smallest over the axes).
    pub fn voxel_size(&self) -> f32 {
        self.view().voxel_size()
    }

    /// The read-only view sampling and rendering use.
    pub fn view(&self) -> GridView<'_, f32> {
        GridView { frames: self.frames.as_deref(), ..GridView::dense(&self.data, self.res, self.channels, self.scene_box).in_space(self.space) }
    }

    /// Trilinear features at a world point (clamped into the box).
    pub fn sample_world(&self, p_in_world: Vec3, out: &mut [f32]) {
        let g = self.grid_from_world(p_in_world);
        gather(&self.data, self.res, self.channels, [g.x, g.y, g.z], out);
    }

    /// Trilinear resampling to a new resolution over the same box (coarse-to-fine upsampling).
    pub fn resampled(&self, new_res: usize) -> Self {
        assert!(self.frames.is_none(), "resampling a volume with view frames (an edit's output) is not supported");
        Self { res: new_res, channels: self.channels, scene_box: self.scene_box, space: self.space, data: resample(&self.data, self.res, self.channels, new_res), frames: None }
    }

    /// Whether every value is finite.
    pub fn is_finite(&self) -> bool {
        self.data.iter().all(|v| v.is_finite())
    }

    /// Bytes of feature storage.
    pub fn bytes(&self) -> usize {
        self.data.len() * 4
    }
}

/// A feature volume in either storage.
#[derive(Clone, Debug, PartialEq)]
pub enum Volume {
    Dense(DenseVolume),
    Sparse(SparseVolume),
}

impl Volume {
    pub fn view(&self) -> GridView<'_, f32> {
        match self {
            Volume::Dense(v) => v.view(),
            Volume::Sparse(v) => v.view(),
        }
    }

    pub fn res(&self) -> usize {
        self.view().res
    }

    pub fn channels(&self) -> usize {
        self.view().channels
    }

    pub fn scene_box(&self) -> Aabb {
        self.view().scene_box
    }

    /// The dense grid (a copy for a sparse volume).
    pub fn to_dense(&self) -> std::borrow::Cow<'_, DenseVolume> {
        match self {
            Volume::Dense(v) => std::borrow::Cow::Borrowed(v),
            Volume::Sparse(v) => std::borrow::Cow::Owned(v.to_dense()),
        }
    }

    /// The dense grid, consuming the volume.
    pub fn into_dense(self) -> DenseVolume {
        match self {
            Volume::Dense(v) => v,
            Volume::Sparse(v) => v.to_dense(),
        }
    }

    /// How the features are stored.
    pub fn storage(&self) -> VolumeStorage {
        match self {
            Volume::Dense(_) => VolumeStorage::Dense,
            Volume::Sparse(v) => VolumeStorage::Sparse { kept: v.kept_fraction() },
        }
    }

    /// Bytes of feature storage.
    pub fn bytes(&self) -> usize {
        match self {
            Volume::Dense(v) => v.bytes(),
            Volume::Sparse(v) => v.bytes(),
        }
    }
}
