//! Training windows for sliding-window detectors: positives, random
//! negatives and hard negatives. Shared by the SVM and the boosted cascade.
//!
//! - Positives: every labelled post (at least [`SampleConfig::min_post_height`]
//!   tall) is cut out of the image at the exact sub-pixel position and scale
//!   where it fills the window's object box, plus one cell of margin, and its
//!   HOG is computed on that crop (same resize filter as the pyramid). So a
//!   positive is perfectly aligned instead of snapped to the level grid.
//!   Horizontal mirrors and small random shifts/rescales are added, and
//!   optionally blurred, hazy or noisy copies ([`crate::augment`]).
//! - Random negatives: windows of the image's pyramid whose object box has
//!   IoU at most [`SampleConfig::negative_max_iou`] with every post and does
//!   not touch an ignored box.
//! - Hard negatives: the top-scoring such windows under a scoring closure.
//!
//! Every sample remembers the index of its image so training can form
//! cross-validation folds by image. This module does not train anything.

use std::cmp::Ordering;
use std::collections::BinaryHeap;

use image::RgbImage;
use railwatch_core::{BBox, LabelledImage, Progress};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::augment::Photometric;
use crate::cache::PyramidCache;
use crate::hog::{HogGrid, HogParams};
use crate::pyramid::{resize_crop_rgb, FeaturePyramid};
use crate::rng::SplitMix64;
use crate::window::{WindowPos, WindowShape};

/// How training windows are drawn. Stored with trained models.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SampleConfig {
    /// Add the horizontal mirror of every positive.
    pub mirror: bool,
    /// Randomly shifted/rescaled copies per positive (besides the exact one).
    pub jitter_copies: usize,
    /// Largest shift, as a fraction of the box width (x) and height (y).
    pub jitter_shift: f32,
    /// Largest relative change of scale.
    pub jitter_scale: f32,
    /// Blurred, hazy and noisy copies per positive (jittered, mirrored at
    /// random), besides the copies above.
    pub photometric: Photometric,
    /// Posts shorter than this (image pixels) are not used as positives.
    pub min_post_height: f32,
    /// Random negative windows per image.
    pub negatives_per_image: usize,
    /// A window is negative when its object box has at most this IoU with every post.
    pub negative_max_iou: f32,
    /// Hard negatives kept per image and mining round.
    pub hard_per_image: usize,
    /// Seed of every random choice.
    pub seed: u64,
}

impl Default for SampleConfig {
    fn default() -> Self {
        Self {
            mirror: true,
            jitter_copies: 2,
            jitter_shift: 0.08,
            jitter_scale: 0.06,
            photometric: Photometric::default(),
            min_post_height: 6.0,
            negatives_per_image: 300,
            negative_max_iou: 0.2,
            hard_per_image: 150,
            seed: 0x5EED,
        }
    }
}

/// Tries per random negative before giving up on it (crowded images).
const NEGATIVE_TRIES: usize = 20;

/// Window descriptors, one row each, with the index of the image they came from.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct WindowSamples {
    /// Descriptor length.
    pub dim: usize,
    /// `len() * dim` values, row-major.
    pub data: Vec<f32>,
    /// Image index (into the training slice) of each row.
    pub image: Vec<usize>,
}

impl WindowSamples {
    /// No samples of dimension `dim`.
    pub fn new(dim: usize) -> Self {
        Self {
            dim,
            data: Vec::new(),
            image: Vec::new(),
        }
    }

    /// Number of rows.
    pub fn len(&self) -> usize {
        self.image.len()
    }

    /// True when there are no rows.
    pub fn is_empty(&self) -> bool {
        self.image.is_empty()
    }

    /// Row `i`.
    pub fn row(&self, i: usize) -> &[f32] {
        &self.data[i * self.dim..(i + 1) * self.dim]
    }

    /// Appends a row (ignored when its length is not `dim`).
    pub fn push(&mut self, row: &[f32], image: usize) {
        if row.len() == self.dim {
            self.data.extend_from_slice(row);
            self.image.push(image);
        }
    }

