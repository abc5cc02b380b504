//! Negatives for each cascade stage, mined afresh from the training images:
//! windows of their HOG pyramids that every stage trained so far accepts and
//! whose object box is not a post (IoU at most `negative_max_iou` with every
//! post, no contact with an ignored box; `railwatch_detect::mining`'s rule),
//! tightened for thin boxes by [`NegativeRule`]: a window whose box is
//! centred on a post's column (within a margin of cells) at a similar height
//! and overlaps it vertically holds most of that post and is not used as a
//! negative, whatever its IoU (off by default: measured worse).
//!
//! Each round scans every window of every image (early rejection makes the
//! scan cheap once a few stages exist), keeps the accepted positions, and
//! draws the wanted number uniformly among all of them with a seeded
//! generator; only those windows' descriptors are copied. Pyramids are built
//! once and kept when `cache` is on, otherwise rebuilt for the scan and for
//! the copy. With the cache, the source also remembers which windows the
//! stages it has already seen rejected: stages are only ever appended, and a
//! rejected window stays rejected, so each round evaluates only the new
//! stages on the windows still alive (the same negatives as a full scan, at
//! a fraction of the cost: on 50 1080p scenes a full scan examines 34
//! million windows every round).
//!
//! What is kept of an image ([`PyramidKeeping`]) is its whole pyramid (up to
//! a byte budget), or its cell histograms (a fifth of that; the blocks are
//! normalised again for each scan, and a window's descriptor is normalised
//! from its own cells), and, once the descriptors of its alive windows take
//! less memory than that (after a few stages), only those descriptors.
//! Every way gives the same negatives.
//!
//! This module does not train; see [`crate::train`] and [`crate::training`].

use std::borrow::Cow;

use railwatch_core::rng::SplitMix64;
use railwatch_core::BBox;
use railwatch_core::LabelledImage;
use railwatch_detect::hog::HogParams;
use railwatch_detect::mining::NegativeIndex;
use railwatch_detect::pyramid::{CellPyramid, FeaturePyramid, PyramidConfig};
use railwatch_detect::window::{WindowPos, WindowShape};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::cascade::Cascade;
use crate::error::CascadeError;
use crate::grid::OffsetTable;
use crate::train::{MinedNegatives, NegativeSource};

/// Which windows may serve as cascade negatives, beyond the IoU rule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NegativeRule {
    /// A window box is negative only when its IoU with every post is at most this.
    pub max_iou: f32,
    /// Exclude windows whose centre lies within the post's x-range widened by
    /// this many cells (of the window's level) on each side; negative: off.
    pub column_margin_cells: f32,
    /// ... when the heights differ by at most this factor ...
    pub height_ratio: f32,
    /// ... and the vertical overlap is at least this fraction of the shorter box.
    pub min_y_overlap: f32,
}

impl Default for NegativeRule {
    fn default() -> Self {
        Self {
            max_iou: 0.2,
            // Off: on synthetic scenes (16 train / 8 test images, 1080p) excluding
            // windows within a cell of a post's column lowered held-out strict F1
            // from 0.25 to 0.17 - the excluded shifted windows then fire as
            // false positives beside every post. They are the hard negatives.
            column_margin_cells: -1.0,
            height_ratio: 1.6,
            min_y_overlap: 0.3,
        }
    }
}

impl NegativeRule {
    /// True when window object box `b` (with `cell_px` image pixels per cell)
    /// may be a negative of `img`; `index` is `img`'s [`NegativeIndex`].
    pub fn is_negative(
        &self,
        b: &BBox,
        cell_px: f32,
        img: &LabelledImage,
        index: &NegativeIndex,
    ) -> bool {
        if !index.is_negative(b, self.max_iou) {
            return false;
        }
        if self.column_margin_cells < 0.0 {
            return true;
        }
        let cx = b.x + 0.5 * b.w;
        let margin = self.column_margin_cells * cell_px;
        !img.posts.iter().any(|p| {
            let ratio = p.h.max(b.h) / p.h.min(b.h).max(1e-6);
            let y_overlap = (p.y2().min(b.y2()) - p.y.max(b.y)).max(0.0) / p.h.min(b.h).max(1e-6);
            cx >= p.x - margin
                && cx <= p.x2() + margin
                && ratio <= self.height_ratio
                && y_overlap >= self.min_y_overlap
        })
    }
}

/// One image's pyramid and which of its windows may serve as negatives.
#[derive(Debug, Clone)]
pub struct ImageWindows {
    pub pyramid: FeaturePyramid,
    /// Per level, row-major over window positions: true when the window is a valid negative.
    pub eligible: Vec<Vec<bool>>,
}

