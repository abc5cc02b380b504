//! Sliding-window geometry: which HOG blocks a window reads and which image
//! box it stands for.
//!
//! A window is `cells_w x cells_h` cells of a pyramid level with its top-left
//! corner on a cell corner `(cx, cy)`. The object (post) box inside it is
//! `context` cells below the window top and above the window bottom,
//! `aspect * height` wide and centred horizontally. The window reads the
//! `(cells_w - block + 1) x (cells_h - block + 1)` blocks starting at block
//! `(cx, cy)`; its descriptor is those blocks' vectors row by row.
//!
//! This module does not score windows and does not resize images.

use railwatch_core::BBox;
use serde::{Deserialize, Serialize};

use crate::hog::{HogFeatures, HogGrid, HogParams};
use crate::pyramid::PyramidLevel;

/// The shape of the detection window. Stored in model files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct WindowShape {
    /// Window width in cells.
    pub cells_w: usize,
    /// Window height in cells.
    pub cells_h: usize,
    /// Margin between the object box and the window's top and bottom, in cells.
    pub context: f32,
    /// Object box width / height.
    pub aspect: f32,
}

impl Default for WindowShape {
    /// 3 x 6 cells, one cell of context above and below: a post 4 cells tall.
    fn default() -> Self {
        Self {
            cells_w: 3,
            cells_h: 6,
            context: 1.0,
            aspect: 0.2,
        }
    }
}

/// A window position: level index and top-left cell.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct WindowPos {
    pub level: usize,
    pub cx: usize,
    pub cy: usize,
}

impl WindowShape {
    /// Smallest window width in cells ever chosen by [`WindowShape::from_boxes`].
    pub const MIN_CELLS_W: usize = 3;

    /// Chooses a window for posts like `boxes`: `cells_h` cells tall with
    /// `context` cells of margin, the median box aspect, and wide enough for
    /// the object plus one cell on each side (at least [`Self::MIN_CELLS_W`]).
    /// `None` when no box is valid or the margins leave no room for the object.
    pub fn from_boxes(boxes: &[BBox], cells_h: usize, context: f32) -> Option<WindowShape> {
        let mut aspects: Vec<f32> = boxes
            .iter()
            .filter(|b| b.is_valid())
            .map(|b| b.w / b.h)
            .collect();
        let obj_cells = cells_h as f32 - 2.0 * context;
        if aspects.is_empty() || obj_cells <= 0.0 || !context.is_finite() || context < 0.0 {
            return None;
        }
        aspects.sort_by(f32::total_cmp);
        let aspect = aspects[aspects.len() / 2];
        let cells_w = ((aspect * obj_cells).ceil() as usize + 2).max(Self::MIN_CELLS_W);
        Some(WindowShape {
            cells_w,
            cells_h,
            context,
            aspect,
        })
    }

    /// The window for blocks of `p` that describes what this one, chosen for
    /// Dalal-Triggs blocks, describes: for [`HogFeatures::Felzenszwalb`]
    /// (one feature per cell, its 3 x 3 block's centre) one more cell on
    /// every side, so that its features are of the same cells; otherwise
    /// itself.
    ///
    /// ```
    /// use railwatch_detect::hog::HogParams;
    /// use railwatch_detect::window::WindowShape;
    /// let w = WindowShape { cells_w: 4, cells_h: 12, context: 1.0, aspect: 0.15 };
    /// let f = w.for_blocks(&HogParams::felzenszwalb(4));
    /// assert_eq!((f.cells_w, f.cells_h, f.context), (6, 14, 2.0));
    /// assert_eq!(f.blocks_w(&HogParams::felzenszwalb(4)), 4);
    /// assert_eq!(w.for_blocks(&HogParams::default()), w);
    /// ```
    pub fn for_blocks(self, p: &HogParams) -> WindowShape {
        match p.features {
            HogFeatures::DalalTriggs => self,
            HogFeatures::Felzenszwalb => self.with_margin(1),
        }
    }

    /// The window grown by `cells` cells on every side around the same
    /// object box: more of the post's surroundings in its descriptor.
    ///
    /// ```
    /// use railwatch_detect::window::WindowShape;
    /// let w = WindowShape { cells_w: 4, cells_h: 12, context: 1.0, aspect: 0.15 };
    /// let m = w.with_margin(1);
    /// assert_eq!((m.cells_w, m.cells_h, m.context, m.aspect), (6, 14, 2.0, 0.15));
    /// assert_eq!(m.object_height_px(4), w.object_height_px(4));
    /// ```
    pub fn with_margin(self, cells: usize) -> WindowShape {
        WindowShape {
            cells_w: self.cells_w + 2 * cells,
            cells_h: self.cells_h + 2 * cells,
            context: self.context + cells as f32,
            aspect: self.aspect,
        }
    }

