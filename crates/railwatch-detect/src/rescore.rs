//! Second-stage rescoring of a detector's candidates with what a linear HOG
//! template cannot see.
//!
//! A sliding-window detector run below its operating threshold finds many
//! more posts, among many more false candidates: on synthetic 1080p test
//! scenes the linear SVM's candidates 0.5 below its threshold cover 66 % of
//! the posts at strict IoU 0.5 (87 % loosely), against 39 % at its threshold.
//! This module describes each candidate by
//! - the detector's own score, the box's size and shape;
//! - its appearance as a *bar*: contrast of the box's central column against
//!   the columns beside it, band by band down its height, and in colour;
//! - the guardrail around it: horizontal rails at its top and middle running
//!   off to either side, the slab edge under its foot, and whether the bar
//!   goes on above or below it (a scaffold tube or mullion does, a post does not);
//! - the other candidates: posts stand in rows of similar height, so the
//!   best-scoring neighbours left and right in its row, how many there are,
//!   and how many candidates are stacked in its column;
//! - with [`FeatureSet::Support`], the windows non-maximum suppression merged
//!   into it: a post answers on several pyramid levels and positions close
//!   together, a chance pattern on one ([`support_features`]);
//!
//! and [`Rescorer`] scores these vectors with gradient-boosted trees
//! ([`crate::gbt`]) trained on the candidates of the training images.
//!
//! By default every window is rescored *before* non-maximum suppression
//! ([`RescoreConfig::before_nms`]): NMS by the first stage's scores keeps a
//! post's strongest window, often a little off its axis (the SVM's windows
//! 0.5 below its threshold match 74 % of the test posts at IoU 0.5 before
//! NMS, 66 % after it); NMS by the rescored scores keeps the window the
//! trees find best placed.
//!
//! It does not find posts the first stage missed, and it does not move boxes.

use image::RgbImage;
use railwatch_core::{BBox, Detection, LabelledImage};
use railwatch_data::eval::{best_threshold, ImageEval};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::gbt::{Gbt, GbtConfig};
use crate::nms::{nms, nms_voted, NmsConfig};

/// Length of the vectors [`candidate_features`] returns.
pub const N_FEATURES: usize = 34;

/// Names of the features, in order (for reports and debugging).
pub const FEATURE_NAMES: [&str; N_FEATURES] = [
    "score",
    "ln_height",
    "aspect",
    "band0_left",
    "band0_right",
    "band1_left",
    "band1_right",
    "band2_left",
    "band2_right",
    "band3_left",
    "band3_right",
    "bar_left",
    "bar_right",
    "bar_min",
    "bar_best",
    "bar_best_offset",
    "bar_best_width",
    "colour_distance",
    "saturation_difference",
    "top_rail_left",
    "top_rail_right",
    "mid_rail_left",
    "mid_rail_right",
    "slab_edge",
    "bar_above",
    "bar_below",
    "row_count",
    "row_best_left",
    "row_best_right",
    "row_height_ratio",
    "column_count",
    "column_best",
    "score_below_best",
    "score_rank",
];

/// Length of the vectors [`support_features`] returns.
pub const N_SUPPORT: usize = 6;

/// Names of the support features, in order.
pub const SUPPORT_FEATURE_NAMES: [&str; N_SUPPORT] = [
    "support_count",
    "support_mass",
    "support_levels",
    "support_dx",
    "support_dbottom",
    "support_rivals",
];

/// Which features the second stage scores.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeatureSet {
    /// The [`N_FEATURES`] features of [`FEATURE_NAMES`] (what model files
    /// written before the support features load as).
    #[default]
    Base,
    /// [`FeatureSet::Base`] followed by the [`N_SUPPORT`] features of
    /// [`SUPPORT_FEATURE_NAMES`].
    Support,
}

impl FeatureSet {
    /// Length of this set's feature vectors.
    pub fn n_features(self) -> usize {
        match self {
            FeatureSet::Base => N_FEATURES,
            FeatureSet::Support => N_FEATURES + N_SUPPORT,
        }
    }

    /// The feature names of this set, in order.
    pub fn names(self) -> Vec<&'static str> {
        let mut v = FEATURE_NAMES.to_vec();
        if self == FeatureSet::Support {
            v.extend_from_slice(&SUPPORT_FEATURE_NAMES);
        }
        v
    }
}

/// Summed-area tables of the three colour channels of an image,
/// interleaved (one `[u32; 3]` per pixel corner).
///
/// The tables' memory is handed back to the thread when they are dropped
/// and reused by the thread's next tables (up to [`KEEP_TABLE_BYTES`]): a
/// 1080p frame's tables take 25 MB, which freshly allocated cost a page
/// fault per 4 KiB and a zero fill every frame.
pub struct ColourIntegral {
    w: usize,
    h: usize,
    sums: Vec<[u32; 3]>,
}

/// Most bytes of table memory a thread keeps for its next
/// [`ColourIntegral`]: a 2560x1440 frame's tables.
pub const KEEP_TABLE_BYTES: usize = 48 << 20;

thread_local! {
    /// The memory of the thread's last dropped [`ColourIntegral`].
    static SPARE_TABLE: std::cell::Cell<Vec<[u32; 3]>> = const { std::cell::Cell::new(Vec::new()) };
}

impl Drop for ColourIntegral {
    fn drop(&mut self) {
        let sums = std::mem::take(&mut self.sums);
        if sums.capacity() * std::mem::size_of::<[u32; 3]>() <= KEEP_TABLE_BYTES {
            // `try_with`: nothing to keep once the thread is shutting down.
            let _ = SPARE_TABLE.try_with(|c| c.set(sums));
        }
    }
}

impl ColourIntegral {
    /// The tables of `img` (`u32` sums hold images up to 16.8 Mpx).
    pub fn new(img: &RgbImage) -> Self {
        let (w, h) = (img.width() as usize, img.height() as usize);
        let stride = w + 1;
        let n = stride * (h + 1);
        let mut sums = SPARE_TABLE.try_with(|c| c.take()).unwrap_or_default();
        // Every entry is written below: the first row and column here, the
        // rest from the image, so reused memory needs no clearing.
        sums.truncate(n);
        sums.resize(n, [0u32; 3]);
        sums[..stride].fill([0; 3]);
        let raw = img.as_raw();
        for y in 0..h {
            let (done, rest) = sums.split_at_mut((y + 1) * stride);
            let prev = &done[y * stride..];
            let cur = &mut rest[..stride];
            cur[0] = [0; 3];
            let src = raw[y * w * 3..(y + 1) * w * 3].chunks_exact(3);
            let (mut r0, mut r1, mut r2) = (0u32, 0u32, 0u32);
            for ((out, up), px) in cur[1..].iter_mut().zip(&prev[1..]).zip(src) {
                r0 = r0.wrapping_add(px[0] as u32);
                r1 = r1.wrapping_add(px[1] as u32);
                r2 = r2.wrapping_add(px[2] as u32);
                *out = [
                    up[0].wrapping_add(r0),
                    up[1].wrapping_add(r1),
                    up[2].wrapping_add(r2),
                ];
            }
        }
        Self { w, h, sums }
    }

