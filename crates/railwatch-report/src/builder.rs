//! Building a report folder image by image: [`ReportBuilder::add_image`] draws the
//! annotated picture, its thumbnail and one close-up per hazard, works out which floor
//! line each post and hazard belongs to, and records it all in [`ReportData`];
//! [`ReportBuilder::finish`] writes `report.html`.
//!
//! Layout of the folder: `report.html`, `annotated/`, `thumbs/`, `hazards/`, `plots/`.

use std::collections::HashSet;
use std::path::{Path, PathBuf};

use image::codecs::jpeg::JpegEncoder;
use image::RgbImage;
use railwatch_core::fsutil::write_atomic;
use railwatch_core::{BBox, FloorLine, Inspection, Point};
use serde::{Deserialize, Serialize};

use crate::annotate::{annotate, crop_around, hazard_label, thumbnail, HazardKind};
use crate::data::{Counts, FloorCounts, HazardEntry, ImageEntry, ReportData};
use crate::{html, plots, ReportError};

/// Settings of the report's pictures and of floor assignment.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ReportConfig {
    /// Longer side of frame thumbnails, pixels.
    pub thumbnail_side: u32,
    /// Longer side of hazard close-ups, pixels.
    pub crop_side: u32,
    /// Context around a hazard in its close-up, in multiples of the hazard's size per side.
    pub crop_context: f32,
    /// Smallest close-up region, pixels (before scaling).
    pub crop_min_side: u32,
    /// JPEG quality of the pictures.
    pub jpeg_quality: u8,
    /// A post (or missing post) belongs to the floor line nearest to its foot, if that is
    /// within this many box heights (vertically).
    pub floor_match_box_heights: f32,
    /// An unprotected edge belongs to the floor line nearest to its middle, if within this
    /// share of the image height.
    pub edge_floor_match_frac: f32,
}

impl Default for ReportConfig {
    fn default() -> Self {
        Self {
            thumbnail_side: 360,
            crop_side: 240,
            crop_context: 1.5,
            crop_min_side: 120,
            jpeg_quality: 88,
            floor_match_box_heights: 0.75,
            edge_floor_match_frac: 0.03,
        }
    }
}

/// Collects images into a report folder; see the module docs.
pub struct ReportBuilder {
    out_dir: PathBuf,
    cfg: ReportConfig,
    data: ReportData,
    names: HashSet<String>,
}

impl ReportBuilder {
    /// A report in `out_dir` (created when needed) with `title` and `created` shown at the top.
    pub fn new(out_dir: &Path, title: &str, created: &str) -> Self {
        Self::with_config(out_dir, title, created, ReportConfig::default())
    }

    pub fn with_config(out_dir: &Path, title: &str, created: &str, cfg: ReportConfig) -> Self {
        Self {
            out_dir: out_dir.to_path_buf(),
            cfg,
            data: ReportData {
                title: title.into(),
                created: created.into(),
                ..Default::default()
            },
            names: HashSet::new(),
        }
    }

    /// The data so far: set `inputs`, `model`, `evaluation`, `notes` here.
    pub fn data_mut(&mut self) -> &mut ReportData {
        &mut self.data
    }

    pub fn data(&self) -> &ReportData {
        &self.data
    }

    /// Adds one inspected image: writes `annotated/<name>.jpg`, `thumbs/<name>.jpg` and
    /// `hazards/<name>_<tag>.jpg`, and records counts per image and per floor line.
    ///
    /// `img` is the image `insp` was computed on; `gt` optional ground-truth post boxes.
    ///
    /// # Errors
    /// [`ReportError::Write`] / [`ReportError::Image`] when a picture cannot be written.
    pub fn add_image(
        &mut self,
        insp: &Inspection,
        img: &RgbImage,
        gt: Option<&[BBox]>,
    ) -> Result<&ImageEntry, ReportError> {
        let name = self.unique_name(insp);
        let annotated = annotate(img, insp, gt);
        let ann_rel = format!("annotated/{name}.jpg");
        let thumb_rel = format!("thumbs/{name}.jpg");
        self.save_jpeg(&ann_rel, &annotated)?;
        self.save_jpeg(&thumb_rel, &thumbnail(&annotated, self.cfg.thumbnail_side))?;

        let floors = floors_top_down(&insp.floors, insp.width as f32);
        let mut per_floor: Vec<FloorCounts> = (0..floors.len())
            .map(|i| FloorCounts {
                floor: i + 1,
                ..Default::default()
            })
            .collect();
        for d in &insp.detections {
            if let Some(f) = self.floor_of_box(&floors, &d.bbox) {
                per_floor[f].posts += 1;
            }
        }
        let mut hazards = Vec::new();
        for (i, b) in insp.missing_posts.iter().enumerate() {
            let floor = self.floor_of_box(&floors, b);
            if let Some(f) = floor {
                per_floor[f].missing_posts += 1;
            }
            hazards.push((HazardKind::MissingPost, i, *b, floor));
        }
        for (i, [a, e]) in insp.unprotected_edges.iter().enumerate() {
            let mid = Point::new((a.x + e.x) / 2.0, (a.y + e.y) / 2.0);
            let tol = self.cfg.edge_floor_match_frac * insp.height.max(img.height()) as f32;
            let floor = nearest_floor(&floors, mid, tol);
            if let Some(f) = floor {
                per_floor[f].open_spans += 1;
            }
            hazards.push((
                HazardKind::UnprotectedEdge,
                i,
                BBox::from_corners(*a, *e),
                floor,
            ));
        }
        for (kind, i, location, floor) in hazards {
            let label = hazard_label(kind, i);
            let crop_rel = format!("hazards/{name}_{label}.jpg");
            let crop = crop_around(
                &annotated,
                &location,
                self.cfg.crop_context,
                self.cfg.crop_min_side,
                self.cfg.crop_side,
            );
            self.save_jpeg(&crop_rel, &crop)?;
            self.data.hazards.push(HazardEntry {
                label,
                kind,
                image: insp.file.clone(),
                frame: insp.frame,
                time_s: insp.time_s,
                floor: floor.map(|f| f + 1),
                location,
                crop: crop_rel,
                annotated: ann_rel.clone(),
            });
        }
        per_floor.retain(|f| f.posts + f.missing_posts + f.open_spans > 0);
        self.data.images.push(ImageEntry {
            file: insp.file.clone(),
            frame: insp.frame,
            time_s: insp.time_s,
            annotated: ann_rel,
            thumbnail: thumb_rel,
            counts: Counts {
                posts: insp.detections.len(),
                missing_posts: insp.missing_posts.len(),
                unprotected_edges: insp.unprotected_edges.len(),
            },
            floors: per_floor,
        });
        Ok(self.data.images.last().expect("just pushed"))
    }