    /// Appends all rows of `other` (of the same dimension).
    pub fn extend(&mut self, other: &WindowSamples) {
        if other.dim == self.dim {
            self.data.extend_from_slice(&other.data);
            self.image.extend_from_slice(&other.image);
        }
    }

    /// The rows whose image satisfies `keep`.
    pub fn filter_images(&self, keep: impl Fn(usize) -> bool) -> WindowSamples {
        let mut out = WindowSamples::new(self.dim);
        for i in 0..self.len() {
            if keep(self.image[i]) {
                out.push(self.row(i), self.image[i]);
            }
        }
        out
    }
}

/// True when `b` may serve as a negative object box in `img`: IoU at most
/// `max_iou` with every post and no overlap with an ignored box.
///
/// Looks at every box of `img`; to test many windows of one image, build a
/// [`NegativeIndex`] once instead.
pub fn is_negative_box(b: &BBox, img: &LabelledImage, max_iou: f32) -> bool {
    img.posts.iter().all(|p| p.iou(b) <= max_iou) && !img.ignored.iter().any(|g| g.intersects(b))
}

/// Boxes sorted by left edge, so that the boxes a query can overlap in x are
/// found by binary search.
#[derive(Debug, Clone, Default)]
struct XSorted {
    boxes: Vec<BBox>,
    max_w: f32,
    /// Boxes with a non-finite coordinate, checked on every query.
    odd: Vec<BBox>,
}

impl XSorted {
    fn new(src: &[BBox]) -> Self {
        let (mut boxes, odd): (Vec<BBox>, Vec<BBox>) = src
            .iter()
            .partition(|b| b.x.is_finite() && b.w.is_finite() && b.w >= 0.0);
        boxes.sort_by(|a, b| a.x.total_cmp(&b.x));
        let max_w = boxes.iter().map(|b| b.w).fold(0.0, f32::max);
        Self { boxes, max_w, odd }
    }

    /// Every box that may overlap `b` in x (and possibly a few that do not).
    fn near<'s>(&'s self, b: &BBox) -> impl Iterator<Item = &'s BBox> + 's {
        // One pixel of slack on both ends keeps rounding in `x + w` from
        // leaving out a box that touches; the callers test exactly.
        let lo = b.x - self.max_w - 1.0;
        let hi = b.x + b.w + 1.0;
        let start = self.boxes.partition_point(|p| p.x < lo);
        let end = self.boxes.partition_point(|p| p.x < hi).max(start);
        let all = !(lo.is_finite() && hi.is_finite());
        let range = if all {
            &self.boxes[..]
        } else {
            &self.boxes[start..end]
        };
        range.iter().chain(&self.odd)
    }
}

/// [`is_negative_box`] for many windows of one image: the image's posts and
/// ignored boxes sorted by x, so a query only tests the few that can overlap
/// it (a 1080p training scene has about 80 posts and tens of millions of
/// candidate windows). Gives exactly the answers of [`is_negative_box`].
#[derive(Debug, Clone, Default)]
pub struct NegativeIndex {
    posts: XSorted,
    ignored: XSorted,
}

impl NegativeIndex {
    /// Indexes the posts and ignored boxes of `img`.
    pub fn new(img: &LabelledImage) -> Self {
        Self {
            posts: XSorted::new(&img.posts),
            ignored: XSorted::new(&img.ignored),
        }
    }

    /// True when `b` has IoU at most `max_iou` with every post and overlaps
    /// no ignored box (the same answer as [`is_negative_box`]).
    pub fn is_negative(&self, b: &BBox, max_iou: f32) -> bool {
        self.posts.near(b).all(|p| p.iou(b) <= max_iou)
            && !self.ignored.near(b).any(|g| g.intersects(b))
    }
}

