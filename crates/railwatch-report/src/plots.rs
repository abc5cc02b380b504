//! Charts as PNG files, drawn with `plotters` on its bitmap backend using the bundled font:
//! the spacing histogram with its fitted Gaussian mixture (the paper's figure 8) and
//! precision-recall curves. Files are written atomically.

use std::path::Path;
use std::sync::OnceLock;

use plotters::prelude::*;
use plotters::style::FontStyle;
use railwatch_core::fsutil::write_atomic;

use crate::font::FONT_BYTES;
use crate::ReportError;

/// Size of every chart in pixels.
pub const PLOT_SIZE: (u32, u32) = (900, 560);
/// Narrowest and widest histogram bin, in units of normalised gap.
const BIN_RANGE: (f32, f32) = (0.01, 0.1);
/// Bin width when the gaps have no spread to measure.
const BIN_FALLBACK: f32 = 0.02;
/// Upper end of the gap axis, in standard deviations beyond the farthest component mean.
const AXIS_SDS: f32 = 3.0;
/// Points per mixture curve.
const CURVE_POINTS: usize = 400;
/// Font family the bundled font is registered under (also the plotters default family).
const FAMILY: &str = "sans-serif";

fn register_font() -> Result<(), ReportError> {
    static DONE: OnceLock<bool> = OnceLock::new();
    let ok = *DONE.get_or_init(|| {
        plotters::style::register_font(FAMILY, FontStyle::Normal, FONT_BYTES).is_ok()
    });
    if ok {
        Ok(())
    } else {
        Err(ReportError::Plot {
            path: Default::default(),
            message: "the bundled font could not be registered with plotters".into(),
        })
    }
}

fn plot_err<E: std::fmt::Display>(path: &Path) -> impl Fn(E) -> ReportError + '_ {
    move |e| ReportError::Plot {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

/// Renders into an RGB buffer with `draw`, then writes it as PNG to `path`.
fn render<F>(path: &Path, draw: F) -> Result<(), ReportError>
where
    F: FnOnce(&DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>) -> Result<(), ReportError>,
{
    register_font()?;
    let (w, h) = PLOT_SIZE;
    let mut buf = vec![255u8; (w * h * 3) as usize];
    {
        let root = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err(path))?;
        draw(&root)?;
        root.present().map_err(plot_err(path))?;
    }
    let img = image::RgbImage::from_raw(w, h, buf).ok_or_else(|| ReportError::Plot {
        path: path.to_path_buf(),
        message: "plot buffer has the wrong size".into(),
    })?;
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|source| ReportError::Image {
            path: path.to_path_buf(),
            source,
        })?;
    write_atomic(path, &png)?;
    Ok(())
}

/// Freedman-Diaconis bin width (2 IQR / n^(1/3)), kept within [`BIN_RANGE`].
fn bin_width(gaps: &[f32]) -> f32 {
    if gaps.len() < 4 {
        return BIN_FALLBACK;
    }
    let mut v = gaps.to_vec();
    v.sort_by(f32::total_cmp);
    let q = |p: f32| v[((v.len() - 1) as f32 * p).round() as usize];
    let iqr = q(0.75) - q(0.25);
    if iqr <= 0.0 {
        return BIN_FALLBACK;
    }
    (2.0 * iqr / (v.len() as f32).cbrt()).clamp(BIN_RANGE.0, BIN_RANGE.1)
}

fn normal_pdf(x: f32, mean: f32, sd: f32) -> f32 {
    let z = (x - mean) / sd;
    (-0.5 * z * z).exp() / (sd * (2.0 * std::f32::consts::PI).sqrt())
}