    /// True when the window holds at least one block and a positive object box.
    pub fn is_valid(&self, p: &HogParams) -> bool {
        self.cells_w >= p.block
            && self.cells_h >= p.block
            && self.context.is_finite()
            && self.context >= 0.0
            && self.aspect.is_finite()
            && self.aspect > 0.0
            && (self.cells_h as f32) > 2.0 * self.context
    }

    /// Blocks per window row.
    pub fn blocks_w(&self, p: &HogParams) -> usize {
        (self.cells_w + 1).saturating_sub(p.block)
    }

    /// Block rows per window.
    pub fn blocks_h(&self, p: &HogParams) -> usize {
        (self.cells_h + 1).saturating_sub(p.block)
    }

    /// Length of the window descriptor.
    pub fn descriptor_len(&self, p: &HogParams) -> usize {
        self.blocks_w(p) * self.blocks_h(p) * p.block_len()
    }

    /// Window size in level pixels.
    pub fn size_px(&self, cell: usize) -> (usize, usize) {
        (self.cells_w * cell, self.cells_h * cell)
    }

    /// Object box height in level pixels.
    pub fn object_height_px(&self, cell: usize) -> f32 {
        (self.cells_h as f32 - 2.0 * self.context) * cell as f32
    }

    /// Number of window positions `(nx, ny)` in a grid (0 when it does not fit).
    pub fn positions(&self, grid: &HogGrid) -> (usize, usize) {
        let p = grid.params();
        let (bw, bh) = (self.blocks_w(p), self.blocks_h(p));
        if grid.blocks_x() < bw || grid.blocks_y() < bh {
            (0, 0)
        } else {
            (grid.blocks_x() - bw + 1, grid.blocks_y() - bh + 1)
        }
    }

    /// Object box in level pixels for a window whose top-left corner is at
    /// cell coordinates `(cx, cy)` (fractional positions are allowed).
    pub fn object_box_level(&self, cell: usize, cx: f32, cy: f32) -> BBox {
        let c = cell as f32;
        let oh = self.object_height_px(cell);
        let ow = self.aspect * oh;
        let x0 = cx * c + 0.5 * (self.cells_w as f32 * c - ow);
        let y0 = cy * c + self.context * c;
        BBox::new(x0, y0, ow, oh)
    }

    /// Object box in image pixels of the window at `(cx, cy)` of `level`,
    /// `cy` counted in the rows of `level.grid` (for a band of a level, see
    /// [`crate::pyramid::LevelBand`], its rows start `row_offset` rows down
    /// the whole level). Exact for whole-cell positions; a fractional row on
    /// a band rounds differently from the same row on the whole level, so
    /// make it from the whole level's row with [`Self::object_box_at_level_row`].
    pub fn object_box(&self, level: &PyramidLevel, cx: f32, cy: f32) -> BBox {
        self.object_box_at_level_row(level, cx, cy + level.band.row_offset as f32)
    }

    /// [`Self::object_box`] with `level_cy` counted in the rows of the whole
    /// level, whether or not `level` is a band of it.
    pub fn object_box_at_level_row(&self, level: &PyramidLevel, cx: f32, level_cy: f32) -> BBox {
        let b = self.object_box_level(level.grid.params().cell, cx, level_cy);
        BBox::new(
            b.x / level.scale_x,
            b.y / level.scale_y,
            b.w / level.scale_x,
            b.h / level.scale_y,
        )
    }

    /// The scale at which an object box `b` of the image fills the window's object box.
    pub fn scale_for(&self, cell: usize, b: &BBox) -> f32 {
        self.object_height_px(cell) / b.h
    }

    /// The image region `(left, top, width, height)` of the window placed
    /// exactly on object box `b`, grown by `margin_cells` cells on every side.
    /// Resizing it to `(cells + 2 margin) * cell` pixels gives the window's
    /// level image around `b` at scale [`Self::scale_for`].
    pub fn image_region_for(&self, cell: usize, b: &BBox, margin_cells: usize) -> [f64; 4] {
        let s = self.scale_for(cell, b) as f64;
        let c = cell as f64;
        let cxm = (b.x + 0.5 * b.w) as f64;
        let wpx = (self.cells_w + 2 * margin_cells) as f64 * c / s;
        let hpx = (self.cells_h + 2 * margin_cells) as f64 * c / s;
        let top = b.y as f64 - (self.context as f64 + margin_cells as f64) * c / s;
        [cxm - 0.5 * wpx, top, wpx, hpx]
    }

