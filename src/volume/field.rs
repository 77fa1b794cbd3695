//! What marching, rendering and the gradient scatter read from a scene's encoding: the features at
//! a sample point. A [`GridView`] (the feature volume, dense or bricked) and a
//! [`super::hash::HashView`] (the multiresolution hash grid) implement it.

use super::view::{Corners, GridView};
use crate::math::Real;

/// Features at grid-unit points (`[0, R-1]^3` of the march's nominal resolution `R`).
pub trait FeatureField<T: Real>: Sync {
    /// What a sample keeps for the backward (where its gradient goes).
    type Lookup: Copy + Send + Sync + Default + std::fmt::Debug;
    /// The lookup at grid-unit point `g`.
    fn lookup(&self, g: [T; 3]) -> Self::Lookup;
    /// The `F` features of a lookup.
    fn gather<const F: usize>(&self, l: &Self::Lookup) -> [T; F];
    /// Whether the lookup reads only the empty feature (absent bricks): no gradient, no density
    /// worth evaluating.
    fn all_empty(&self, l: &Self::Lookup) -> bool;
    /// Hint that `l`'s values will be read soon (a software prefetch; no effect on results).
    #[inline(always)]
    fn prefetch(&self, l: &Self::Lookup) {
        let _ = l;
    }
    /// Whether the field carries view frames ([`crate::math::frame`]; an edit's output).
    fn has_frames(&self) -> bool {
        false
    }
    /// The view frame at a lookup (not normalised), `None` where it is the identity.
    fn frame(&self, l: &Self::Lookup) -> Option<[f32; 4]> {
        let _ = l;
        None
    }
}

impl<T: Real> FeatureField<T> for GridView<'_, T> {
    type Lookup = Corners<T>;

    #[inline(always)]
    fn lookup(&self, g: [T; 3]) -> Corners<T> {
        self.corners(g)
    }

    #[inline(always)]
    fn gather<const F: usize>(&self, l: &Corners<T>) -> [T; F] {
        self.gather_corners::<F>(l)
    }

    #[inline(always)]
    fn all_empty(&self, l: &Corners<T>) -> bool {
        GridView::all_empty(self, l)
    }

    fn has_frames(&self) -> bool {
        self.frames.is_some()
    }

    #[inline]
    fn frame(&self, l: &Corners<T>) -> Option<[f32; 4]> {
        self.frame_at(l)
    }

    /// The 8 corner rows (the pairs `x`, `x + 1` are adjacent in memory).
    #[inline(always)]
    fn prefetch(&self, l: &Corners<T>) {
        let f = self.channels;
        for k in 0..8 {
            crate::prefetch::prefetch(self.data.as_ptr().wrapping_add(l.rows[k] as usize * f));
        }
    }
}