/// Histogram of normalised gaps between neighbouring posts, as a density, with each
/// mixture component `(weight, mean, sd)` and their sum drawn as curves on the same scale.
///
/// Non-finite gaps and components with `sd <= 0` are left out. With no gaps the chart
/// says so in its title.
///
/// # Errors
/// [`ReportError::Plot`] if drawing fails, [`ReportError::Write`] if the PNG cannot be written.
pub fn spacing_histogram(
    path: &Path,
    gaps: &[f32],
    components: &[(f32, f32, f32)],
) -> Result<(), ReportError> {
    let gaps: Vec<f32> = gaps
        .iter()
        .copied()
        .filter(|g| g.is_finite() && *g >= 0.0)
        .collect();
    let comps: Vec<(f32, f32, f32)> = components
        .iter()
        .copied()
        .filter(|(w, m, s)| w.is_finite() && m.is_finite() && s.is_finite() && *s > 0.0)
        .collect();
    let gap_max = gaps.iter().copied().fold(0.0f32, f32::max);
    let comp_max = comps
        .iter()
        .map(|(_, m, s)| m + AXIS_SDS * s)
        .fold(0.0f32, f32::max);
    let x_max = (gap_max.max(comp_max) * 1.05).max(1.0);
    let bin_w = bin_width(&gaps);
    let n_bins = (x_max / bin_w).ceil() as usize;
    let mut counts = vec![0usize; n_bins.max(1)];
    for g in &gaps {
        let b = ((g / bin_w) as usize).min(counts.len() - 1);
        counts[b] += 1;
    }
    let norm = gaps.len().max(1) as f32 * bin_w;
    let density: Vec<f32> = counts.iter().map(|&c| c as f32 / norm).collect();
    let xs: Vec<f32> = (0..=CURVE_POINTS)
        .map(|i| x_max * i as f32 / CURVE_POINTS as f32)
        .collect();
    let mix = |x: f32| {
        comps
            .iter()
            .map(|(w, m, s)| w * normal_pdf(x, *m, *s))
            .sum::<f32>()
    };
    let y_max = density
        .iter()
        .copied()
        .chain(xs.iter().map(|&x| mix(x)))
        .fold(0.0f32, f32::max)
        .max(0.1)
        * 1.1;

    let caption = if gaps.is_empty() {
        "Post spacing: no gaps between posts were measured".to_string()
    } else {
        format!(
            "Post spacing: {} gaps between neighbouring posts",
            gaps.len()
        )
    };
    render(path, |root| {
        let e = plot_err(path);
        let mut chart = ChartBuilder::on(root)
            .caption(caption, (FAMILY, 26))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(0f32..x_max, 0f32..y_max)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("gap between neighbouring posts (1 = the usual spacing)")
            .y_desc("density")
            .label_style((FAMILY, 16))
            .axis_desc_style((FAMILY, 18))
            .draw()
            .map_err(&e)?;
        let bar = RGBColor(150, 170, 200);
        chart
            .draw_series(
                density
                    .iter()
                    .enumerate()
                    .filter(|(_, d)| **d > 0.0)
                    .map(|(i, d)| {
                        let x0 = i as f32 * bin_w;
                        Rectangle::new([(x0, 0.0), (x0 + bin_w, *d)], bar.filled())
                    }),
            )
            .map_err(&e)?
            .label("measured gaps")
            .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 18, y + 6)], bar.filled()));
        if !comps.is_empty() {
            chart
                .draw_series(LineSeries::new(
                    xs.iter().map(|&x| (x, mix(x))),
                    BLACK.stroke_width(5),
                ))
                .map_err(&e)?
                .label("fitted mixture (sum)")
                .legend(|(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], BLACK.stroke_width(5))
                });
        }
        let palette = [
            RGBColor(230, 120, 0),
            RGBColor(0, 150, 80),
            RGBColor(150, 40, 200),
        ];
        for (k, (w, m, s)) in comps.iter().enumerate() {
            let c = palette[k % palette.len()];
            chart
                .draw_series(LineSeries::new(
                    xs.iter().map(|&x| (x, w * normal_pdf(x, *m, *s))),
                    c.stroke_width(2),
                ))
                .map_err(&e)?
                .label(format!(
                    "component {}: weight {w:.2}, mean {m:.2}, sd {s:.2}",
                    k + 1
                ))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(2))
                });
        }
        chart
            .configure_series_labels()
            .label_font((FAMILY, 16))
            .background_style(WHITE.mix(0.85))
            .border_style(BLACK)
            .position(SeriesLabelPosition::UpperRight)
            .draw()
            .map_err(&e)?;
        Ok(())
    })
}