/// The window descriptor of object box `b` cut exactly out of `img`
/// (see the module documentation); `mirror` flips the crop horizontally.
/// `None` when the window region leaves the image or cannot be resized.
pub fn descriptor_for_box(
    img: &RgbImage,
    b: &BBox,
    hog: &HogParams,
    window: &WindowShape,
    mirror: bool,
) -> Option<Vec<f32>> {
    degraded_descriptor_for_box(img, b, hog, window, mirror, None)
}

/// As [`descriptor_for_box`], with the crop degraded by `degrade` (a
/// [`Photometric`] draw from the generator) before its HOG is computed.
fn degraded_descriptor_for_box(
    img: &RgbImage,
    b: &BBox,
    hog: &HogParams,
    window: &WindowShape,
    mirror: bool,
    degrade: Option<(&Photometric, &mut SplitMix64)>,
) -> Option<Vec<f32>> {
    if !b.is_valid() || !window.is_valid(hog) {
        return None;
    }
    const MARGIN: usize = 1;
    let [l, t, w, h] = window.image_region_for(hog.cell, b, MARGIN);
    let inside = l >= 0.0
        && t >= 0.0
        && l + w <= img.width() as f64
        && t + h <= img.height() as f64
        && w > 0.0
        && h > 0.0;
    if !inside {
        return None;
    }
    let cw = ((window.cells_w + 2 * MARGIN) * hog.cell) as u32;
    let ch = ((window.cells_h + 2 * MARGIN) * hog.cell) as u32;
    // A crop that would be upsampled is made as its pyramid level would be.
    let half = ch as f64 > h && hog.half_cells_at(ch as f64 / h);
    let (cw, ch) = if half { (cw / 2, ch / 2) } else { (cw, ch) };
    let mut crop = resize_crop_rgb(img, Some((l, t, w, h)), cw, ch).ok()?;
    if mirror {
        image::imageops::flip_horizontal_in_place(&mut crop);
    }
    if let Some((p, rng)) = degrade {
        p.apply(&mut crop, rng);
    }
    let g = if half {
        HogGrid::compute_half_cells(&crop, hog, Default::default())
    } else {
        HogGrid::compute(&crop, hog)
    };
    let (nx, ny) = window.positions(&g);
    (nx > MARGIN && ny > MARGIN).then(|| window.descriptor(&g, MARGIN, MARGIN))
}

/// Positive descriptors of all posts of `images` (exact, mirrored, jittered),
/// in parallel over images. Returns the samples and the number of posts
/// skipped (too small, or window leaving the image).
pub fn positive_samples(
    images: &[LabelledImage],
    hog: &HogParams,
    window: &WindowShape,
    cfg: &SampleConfig,
) -> (WindowSamples, usize) {
    let dim = window.descriptor_len(hog);
    let parts: Vec<(WindowSamples, usize)> = images
        .par_iter()
        .enumerate()
        .map(|(i, li)| {
            let mut rng = SplitMix64::stream(cfg.seed, i as u64);
            let mut s = WindowSamples::new(dim);
            let mut skipped = 0;
            for b in &li.posts {
                if !b.is_valid() || b.h < cfg.min_post_height {
                    skipped += 1;
                    continue;
                }
                let mut any = false;
                for v in 0..=cfg.jitter_copies {
                    let bj = if v == 0 { *b } else { jitter(b, cfg, &mut rng) };
                    let mirrors: &[bool] = if cfg.mirror { &[false, true] } else { &[false] };
                    for &m in mirrors {
                        if let Some(d) = descriptor_for_box(&li.image, &bj, hog, window, m) {
                            s.push(&d, i);
                            any = true;
                        }
                    }
                }
                for _ in 0..cfg.photometric.copies {
                    let bj = jitter(b, cfg, &mut rng);
                    let m = cfg.mirror && rng.next_f32() < 0.5;
                    let degrade = Some((&cfg.photometric, &mut rng));
                    if let Some(d) =
                        degraded_descriptor_for_box(&li.image, &bj, hog, window, m, degrade)
                    {
                        s.push(&d, i);
                        any = true;
                    }
                }
                if !any {
                    skipped += 1;
                }
            }
            (s, skipped)
        })
        .collect();
    let mut out = WindowSamples::new(dim);
    let mut skipped = 0;
    for (s, k) in &parts {
        out.extend(s);
        skipped += k;
    }
    (out, skipped)
}