    /// Mean colour of the pixels of `[x0, x1) x [y0, y1)` clipped to the
    /// image (rounded outwards to whole pixels, at least one pixel), or
    /// `None` when the rectangle lies outside the image.
    pub fn mean(&self, x0: f32, y0: f32, x1: f32, y1: f32) -> Option<[f32; 3]> {
        if x1 <= 0.0 || y1 <= 0.0 || x0 >= self.w as f32 || y0 >= self.h as f32 {
            return None;
        }
        // `floor` and `ceil` of a value clamped at 0 without `f32::floor`
        // and `f32::ceil`, which are libm calls on baseline x86-64: a cast
        // truncates, and truncation is the floor of a non-negative value.
        let floor0 = |v: f32| v.max(0.0) as usize;
        let ceil0 = |v: f32| {
            let t = v.max(0.0) as usize;
            t.saturating_add(usize::from((t as f32) < v))
        };
        let (mut a, mut b) = (floor0(x0).min(self.w), ceil0(x1).min(self.w));
        let (mut c, mut d) = (floor0(y0).min(self.h), ceil0(y1).min(self.h));
        if b <= a {
            (a, b) = (a.min(self.w - 1), a.min(self.w - 1) + 1);
        }
        if d <= c {
            (c, d) = (c.min(self.h - 1), c.min(self.h - 1) + 1);
        }
        let stride = self.w + 1;
        let n = ((b - a) * (d - c)) as f32;
        let (p, q, r, t) = (
            self.sums[d * stride + b],
            self.sums[c * stride + b],
            self.sums[d * stride + a],
            self.sums[c * stride + a],
        );
        let mut out = [0f32; 3];
        for (k, o) in out.iter_mut().enumerate() {
            let s = p[k]
                .wrapping_sub(q[k])
                .wrapping_sub(r[k])
                .wrapping_add(t[k]);
            *o = s as f32 / n;
        }
        Some(out)
    }

    /// Mean luminance (channel average) of a rectangle, see [`Self::mean`].
    pub fn lum(&self, x0: f32, y0: f32, x1: f32, y1: f32) -> Option<f32> {
        self.mean(x0, y0, x1, y1)
            .map(|c| (c[0] + c[1] + c[2]) / 3.0)
    }
}

/// Weber-like contrast of `a` against `b`, in (-1, 1); 0 when either is missing.
fn contrast(a: Option<f32>, b: Option<f32>) -> f32 {
    match (a, b) {
        (Some(a), Some(b)) => (a - b) / (a + b + 10.0),
        _ => 0.0,
    }
}

/// The strongest (by magnitude) of a few signed responses.
fn strongest(v: impl IntoIterator<Item = f32>) -> f32 {
    v.into_iter()
        .fold(0.0f32, |acc, x| if x.abs() > acc.abs() { x } else { acc })
}

/// Response of a horizontal bar of half-thickness `t` around row `yc`,
/// spanning `[x0, x1)`: its mean against the mean of the strips above and below.
fn rail(ci: &ColourIntegral, x0: f32, x1: f32, yc: f32, t: f32) -> f32 {
    let bar = ci.lum(x0, yc - t, x1, yc + t);
    let above = ci.lum(x0, yc - 3.0 * t, x1, yc - t);
    let below = ci.lum(x0, yc + t, x1, yc + 3.0 * t);
    let side = match (above, below) {
        (Some(a), Some(b)) => Some((a + b) / 2.0),
        (a, b) => a.or(b),
    };
    contrast(bar, side)
}

/// Bar contrast of the central column of `[x, x + w) x [y0, y1)` against the
/// left and the right flank, each as wide as the box.
fn bar(ci: &ColourIntegral, x: f32, w: f32, y0: f32, y1: f32) -> (f32, f32) {
    let wc = w.max(2.0);
    let cx = x + w / 2.0;
    let half = (w / 4.0).max(0.5);
    let core = ci.lum(cx - half, y0, cx + half, y1);
    let left = ci.lum(x - wc, y0, x, y1);
    let right = ci.lum(x + w, y0, x + w + wc, y1);
    (contrast(core, left), contrast(core, right))
}