impl ImageWindows {
    /// Builds the pyramid of `img` and marks its negative windows.
    pub fn build(
        img: &LabelledImage,
        hog: &HogParams,
        pyramid: &PyramidConfig,
        window: &WindowShape,
        rule: &NegativeRule,
    ) -> Self {
        let pyr = FeaturePyramid::build(&img.image, hog, pyramid);
        let index = NegativeIndex::new(img);
        let eligible = pyr
            .levels
            .iter()
            .map(|l| {
                let (nx, ny) = window.positions(&l.grid);
                let cell_px = hog.cell as f32 / l.scale_x;
                let mut v = Vec::with_capacity(nx * ny);
                for cy in 0..ny {
                    for cx in 0..nx {
                        let b = window.object_box(l, cx as f32, cy as f32);
                        v.push(rule.is_negative(&b, cell_px, img, &index));
                    }
                }
                v
            })
            .collect();
        Self {
            pyramid: pyr,
            eligible,
        }
    }

    /// Number of windows that may serve as negatives.
    pub fn n_eligible(&self) -> u64 {
        self.eligible
            .iter()
            .map(|l| l.iter().filter(|&&e| e).count() as u64)
            .sum()
    }
}

/// An image's windows as kept between rounds.
#[derive(Debug, Clone)]
enum Kept {
    /// The whole pyramid.
    Full(ImageWindows),
    /// The cell histograms only (a fifth of the memory); the blocks are
    /// normalised again when the image is scanned.
    Cells {
        cells: CellPyramid,
        eligible: Vec<Vec<bool>>,
    },
    /// The descriptors of the windows every stage so far accepted, in scan
    /// order (level, row, column), once they take less memory than the
    /// above: after a few stages only a small share of the windows is left,
    /// and each later round reads only them.
    Windows {
        positions: Vec<WindowPos>,
        /// `positions.len()` descriptors laid end to end.
        descriptors: Vec<f32>,
    },
}

impl Kept {
    /// `iw` kept as its cell histograms (moved, not copied).
    fn cells_of(iw: ImageWindows) -> Kept {
        Kept::Cells {
            cells: CellPyramid::from_pyramid(iw.pyramid),
            eligible: iw.eligible,
        }
    }

    fn bytes(&self) -> usize {
        match self {
            Kept::Full(iw) => pyramid_bytes(&iw.pyramid),
            Kept::Cells { cells, .. } => cells.bytes(),
            Kept::Windows { descriptors, .. } => std::mem::size_of_val(&descriptors[..]),
        }
    }
}

/// How [`PyramidNegatives`] keeps the training images' pyramids between rounds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PyramidKeeping {
    /// Keep anything at all (otherwise every round rebuilds every pyramid).
    pub cache: bool,
    /// Whole pyramids are kept up to this many bytes; the other images keep
    /// their cell histograms only.
    pub full_bytes: usize,
}

/// The [`NegativeSource`] over labelled training images.
pub struct PyramidNegatives<'a> {
    images: &'a [LabelledImage],
    hog: HogParams,
    pyramid: PyramidConfig,
    window: WindowShape,
    rule: NegativeRule,
    cached: Option<Vec<Kept>>,
    /// With the cache: eligible windows of each image on the levels the
    /// cascade can read, as counted by its last scan of the image's levels
    /// (the count an image kept as its windows' descriptors reports).
    examined: Vec<Option<u64>>,
    /// With the cache: per image and level, the eligible windows that every
    /// stage of `applied` accepts.
    alive: Vec<Vec<Vec<bool>>>,
    /// The stages `alive` has been filtered by (a prefix of the cascades
    /// mined for since).
    applied: Vec<crate::stage::CascadeStage>,
}

impl<'a> PyramidNegatives<'a> {
    /// A source over `images`; with `keep.cache`, every pyramid is built now
    /// (in parallel) and kept, whole up to `keep.full_bytes` and as cell
    /// histograms beyond. What is kept changes the time and memory of
    /// mining, never the negatives it finds.
    pub fn new(
        images: &'a [LabelledImage],
        hog: HogParams,
        pyramid: PyramidConfig,
        window: WindowShape,
        rule: NegativeRule,
        keep: PyramidKeeping,
    ) -> Self {
        let mut s = Self {
            images,
            hog,
            pyramid,
            window,
            rule,
            cached: None,
            examined: vec![None; images.len()],
            alive: Vec::new(),
            applied: Vec::new(),
        };
        if keep.cache {
            let used = std::sync::atomic::AtomicUsize::new(0);
            s.cached = Some(
                (0..images.len())
                    .into_par_iter()
                    .map(|i| {
                        let iw = s.build(i);
                        let bytes = pyramid_bytes(&iw.pyramid);
                        let total = used.fetch_add(bytes, std::sync::atomic::Ordering::Relaxed);
                        if total + bytes <= keep.full_bytes {
                            Kept::Full(iw)
                        } else {
                            used.fetch_sub(bytes, std::sync::atomic::Ordering::Relaxed);
                            Kept::cells_of(iw)
                        }
                    })
                    .collect(),
            );
        }
        s
    }