fn jitter(b: &BBox, cfg: &SampleConfig, rng: &mut SplitMix64) -> BBox {
    let s = 1.0 + cfg.jitter_scale * rng.symmetric();
    let (w, h) = (b.w * s, b.h * s);
    let cx = b.x + 0.5 * b.w + cfg.jitter_shift * b.w * rng.symmetric();
    let cy = b.y + 0.5 * b.h + cfg.jitter_shift * b.h * rng.symmetric();
    BBox::new(cx - 0.5 * w, cy - 0.5 * h, w, h)
}

/// `n` random negative windows of image `index` drawn from its pyramid.
pub fn random_negatives(
    img: &LabelledImage,
    index: usize,
    pyr: &FeaturePyramid,
    window: &WindowShape,
    cfg: &SampleConfig,
) -> WindowSamples {
    let dim = window.descriptor_len(&pyr.hog);
    let mut out = WindowSamples::new(dim);
    let counts: Vec<usize> = pyr
        .levels
        .iter()
        .map(|l| {
            let (nx, ny) = window.positions(&l.grid);
            nx * ny
        })
        .collect();
    let total: usize = counts.iter().sum();
    if total == 0 {
        return out;
    }
    let mut rng = SplitMix64::stream(cfg.seed ^ 0x4E47, index as u64);
    let negatives = NegativeIndex::new(img);
    let mut buf = Vec::with_capacity(dim);
    for _ in 0..cfg.negatives_per_image {
        for _ in 0..NEGATIVE_TRIES {
            // Level with probability proportional to its number of windows.
            let mut k = rng.below(total);
            let mut lev = 0;
            while k >= counts[lev] {
                k -= counts[lev];
                lev += 1;
            }
            let l = &pyr.levels[lev];
            let (nx, _) = window.positions(&l.grid);
            let (cx, cy) = (k % nx, k / nx);
            let b = window.object_box(l, cx as f32, cy as f32);
            if negatives.is_negative(&b, cfg.negative_max_iou) {
                buf.clear();
                window.descriptor_into(&l.grid, cx, cy, &mut buf);
                out.push(&buf, index);
                break;
            }
        }
    }
    out
}

/// A scored window.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredWindow {
    pub pos: WindowPos,
    pub score: f32,
}

impl Eq for ScoredWindow {}
impl PartialOrd for ScoredWindow {
    fn partial_cmp(&self, o: &Self) -> Option<Ordering> {
        Some(self.cmp(o))
    }
}
impl Ord for ScoredWindow {
    /// Reversed on score so a `BinaryHeap` keeps the weakest on top.
    fn cmp(&self, o: &Self) -> Ordering {
        o.score.total_cmp(&self.score).then_with(|| {
            (self.pos.level, self.pos.cy, self.pos.cx).cmp(&(o.pos.level, o.pos.cy, o.pos.cx))
        })
    }
}