/// One feature vector per detection (see [`FEATURE_NAMES`]), computed on
/// `img` and on the other detections of the same image.
pub fn candidate_features(img: &RgbImage, dets: &[Detection]) -> Vec<Vec<f32>> {
    let ci = ColourIntegral::new(img);
    let best = dets
        .iter()
        .map(|d| d.score)
        .fold(f32::NEG_INFINITY, f32::max);
    let mut by_score: Vec<f32> = dets.iter().map(|d| d.score).collect();
    by_score.sort_by(|a, b| b.total_cmp(a));
    // Candidates ordered by centre x, to find row neighbours quickly.
    let mut order: Vec<usize> = (0..dets.len()).collect();
    let cx = |b: &BBox| b.x + b.w / 2.0;
    order.sort_by(|&a, &b| cx(&dets[a].bbox).total_cmp(&cx(&dets[b].bbox)));
    let xs: Vec<f32> = order.iter().map(|&i| cx(&dets[i].bbox)).collect();
    // What the row and column tests read of each candidate, in the same
    // order, side by side: bottom, centre height, height (at least 1), score.
    let near: Vec<[f32; 4]> = order
        .iter()
        .map(|&i| {
            let o = &dets[i];
            [o.bbox.y2(), o.bbox.center().y, o.bbox.h.max(1.0), o.score]
        })
        .collect();
    dets.iter()
        .enumerate()
        .map(|(i, d)| {
            // Room for the support features too: `features_of` appends them.
            let mut f = Vec::with_capacity(N_FEATURES + N_SUPPORT);
            let b = d.bbox;
            let h = b.h.max(1.0);
            f.push(d.score);
            f.push(h.ln());
            f.push(b.w / h);
            // Bar contrast band by band and over the whole height.
            let mut bands = [0f32; 8];
            for k in 0..4 {
                let y0 = b.y + h * k as f32 / 4.0;
                let (l, r) = bar(&ci, b.x, b.w, y0, y0 + h / 4.0);
                bands[2 * k] = l;
                bands[2 * k + 1] = r;
            }
            f.extend_from_slice(&bands);
            let (bl, br) = bar(&ci, b.x, b.w, b.y, b.y + h);
            f.push(bl);
            f.push(br);
            let sign = if bl + br >= 0.0 { 1.0 } else { -1.0 };
            f.push(bands.iter().map(|v| v * sign).fold(f32::INFINITY, f32::min));
            // Where across the box the bar is strongest, and how wide it is:
            // a bar contrasts with both flanks (an edge with one), and a box
            // off the post's axis is a poor match at IoU 0.5.
            let (mut bar_best, mut bar_off, mut bar_width) = (f32::NEG_INFINITY, 0.0, 1.0);
            for wr in [0.5f32, 1.0, 1.5] {
                let bw = (b.w * wr).max(1.0);
                for k in -2..=2 {
                    let off = k as f32 / 4.0;
                    let x = b.x + b.w * (0.5 + off) - bw / 2.0;
                    let (l, r) = bar(&ci, x, bw, b.y, b.y + h);
                    let c = (sign * l).min(sign * r);
                    if c > bar_best {
                        (bar_best, bar_off, bar_width) = (c, off, wr);
                    }
                }
            }
            f.push(bar_best);
            f.push(bar_off);
            f.push(bar_width);
            // Colour of the column against its flanks (opponent channels).
            let wc = b.w.max(2.0);
            let (ccx, half) = (b.x + b.w / 2.0, (b.w / 4.0).max(0.5));
            let core = ci.mean(ccx - half, b.y, ccx + half, b.y + h);
            let flank = match (
                ci.mean(b.x - wc, b.y, b.x, b.y + h),
                ci.mean(b.x + b.w, b.y, b.x + b.w + wc, b.y + h),
            ) {
                (Some(l), Some(r)) => Some([
                    (l[0] + r[0]) / 2.0,
                    (l[1] + r[1]) / 2.0,
                    (l[2] + r[2]) / 2.0,
                ]),
                (l, r) => l.or(r),
            };
            let opp = |c: [f32; 3]| {
                let lum = (c[0] + c[1] + c[2]) / 3.0 + 10.0;
                ((c[0] - c[1]) / lum, ((c[0] + c[1]) / 2.0 - c[2]) / lum)
            };
            match (core, flank) {
                (Some(c), Some(fl)) => {
                    // Magnitudes only: which colour a post is painted is the
                    // site's choice, that it differs from its background is not.
                    let (a, bb) = (opp(c), opp(fl));
                    f.push((a.0 - bb.0).hypot(a.1 - bb.1));
                    f.push(a.0.hypot(a.1) - bb.0.hypot(bb.1));
                }
                _ => f.extend_from_slice(&[0.0, 0.0]),
            }
            // Rails at the top and the middle, to either side.
            let t = (0.06 * h).max(1.0);
            let span = 2.0 * h;
            for yr in [b.y, b.y + h / 2.0] {
                let offs = [-0.1 * h, 0.0, 0.1 * h];
                f.push(strongest(
                    offs.iter().map(|o| rail(&ci, b.x - span, b.x, yr + o, t)),
                ));
                f.push(strongest(
                    offs.iter()
                        .map(|o| rail(&ci, b.x + b.w, b.x + b.w + span, yr + o, t)),
                ));
            }
            // The slab edge under the foot: a step in brightness across the bottom.
            let yb = b.y + h;
            let step = 0.2 * h;
            f.push(strongest([-0.1 * h, 0.0, 0.1 * h].iter().map(|o| {
                contrast(
                    ci.lum(b.x - span, yb + o - step, b.x + b.w + span, yb + o),
                    ci.lum(b.x - span, yb + o, b.x + b.w + span, yb + o + step),
                )
            })));
            // Does the bar go on above or below the box?
            let (al, ar) = bar(&ci, b.x, b.w, b.y - h / 2.0, b.y);
            let (bl2, br2) = bar(&ci, b.x, b.w, yb, yb + h / 2.0);
            f.push(sign * (al + ar) / 2.0);
            f.push(sign * (bl2 + br2) / 2.0);
            // Row and column context among the candidates.
            let c0 = cx(&b);
            let (lo, hi) = (
                xs.partition_point(|&x| x < c0 - 8.0 * h),
                xs.partition_point(|&x| x <= c0 + 8.0 * h),
            );
            let (mut n_row, mut best_l, mut best_r) = (0f32, -2f32, -2f32);
            let mut ratio_sum = 0f32;
            let (mut n_col, mut best_col) = (0f32, -2f32);
            let cy0 = b.center().y;
            let pairs = order[lo..hi].iter().zip(&xs[lo..hi]).zip(&near[lo..hi]);
            for ((&j, &o_x), &[o_y2, o_cy, o_h, o_score]) in pairs {
                if j == i {
                    continue;
                }
                let dx = o_x - c0;
                let dbottom = (o_y2 - yb).abs();
                // The cheap tests first: most pairs are on other floors, and
                // the logarithm is the costly part.
                if dx.abs() > 0.4 * h && dbottom < 0.25 * h + 0.6 * dx.abs() {
                    let rel = (o_h / h).ln();
                    if rel.abs() < 0.35 {
                        n_row += 1.0;
                        ratio_sum += rel;
                        let rs = o_score - d.score;
                        if dx < 0.0 {
                            best_l = best_l.max(rs);
                        } else {
                            best_r = best_r.max(rs);
                        }
                    }
                }
                if (o_cy - cy0).abs() < 3.0 * h
                    && b.x_overlap_ratio(&dets[j].bbox) > 0.5
                    && !b.intersects(&dets[j].bbox)
                {
                    n_col += 1.0;
                    best_col = best_col.max(o_score - d.score);
                }
            }
            f.push(n_row.ln_1p());
            f.push(best_l);
            f.push(best_r);
            f.push(if n_row > 0.0 { ratio_sum / n_row } else { 0.0 });
            f.push(n_col.ln_1p());
            f.push(best_col);
            f.push(d.score - best);
            let rank = by_score.partition_point(|&s| s > d.score);
            f.push((rank as f32 + 1.0).ln());
            debug_assert_eq!(f.len(), N_FEATURES);
            f
        })
        .collect()
}

