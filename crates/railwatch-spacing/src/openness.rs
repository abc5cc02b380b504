//! Is the floor behind a slab edge open (a fall hazard without guardrail) or
//! enclosed by a facade? Decided from the image band above the edge.
//!
//! # How we tell
//! We look at the band from `band_lo` to `band_hi` post heights above the floor
//! line (by default 1.15–2.6: above the guardrail itself, which is about one
//! post height tall, and below the next slab, which is about 3.3 post heights
//! up for a 3.5 m storey). The band is resampled along the line into a grid of
//! luma values (columns follow the line, so a tilted edge gives an upright
//! grid) and described by four numbers ([`EdgeFeatures`]):
//!
//! * `brightness`: mean luma. An open floor shows the unlit interior: dark.
//!   Curtain wall reflects the sky, masonry and cladding are lit.
//! * `contrast`: standard deviation of luma. Clutter (formwork, props,
//!   materials) against a dark interior is high-contrast.
//! * `periodicity`: the peak of the normalised autocorrelation of the column
//!   profile of horizontal-gradient energy, over lags of 3 px to a third of the
//!   band. Mullions and window jambs are regular vertical edges: high; clutter
//!   and shoring are irregular: low.
//! * `grid`: the share of the band's luma variance explained by row means plus
//!   column means (a two-way additive model). Facades are grid-like (floor
//!   bands, window columns): high; an interior scene is not.
//! * `saturation`: mean colour saturation. Tinted glass and painted or brick
//!   masonry are coloured; bare concrete and shadowed interiors are grey.
//! * `dark`: share of samples with luma below 0.25: the unlit depth of an open floor.
//! * `vertical_edges`: horizontal-gradient energy over the sum of horizontal and
//!   vertical gradient energy. Mullions and jambs make it high; slab undersides,
//!   rails and stacked material make an open floor's band more horizontal.
//! * `relative_brightness`: band brightness minus that of the slab's front face
//!   (`face_lo..face_hi` post heights below the line). A facade is flush with
//!   the slab edge and lit like it; an open storey is recessed in the shadow of
//!   the slab above, darker than the face below it.
//!
//! A logistic model on the standardised features gives `P(open)`
//! ([`OpennessModel`]), or, when the model holds them, shallow
//! gradient-boosted trees on the same features ([`fit_openness_trees`]): the
//! logistic model is fitted from labelled floors with
//! [`fit_openness`] (floors of state guarded/partial/unprotected are open
//! behind the edge, `enclosed` is not) and the default is such a fit on
//! synthetic views. On 351 synthetic test floors it reaches a balanced
//! accuracy of about 0.76 (enclosed called open 2/42, open called enclosed
//! 134/309 at threshold 0.5; at 0.4: 24 % / 29 %, at 0.3: 41 % / 18 %): the
//! features separate lit, flush facades from dark recessed interiors, but
//! see-through or sunlit open storeys still pass for facades. The post height
//! for floors without posts comes from [`storey_post_height`].
//! When too little of the band is inside the image the answer is "open"
//! (flag rather than miss a hazard) with `reliable = false`.
//!
//! `railwatch train` refits the model on the open spans the spacing stage
//! considers on its training images (most lie on lines that are no slab edge
//! at all), weighted by length ([`fit_openness_weighted`]), and fits the trees
//! on the same spans: a threshold on a weighted sum cannot say "dark, unless
//! also grey and flat", and on the unseen synthetic test scenes the trees
//! found more of the open length at a higher precision (see
//! [`OpennessModel::trees`]).
//!
//! This module does not look at posts; [`crate::hazards`] combines the two.

use image::RgbImage;
use railwatch_core::FloorLine;
use railwatch_detect::gbt::{Gbt, GbtConfig};
use serde::{Deserialize, Serialize};

/// Number of features in [`EdgeFeatures::to_array`].
pub const N_FEATURES: usize = 8;