    /// Images kept whole, as cell histograms, and as their alive windows' descriptors.
    pub fn kept(&self) -> (usize, usize, usize) {
        let c = self.cached.as_deref().unwrap_or(&[]);
        let count = |f: fn(&Kept) -> bool| c.iter().filter(|k| f(k)).count();
        (
            count(|k| matches!(k, Kept::Full(_))),
            count(|k| matches!(k, Kept::Cells { .. })),
            count(|k| matches!(k, Kept::Windows { .. })),
        )
    }

    /// Bytes of features kept between rounds.
    pub fn kept_bytes(&self) -> usize {
        self.cached.iter().flatten().map(Kept::bytes).sum()
    }

    fn build(&self, i: usize) -> ImageWindows {
        ImageWindows::build(
            &self.images[i],
            &self.hog,
            &self.pyramid,
            &self.window,
            &self.rule,
        )
    }

    /// Image `i`'s windows, cached or built now.
    pub fn image(&self, i: usize) -> Cow<'_, ImageWindows> {
        match self.cached.as_ref().map(|c| &c[i]) {
            Some(Kept::Full(iw)) => Cow::Borrowed(iw),
            Some(Kept::Cells { cells, eligible }) => Cow::Owned(ImageWindows {
                pyramid: cells.to_pyramid(),
                eligible: eligible.clone(),
            }),
            Some(Kept::Windows { .. }) | None => Cow::Owned(self.build(i)),
        }
    }

    /// The descriptors of windows `wins` of image `i`. Of an image kept as
    /// cell histograms, only those windows' blocks are normalised; of one
    /// kept as its windows, they are looked up (a window not kept, which the
    /// last scan did not accept, gets an empty descriptor).
    fn descriptors(&self, i: usize, wins: &[WindowPos]) -> Vec<Vec<f32>> {
        let dim = self.window.descriptor_len(&self.hog);
        match self.cached.as_ref().map(|c| &c[i]) {
            Some(Kept::Cells { cells, .. }) => {
                let (w, h) = (self.window.cells_w, self.window.cells_h);
                wins.iter()
                    .map(|p| {
                        cells
                            .window_grid(p.level, p.cx, p.cy, w, h)
                            .map(|g| self.window.descriptor(&g, 0, 0))
                            .unwrap_or_default()
                    })
                    .collect()
            }
            Some(Kept::Windows {
                positions,
                descriptors,
            }) => wins
                .iter()
                .map(|p| {
                    positions
                        .binary_search_by_key(&scan_key(p), scan_key)
                        .map(|k| descriptors[k * dim..(k + 1) * dim].to_vec())
                        .unwrap_or_default()
                })
                .collect(),
            _ => {
                let iw = self.image(i);
                wins.iter()
                    .map(|p| {
                        self.window
                            .descriptor(&iw.pyramid.levels[p.level].grid, p.cx, p.cy)
                    })
                    .collect()
            }
        }
    }

    /// Scans image `kept` with `stages` (the stages it has not seen yet):
    /// the positions it accepts and the eligible windows on the levels the
    /// cascade reads. `alive` (per level) marks the windows earlier stages
    /// accepted and is updated; once the accepted windows' descriptors take
    /// less memory than what `kept` holds, `kept` becomes those descriptors
    /// and `alive` is emptied. `examined` is the count of the last scan.
    fn scan(
        &self,
        kept: &mut Kept,
        alive: &mut Vec<Vec<bool>>,
        examined: Option<u64>,
        stages: &Cascade,
    ) -> (Vec<WindowPos>, u64) {
        let dim = self.window.descriptor_len(&self.hog);
        let held = kept.bytes();
        // Taken out and put back: the histograms are moved into the pyramid
        // and back, not copied.
        let placeholder = Kept::Windows {
            positions: Vec::new(),
            descriptors: Vec::new(),
        };
        let (pyramid, eligible, was_full) = match std::mem::replace(kept, placeholder) {
            Kept::Full(iw) => (iw.pyramid, iw.eligible, true),
            Kept::Cells { cells, eligible } => (cells.into_pyramid(), eligible, false),
            Kept::Windows {
                mut positions,
                mut descriptors,
            } => {
                let mut keep = 0;
                for k in 0..positions.len() {
                    if stages.accepts(&descriptors[k * dim..(k + 1) * dim]) {
                        positions[keep] = positions[k];
                        descriptors.copy_within(k * dim..(k + 1) * dim, keep * dim);
                        keep += 1;
                    }
                }
                positions.truncate(keep);
                descriptors.truncate(keep * dim);
                descriptors.shrink_to_fit();
                let out = positions.clone();
                *kept = Kept::Windows {
                    positions,
                    descriptors,
                };
                return (out, examined.unwrap_or(0));
            }
        };
        let (out, n) = self.accepted_alive(&pyramid, &eligible, alive, stages);
        *kept = if out.len() * dim * 4 < held {
            let mut descriptors = Vec::with_capacity(out.len() * dim);
            for p in &out {
                self.window.descriptor_into(
                    &pyramid.levels[p.level].grid,
                    p.cx,
                    p.cy,
                    &mut descriptors,
                );
            }
            *alive = Vec::new();
            Kept::Windows {
                positions: out.clone(),
                descriptors,
            }
        } else if was_full {
            Kept::Full(ImageWindows { pyramid, eligible })
        } else {
            Kept::Cells {
                cells: CellPyramid::from_pyramid(pyramid),
                eligible,
            }
        };
        (out, n)
    }

    /// Number of images.
    pub fn len(&self) -> usize {
        self.images.len()
    }

    /// True when there are no images.
    pub fn is_empty(&self) -> bool {
        self.images.is_empty()
    }

    /// The images.
    pub fn images(&self) -> &'a [LabelledImage] {
        self.images
    }

    /// Positions of the windows of `iw` marked in `alive` that `stages`
    /// accepts (rejected ones are unmarked), and the number of eligible
    /// windows on the levels the cascade can read. `alive` starts as the
    /// eligible windows.
    fn accepted_alive(
        &self,
        pyramid: &FeaturePyramid,
        eligible: &[Vec<bool>],
        alive: &mut [Vec<bool>],
        stages: &Cascade,
    ) -> (Vec<WindowPos>, u64) {
        let mut out = Vec::new();
        let mut examined = 0u64;
        for (lev, l) in pyramid.levels.iter().enumerate() {
            let table = OffsetTable::new(&self.window, &l.grid);
            let (nx, ny) = self.window.positions(&l.grid);
            let al = &mut alive[lev];
            if table.len() != stages.n_features as usize {
                al.iter_mut().for_each(|a| *a = false);
                continue;
            }
            examined += eligible[lev].iter().filter(|&&e| e).count() as u64;
            for cy in 0..ny {
                for cx in 0..nx {
                    let a = &mut al[cy * nx + cx];
                    if !*a {
                        continue;
                    }
                    if stages.accepts(&table.window(&l.grid, cx, cy)) {
                        out.push(WindowPos { level: lev, cx, cy });
                    } else {
                        *a = false;
                    }
                }
            }
        }
        (out, examined)
    }

    /// Positions of the eligible windows of every image that `cascade`
    /// accepts, and the number of eligible windows. Uses and updates the
    /// alive windows when the pyramids are cached.
    fn accepted_all(&mut self, cascade: &Cascade) -> Vec<(Vec<WindowPos>, u64)> {
        if self.cached.is_none() {
            // Rebuilt pyramids: every eligible window through the whole cascade.
            return (0..self.images.len())
                .into_par_iter()
                .map(|i| {
                    let iw = self.image(i);
                    let mut alive = iw.eligible.clone();
                    self.accepted_alive(&iw.pyramid, &iw.eligible, &mut alive, cascade)
                })
                .collect();
        }
        let k = self.applied.len();
        let extends = cascade.stages.len() >= k && cascade.stages[..k] == self.applied[..];
        let mut cached = self.cached.take().unwrap_or_default();
        if !extends || self.alive.len() != cached.len() {
            // Start over: every window of every image is alive again.
            for (i, kept) in cached.iter_mut().enumerate() {
                if matches!(kept, Kept::Windows { .. }) {
                    *kept = Kept::cells_of(self.build(i));
                }
            }
            self.alive = cached
                .iter()
                .map(|k| match k {
                    Kept::Full(iw) => iw.eligible.clone(),
                    Kept::Cells { eligible, .. } => eligible.clone(),
                    Kept::Windows { .. } => Vec::new(),
                })
                .collect();
            self.applied.clear();
            self.examined = vec![None; cached.len()];
        }
        let new_stages = cascade.stages_from(self.applied.len());
        let mut alive = std::mem::take(&mut self.alive);
        let this = &*self;
        let out: Vec<(Vec<WindowPos>, u64)> = cached
            .par_iter_mut()
            .zip(alive.par_iter_mut())
            .zip(&self.examined)
            .map(|((kept, al), &ex)| this.scan(kept, al, ex, &new_stages))
            .collect();
        self.cached = Some(cached);
        self.examined = out.iter().map(|o| Some(o.1)).collect();
        self.alive = alive;
        self.applied = cascade.stages.clone();
        out
    }
}