/// The [`N_SUPPORT`] support features of each of `dets` (see
/// [`SUPPORT_FEATURE_NAMES`]) from `windows`, the candidates of all pyramid
/// levels before non-maximum suppression (`dets` are their NMS output, or
/// the windows themselves when rescoring before NMS):
/// - how many windows overlap it at IoU 0.5 or more (log);
/// - their log-summed score relative to its own, over windows at IoU 0.3 or more;
/// - on how many distinct pyramid scales those windows were found (log;
///   heights quantised to an eighth of an octave);
/// - the score-weighted spread of their centres across, and of their
///   bottoms, in box heights;
/// - how many windows nearby (centre within a box height) overlap it only a
///   little (IoU below 0.3): competing explanations of the same spot (log).
///
/// With no windows (candidates that were not kept before NMS) every
/// feature is 0.
pub fn support_features(dets: &[Detection], windows: &[Detection]) -> Vec<[f32; N_SUPPORT]> {
    let cx = |b: &BBox| b.x + b.w / 2.0;
    let mut order: Vec<&Detection> = windows.iter().collect();
    order.sort_by(|a, b| cx(&a.bbox).total_cmp(&cx(&b.bbox)));
    let xs: Vec<f32> = order.iter().map(|w| cx(&w.bbox)).collect();
    let q = 8.0 / std::f32::consts::LN_2;
    // Each window's scale bin, once (not once per overlapping pair).
    let bins: Vec<i32> = order
        .iter()
        .map(|w| (w.bbox.h.max(1.0).ln() * q).floor() as i32)
        .collect();
    dets.iter()
        .map(|d| {
            let b = d.bbox;
            let h = b.h.max(1.0);
            let c0 = cx(&b);
            let lo = xs.partition_point(|&x| x < c0 - 2.0 * h);
            let hi = xs.partition_point(|&x| x <= c0 + 2.0 * h);
            let (mut count, mut mass, mut rivals) = (0f32, 0f32, 0f32);
            let (mut sx, mut sxx, mut sb, mut sbb) = (0f32, 0f32, 0f32, 0f32);
            let mut scales: Vec<i32> = Vec::new();
            for (w, &k) in order[lo..hi].iter().zip(&bins[lo..hi]) {
                let o = w.bbox;
                // Boxes apart have IoU 0: no need for its f64 arithmetic.
                let apart = o.x >= b.x2() || o.x2() <= b.x || o.y >= b.y2() || o.y2() <= b.y;
                let iou = if apart { 0.0 } else { b.iou(&o) };
                if iou >= 0.5 {
                    count += 1.0;
                }
                if iou >= 0.3 {
                    let wt = (w.score - d.score).clamp(-20.0, 20.0).exp();
                    mass += wt;
                    let (dx, db) = ((cx(&o) - c0) / h, (o.y2() - b.y2()) / h);
                    sx += wt * dx;
                    sxx += wt * dx * dx;
                    sb += wt * db;
                    sbb += wt * db * db;
                    if !scales.contains(&k) {
                        scales.push(k);
                    }
                } else if (cx(&o) - c0).abs() < h && (o.center().y - b.center().y).abs() < h {
                    rivals += 1.0;
                }
            }
            let spread = |s: f32, ss: f32| {
                if mass > 0.0 {
                    (ss / mass - (s / mass).powi(2)).max(0.0).sqrt()
                } else {
                    0.0
                }
            };
            [
                count.ln_1p(),
                if mass > 0.0 { mass.ln() } else { 0.0 },
                (scales.len() as f32).ln_1p(),
                spread(sx, sxx),
                spread(sb, sbb),
                rivals.ln_1p(),
            ]
        })
        .collect()
}

/// The feature vectors of `set` for `dets`: [`candidate_features`], then
/// with [`FeatureSet::Support`] the [`support_features`] from `windows`.
pub fn features_of(
    set: FeatureSet,
    img: &RgbImage,
    dets: &[Detection],
    windows: &[Detection],
) -> Vec<Vec<f32>> {
    let mut f = candidate_features(img, dets);
    if set == FeatureSet::Support {
        for (row, s) in f.iter_mut().zip(support_features(dets, windows)) {
            row.extend_from_slice(&s);
        }
    }
    f
}

/// The trained second stage: candidates the detector finds at `candidate_threshold`
/// are rescored by `model`; those scoring at least `threshold` are kept.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rescorer {
    /// The first stage's threshold for candidates (below its own operating threshold).
    pub candidate_threshold: f32,
    /// The rescored operating threshold (log-odds).
    pub threshold: f32,
    /// Training settings, kept for the record.
    pub config: GbtConfig,
    /// The features `model` scores (older model files: [`FeatureSet::Base`]).
    #[serde(default)]
    pub features: FeatureSet,
    /// Whether the windows are rescored before non-maximum suppression (see
    /// [`RescoreConfig::before_nms`]; older model files: after).
    #[serde(default)]
    pub before_nms: bool,
    pub model: Gbt,
}

impl Rescorer {
    /// True when the model scores vectors of this module's length.
    pub fn is_valid(&self) -> bool {
        self.model.is_valid_for(self.features.n_features())
            && self.threshold.is_finite()
            && self.candidate_threshold.is_finite()
    }

    /// The detections among `dets` whose rescored log-odds reach the
    /// threshold, with those scores, best first. `windows` are the
    /// candidates before non-maximum suppression that `dets` come from (see
    /// [`support_features`]; unused by [`FeatureSet::Base`]). This applies no
    /// NMS: [`finish`] does, before or after it as the second stage was trained.
    pub fn apply(
        &self,
        img: &RgbImage,
        dets: &[Detection],
        windows: &[Detection],
    ) -> Vec<Detection> {
        let mut out = self.rescore(img, dets, windows);
        out.retain(|d| d.score >= self.threshold);
        out.sort_by(|a, b| b.score.total_cmp(&a.score));
        out
    }

    /// `dets` with their scores replaced by the rescored log-odds, all of them
    /// (the caller applies the threshold); `windows` as for [`Self::apply`].
    pub fn rescore(
        &self,
        img: &RgbImage,
        dets: &[Detection],
        windows: &[Detection],
    ) -> Vec<Detection> {
        let feats = features_of(self.features, img, dets, windows);
        dets.iter()
            .zip(&feats)
            .map(|(d, f)| {
                let mut d = *d;
                d.score = self.model.predict(f);
                d
            })
            .collect()
    }
}

/// Which first-stage detections of the training images the second stage learns from.
///
/// Measured on 30 synthetic 1080p training scenes, held-out strict F1 on 10
/// default-style / 10 hard-style test scenes: in-sample 0.577 / 0.433,
/// held-out 0.545 / 0.406, both sets together 0.559 / 0.433 (the SVM alone:
/// 0.505 / 0.375). The held-out detections are lower-scored than the final
/// model's on new images, and trees fitted to them choose a threshold that
/// is too high on test images.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CandidateSource {
    /// The final model's detections of its own training images.
    InSample,
    /// The cross-validation fold models' detections of the images they did not see.
    HeldOut,
}