/// Descriptors of the band above a slab edge (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EdgeFeatures {
    pub brightness: f32,
    pub contrast: f32,
    pub periodicity: f32,
    pub grid: f32,
    pub saturation: f32,
    pub dark: f32,
    pub vertical_edges: f32,
    /// Band brightness minus the brightness of the slab's front face just below the line.
    pub relative_brightness: f32,
}

impl EdgeFeatures {
    /// The features in a fixed order: brightness, contrast, periodicity, grid,
    /// saturation, dark, vertical_edges.
    pub fn to_array(&self) -> [f32; N_FEATURES] {
        [
            self.brightness,
            self.contrast,
            self.periodicity,
            self.grid,
            self.saturation,
            self.dark,
            self.vertical_edges,
            self.relative_brightness,
        ]
    }
}

/// The answer of [`edge_openness`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Openness {
    /// Probability that the floor behind the edge is open.
    pub p_open: f32,
    /// `p_open >= threshold` (or an unreliable band).
    pub open: bool,
    /// False when too little of the band lies in the image to decide.
    pub reliable: bool,
    pub features: EdgeFeatures,
}

/// The band geometry and the classifier: the logistic model, and the boosted
/// trees that decide instead when present. Stored in the model file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OpennessModel {
    /// Band above the line, in post heights.
    pub band_lo: f32,
    pub band_hi: f32,
    /// Strip below the line holding the slab's front face, in post heights.
    pub face_lo: f32,
    pub face_hi: f32,
    /// Largest resampled grid (columns x rows).
    pub max_cols: usize,
    pub rows: usize,
    /// Smallest share of band samples inside the image for a reliable answer.
    pub min_inside: f32,
    /// Standardisation: `(x - mean) / scale` before the linear model.
    pub mean: [f32; N_FEATURES],
    pub scale: [f32; N_FEATURES],
    pub weights: [f32; N_FEATURES],
    pub bias: f32,
    /// `P(open)` at or above this is open.
    pub threshold: f32,
    /// Gradient-boosted trees on the unstandardised features
    /// ([`EdgeFeatures::to_array`]); when present `P(open)` is the logistic of
    /// their log-odds and the linear model above is kept for the record. On
    /// the d50m training scenes (`railwatch train` with its defaults) and the
    /// unseen d1080t / d1080ht scenes, unprotected-edge F1 of the cascade
    /// pipeline went 0.558 → 0.588 / 0.265 → 0.352 with 50 trees of depth 2
    /// against the linear model `railwatch train` had fitted on the same spans
    /// (seed 17: 0.532 → 0.548 / 0.316 → 0.427;
    /// the SVM pipeline 0.623 → 0.617 / 0.349 → 0.367; `cargo run --release -p
    /// railwatch --example edge_clf_eval -- MODEL TRAIN.json TEST.json`).
    /// Deeper trees or more of them, and features of the line around the
    /// span, fitted the training spans better and did worse on new scenes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub trees: Option<Gbt>,
}

impl Default for OpennessModel {
    /// Parameters fitted by [`fit_openness`] (L2 = 1, class-balanced) on the
    /// 706 labelled floors of 80 synthetic training views (`railwatch-synth`,
    /// seed 1, 960x540), with the post height from [`storey_post_height`];
    /// reproduce with `cargo run --release -p railwatch-spacing --example
    /// spacing_eval -- 80 40`. Refit on your own labelled floors when you have them.
    fn default() -> Self {
        Self {
            band_lo: 1.15,
            band_hi: 2.6,
            face_lo: 0.05,
            face_hi: 0.25,
            max_cols: 256,
            rows: 24,
            min_inside: 0.5,
            mean: [
                0.3578, 0.1054, 0.3458, 0.6428, 0.1519, 0.2837, 0.5430, -0.0942,
            ],
            scale: [
                0.1995, 0.0747, 0.1922, 0.2164, 0.1730, 0.3724, 0.1280, 0.2118,
            ],
            weights: [
                0.8477, 0.2701, 0.2097, 0.4523, -1.1248, 2.0987, -1.2620, -0.6232,
            ],
            bias: 0.8640,
            threshold: 0.5,
            trees: None,
        }
    }
}