    /// Draws `plots/spacing.png` (see [`plots::spacing_histogram`]) and links it.
    pub fn spacing_plot(
        &mut self,
        gaps: &[f32],
        components: &[(f32, f32, f32)],
    ) -> Result<(), ReportError> {
        let rel = "plots/spacing.png";
        plots::spacing_histogram(&self.out_dir.join(rel), gaps, components)?;
        self.data.spacing_plot = Some(rel.into());
        Ok(())
    }

    /// Draws `plots/pr.png` (see [`plots::pr_curves`]) and links it.
    pub fn pr_plot(&mut self, curves: &[(String, Vec<(f32, f32)>)]) -> Result<(), ReportError> {
        let rel = "plots/pr.png";
        plots::pr_curves(&self.out_dir.join(rel), curves)?;
        self.data.pr_plot = Some(rel.into());
        Ok(())
    }

    /// Writes `report.html` (unprotected edges listed before missing posts) and returns its path.
    pub fn finish(mut self) -> Result<PathBuf, ReportError> {
        self.data
            .hazards
            .sort_by_key(|h| matches!(h.kind, HazardKind::MissingPost));
        html::write_report(&self.out_dir, &self.data)
    }

    fn floor_of_box(&self, floors: &[FloorLine], b: &BBox) -> Option<usize> {
        nearest_floor(
            floors,
            b.bottom_center(),
            self.cfg.floor_match_box_heights * b.h.abs(),
        )
    }

    fn save_jpeg(&self, rel: &str, img: &RgbImage) -> Result<(), ReportError> {
        let path = self.out_dir.join(rel);
        let mut bytes = Vec::new();
        JpegEncoder::new_with_quality(&mut bytes, self.cfg.jpeg_quality)
            .encode_image(img)
            .map_err(|source| ReportError::Image {
                path: path.clone(),
                source,
            })?;
        write_atomic(&path, &bytes)?;
        Ok(())
    }

    /// A file-name stem for the image, unique within the report and safe in URLs.
    fn unique_name(&mut self, insp: &Inspection) -> String {
        let base_file = insp.file.split('#').next().unwrap_or(&insp.file);
        let stem = Path::new(base_file)
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "image".into());
        let mut base: String = stem
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        if base.is_empty() {
            base = "image".into();
        }
        if let Some(f) = insp.frame {
            base = format!("{base}_f{f:06}");
        }
        let mut name = base.clone();
        let mut k = 2;
        while !self.names.insert(name.clone()) {
            name = format!("{base}_{k}");
            k += 1;
        }
        name
    }
}

/// Floor lines ordered from the top of the picture down (by height at the image centre).
fn floors_top_down(floors: &[FloorLine], width: f32) -> Vec<FloorLine> {
    let mut v: Vec<FloorLine> = floors.to_vec();
    let cx = width / 2.0;
    let y = |f: &FloorLine| f.y_at(cx).unwrap_or((f.p1.y + f.p2.y) / 2.0);
    v.sort_by(|a, b| y(a).total_cmp(&y(b)));
    v
}

/// Index of the floor line vertically nearest to `p`, if within `tol` pixels.
fn nearest_floor(floors: &[FloorLine], p: Point, tol: f32) -> Option<usize> {
    floors
        .iter()
        .enumerate()
        .filter_map(|(i, f)| f.y_at(p.x).map(|y| (i, (y - p.y).abs())))
        .filter(|(_, d)| d.is_finite() && *d <= tol)
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .map(|(i, _)| i)
}
