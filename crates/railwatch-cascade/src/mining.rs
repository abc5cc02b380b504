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
//! once and kept when `cache` is on (fast, memory-hungry), otherwise rebuilt
//! for the scan and for the copy. With the cache, the source also remembers
//! which windows the stages it has already seen rejected: stages are only
//! ever appended, and a rejected window stays rejected, so each round
//! evaluates only the new stages on the windows still alive (the same
//! negatives as a full scan, at a fraction of the cost: on 50 1080p scenes
//! a full scan examines 34 million windows every round).
//!
//! This module does not train; see [`crate::train`] and [`crate::training`].

use std::borrow::Cow;

use railwatch_core::rng::SplitMix64;
use railwatch_core::BBox;
use railwatch_core::LabelledImage;
use railwatch_detect::hog::HogParams;
use railwatch_detect::mining::NegativeIndex;
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig};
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

/// The [`NegativeSource`] over labelled training images.
pub struct PyramidNegatives<'a> {
    images: &'a [LabelledImage],
    hog: HogParams,
    pyramid: PyramidConfig,
    window: WindowShape,
    rule: NegativeRule,
    cached: Option<Vec<ImageWindows>>,
    /// With the cache: per image and level, the eligible windows that every
    /// stage of `applied` accepts.
    alive: Vec<Vec<Vec<bool>>>,
    /// The stages `alive` has been filtered by (a prefix of the cascades
    /// mined for since).
    applied: Vec<crate::stage::CascadeStage>,
}

impl<'a> PyramidNegatives<'a> {
    /// A source over `images`; with `cache`, every pyramid is built now (in
    /// parallel) and kept.
    pub fn new(
        images: &'a [LabelledImage],
        hog: HogParams,
        pyramid: PyramidConfig,
        window: WindowShape,
        rule: NegativeRule,
        cache: bool,
    ) -> Self {
        let mut s = Self {
            images,
            hog,
            pyramid,
            window,
            rule,
            cached: None,
            alive: Vec::new(),
            applied: Vec::new(),
        };
        if cache {
            s.cached = Some(
                (0..images.len())
                    .into_par_iter()
                    .map(|i| s.build(i))
                    .collect(),
            );
        }
        s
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
        match &self.cached {
            Some(c) => Cow::Borrowed(&c[i]),
            None => Cow::Owned(self.build(i)),
        }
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
        iw: &ImageWindows,
        alive: &mut [Vec<bool>],
        stages: &Cascade,
    ) -> (Vec<WindowPos>, u64) {
        let mut out = Vec::new();
        let mut examined = 0u64;
        for (lev, l) in iw.pyramid.levels.iter().enumerate() {
            let table = OffsetTable::new(&self.window, &l.grid);
            let (nx, ny) = self.window.positions(&l.grid);
            let al = &mut alive[lev];
            if table.len() != stages.n_features as usize {
                al.iter_mut().for_each(|a| *a = false);
                continue;
            }
            examined += iw.eligible[lev].iter().filter(|&&e| e).count() as u64;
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
        let Some(cached) = &self.cached else {
            // Rebuilt pyramids: every eligible window through the whole cascade.
            return (0..self.images.len())
                .into_par_iter()
                .map(|i| {
                    let iw = self.image(i);
                    let mut alive = iw.eligible.clone();
                    self.accepted_alive(&iw, &mut alive, cascade)
                })
                .collect();
        };
        let k = self.applied.len();
        let extends = cascade.stages.len() >= k && cascade.stages[..k] == self.applied[..];
        if !extends || self.alive.len() != cached.len() {
            self.alive = cached.iter().map(|iw| iw.eligible.clone()).collect();
            self.applied.clear();
        }
        let new_stages = Cascade {
            n_features: cascade.n_features,
            stages: cascade.stages[self.applied.len()..].to_vec(),
        };
        let mut alive = std::mem::take(&mut self.alive);
        let this = &*self;
        let out = cached
            .par_iter()
            .zip(alive.par_iter_mut())
            .map(|(iw, al)| this.accepted_alive(iw, al, &new_stages))
            .collect();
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
        let all: Vec<(usize, WindowPos)> = per_image
            .iter()
            .enumerate()
            .flat_map(|(i, (p, _))| p.iter().map(move |&w| (i, w)))
            .collect();
        let passed = all.len() as u64;
        let picks = SplitMix64::new(seed).sample_indices(all.len(), wanted);
        // Group the picks by image (they are in increasing order, so already grouped).
        let mut groups: Vec<(usize, Vec<WindowPos>)> = Vec::new();
        for &k in &picks {
            let (i, w) = all[k];
            match groups.last_mut() {
                Some((gi, v)) if *gi == i => v.push(w),
                _ => groups.push((i, vec![w])),
            }
        }
        let parts: Vec<Vec<Vec<f32>>> = groups
            .par_iter()
            .map(|(i, wins)| {
                let iw = self.image(*i);
                wins.iter()
                    .map(|w| {
                        self.window
                            .descriptor(&iw.pyramid.levels[w.level].grid, w.cx, w.cy)
                    })
                    .collect()
            })
            .collect();
        Ok(MinedNegatives {
            descriptors: parts.into_iter().flatten().collect(),
            examined,
            passed,
        })
    }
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