/// Settings of [`train_rescorer`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct RescoreConfig {
    /// Train a second stage at all.
    pub enabled: bool,
    /// The training candidates.
    pub source: CandidateSource,
    /// Candidates are the first stage's windows scoring at least its
    /// operating threshold minus this margin.
    pub margin: f32,
    /// Cross-validation folds (by image) that choose the threshold.
    pub folds: usize,
    /// The boosted trees.
    pub gbt: GbtConfig,
    /// The features the trees score.
    pub features: FeatureSet,
    /// Rescore every window before non-maximum suppression, which then
    /// keeps the best-rescored window of each post, instead of rescoring
    /// the survivors of NMS by the first stage's scores.
    pub before_nms: bool,
    /// Other trees for large training sets: from this many training
    /// candidates on, these trees instead of [`Self::gbt`] (`None`: always
    /// `gbt`).
    pub larger: Option<LargerTrees>,
}

/// The trees of [`RescoreConfig::larger`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct LargerTrees {
    /// Training candidates (labelled rows) from which on `gbt` is used.
    pub from_candidates: usize,
    /// The trees.
    pub gbt: GbtConfig,
}

impl RescoreConfig {
    /// The trees fitted on `candidates` training rows.
    pub fn gbt_for(&self, candidates: usize) -> GbtConfig {
        match self.larger {
            Some(l) if candidates >= l.from_candidates => l.gbt,
            _ => self.gbt,
        }
    }
}

impl Default for RescoreConfig {
    fn default() -> Self {
        Self {
            enabled: true,
            source: CandidateSource::InSample,
            // Measured (examples/rescore_eval.rs, SVM trained on 30 synthetic
            // 1080p scenes): margins 0.3 / 0.5 / 0.65 / 0.8 gave held-out F1
            // 0.560 / 0.575 / 0.579 / 0.566; 0.5 has a third of 0.65's
            // candidates (13 386 vs 32 336 on the training images).
            margin: 0.5,
            folds: 3,
            gbt: GbtConfig::default(),
            // Measured (examples/rescore_eval.rs, the same SVM and data as
            // `margin`), strict F1 on 10 default-style / 10 hard-style test
            // scenes at the cross-validated threshold: base features after
            // NMS 0.576 / 0.446; with the support features 0.593 / 0.447;
            // both and before NMS 0.603 / 0.455 (base features alone before
            // NMS: 0.564: the trees need the support to tell a post's
            // duplicates apart).
            features: FeatureSet::Support,
            before_nms: true,
            larger: None,
        }
    }
}

/// What [`train_rescorer`] measured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RescoreReport {
    /// Training candidates (out-of-fold first-stage detections above the candidate threshold).
    pub candidates: usize,
    /// Of them, those matching a post at the strict IoU.
    pub positive_candidates: usize,
    /// Cross-validated strict F1 of the rescored candidates at the chosen threshold.
    pub cv_f1: f64,
    pub cv_precision: f64,
    pub cv_recall: f64,
    /// Strict F1 of the same candidates ranked by the first stage's own
    /// scores at their best threshold, for comparison.
    pub first_stage_f1: f64,
    /// The chosen threshold on the rescored log-odds.
    pub threshold: f32,
    /// Whether the second stage is used: only when it beats the first stage in cross-validation.
    pub used: bool,
    /// Per training image, in order: its candidates after non-maximum
    /// suppression, scored by the trees fitted without the image's fold,
    /// as the second stage would score an image it never saw (the final
    /// trees, fitted on every image, score their own training images too
    /// well to tune later stages on). Empty when the stage is not used;
    /// not written to model files.
    #[serde(skip)]
    pub out_of_fold: Vec<Vec<Detection>>,
}

impl RescoreReport {
    /// One line for the training log; `first` names the first stage ("SVM", "cascade").
    pub fn summary(&self, first: &str) -> String {
        format!(
            "{first} second stage: {} candidates ({} posts), CV F1 {:.3} vs {:.3} for the {first}'s scores: {}",
            self.candidates,
            self.positive_candidates,
            self.cv_f1,
            self.first_stage_f1,
            if self.used { "used" } else { "not used" }
        )
    }
}

/// A detector's detections from the candidates of all its levels (what
/// [`crate::Detector::finish`] does for both detectors): NMS, then the
/// second stage `second` when it has one; or, for a second stage trained
/// [`RescoreConfig::before_nms`], the second stage on every candidate, then
/// NMS by the rescored scores with box voting on them
/// ([`crate::nms::vote_boxes`], when `nms_cfg` asks for it), then its
/// threshold.
pub fn finish(
    second: Option<&Rescorer>,
    img: &RgbImage,
    cands: Vec<Detection>,
    nms_cfg: &NmsConfig,
) -> Vec<Detection> {
    match second {
        Some(r) if r.before_nms => {
            let rescored = r.rescore(img, &cands, &cands);
            let mut kept = nms_voted(rescored, nms_cfg);
            kept.retain(|d| d.score >= r.threshold);
            kept
        }
        Some(r) => r.apply(img, &nms(cands.clone(), nms_cfg), &cands),
        None => nms(cands, nms_cfg),
    }
}

/// Features of one image's candidates and their training labels: whether
/// the candidate overlaps a counted post at IoU >= `iou`, `None` for a
/// candidate on a don't-care box and nowhere near a counted one (left out of
/// training, still scored in cross-validation).
fn labelled(
    li: &LabelledImage,
    cands: &[Detection],
    windows: &[Detection],
    set: FeatureSet,
    iou: f32,
) -> Labelled {
    let feats = features_of(set, &li.image, cands, windows);
    let labels = cands
        .iter()
        .map(|c| {
            let best = li.posts.iter().map(|g| g.iou(&c.bbox)).fold(0.0, f32::max);
            if best < iou && li.ignored.iter().any(|g| g.iou(&c.bbox) >= iou) {
                None
            } else {
                Some(best >= iou)
            }
        })
        .collect();
    (feats, labels)
}

/// One feature vector per candidate and its label (see [`labelled`]).
type Labelled = (Vec<Vec<f32>>, Vec<Option<bool>>);

