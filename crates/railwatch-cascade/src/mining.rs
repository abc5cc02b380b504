//! Negatives for each cascade stage, mined afresh from the training images:
//! windows of their HOG pyramids that every stage trained so far accepts and
//! whose object box is not a post (IoU at most `negative_max_iou` with every
//! post, no contact with an ignored box; `railwatch_detect::mining`'s rule).
//!
//! Each round scans every window of every image (early rejection makes the
//! scan cheap once a few stages exist), keeps the accepted positions, and
//! draws the wanted number uniformly among all of them with a seeded
//! generator; only those windows' descriptors are copied. Pyramids are built
//! once and kept when `cache` is on (fast, memory-hungry), otherwise rebuilt
//! for the scan and for the copy.
//!
//! This module does not train; see [`crate::train`] and [`crate::training`].

use std::borrow::Cow;

use railwatch_core::rng::SplitMix64;
use railwatch_core::LabelledImage;
use railwatch_detect::hog::HogParams;
use railwatch_detect::mining::is_negative_box;
use railwatch_detect::pyramid::{FeaturePyramid, PyramidConfig};
use railwatch_detect::window::{WindowPos, WindowShape};
use rayon::prelude::*;

use crate::cascade::Cascade;
use crate::error::CascadeError;
use crate::grid::OffsetTable;
use crate::train::{MinedNegatives, NegativeSource};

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
        max_iou: f32,
    ) -> Self {
        let pyr = FeaturePyramid::build(&img.image, hog, pyramid);
        let eligible = pyr
            .levels
            .iter()
            .map(|l| {
                let (nx, ny) = window.positions(&l.grid);
                let mut v = Vec::with_capacity(nx * ny);
                for cy in 0..ny {
                    for cx in 0..nx {
                        let b = window.object_box(l, cx as f32, cy as f32);
                        v.push(is_negative_box(&b, img, max_iou));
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
    max_iou: f32,
    cached: Option<Vec<ImageWindows>>,
}

impl<'a> PyramidNegatives<'a> {
    /// A source over `images`; with `cache`, every pyramid is built now (in
    /// parallel) and kept.
    pub fn new(
        images: &'a [LabelledImage],
        hog: HogParams,
        pyramid: PyramidConfig,
        window: WindowShape,
        max_iou: f32,
        cache: bool,
    ) -> Self {
        let mut s = Self {
            images,
            hog,
            pyramid,
            window,
            max_iou,
            cached: None,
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
            self.max_iou,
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

    /// Positions of the eligible windows of `iw` that `cascade` accepts, and
    /// the number of eligible windows.
    fn accepted(&self, iw: &ImageWindows, cascade: &Cascade) -> (Vec<WindowPos>, u64) {
        let mut out = Vec::new();
        let mut examined = 0u64;
        for (lev, l) in iw.pyramid.levels.iter().enumerate() {
            let table = OffsetTable::new(&self.window, &l.grid);
            if table.len() != cascade.n_features as usize {
                continue;
            }
            let (nx, ny) = self.window.positions(&l.grid);
            let elig = &iw.eligible[lev];
            for cy in 0..ny {
                for cx in 0..nx {
                    if !elig[cy * nx + cx] {
                        continue;
                    }
                    examined += 1;
                    if cascade.accepts(&table.window(&l.grid, cx, cy)) {
                        out.push(WindowPos { level: lev, cx, cy });
                    }
                }
            }
        }
        (out, examined)
    }
}

impl NegativeSource for PyramidNegatives<'_> {
    fn mine(
        &mut self,
        cascade: &Cascade,
        wanted: usize,
        seed: u64,
    ) -> Result<MinedNegatives, CascadeError> {
        let per_image: Vec<(Vec<WindowPos>, u64)> = (0..self.images.len())
            .into_par_iter()
            .map(|i| self.accepted(&self.image(i), cascade))
            .collect();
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
