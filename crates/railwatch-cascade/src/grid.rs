//! Reading a window's features straight out of a HOG grid, without copying
//! its descriptor.
//!
//! A window descriptor is the window's block rows laid end to end (see
//! `railwatch_detect::window`), and the grid stores blocks row-major with each
//! block's values contiguous. So feature `f` of the window whose top-left
//! block is `(bx, by)` sits at `base(bx, by) + offset[f]` of the grid's block
//! array, where the offset table depends only on the grid width. The table is
//! built once per pyramid level; a feature read is then two loads.
//!
//! This module does not decide which windows to read.

use railwatch_detect::hog::{HogGrid, HogParams};
use railwatch_detect::window::WindowShape;

use crate::features::FeatureSource;

/// Descriptor index -> offset in a grid's block array, for one grid width.
#[derive(Debug, Clone)]
pub struct OffsetTable {
    offsets: Vec<u32>,
    block_len: usize,
    blocks_x: usize,
}

impl OffsetTable {
    /// The table of `window` over `grid`. Empty when the window does not fit
    /// the grid or the offsets overflow `u32`.
    pub fn new(window: &WindowShape, grid: &HogGrid) -> Self {
        let p: &HogParams = grid.params();
        let (bw, bh, l) = (window.blocks_w(p), window.blocks_h(p), p.block_len());
        let row_len = bw * l;
        let stride = grid.blocks_x() * l;
        let fits =
            grid.blocks_x() >= bw && grid.blocks_y() >= bh && (bh * stride) <= u32::MAX as usize;
        let offsets = if fits {
            (0..bh * row_len)
                .map(|f| ((f / row_len) * stride + f % row_len) as u32)
                .collect()
        } else {
            Vec::new()
        };
        Self {
            offsets,
            block_len: l,
            blocks_x: grid.blocks_x(),
        }
    }

    /// Number of features (the descriptor length), 0 when the window does not fit.
    pub fn len(&self) -> usize {
        self.offsets.len()
    }

    /// True when the window does not fit the grid.
    pub fn is_empty(&self) -> bool {
        self.offsets.is_empty()
    }

    /// Offset of descriptor index `f` from a window's base, `None` past the descriptor.
    #[inline]
    pub fn offset(&self, f: u32) -> Option<u32> {
        self.offsets.get(f as usize).copied()
    }

    /// Values per block and blocks per grid row of the grid the table was made for.
    pub fn block_layout(&self) -> (usize, usize) {
        (self.block_len, self.blocks_x)
    }

    /// The window whose top-left block is `(bx, by)` of `grid` (the grid this
    /// table was made for; `(bx, by)` within [`WindowShape::positions`]).
    #[inline]
    pub fn window<'a>(&'a self, grid: &'a HogGrid, bx: usize, by: usize) -> GridWindow<'a> {
        GridWindow {
            data: grid.blocks(),
            base: (by * self.blocks_x + bx) * self.block_len,
            offsets: &self.offsets,
        }
    }
}

/// One window of a HOG grid, read in place.
#[derive(Debug, Clone, Copy)]
pub struct GridWindow<'a> {
    data: &'a [f32],
    base: usize,
    offsets: &'a [u32],
}

impl FeatureSource for GridWindow<'_> {
    #[inline]
    fn value(&self, f: u32) -> f32 {
        self.data[self.base + self.offsets[f as usize] as usize]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::{Rgb, RgbImage};

    #[test]
    fn in_place_reads_equal_the_copied_descriptor() {
        let img = RgbImage::from_fn(120, 90, |x, y| {
            Rgb([
                ((x * 7 + y * 3) % 251) as u8,
                ((x * x + y) % 239) as u8,
                (y * 5 % 256) as u8,
            ])
        });
        let p = HogParams {
            cell: 6,
            ..HogParams::default()
        };
        let g = HogGrid::compute(&img, &p);
        let w = WindowShape::default();
        let t = OffsetTable::new(&w, &g);
        assert_eq!(t.len(), w.descriptor_len(&p));
        let (nx, ny) = w.positions(&g);
        for (cx, cy) in [(0, 0), (nx - 1, ny - 1), (3, 2)] {
            let d = w.descriptor(&g, cx, cy);
            let win = t.window(&g, cx, cy);
            for (f, &v) in d.iter().enumerate() {
                assert_eq!(win.value(f as u32), v);
            }
        }
        let tiny = HogGrid::compute(&RgbImage::new(12, 12), &p);
        assert!(OffsetTable::new(&w, &tiny).is_empty());
    }
}