/// Trains the second stage on first-stage candidates of the training images.
///
/// `windows[i]` are the first-stage windows of `images[i]` before
/// non-maximum suppression (see [`CandidateSource`]; detections after NMS
/// serve too, as NMS of its own output changes nothing, but then the
/// support features see no merged windows). Those scoring at least
/// `candidate_threshold` are kept, and `nms_cfg` makes the candidates of
/// them, as [`finish`] does when detecting. The threshold on the rescored log-odds is
/// chosen by k-fold cross-validation over the images (strict F1 at `iou`);
/// the second stage is returned only when that F1 beats the first stage's
/// own scores on the same candidates (at their best threshold).
/// Deterministic.
pub fn train_rescorer(
    images: &[LabelledImage],
    windows: &[Vec<Detection>],
    nms_cfg: &NmsConfig,
    candidate_threshold: f32,
    cfg: &RescoreConfig,
    iou: f32,
) -> (Option<Rescorer>, RescoreReport) {
    let windows: Vec<Vec<Detection>> = windows
        .iter()
        .map(|c| {
            c.iter()
                .filter(|d| d.score >= candidate_threshold)
                .copied()
                .collect()
        })
        .collect();
    let after_nms: Vec<Vec<Detection>> = windows.iter().map(|w| nms(w.clone(), nms_cfg)).collect();
    // The candidates the trees score: every window, or NMS's survivors.
    let cands = if cfg.before_nms { &windows } else { &after_nms };
    let per_image: Vec<Labelled> = images
        .par_iter()
        .zip(cands)
        .zip(&windows)
        .map(|((li, c), w)| labelled(li, c, w, cfg.features, iou))
        .collect();
    let rows_of = |keep: &dyn Fn(usize) -> bool| {
        let mut rows = Vec::new();
        let mut labels = Vec::new();
        for (i, (r, l)) in per_image.iter().enumerate() {
            if keep(i) {
                for (row, label) in r.iter().zip(l) {
                    if let Some(label) = label {
                        rows.push(row.clone());
                        labels.push(*label);
                    }
                }
            }
        }
        (rows, labels)
    };
    let (rows, labels) = rows_of(&|_| true);
    let mut report = RescoreReport {
        candidates: rows.len(),
        positive_candidates: labels.iter().filter(|&&l| l).count(),
        cv_f1: 0.0,
        cv_precision: 0.0,
        cv_recall: 0.0,
        first_stage_f1: 0.0,
        threshold: f32::MAX,
        used: false,
        out_of_fold: Vec::new(),
    };
    let n = images.len();
    let k = cfg.folds.clamp(2, n.max(2));
    if n < 2 || report.positive_candidates == 0 {
        return (None, report);
    }
    let gbt = cfg.gbt_for(rows.len());
    // Out-of-fold rescored candidates of every image.
    let mut scored: Vec<Vec<f32>> = vec![Vec::new(); n];
    for fold in 0..k {
        let (r, l) = rows_of(&|i| i % k != fold);
        let m = Gbt::fit(&r, &l, &gbt);
        for i in (0..n).filter(|i| i % k == fold) {
            scored[i] = per_image[i].0.iter().map(|f| m.predict(f)).collect();
        }
    }
    let out_of_fold: Vec<Vec<Detection>> = cands
        .iter()
        .zip(&scored)
        .map(|(c, s)| {
            let rescored = c.iter().zip(s).map(|(d, &s)| Detection { score: s, ..*d });
            if cfg.before_nms {
                nms_voted(rescored.collect(), nms_cfg)
            } else {
                rescored.collect()
            }
        })
        .collect();
    let evals: Vec<ImageEval> = images
        .iter()
        .zip(&out_of_fold)
        .map(|(li, kept)| ImageEval {
            gt: li.posts.clone(),
            ignored: li.ignored.clone(),
            dets: kept.iter().map(|d| (d.bbox, d.score)).collect(),
        })
        .collect();
    let (threshold, m) = best_threshold(&evals, iou);
    let first: Vec<ImageEval> = evals
        .iter()
        .zip(&after_nms)
        .map(|(e, c)| ImageEval {
            dets: c.iter().map(|d| (d.bbox, d.score)).collect(),
            ..e.clone()
        })
        .collect();
    report.first_stage_f1 = best_threshold(&first, iou).1.strict.f1;
    report.cv_f1 = m.strict.f1;
    report.cv_precision = m.strict.precision;
    report.cv_recall = m.strict.recall;
    report.threshold = threshold;
    report.used = m.strict.tp > 0 && m.strict.f1 > report.first_stage_f1;
    if !report.used {
        return (None, report);
    }
    report.out_of_fold = out_of_fold;
    let model = Gbt::fit(&rows, &labels, &gbt);
    (
        Some(Rescorer {
            candidate_threshold,
            threshold,
            config: gbt,
            features: cfg.features,
            before_nms: cfg.before_nms,
            model,
        }),
        report,
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use image::Rgb;
    use railwatch_core::DetectorKind;

    /// A light facade with dark vertical bars (posts) every 40 px standing on a
    /// dark slab, 30 px tall.
    fn posts_image() -> (RgbImage, Vec<BBox>) {
        let mut img = RgbImage::from_pixel(400, 200, Rgb([200, 200, 190]));
        let mut posts = Vec::new();
        for k in 0..8u32 {
            let x0 = 20 + 40 * k;
            for y in 60..90 {
                for x in x0..x0 + 4 {
                    img.put_pixel(x, y, Rgb([60, 60, 50]));
                }
            }
            posts.push(BBox::new(x0 as f32, 60.0, 4.0, 30.0));
        }
        for y in 90..100 {
            for x in 0..400 {
                img.put_pixel(x, y, Rgb([90, 90, 90]));
            }
        }
        (img, posts)
    }

    #[test]
    fn box_means_match_a_direct_sum() {
        let img = RgbImage::from_fn(37, 23, |x, y| Rgb([(x * 7) as u8, (y * 11) as u8, 3]));
        let ci = ColourIntegral::new(&img);
        for &(x0, y0, x1, y1) in &[(0u32, 0u32, 37u32, 23u32), (3, 4, 10, 9), (36, 22, 37, 23)] {
            let m = ci.mean(x0 as f32, y0 as f32, x1 as f32, y1 as f32).unwrap();
            let n = ((x1 - x0) * (y1 - y0)) as f32;
            for (c, mean) in m.iter().enumerate() {
                let s: u32 = (y0..y1)
                    .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                    .map(|(x, y)| img.get_pixel(x, y)[c] as u32)
                    .sum();
                assert!((mean - s as f32 / n).abs() < 1e-3);
            }
        }
        assert!(ci.mean(40.0, 0.0, 50.0, 5.0).is_none());
        // Clipped to the image, at least one pixel.
        assert!(ci.mean(-5.0, -5.0, 0.2, 0.2).is_some());
    }

    #[test]
    fn tables_in_reused_memory_and_fractional_boxes_read_whole_pixels() {
        let direct = |img: &RgbImage, x0: u32, y0: u32, x1: u32, y1: u32| -> [f32; 3] {
            let n = ((x1 - x0) * (y1 - y0)) as f32;
            std::array::from_fn(|c| {
                let s: u32 = (y0..y1)
                    .flat_map(|y| (x0..x1).map(move |x| (x, y)))
                    .map(|(x, y)| img.get_pixel(x, y)[c] as u32)
                    .sum();
                s as f32 / n
            })
        };
        // A larger frame's tables first, left behind for the next ones.
        let big = RgbImage::from_fn(90, 61, |x, y| Rgb([200, (x + y) as u8, 255]));
        let first = ColourIntegral::new(&big);
        assert_eq!(
            first.mean(0.0, 0.0, 90.0, 61.0),
            Some(direct(&big, 0, 0, 90, 61))
        );
        drop(first);
        let img = RgbImage::from_fn(37, 23, |x, y| Rgb([(x * 7) as u8, (y * 11) as u8, 3]));
        let ci = ColourIntegral::new(&img);
        for (x0, y0, x1, y1) in [
            (0, 0, 37, 23),
            (0, 0, 1, 1),
            (5, 2, 6, 20),
            (36, 22, 37, 23),
        ] {
            let want = direct(&img, x0, y0, x1, y1);
            let m = ci.mean(x0 as f32, y0 as f32, x1 as f32, y1 as f32);
            assert_eq!(m, Some(want), "({x0}, {y0}, {x1}, {y1})");
        }
        // Fractional bounds round outwards: [2.5, 7.01) x [3.99, 4.0) reads
        // columns 2-7 of row 3.
        assert_eq!(
            ci.mean(2.5, 3.99, 7.01, 4.0),
            Some(direct(&img, 2, 3, 8, 4))
        );
        // Clipped to the image, at least one pixel, also for bounds past it.
        assert_eq!(
            ci.mean(-3.5, 21.2, 0.4, f32::INFINITY),
            Some(direct(&img, 0, 21, 1, 23))
        );
        assert_eq!(
            ci.mean(30.0, 5.0, 30.0, 5.0),
            Some(direct(&img, 30, 5, 31, 6))
        );
    }

    #[test]
    fn a_post_reads_as_a_bar_in_a_row_and_blank_wall_does_not() {
        let (img, posts) = posts_image();
        let mut dets: Vec<Detection> = posts
            .iter()
            .map(|&b| Detection::new(b, 1.0, DetectorKind::Svm))
            .collect();
        dets.push(Detection::new(
            BBox::new(350.0, 120.0, 4.0, 30.0),
            1.0,
            DetectorKind::Svm,
        ));
        let f = candidate_features(&img, &dets);
        assert!(f.iter().all(|v| v.len() == N_FEATURES));
        let idx = |name: &str| FEATURE_NAMES.iter().position(|&n| n == name).unwrap();
        let post = &f[3];
        let blank = &f[8];
        assert!(post[idx("bar_min")] > 0.3, "{}", post[idx("bar_min")]);
        assert!(blank[idx("bar_min")].abs() < 0.01);
        assert!(post[idx("row_count")] > blank[idx("row_count")]);
        // The slab under the post's foot is darker: a step across the bottom.
        assert!(post[idx("slab_edge")] > 0.1);
        // Nothing goes on above the post.
        assert!(post[idx("bar_above")].abs() < 0.05);
    }

    /// Images with posts; candidates on every post and as many on blank wall,
    /// all with the same first-stage score, so only the image tells them apart.
    fn scenes(n: usize) -> (Vec<LabelledImage>, Vec<Vec<Detection>>) {
        let (img, posts) = posts_image();
        let mut images = Vec::new();
        let mut cands = Vec::new();
        for i in 0..n {
            let mut c: Vec<Detection> = posts
                .iter()
                .map(|&b| Detection::new(b, 0.5, DetectorKind::Svm))
                .collect();
            for k in 0..8 {
                let b = BBox::new(30.0 + 45.0 * k as f32 + i as f32, 130.0, 4.0, 30.0);
                c.push(Detection::new(b, 0.5, DetectorKind::Svm));
            }
            images.push(LabelledImage {
                image_id: i as u64,
                image: img.clone(),
                posts: posts.clone(),
                ignored: Vec::new(),
            });
            cands.push(c);
        }
        (images, cands)
    }

    /// Settings with trees small enough for the test scenes.
    fn small_trees() -> RescoreConfig {
        RescoreConfig {
            gbt: GbtConfig {
                trees: 20,
                min_child_hessian: 0.5,
                ..GbtConfig::default()
            },
            ..RescoreConfig::default()
        }
    }

    #[test]
    fn the_second_stage_learns_what_the_score_cannot_tell() {
        let (images, cands) = scenes(6);
        let cfg = small_trees();
        // The first stage alone: every candidate kept, precision 0.5.
        let (r, rep) = train_rescorer(&images, &cands, &NmsConfig::default(), 0.0, &cfg, 0.5);
        assert!((rep.first_stage_f1 - 2.0 / 3.0).abs() < 1e-9);
        assert_eq!(rep.candidates, 96);
        assert_eq!(rep.positive_candidates, 48);
        assert!(rep.used && rep.cv_f1 > 0.95, "{rep:?}");
        let r = r.unwrap();
        assert!(r.is_valid());
        let out = r.rescore(&images[0].image, &cands[0], &cands[0]);
        let kept: Vec<_> = out.iter().filter(|d| d.score >= r.threshold).collect();
        assert_eq!(kept.len(), 8);
        assert!(kept.iter().all(|d| d.bbox.y == 60.0));
    }

    #[test]
    fn out_of_fold_candidates_are_scored_by_trees_that_never_saw_their_image() {
        let (images, cands) = scenes(6);
        let cfg = RescoreConfig {
            folds: 3,
            ..small_trees()
        };
        let scores = |images: &[LabelledImage]| {
            let (r, rep) = train_rescorer(images, &cands, &NmsConfig::default(), 0.0, &cfg, 0.5);
            assert!(r.is_some() && rep.used, "{rep:?}");
            assert_eq!(rep.out_of_fold.len(), images.len());
            rep.out_of_fold
                .iter()
                .map(|d| d.iter().map(|d| d.score.to_bits()).collect::<Vec<_>>())
                .collect::<Vec<_>>()
        };
        let clean = scores(&images);
        // Image 0 labelled wrongly: its posts are said to be the slab's
        // candidates. Only the trees that learn from image 0 change: those
        // of the other folds, not those that score image 0 (fold 0: images
        // 0 and 3).
        let mut poisoned = images.clone();
        poisoned[0].posts = cands[0]
            .iter()
            .filter(|d| d.bbox.y != 60.0)
            .map(|d| d.bbox)
            .collect();
        let dirty = scores(&poisoned);
        assert_eq!(dirty[0], clean[0]);
        assert_eq!(dirty[3], clean[3]);
        assert_ne!(dirty[1], clean[1]);
        // Without a second stage there is nothing out of fold.
        let (r, rep) = train_rescorer(&images, &cands, &NmsConfig::default(), 0.95, &cfg, 0.5);
        assert!(r.is_none() && rep.out_of_fold.is_empty());
    }

    #[test]
    fn larger_trees_are_fitted_only_from_their_candidate_count() {
        let (images, cands) = scenes(6);
        let small = GbtConfig {
            depth: 3,
            ..small_trees().gbt
        };
        let large = GbtConfig { depth: 4, ..small };
        let cfg = |from_candidates| RescoreConfig {
            gbt: small,
            larger: Some(LargerTrees {
                from_candidates,
                gbt: large,
            }),
            ..RescoreConfig::default()
        };
        // 96 candidates.
        for (from, want) in [(96, large), (97, small)] {
            let (r, _) =
                train_rescorer(&images, &cands, &NmsConfig::default(), 0.0, &cfg(from), 0.5);
            assert_eq!(r.unwrap().config, want, "from {from}");
        }
        assert_eq!(
            RescoreConfig::default().gbt_for(usize::MAX),
            GbtConfig::default()
        );
    }

    #[test]
    fn a_second_stage_that_does_not_beat_the_first_is_not_used() {
        // The first-stage scores already rank posts first: nothing to gain.
        let (images, mut cands) = scenes(4);
        for c in &mut cands {
            for d in c.iter_mut() {
                d.score = if d.bbox.y == 60.0 { 0.9 } else { 0.1 };
            }
        }
        let (r, rep) = train_rescorer(
            &images,
            &cands,
            &NmsConfig::default(),
            0.0,
            &RescoreConfig::default(),
            0.5,
        );
        assert_eq!(rep.first_stage_f1, 1.0);
        assert!(r.is_none() && !rep.used, "{rep:?}");
        // Candidates below the candidate threshold are not used at all.
        let (r, rep) = train_rescorer(
            &images,
            &cands,
            &NmsConfig::default(),
            0.95,
            &RescoreConfig::default(),
            0.5,
        );
        assert!(r.is_none() && rep.candidates == 0);
    }

    #[test]
    fn windows_merged_into_a_detection_are_its_support() {
        let b = BBox::new(100.0, 50.0, 5.0, 40.0);
        let lone = BBox::new(300.0, 50.0, 5.0, 40.0);
        let det = |b: BBox, s: f32| Detection::new(b, s, DetectorKind::Svm);
        let mut windows = vec![det(b, 1.0), det(lone, 1.0)];
        for k in 1..=4 {
            let d = k as f32 * 0.3;
            windows.push(det(
                BBox::new(100.0 + d, 50.0 - d, 5.0, 40.0 + 2.0 * d),
                0.5,
            ));
        }
        let f = support_features(&[det(b, 1.0), det(lone, 1.0)], &windows);
        let idx = |name: &str| {
            SUPPORT_FEATURE_NAMES
                .iter()
                .position(|&n| n == name)
                .unwrap()
        };
        let (post, chance) = (&f[0], &f[1]);
        assert!((post[idx("support_count")] - 5f32.ln_1p()).abs() < 1e-5);
        assert!((chance[idx("support_count")] - 2f32.ln()).abs() < 1e-5);
        assert!(post[idx("support_mass")] > chance[idx("support_mass")]);
        assert!(post[idx("support_dbottom")] > 0.0);
        assert_eq!(chance[idx("support_dx")], 0.0);
        // No windows: every support feature is 0.
        let none = support_features(&[det(b, 1.0)], &[]);
        assert!(none[0].iter().all(|&v| v == 0.0));
        assert_eq!(
            features_of(
                FeatureSet::Support,
                &posts_image().0,
                &[det(b, 1.0)],
                &windows
            )[0]
            .len(),
            FeatureSet::Support.n_features()
        );
    }

    /// Every post found twice: by an aligned window and, scoring higher, by
    /// one 1.5 px off its axis (IoU 0.45, too little to count, enough for
    /// NMS to merge them), plus windows on blank wall.
    fn offset_scenes(n: usize) -> (Vec<LabelledImage>, Vec<Vec<Detection>>) {
        let (images, cands) = scenes(n);
        let windows = cands
            .into_iter()
            .map(|c| {
                c.into_iter()
                    .flat_map(|d| {
                        let off = BBox {
                            x: d.bbox.x + 1.5,
                            ..d.bbox
                        };
                        [
                            Detection { score: 0.4, ..d },
                            Detection {
                                bbox: off,
                                score: 0.6,
                                ..d
                            },
                        ]
                    })
                    .collect()
            })
            .collect();
        (images, windows)
    }

    #[test]
    fn rescoring_before_nms_keeps_the_aligned_window_of_each_post() {
        let (images, windows) = offset_scenes(6);
        let nms_cfg = NmsConfig::default();
        let cfg = |before_nms: bool| RescoreConfig {
            gbt: GbtConfig {
                trees: 30,
                min_child_hessian: 0.5,
                ..GbtConfig::default()
            },
            before_nms,
            ..RescoreConfig::default()
        };
        // After NMS only the offset windows are left: nothing to rescore into a match.
        let (_, after) = train_rescorer(&images, &windows, &nms_cfg, 0.0, &cfg(false), 0.5);
        assert!(after.cv_f1 < 0.1, "{after:?}");
        let (r, before) = train_rescorer(&images, &windows, &nms_cfg, 0.0, &cfg(true), 0.5);
        assert!(before.used && before.cv_f1 > 0.9, "{before:?}");
        let r = r.unwrap();
        assert!(r.before_nms && r.is_valid());
        let kept = finish(Some(&r), &images[0].image, windows[0].clone(), &nms_cfg);
        let posts = &images[0].posts;
        assert_eq!(kept.len(), posts.len());
        assert!(kept.iter().all(|d| posts.contains(&d.bbox)), "{kept:?}");
    }

    #[test]
    fn model_files_without_the_new_fields_load_as_base_after_nms() {
        let r = Rescorer {
            candidate_threshold: 0.0,
            threshold: 0.0,
            config: GbtConfig::default(),
            features: FeatureSet::Support,
            before_nms: true,
            model: Gbt {
                n_features: N_FEATURES,
                base: 0.0,
                trees: Vec::new(),
            },
        };
        let mut v = serde_json::to_value(&r).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("features");
        o.remove("before_nms");
        let old: Rescorer = serde_json::from_value(v).unwrap();
        assert_eq!((old.features, old.before_nms), (FeatureSet::Base, false));
        assert!(old.is_valid());
    }

    #[test]
    fn a_rescorer_for_another_feature_set_is_invalid() {
        let r = Rescorer {
            candidate_threshold: 0.0,
            threshold: 0.0,
            config: GbtConfig::default(),
            features: FeatureSet::Base,
            before_nms: false,
            model: Gbt {
                n_features: N_FEATURES + 1,
                base: 0.0,
                trees: Vec::new(),
            },
        };
        assert!(!r.is_valid());
    }
}