/// Storey heights per post height: a 3.6–4.3 m floor-to-floor height over a 1.07 m post.
pub const STOREY_POST_HEIGHTS: f32 = 3.7;

/// A post-height scale for floor line `index` from the image storey height:
/// the vertical distance at its midpoint to the nearest other line of
/// `lines` (more than 4 px away), over [`STOREY_POST_HEIGHTS`]. Use it for
/// floors without detections (enclosed floors have none); `None` when there
/// is no other line.
pub fn storey_post_height(lines: &[FloorLine], index: usize) -> Option<f32> {
    let mid = lines.get(index)?.point_at(0.5);
    lines
        .iter()
        .enumerate()
        .filter(|(j, _)| *j != index)
        .filter_map(|(_, o)| o.y_at(mid.x).map(|y| (y - mid.y).abs()))
        .filter(|d| *d > 4.0)
        .min_by(f32::total_cmp)
        .map(|d| d / STOREY_POST_HEIGHTS)
}

fn luma(p: &image::Rgb<u8>) -> f32 {
    (0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2])) / 255.0
}

fn saturation(p: &image::Rgb<u8>) -> f32 {
    let mx = p.0.iter().copied().max().unwrap_or(0);
    let mn = p.0.iter().copied().min().unwrap_or(0);
    if mx == 0 {
        0.0
    } else {
        f32::from(mx - mn) / f32::from(mx)
    }
}

/// The band above a line resampled into a `rows x cols` grid (`NaN` outside the image).
struct Band {
    luma: Vec<f32>,
    sat: Vec<f32>,
    rows: usize,
    cols: usize,
}

/// Resamples the band above `line` (row 0 at the top of the band).
/// `lo..hi` are post heights above the line (negative: below).
fn sample_band(
    img: &RgbImage,
    line: &FloorLine,
    post_h: f32,
    m: &OpennessModel,
    lo: f32,
    hi: f32,
) -> Band {
    let len = line.length();
    let cols = (len.round() as usize).clamp(2, m.max_cols.max(2));
    let rows = m.rows.max(2);
    let (w, h) = (img.width() as f32, img.height() as f32);
    let lo = lo * post_h;
    let hi = hi * post_h;
    let mut luma_g = vec![f32::NAN; rows * cols];
    let mut sat_g = vec![f32::NAN; rows * cols];
    for c in 0..cols {
        let t = (c as f32 + 0.5) / cols as f32;
        let base = line.point_at(t);
        for r in 0..rows {
            let up = hi - (hi - lo) * (r as f32 + 0.5) / rows as f32;
            let (x, y) = (base.x, base.y - up);
            if x >= 0.0 && y >= 0.0 && x < w && y < h {
                let p = img.get_pixel(x as u32, y as u32);
                luma_g[r * cols + c] = luma(p);
                sat_g[r * cols + c] = saturation(p);
            }
        }
    }
    Band {
        luma: luma_g,
        sat: sat_g,
        rows,
        cols,
    }
}

/// Luma below which a sample counts as dark.
const DARK_LUMA: f32 = 0.25;