    /// Appends the descriptor of the window at `(cx, cy)` of `grid` to `out`:
    /// one contiguous run of blocks per window block row. Panics when the
    /// window is out of the grid (see [`Self::positions`]).
    pub fn descriptor_into(&self, grid: &HogGrid, cx: usize, cy: usize, out: &mut Vec<f32>) {
        for run in self.block_runs(grid, cx, cy) {
            out.extend_from_slice(run);
        }
    }

    /// The window's descriptor at `(cx, cy)` as it lies in `grid`: one
    /// contiguous run of blocks per block row, top to bottom (their
    /// concatenation is [`Self::descriptor`]).
    ///
    /// # Panics
    /// When the window leaves the grid.
    pub fn block_runs<'g>(
        &self,
        grid: &'g HogGrid,
        cx: usize,
        cy: usize,
    ) -> impl Iterator<Item = &'g [f32]> + 'g {
        let p = grid.params();
        let bw = self.blocks_w(p);
        (0..self.blocks_h(p)).map(move |r| grid.block_run(cx, cy + r, bw))
    }

    /// The descriptor of the window at `(cx, cy)` of `grid`.
    pub fn descriptor(&self, grid: &HogGrid, cx: usize, cy: usize) -> Vec<f32> {
        let mut v = Vec::with_capacity(self.descriptor_len(grid.params()));
        self.descriptor_into(grid, cx, cy, &mut v);
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hog::HogParams;

    fn p4() -> HogParams {
        HogParams {
            cell: 4,
            ..HogParams::default()
        }
    }

    #[test]
    fn window_from_boxes_uses_median_aspect() {
        let boxes = [
            BBox::new(0.0, 0.0, 4.0, 20.0),
            BBox::new(0.0, 0.0, 5.0, 20.0),
            BBox::new(0.0, 0.0, 12.0, 20.0),
        ];
        let w = WindowShape::from_boxes(&boxes, 8, 1.0).unwrap();
        assert!((w.aspect - 0.25).abs() < 1e-6);
        assert_eq!(w.cells_w, 4); // ceil(0.25 * 6) + 2
        assert!(w.is_valid(&p4()));
        assert!(WindowShape::from_boxes(&[], 8, 1.0).is_none());
        assert!(WindowShape::from_boxes(&boxes, 2, 1.0).is_none());
    }

    #[test]
    fn object_box_round_trips_through_image_region() {
        let w = WindowShape::default();
        let b = BBox::new(100.0, 50.0, 6.0, 30.0);
        let s = w.scale_for(4, &b);
        let [l, t, rw, rh] = w.image_region_for(4, &b, 0);
        // The window region at scale s is exactly cells * cell pixels.
        assert!((rw * s as f64 - 12.0).abs() < 1e-4 && (rh * s as f64 - 24.0).abs() < 1e-4);
        // Object box of the window at the region's corner, mapped back, is b (height-wise).
        let ob = w.object_box_level(4, 0.0, 0.0);
        let back_y = t as f32 + ob.y / s;
        let back_h = ob.h / s;
        assert!((back_y - b.y).abs() < 1e-3 && (back_h - b.h).abs() < 1e-3);
        let back_cx = l as f32 + (ob.x + 0.5 * ob.w) / s;
        assert!((back_cx - (b.x + 0.5 * b.w)).abs() < 1e-3);
    }

    #[test]
    fn descriptor_is_the_block_runs() {
        let img = image::RgbImage::from_fn(40, 40, |x, y| image::Rgb([(x * y) as u8, x as u8, 0]));
        let g = HogGrid::compute(&img, &p4());
        let w = WindowShape::default();
        let (nx, ny) = w.positions(&g);
        assert_eq!((nx, ny), (8, 5)); // 9 x 9 blocks, window 2 x 5 blocks
        let d = w.descriptor(&g, 3, 2);
        assert_eq!(d.len(), w.descriptor_len(&p4()));
        assert_eq!(&d[0..36], g.block(3, 2));
        assert_eq!(&d[72..108], g.block(3, 3));
    }
}