/// The `k` top-scoring windows of `pyr` scoring above `threshold` whose
/// object box is a valid negative of `img` (false positives), strongest
/// first, together with the number of such windows in total.
/// `score(grid)` gives the scores of every window position of a level,
/// row-major as [`WindowShape::positions`] (a level whose map has another
/// length is skipped).
pub fn false_positive_windows<F>(
    img: &LabelledImage,
    pyr: &FeaturePyramid,
    window: &WindowShape,
    max_iou: f32,
    threshold: f32,
    k: usize,
    score: &F,
) -> (Vec<ScoredWindow>, usize)
where
    F: Fn(&HogGrid) -> Vec<f32> + Sync,
{
    let mut heap: BinaryHeap<ScoredWindow> = BinaryHeap::with_capacity(k + 1);
    let mut count = 0;
    let negatives = NegativeIndex::new(img);
    for (lev, l) in pyr.levels.iter().enumerate() {
        let (nx, ny) = window.positions(&l.grid);
        let map = score(&l.grid);
        if map.len() != nx * ny {
            continue;
        }
        for cy in 0..ny {
            for cx in 0..nx {
                let s = map[cy * nx + cx];
                if s.is_nan() || s <= threshold {
                    continue;
                }
                let b = window.object_box(l, cx as f32, cy as f32);
                if !negatives.is_negative(&b, max_iou) {
                    continue;
                }
                count += 1;
                let sw = ScoredWindow {
                    pos: WindowPos { level: lev, cx, cy },
                    score: s,
                };
                if heap.len() < k {
                    heap.push(sw);
                } else if k > 0 && heap.peek().is_some_and(|w| s > w.score) {
                    heap.pop();
                    heap.push(sw);
                }
            }
        }
    }
    let mut v = heap.into_vec();
    v.sort_by(|a, b| b.score.total_cmp(&a.score));
    (v, count)
}

/// Hard negatives of one mining round.
#[derive(Debug, Clone, Default)]
pub struct HardNegatives {
    /// Descriptors of the kept false positives (at most `hard_per_image` per image).
    pub samples: WindowSamples,
    /// Their scores, row by row.
    pub scores: Vec<f32>,
    /// Their window positions in their image's pyramid, row by row.
    pub positions: Vec<WindowPos>,
    /// False-positive windows above the threshold in all images, kept or not.
    pub total_false_positives: usize,
}