/// Features of a band; also the share of its samples inside the image.
fn features(b: &Band) -> (EdgeFeatures, f32) {
    let (g, rows, cols) = (&b.luma, b.rows, b.cols);
    let valid: Vec<f32> = g.iter().copied().filter(|v| v.is_finite()).collect();
    let inside = valid.len() as f32 / g.len().max(1) as f32;
    if valid.len() < 4 {
        let f = EdgeFeatures {
            brightness: 0.0,
            contrast: 0.0,
            periodicity: 0.0,
            grid: 0.0,
            saturation: 0.0,
            dark: 0.0,
            vertical_edges: 0.0,
            relative_brightness: 0.0,
        };
        return (f, inside);
    }
    let n = valid.len() as f32;
    let mean = valid.iter().sum::<f32>() / n;
    let var = valid.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / n;
    let dark = valid.iter().filter(|&&v| v < DARK_LUMA).count() as f32 / n;
    let sats: Vec<f32> = b.sat.iter().copied().filter(|v| v.is_finite()).collect();
    let saturation = sats.iter().sum::<f32>() / sats.len().max(1) as f32;
    // Column profile of horizontal-gradient energy, and the two gradient energies.
    let mut prof = vec![0.0f32; cols.saturating_sub(1)];
    let (mut ex, mut nx, mut ey, mut ny) = (0.0f32, 0usize, 0.0f32, 0usize);
    for (c, p) in prof.iter_mut().enumerate() {
        let (mut s, mut k) = (0.0, 0);
        for r in 0..rows {
            let (a, bb) = (g[r * cols + c], g[r * cols + c + 1]);
            if a.is_finite() && bb.is_finite() {
                s += (bb - a).abs();
                k += 1;
            }
        }
        ex += s;
        nx += k;
        *p = if k > 0 { s / k as f32 } else { 0.0 };
    }
    for r in 0..rows.saturating_sub(1) {
        for c in 0..cols {
            let (a, bb) = (g[r * cols + c], g[(r + 1) * cols + c]);
            if a.is_finite() && bb.is_finite() {
                ey += (bb - a).abs();
                ny += 1;
            }
        }
    }
    let (mx, my) = (ex / nx.max(1) as f32, ey / ny.max(1) as f32);
    let vertical_edges = if mx + my > 1e-9 { mx / (mx + my) } else { 0.5 };
    let periodicity = autocorr_peak(&prof, 3, prof.len() / 3);
    // Two-way additive fit: value ~ row mean + column mean - grand mean.
    let mut rs = vec![(0.0f32, 0usize); rows];
    let mut cs = vec![(0.0f32, 0usize); cols];
    for r in 0..rows {
        for c in 0..cols {
            let v = g[r * cols + c];
            if v.is_finite() {
                rs[r].0 += v;
                rs[r].1 += 1;
                cs[c].0 += v;
                cs[c].1 += 1;
            }
        }
    }
    let avg = |p: (f32, usize)| if p.1 > 0 { p.0 / p.1 as f32 } else { mean };
    let mut resid = 0.0;
    for r in 0..rows {
        for c in 0..cols {
            let v = g[r * cols + c];
            if v.is_finite() {
                resid += (v - (avg(rs[r]) + avg(cs[c]) - mean)).powi(2);
            }
        }
    }
    let grid = if var > 1e-8 {
        (1.0 - resid / n / var).clamp(0.0, 1.0)
    } else {
        1.0
    };
    let f = EdgeFeatures {
        brightness: mean,
        contrast: var.sqrt(),
        periodicity,
        grid,
        saturation,
        dark,
        vertical_edges,
        relative_brightness: 0.0,
    };
    (f, inside)
}

/// Largest normalised autocorrelation of `p` over lags `lo..=hi` (0 when undefined).
fn autocorr_peak(p: &[f32], lo: usize, hi: usize) -> f32 {
    let n = p.len();
    if n < 2 * lo.max(1) || hi < lo {
        return 0.0;
    }
    let m = p.iter().sum::<f32>() / n as f32;
    let d: Vec<f32> = p.iter().map(|v| v - m).collect();
    let e: f32 = d.iter().map(|v| v * v).sum();
    if e <= 1e-12 {
        return 0.0;
    }
    let mut best = 0.0f32;
    for lag in lo..=hi.min(n - 1) {
        let s: f32 = (0..n - lag).map(|i| d[i] * d[i + lag]).sum();
        // Unbiased for the overlap length so long lags are not penalised.
        best = best.max(s / e * n as f32 / (n - lag) as f32);
    }
    best.clamp(-1.0, 1.0)
}