impl NegativeSource for PyramidNegatives<'_> {
    fn mine(
        &mut self,
        cascade: &Cascade,
        wanted: usize,
        seed: u64,
    ) -> Result<MinedNegatives, CascadeError> {
        let per_image = self.accepted_all(cascade);
        let examined: u64 = per_image.iter().map(|p| p.1).sum();
        // The accepted windows of all images, numbered image after image.
        let passed: usize = per_image.iter().map(|p| p.0.len()).sum();
        let picks = SplitMix64::new(seed).sample_indices(passed, wanted);
        // Group the picks by image (they are in increasing order, so already
        // grouped), walking the images' counts instead of listing every window.
        let mut groups: Vec<(usize, Vec<WindowPos>)> = Vec::new();
        let (mut image, mut first) = (0usize, 0usize);
        for &k in &picks {
            while k >= first + per_image[image].0.len() {
                first += per_image[image].0.len();
                image += 1;
            }
            let w = per_image[image].0[k - first];
            match groups.last_mut() {
                Some((gi, v)) if *gi == image => v.push(w),
                _ => groups.push((image, vec![w])),
            }
        }
        let passed = passed as u64;
        let parts: Vec<Vec<Vec<f32>>> = groups
            .par_iter()
            .map(|(i, wins)| self.descriptors(*i, wins))
            .collect();
        Ok(MinedNegatives {
            descriptors: parts.into_iter().flatten().collect(),
            examined,
            passed,
        })
    }
}