/// Runs `score` over every window of every image's pyramid and returns the
/// top [`SampleConfig::hard_per_image`] false positives per image scoring
/// above `threshold`. Pyramids come from `pyramids` (image `i` of `images`
/// is its index `i`), one image at a time in parallel over images. Reports
/// one progress step per image.
pub fn mine_hard_negatives<F>(
    images: &[LabelledImage],
    pyramids: &PyramidCache,
    window: &WindowShape,
    cfg: &SampleConfig,
    threshold: f32,
    score: &F,
    progress: &dyn Progress,
) -> HardNegatives
where
    F: Fn(&HogGrid) -> Vec<f32> + Sync,
{
    let dim = window.descriptor_len(pyramids.hog());
    type Part = (WindowSamples, Vec<f32>, Vec<WindowPos>, usize);
    let parts: Vec<Part> = images
        .par_iter()
        .enumerate()
        .map(|(i, li)| {
            let pyr = pyramids.pyramid(i, &li.image);
            let (wins, count) = false_positive_windows(
                li,
                &pyr,
                window,
                cfg.negative_max_iou,
                threshold,
                cfg.hard_per_image,
                score,
            );
            let mut s = WindowSamples::new(dim);
            let mut sc = Vec::with_capacity(wins.len());
            for w in &wins {
                let g = &pyr.levels[w.pos.level].grid;
                s.push(&window.descriptor(g, w.pos.cx, w.pos.cy), i);
                sc.push(w.score);
            }
            progress.inc(1);
            let pos = wins.iter().map(|w| w.pos).collect();
            (s, sc, pos, count)
        })
        .collect();
    let mut out = HardNegatives {
        samples: WindowSamples::new(dim),
        ..HardNegatives::default()
    };
    for (s, sc, pos, c) in &parts {
        out.samples.extend(s);
        out.scores.extend_from_slice(sc);
        out.positions.extend_from_slice(pos);
        out.total_false_positives += c;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pyramid::PyramidConfig;
    use image::Rgb;
    use proptest::prelude::*;

    fn arb_box() -> impl Strategy<Value = BBox> {
        (0f32..200.0, 0f32..100.0, 0.5f32..30.0, 0.5f32..60.0)
            .prop_map(|(x, y, w, h)| BBox::new(x, y, w, h))
    }

    proptest! {
        #[test]
        fn the_index_answers_as_the_linear_scan(
            posts in prop::collection::vec(arb_box(), 0..40),
            ignored in prop::collection::vec(arb_box(), 0..4),
            queries in prop::collection::vec(arb_box(), 1..60),
            max_iou in 0f32..0.6,
        ) {
            let li = LabelledImage {
                image_id: 1,
                image: RgbImage::new(1, 1),
                posts,
                ignored,
            };
            let idx = NegativeIndex::new(&li);
            // Queries on the posts' own edges as well as random ones.
            let edges = li.posts.iter().map(|p| BBox::new(p.x2(), p.y, 3.0, p.h));
            for q in queries.iter().copied().chain(edges) {
                prop_assert_eq!(idx.is_negative(&q, max_iou), is_negative_box(&q, &li, max_iou));
            }
        }
    }

    /// Textured background with dark vertical bars at the given boxes.
    fn scene(w: u32, h: u32, posts: &[BBox]) -> LabelledImage {
        let mut img = RgbImage::from_fn(w, h, |x, y| {
            let v = (x.wrapping_mul(73) ^ y.wrapping_mul(151)) % 40;
            Rgb([150 + v as u8, 140 + v as u8, 130])
        });
        for b in posts {
            for y in b.y as u32..b.y2() as u32 {
                for x in b.x as u32..b.x2() as u32 {
                    img.put_pixel(x, y, Rgb([30, 30, 40]));
                }
            }
        }
        LabelledImage {
            image_id: 1,
            image: img,
            posts: posts.to_vec(),
            ignored: vec![BBox::new(0.0, 0.0, 20.0, 20.0)],
        }
    }

    fn hog4() -> HogParams {
        HogParams {
            cell: 4,
            ..HogParams::default()
        }
    }

    #[test]
    fn positives_come_with_mirrors_and_jitter() {
        let posts = [
            BBox::new(50.0, 40.0, 4.0, 20.0),
            BBox::new(1.0, 1.0, 4.0, 20.0),
        ];
        let li = scene(160, 100, &posts);
        let w = WindowShape::default();
        let cfg = SampleConfig::default();
        let (s, skipped) = positive_samples(std::slice::from_ref(&li), &hog4(), &w, &cfg);
        // The second post's window leaves the image.
        assert_eq!(skipped, 1);
        assert_eq!(s.len(), 2 * (1 + cfg.jitter_copies));
        assert_eq!(s.dim, w.descriptor_len(&hog4()));
        // The exact positive's descriptor is strongest where the bar is.
        assert!(s.row(0).iter().any(|&v| v > 0.1));
    }

    #[test]
    fn degraded_copies_are_added_and_differ_from_the_clean_ones() {
        let li = scene(160, 100, &[BBox::new(50.0, 40.0, 4.0, 20.0)]);
        let w = WindowShape::default();
        let clean = SampleConfig::default();
        let cfg = SampleConfig {
            photometric: Photometric {
                copies: 3,
                max_noise: 20.0,
                ..Photometric::default()
            },
            ..clean
        };
        let one = std::slice::from_ref(&li);
        let (a, _) = positive_samples(one, &hog4(), &w, &clean);
        let (b, _) = positive_samples(one, &hog4(), &w, &cfg);
        assert_eq!(b.len(), a.len() + 3);
        // The clean samples come first and are unchanged.
        assert_eq!(b.row(0), a.row(0));
        for k in a.len()..b.len() {
            assert!(
                (0..a.len()).all(|j| b.row(k) != a.row(j)),
                "copy {k} is not degraded"
            );
        }
    }

    #[test]
    fn crops_that_would_be_upsampled_take_half_cells_when_asked() {
        let posts = [
            BBox::new(60.0, 30.0, 2.0, 10.0),
            BBox::new(100.0, 40.0, 6.0, 40.0),
        ];
        let li = scene(180, 140, &posts);
        let w = WindowShape::default();
        let up = hog4();
        let half = HogParams {
            half_cells_from: Some(1.0),
            ..up
        };
        let d = |b: &BBox, p: &HogParams| descriptor_for_box(&li.image, b, p, &w, false).unwrap();
        // A post taller than the window's object box is shrunk: no change.
        assert!(w.scale_for(4, &posts[1]) < 1.0 && w.scale_for(4, &posts[0]) > 1.0);
        assert_eq!(d(&posts[1], &up), d(&posts[1], &half));
        // A small one is cut at half the window size with 2-px cells: the
        // same length and nearly the same descriptor, but not the same.
        let (a, b) = (d(&posts[0], &up), d(&posts[0], &half));
        assert_eq!(a.len(), b.len());
        assert_ne!(a, b);
        let dot: f32 = a.iter().zip(&b).map(|(x, y)| x * y).sum();
        let n = |v: &[f32]| v.iter().map(|x| x * x).sum::<f32>().sqrt();
        assert!(dot / (n(&a) * n(&b)) > 0.9);
    }

    #[test]
    fn negatives_avoid_posts_and_ignored_boxes() {
        let posts = [BBox::new(50.0, 40.0, 4.0, 20.0)];
        let li = scene(160, 100, &posts);
        let hog = hog4();
        let pc = PyramidConfig {
            min_scale: 0.5,
            max_scale: 1.0,
            scales_per_octave: 2,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let pyr = FeaturePyramid::build(&li.image, &hog, &pc);
        let w = WindowShape::default();
        let cfg = SampleConfig {
            negatives_per_image: 50,
            ..SampleConfig::default()
        };
        let n = random_negatives(&li, 3, &pyr, &w, &cfg);
        assert_eq!(n.len(), 50);
        assert!(n.image.iter().all(|&i| i == 3));
        // Deterministic for a seed.
        assert_eq!(n, random_negatives(&li, 3, &pyr, &w, &cfg));
    }

    #[test]
    fn hard_negatives_are_top_false_positives() {
        let posts = [BBox::new(50.0, 40.0, 4.0, 20.0)];
        let li = scene(160, 100, &posts);
        let hog = hog4();
        let pc = PyramidConfig {
            min_scale: 1.0,
            max_scale: 1.0,
            scales_per_octave: 1,
            approx_levels: 0,
            frame_min_scale_px: None,
        };
        let w = WindowShape::default();
        // Score = position, so the top windows are bottom-right ones.
        let score = |g: &HogGrid| {
            let (nx, ny) = w.positions(g);
            (0..nx * ny)
                .map(|i| (i % nx + 100 * (i / nx)) as f32)
                .collect::<Vec<f32>>()
        };
        let pyr = FeaturePyramid::build(&li.image, &hog, &pc);
        let (wins, count) = false_positive_windows(&li, &pyr, &w, 0.2, -1.0, 5, &score);
        assert_eq!(wins.len(), 5);
        assert!(count > 5);
        assert!(wins.windows(2).all(|p| p[0].score >= p[1].score));
        let (nx, ny) = w.positions(&pyr.levels[0].grid);
        assert_eq!(wins[0].pos.cy, ny - 1);
        assert_eq!(wins[0].pos.cx, nx - 1);
        for x in &wins {
            let b = w.object_box(&pyr.levels[0], x.pos.cx as f32, x.pos.cy as f32);
            assert!(is_negative_box(&b, &li, 0.2));
        }
        let cfg = SampleConfig {
            hard_per_image: 4,
            ..SampleConfig::default()
        };
        let hn = mine_hard_negatives(
            &[li.clone(), li],
            &PyramidCache::new(2, hog, pc, 0),
            &w,
            &cfg,
            -1.0,
            &score,
            &railwatch_core::NoProgress,
        );
        assert_eq!(hn.samples.len(), 8);
        assert_eq!(hn.total_false_positives, 2 * count);
    }
}