impl OpennessModel {
    /// Why the model cannot score [`EdgeFeatures`], if it cannot: trees for
    /// vectors of another length or reading a feature past them (a file
    /// written by another version, or edited).
    pub fn problem(&self) -> Option<String> {
        let t = self.trees.as_ref()?;
        (!t.is_valid_for(N_FEATURES)).then(|| {
            format!(
                "its trees are for {} features or read one past them; this version describes an edge by {N_FEATURES}",
                t.n_features
            )
        })
    }
    /// `P(open)` for the features.
    #[allow(clippy::needless_range_loop)] // parallel arrays indexed by feature
    pub fn p_open(&self, f: &EdgeFeatures) -> f32 {
        let x = f.to_array();
        if let Some(t) = &self.trees {
            return 1.0 / (1.0 + (-t.predict(&x)).exp());
        }
        let mut z = self.bias;
        for i in 0..N_FEATURES {
            let s = if self.scale[i].abs() > 1e-9 {
                self.scale[i]
            } else {
                1.0
            };
            z += self.weights[i] * (x[i] - self.mean[i]) / s;
        }
        1.0 / (1.0 + (-z).exp())
    }

    /// The features of the band above `line` (and the share of it inside the image).
    pub fn features(
        &self,
        img: &RgbImage,
        line: &FloorLine,
        post_h_px: f32,
    ) -> (EdgeFeatures, f32) {
        let ph = post_h_px.max(1.0);
        let (mut f, inside) = features(&sample_band(
            img,
            line,
            ph,
            self,
            self.band_lo,
            self.band_hi,
        ));
        let face = sample_band(img, line, ph, self, -self.face_hi, -self.face_lo);
        let v: Vec<f32> = face
            .luma
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .collect();
        if !v.is_empty() {
            f.relative_brightness = f.brightness - v.iter().sum::<f32>() / v.len() as f32;
        }
        (f, inside)
    }
}

/// Decides whether the floor behind the slab edge `line` is open, from the
/// band above it (see the module docs); `post_h_px` is the post height in
/// pixels near the line (the median height of the floor's detections).
pub fn edge_openness(
    model: &OpennessModel,
    img: &RgbImage,
    line: &FloorLine,
    post_h_px: f32,
) -> Openness {
    let (features, inside) = model.features(img, line, post_h_px);
    let reliable = inside >= model.min_inside;
    let p_open = if reliable {
        model.p_open(&features)
    } else {
        1.0
    };
    Openness {
        p_open,
        open: !reliable || p_open >= model.threshold,
        reliable,
        features,
    }
}

/// Fits the logistic classifier to labelled samples `(features, open)`.
///
/// Features are standardised by their sample mean and deviation, then the
/// weights are found by Newton's method (IRLS) with an L2 penalty `l2` on the
/// weights (not the bias). The classes are weighted to equal total weight, so
/// a rare class (enclosed floors are few on a construction site) is not
/// simply voted down. Band geometry is copied from `base`. With fewer
/// than one sample of each class `base` is returned unchanged.
pub fn fit_openness(
    base: &OpennessModel,
    samples: &[(EdgeFeatures, bool)],
    l2: f32,
) -> OpennessModel {
    let weighted: Vec<(EdgeFeatures, bool, f32)> =
        samples.iter().map(|&(f, open)| (f, open, 1.0)).collect();
    fit_openness_weighted(base, &weighted, l2)
}