/// The order of a scan: level, then row, then column.
fn scan_key(p: &WindowPos) -> (usize, usize, usize) {
    (p.level, p.cy, p.cx)
}

/// Bytes of a pyramid's cells and blocks.
fn pyramid_bytes(p: &FeaturePyramid) -> usize {
    p.levels
        .iter()
        .map(|l| {
            std::mem::size_of_val(l.grid.cell_histograms()) + std::mem::size_of_val(l.grid.blocks())
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::RgbImage;

    fn image_with_post(post: BBox) -> LabelledImage {
        LabelledImage {
            image_id: 1,
            image: RgbImage::new(200, 200),
            posts: vec![post],
            ignored: vec![],
        }
    }

    #[test]
    fn windows_centred_near_a_post_column_are_not_negatives_even_at_zero_iou() {
        let post = BBox::new(100.0, 50.0, 5.0, 48.0);
        let img = image_with_post(post);
        let rule = NegativeRule {
            column_margin_cells: 1.0,
            ..NegativeRule::default()
        };
        // Shifted by one 8-px cell: IoU 0 with the post, but the window holds it.
        let shifted = BBox::new(108.0, 50.0, 5.0, 48.0);
        assert_eq!(shifted.iou(&post), 0.0);
        let idx = NegativeIndex::new(&img);
        assert!(!rule.is_negative(&shifted, 8.0, &img, &idx));
        // The plain IoU rule alone would accept it.
        let off = NegativeRule {
            column_margin_cells: -1.0,
            ..rule
        };
        assert!(off.is_negative(&shifted, 8.0, &img, &idx));
        // Far to the side, or at a very different height, it is a negative.
        assert!(rule.is_negative(&BBox::new(130.0, 50.0, 5.0, 48.0), 8.0, &img, &idx));
        assert!(rule.is_negative(&BBox::new(103.0, 50.0, 1.0, 10.0), 8.0, &img, &idx));
        assert!(rule.is_negative(&BBox::new(100.0, 150.0, 5.0, 48.0), 8.0, &img, &idx));
        // The post itself never is.
        assert!(!off.is_negative(&post, 8.0, &img, &idx));
    }
}