/// Precision-recall curves, one line per `(name, [(recall, precision)])`, both axes 0..1.
///
/// # Errors
/// As [`spacing_histogram`].
pub fn pr_curves(path: &Path, curves: &[(String, Vec<(f32, f32)>)]) -> Result<(), ReportError> {
    render(path, |root| {
        let e = plot_err(path);
        let mut chart = ChartBuilder::on(root)
            .caption("Precision against recall", (FAMILY, 26))
            .margin(16)
            .x_label_area_size(50)
            .y_label_area_size(60)
            .build_cartesian_2d(0f32..1f32, 0f32..1.02f32)
            .map_err(&e)?;
        chart
            .configure_mesh()
            .x_desc("recall (share of real posts found)")
            .y_desc("precision (share of detections that are posts)")
            .label_style((FAMILY, 16))
            .axis_desc_style((FAMILY, 18))
            .draw()
            .map_err(&e)?;
        for (k, (name, pts)) in curves.iter().enumerate() {
            let c = Palette99::pick(k).to_rgba();
            let mut pts: Vec<(f32, f32)> = pts
                .iter()
                .copied()
                .filter(|(r, p)| r.is_finite() && p.is_finite())
                .map(|(r, p)| (r.clamp(0.0, 1.0), p.clamp(0.0, 1.0)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts, c.stroke_width(3)))
                .map_err(&e)?
                .label(name.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], c.stroke_width(3))
                });
        }
        if !curves.is_empty() {
            chart
                .configure_series_labels()
                .label_font((FAMILY, 16))
                .background_style(WHITE.mix(0.85))
                .border_style(BLACK)
                .position(SeriesLabelPosition::LowerLeft)
                .draw()
                .map_err(&e)?;
        }
        Ok(())
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn non_white(img: &image::RgbImage) -> usize {
        img.pixels().filter(|p| p.0 != [255, 255, 255]).count()
    }

    #[test]
    fn spacing_histogram_draws_bars_and_curves() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("spacing.png");
        let gaps: Vec<f32> = (0..200)
            .map(|i| 1.0 + 0.1 * ((i as f32 * 0.7).sin()))
            .chain((0..30).map(|i| 2.0 + 0.01 * i as f32))
            .collect();
        spacing_histogram(&p, &gaps, &[(0.85, 1.0, 0.07), (0.15, 2.0, 0.1)]).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), PLOT_SIZE);
        assert!(non_white(&img) > 5000);
        // The bar colour and the first component's colour both appear.
        assert!(img.pixels().any(|p| p.0 == [150, 170, 200]));
        assert!(img.pixels().any(|p| p.0 == [230, 120, 0]));
    }

    #[test]
    fn empty_inputs_still_make_a_chart() {
        let dir = tempfile::tempdir().unwrap();
        spacing_histogram(&dir.path().join("s.png"), &[], &[]).unwrap();
        pr_curves(&dir.path().join("pr.png"), &[]).unwrap();
        assert!(dir.path().join("s.png").exists() && dir.path().join("pr.png").exists());
    }

    #[test]
    fn pr_curves_draw_each_curve() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pr.png");
        let a: Vec<(f32, f32)> = (0..=10)
            .map(|i| (i as f32 / 10.0, 1.0 - i as f32 / 20.0))
            .collect();
        let b: Vec<(f32, f32)> = (0..=10)
            .map(|i| (i as f32 / 10.0, 0.9 - i as f32 / 12.0))
            .collect();
        pr_curves(&p, &[("cascade".into(), a), ("svm".into(), b)]).unwrap();
        let img = image::open(&p).unwrap().to_rgb8();
        let c0 = Palette99::pick(0).to_rgba();
        assert!(img.pixels().any(|p| p.0 == [c0.0, c0.1, c0.2]));
    }
}