/// [`fit_openness`] with a weight per sample `(features, open, weight)` (for
/// example an edge's length, so that long edges count more). The classes are
/// balanced by their total weight, the standardisation uses the weighted
/// moments. Samples of weight zero or less are left out.
#[allow(clippy::needless_range_loop)] // small dense matrix arithmetic
pub fn fit_openness_weighted(
    base: &OpennessModel,
    samples: &[(EdgeFeatures, bool, f32)],
    l2: f32,
) -> OpennessModel {
    let samples: Vec<(EdgeFeatures, bool, f64)> = samples
        .iter()
        .filter(|s| s.2 > 0.0 && s.2.is_finite())
        .map(|&(f, open, w)| (f, open, f64::from(w)))
        .collect();
    let w_open_total: f64 = samples.iter().filter(|s| s.1).map(|s| s.2).sum();
    let w_closed_total: f64 = samples.iter().filter(|s| !s.1).map(|s| s.2).sum();
    if w_open_total <= 0.0 || w_closed_total <= 0.0 {
        return base.clone();
    }
    let n = w_open_total + w_closed_total;
    let mut mean = [0.0f64; N_FEATURES];
    let mut sd = [0.0f64; N_FEATURES];
    for (f, _, w) in &samples {
        for (m, x) in mean.iter_mut().zip(f.to_array()) {
            *m += w * f64::from(x) / n;
        }
    }
    for (f, _, w) in &samples {
        for i in 0..N_FEATURES {
            sd[i] += w * (f64::from(f.to_array()[i]) - mean[i]).powi(2) / n;
        }
    }
    let sd: Vec<f64> = sd.iter().map(|v| v.sqrt().max(1e-6)).collect();
    let xs: Vec<[f64; N_FEATURES + 1]> = samples
        .iter()
        .map(|(f, _, _)| {
            let a = f.to_array();
            let mut x = [1.0; N_FEATURES + 1];
            for i in 0..N_FEATURES {
                x[i + 1] = (f64::from(a[i]) - mean[i]) / sd[i];
            }
            x
        })
        .collect();
    const D: usize = N_FEATURES + 1;
    // Each class gets half the total weight, in units where a sample weighs one on average.
    let per = samples.len() as f64 / n;
    let w_open = 0.5 * n / w_open_total * per;
    let w_closed = 0.5 * n / w_closed_total * per;
    let mut w = [0.0f64; D];
    for _ in 0..50 {
        let mut grad = [0.0f64; D];
        let mut hess = [[0.0f64; D]; D];
        for (x, (_, y, sw)) in xs.iter().zip(&samples) {
            let z: f64 = (0..D).map(|i| w[i] * x[i]).sum();
            let p = 1.0 / (1.0 + (-z).exp());
            let cw = sw * if *y { w_open } else { w_closed };
            let r = cw * (p - f64::from(u8::from(*y)));
            let s = cw * (p * (1.0 - p)).max(1e-9);
            for i in 0..D {
                grad[i] += r * x[i];
                for j in 0..D {
                    hess[i][j] += s * x[i] * x[j];
                }
            }
        }
        for i in 1..D {
            grad[i] += f64::from(l2) * w[i];
            hess[i][i] += f64::from(l2);
        }
        hess[0][0] += 1e-9;
        let Some(step) = solve(hess, grad) else { break };
        let mut change = 0.0f64;
        for i in 0..D {
            w[i] -= step[i];
            change = change.max(step[i].abs());
        }
        if change < 1e-8 {
            break;
        }
    }
    let mut out = base.clone();
    out.bias = w[0] as f32;
    for i in 0..N_FEATURES {
        out.mean[i] = mean[i] as f32;
        out.scale[i] = sd[i] as f32;
        out.weights[i] = w[i + 1] as f32;
    }
    out
}

/// Trees for [`fit_openness_trees`]: 50 of depth 2 (see [`OpennessModel::trees`]).
pub fn openness_trees_config() -> GbtConfig {
    GbtConfig {
        trees: 50,
        depth: 2,
        ..GbtConfig::default()
    }
}

/// `base` with [`OpennessModel::trees`] fitted to labelled samples
/// `(features, open)` by [`Gbt::fit`] with `cfg` (every sample counts once);
/// `base`'s threshold is kept, for the caller to choose. With no sample of
/// one class the trees are a constant.
pub fn fit_openness_trees(
    base: &OpennessModel,
    samples: &[(EdgeFeatures, bool)],
    cfg: &GbtConfig,
) -> OpennessModel {
    let rows: Vec<Vec<f32>> = samples.iter().map(|s| s.0.to_array().to_vec()).collect();
    let labels: Vec<bool> = samples.iter().map(|s| s.1).collect();
    OpennessModel {
        trees: Some(Gbt::fit(&rows, &labels, cfg)),
        ..base.clone()
    }
}

/// Solves `a x = b` by Gaussian elimination with partial pivoting.
#[allow(clippy::needless_range_loop)] // small dense matrix arithmetic
fn solve<const D: usize>(mut a: [[f64; D]; D], mut b: [f64; D]) -> Option<[f64; D]> {
    for col in 0..D {
        let piv = (col..D).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs()))?;
        if a[piv][col].abs() < 1e-12 {
            return None;
        }
        a.swap(col, piv);
        b.swap(col, piv);
        for r in col + 1..D {
            let f = a[r][col] / a[col][col];
            for c in col..D {
                a[r][c] -= f * a[col][c];
            }
            b[r] -= f * b[col];
        }
    }
    let mut x = [0.0; D];
    for r in (0..D).rev() {
        let s: f64 = (r + 1..D).map(|c| a[r][c] * x[c]).sum();
        x[r] = (b[r] - s) / a[r][r];
    }
    Some(x)
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use railwatch_core::rng::SplitMix64;
    use railwatch_core::Point;

    /// A facade: bright panels with dark mullions every 24 px and floor bands.
    fn facade(w: u32, h: u32) -> RgbImage {
        RgbImage::from_fn(w, h, |x, y| {
            let v = if x % 24 < 3 || y % 60 < 4 { 70 } else { 190 };
            image::Rgb([v, v, v + 20])
        })
    }

    /// An open floor: a dark interior with random bright clutter.
    fn interior(w: u32, h: u32, seed: u64) -> RgbImage {
        let mut rng = SplitMix64::new(seed);
        let mut img = RgbImage::from_pixel(w, h, image::Rgb([35, 33, 30]));
        for _ in 0..60 {
            let (x0, y0) = (rng.below(w as usize) as u32, rng.below(h as usize) as u32);
            let (bw, bh) = (2 + rng.below(20) as u32, 2 + rng.below(12) as u32);
            let v = 80 + rng.below(150) as u8;
            for y in y0..(y0 + bh).min(h) {
                for x in x0..(x0 + bw).min(w) {
                    img.put_pixel(x, y, image::Rgb([v, v, v]));
                }
            }
        }
        img
    }

    #[test]
    fn features_separate_a_facade_from_an_open_floor() {
        let line = FloorLine::new(Point::new(10.0, 190.0), Point::new(390.0, 195.0), 1.0);
        let m = OpennessModel::default();
        let (ff, inside) = m.features(&facade(400, 200), &line, 40.0);
        let (fo, _) = m.features(&interior(400, 200, 3), &line, 40.0);
        assert!(inside > 0.99);
        assert!(ff.brightness > fo.brightness + 0.2, "{ff:?} {fo:?}");
        assert!(ff.periodicity > fo.periodicity + 0.2, "{ff:?} {fo:?}");
        assert!(ff.grid > fo.grid, "{ff:?} {fo:?}");
        let toy = toy_model();
        assert!(!edge_openness(&toy, &facade(400, 200), &line, 40.0).open);
        assert!(edge_openness(&toy, &interior(400, 200, 4), &line, 40.0).open);
    }

    /// The bands of shaded toy facades (enclosed) and toy interiors (open)
    /// above a level line at y = 190.
    fn toy_samples() -> Vec<(EdgeFeatures, bool)> {
        let line = FloorLine::new(Point::new(10.0, 190.0), Point::new(390.0, 190.0), 1.0);
        let base = OpennessModel::default();
        let mut samples = Vec::new();
        for s in 0..12u64 {
            let shade = 0.7 + 0.05 * s as f32;
            let mut f = facade(400, 200);
            for p in f.pixels_mut() {
                p[0] = (f32::from(p[0]) * shade) as u8;
            }
            samples.push((base.features(&f, &line, 40.0).0, false));
            samples.push((
                base.features(&interior(400, 200, 10 + s), &line, 40.0).0,
                true,
            ));
        }
        samples
    }

    /// A classifier fitted on [`toy_samples`].
    pub(crate) fn toy_model() -> OpennessModel {
        fit_openness(&OpennessModel::default(), &toy_samples(), 1.0)
    }

    #[test]
    fn trees_fitted_on_toy_bands_decide_instead_of_the_linear_model() {
        let base = OpennessModel::default();
        let samples = toy_samples();
        let m = fit_openness_trees(&base, &samples, &openness_trees_config());
        assert!(m.problem().is_none());
        assert_eq!((m.weights, m.threshold), (base.weights, base.threshold));
        // Each training band on its side (50 small steps of 0.1 and the leaves'
        // L2 penalty keep the answers away from 0 and 1).
        for (f, open) in &samples {
            let p = m.p_open(f);
            assert!(if *open { p > 0.7 } else { p < 0.3 }, "{open} {p}");
        }
        // The trees, not the weights, give the answer.
        let mut no_weights = m.clone();
        no_weights.weights = [0.0; N_FEATURES];
        no_weights.bias = -50.0;
        let f = samples[1].0;
        assert_eq!(no_weights.p_open(&f), m.p_open(&f));
        // Trees for vectors of another length cannot score these.
        let mut other = m.clone();
        if let Some(t) = &mut other.trees {
            t.n_features = N_FEATURES + 2;
        }
        assert!(other.problem().is_some());
    }

    #[test]
    fn band_outside_the_image_is_open_and_unreliable() {
        let line = FloorLine::new(Point::new(10.0, 5.0), Point::new(390.0, 5.0), 1.0);
        let o = edge_openness(&OpennessModel::default(), &facade(400, 200), &line, 40.0);
        assert!(!o.reliable && o.open);
    }

    #[test]
    fn fitted_classifier_separates_its_training_classes() {
        let line = FloorLine::new(Point::new(10.0, 190.0), Point::new(390.0, 190.0), 1.0);
        let base = OpennessModel::default();
        let mut samples = Vec::new();
        for s in 0..12u64 {
            let shade = 0.7 + 0.05 * s as f32;
            let mut f = facade(400, 200);
            for p in f.pixels_mut() {
                p[0] = (f32::from(p[0]) * shade) as u8;
            }
            samples.push((base.features(&f, &line, 40.0).0, false));
            samples.push((
                base.features(&interior(400, 200, 10 + s), &line, 40.0).0,
                true,
            ));
        }
        let fitted = fit_openness(&base, &samples, 1.0);
        let correct = samples
            .iter()
            .filter(|(f, y)| (fitted.p_open(f) >= 0.5) == *y)
            .count();
        assert_eq!(correct, samples.len());
        assert_eq!(
            fit_openness(&base, &samples[..1], 1.0),
            base,
            "one class: unchanged"
        );
    }

    #[test]
    fn sample_weights_count_and_weightless_samples_do_not() {
        let line = FloorLine::new(Point::new(10.0, 190.0), Point::new(390.0, 190.0), 1.0);
        let base = OpennessModel::default();
        let fac = base.features(&facade(400, 200), &line, 40.0).0;
        let int = base.features(&interior(400, 200, 3), &line, 40.0).0;
        // Facade and interior, plus one interior labelled enclosed (a wrong label).
        let one = |w: f32| vec![(fac, false, 1.0), (int, true, 1.0), (int, false, w)];
        let p = |m: &OpennessModel| m.p_open(&int);
        let light = fit_openness_weighted(&base, &one(0.1), 1.0);
        let heavy = fit_openness_weighted(&base, &one(10.0), 1.0);
        assert!(p(&light) > p(&heavy), "{} vs {}", p(&light), p(&heavy));
        // A weight of zero is no sample: the same as leaving it out.
        let none = fit_openness_weighted(&base, &one(0.0), 1.0);
        let two = fit_openness_weighted(&base, &one(0.0)[..2], 1.0);
        assert_eq!(none, two);
        // Unit weights are the unweighted fit.
        let plain = fit_openness(&base, &[(fac, false), (int, true)], 1.0);
        assert_eq!(two, plain);
    }
}
