//! The in-memory labelled data set, modelled on COCO.
//!
//! [`Dataset`] mirrors a COCO detection file: images, annotations, categories.
//! Every field railwatch does not know (for example `floor_lines`,
//! `missing_posts`, `camera` written by `railwatch synth`, or a labelling tool's
//! own fields) is kept in the `extra` maps and written back unchanged.
//!
//! Parsing from disk with validation and the other label formats (VOC, YOLO,
//! CVAT) live in `railwatch-data`; this module only defines the types and the
//! ground-truth extras railwatch itself writes and reads.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Deserializer, Serialize};
use serde_json::{Map, Value};

use crate::geometry::{BBox, Point};

/// The COCO category name of a guardrail post.
pub const POST_CATEGORY: &str = "guardrail_post";

/// A labelled data set: COCO's `images`, `annotations` and `categories`.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub struct Dataset {
    #[serde(default)]
    pub images: Vec<ImageRecord>,
    #[serde(default)]
    pub annotations: Vec<Annotation>,
    #[serde(default)]
    pub categories: Vec<Category>,
    /// Top-level fields other than the three above (`info`, `licenses`, ...).
    #[serde(flatten)]
    pub extra: Map<String, Value>,
    /// Folder that relative `file_name`s are resolved against. Not serialised.
    #[serde(skip)]
    pub root: PathBuf,
}

/// One image of a data set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ImageRecord {
    pub id: u64,
    /// Path of the image, relative to the data set's root (or absolute).
    pub file_name: String,
    pub width: u32,
    pub height: u32,
    /// Fields other than the four above, kept verbatim.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// One labelled box.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Annotation {
    pub id: u64,
    pub image_id: u64,
    pub category_id: u64,
    pub bbox: BBox,
    #[serde(default)]
    pub area: Option<f32>,
    /// COCO's crowd flag: a don't-care region.
    #[serde(
        default,
        deserialize_with = "de_flag",
        serialize_with = "ser_flag",
        skip_serializing_if = "is_false"
    )]
    pub iscrowd: bool,
    /// railwatch's don't-care flag (for example a post less than half visible).
    #[serde(
        default,
        deserialize_with = "de_flag",
        serialize_with = "ser_flag",
        skip_serializing_if = "is_false"
    )]
    pub ignore: bool,
    /// Fields other than the above, kept verbatim.
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

/// A category of objects.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Category {
    pub id: u64,
    pub name: String,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub supercategory: Option<String>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

fn is_false(b: &bool) -> bool {
    !*b
}

/// Writes a flag the way COCO tools expect it: the integer `1` (or `0`).
fn ser_flag<S: serde::Serializer>(b: &bool, s: S) -> Result<S::Ok, S::Error> {
    s.serialize_u8(u8::from(*b))
}

/// Accepts `0`/`1`, `true`/`false` (and `null` as false) for COCO's integer flags.
fn de_flag<'de, D: Deserializer<'de>>(d: D) -> Result<bool, D::Error> {
    let v = Value::deserialize(d)?;
    match v {
        Value::Null => Ok(false),
        Value::Bool(b) => Ok(b),
        Value::Number(n) => {
            let x = n.as_f64();
            if x == Some(0.0) {
                Ok(false)
            } else if x == Some(1.0) {
                Ok(true)
            } else {
                Err(serde::de::Error::custom(format!(
                    "flag must be 0 or 1, got {n}"
                )))
            }
        }
        other => Err(serde::de::Error::custom(format!(
            "flag must be 0, 1, true or false, got {other}"
        ))),
    }
}

impl Annotation {
    /// True for don't-care boxes (`iscrowd` or `ignore`): neither positive nor negative.
    pub fn is_ignored(&self) -> bool {
        self.iscrowd || self.ignore
    }
}

/// What guards a slab edge, as labelled by the synthetic generator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum EdgeState {
    /// A guardrail along the whole visible edge.
    Guarded,
    /// A guardrail along part of the edge; the rest is open.
    Partial,
    /// An open edge with no guardrail: a fall hazard.
    Unprotected,
    /// Closed by a facade (curtain wall, masonry): no guardrail needed.
    Enclosed,
}

/// A labelled slab edge (`floor_lines` on an image record).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LabelledFloor {
    pub p1: Point,
    pub p2: Point,
    pub state: EdgeState,
    /// Open (unguarded) spans of this edge, as image segments, when the generator knows them.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub open_spans: Vec<[Point; 2]>,
    #[serde(flatten)]
    pub extra: Map<String, Value>,
}

impl LabelledFloor {
    /// True for a don't-care line (`"ignore": true` or `1`, for example a facade
    /// seen almost edge-on): neither to be found nor wrong to report.
    pub fn is_ignored(&self) -> bool {
        match self.extra.get("ignore") {
            Some(Value::Bool(b)) => *b,
            Some(Value::Number(n)) => n.as_f64().is_some_and(|v| v != 0.0),
            _ => false,
        }
    }
}

impl ImageRecord {
    /// The labelled slab edges (`floor_lines`), if the record has them.
    pub fn floor_lines(&self) -> Option<Vec<LabelledFloor>> {
        self.extra
            .get("floor_lines")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
    }

    /// The labelled missing-post boxes (`missing_posts`), if the record has them.
    pub fn missing_posts(&self) -> Option<Vec<BBox>> {
        self.extra
            .get("missing_posts")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
    }

    /// The labelled horizontal vanishing point (`vanishing_point`, homogeneous), if any.
    pub fn vanishing_point(&self) -> Option<[f64; 3]> {
        self.extra
            .get("vanishing_point")
            .and_then(|v| serde_json::from_value(v.clone()).ok())
    }
}

impl Dataset {
    /// An empty data set with the one railwatch category, `guardrail_post` (id 1).
    pub fn new_posts() -> Self {
        Dataset {
            categories: vec![Category {
                id: 1,
                name: POST_CATEGORY.to_string(),
                supercategory: Some("fall_protection".to_string()),
                extra: Map::new(),
            }],
            ..Default::default()
        }
    }

    /// Where the image file of `img` is: its `file_name` joined to the data set's root.
    pub fn image_path(&self, img: &ImageRecord) -> PathBuf {
        let p = Path::new(&img.file_name);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.root.join(p)
        }
    }

    /// The annotations of one image, in file order.
    pub fn annotations_of(&self, image_id: u64) -> impl Iterator<Item = &Annotation> {
        self.annotations
            .iter()
            .filter(move |a| a.image_id == image_id)
    }

    /// Ground truth of one image split into (counted boxes, don't-care boxes).
    pub fn boxes_of(&self, image_id: u64) -> (Vec<BBox>, Vec<BBox>) {
        let mut pos = Vec::new();
        let mut ign = Vec::new();
        for a in self.annotations_of(image_id) {
            if a.is_ignored() {
                ign.push(a.bbox);
            } else {
                pos.push(a.bbox);
            }
        }
        (pos, ign)
    }

    /// The next free annotation id (one more than the largest in use).
    pub fn next_annotation_id(&self) -> u64 {
        self.annotations
            .iter()
            .map(|a| a.id)
            .max()
            .unwrap_or(0)
            .saturating_add(1)
    }
}

/// A decoded training or test image with its boxes, ready for a detector.
#[derive(Debug, Clone)]
pub struct LabelledImage {
    pub image_id: u64,
    pub image: image::RgbImage,
    /// Boxes that count: positives in training, what recall is measured on.
    pub posts: Vec<BBox>,
    /// Don't-care boxes: never sampled as negatives, never counted.
    pub ignored: Vec<BBox>,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_floor_line_is_ignored_when_it_says_so() {
        let line = |extra: &str| -> LabelledFloor {
            serde_json::from_str(&format!(
                r#"{{"p1": [0, 0], "p2": [10, 0], "state": "guarded"{extra}}}"#
            ))
            .unwrap()
        };
        assert!(!line("").is_ignored());
        assert!(line(r#", "ignore": true"#).is_ignored());
        assert!(line(r#", "ignore": 1"#).is_ignored());
        assert!(!line(r#", "ignore": false"#).is_ignored());
        assert!(!line(r#", "ignore": 0"#).is_ignored());
    }

    #[test]
    fn unknown_fields_survive_a_round_trip() {
        let text = r#"{
          "info": {"description": "x"},
          "images": [{"id": 3, "file_name": "a.jpg", "width": 10, "height": 20,
                      "camera": {"K": [1,2,3]}, "floor_lines": []}],
          "annotations": [{"id": 1, "image_id": 3, "category_id": 1, "bbox": [1,2,3,4],
                           "iscrowd": 0, "ignore": 1, "attributes": {"occluded": true}}],
          "categories": [{"id": 1, "name": "guardrail_post"}]
        }"#;
        let ds: Dataset = serde_json::from_str(text).unwrap();
        assert!(ds.annotations[0].ignore && !ds.annotations[0].iscrowd);
        assert!(ds.annotations[0].is_ignored());
        let back: Value = serde_json::to_value(&ds).unwrap();
        assert_eq!(back["info"]["description"], "x");
        assert_eq!(back["images"][0]["camera"]["K"][2], 3);
        assert_eq!(back["annotations"][0]["attributes"]["occluded"], true);
        assert_eq!(back["annotations"][0]["ignore"], 1);
    }

    #[test]
    fn flags_reject_other_numbers() {
        let text = r#"{"id": 1, "image_id": 3, "category_id": 1, "bbox": [1,2,3,4], "iscrowd": 2}"#;
        assert!(serde_json::from_str::<Annotation>(text).is_err());
    }

    #[test]
    fn boxes_split_by_ignore_flag() {
        let mut ds = Dataset::new_posts();
        for (id, ignore) in [(1, false), (2, true), (3, false)] {
            ds.annotations.push(Annotation {
                id,
                image_id: 7,
                category_id: 1,
                bbox: BBox::new(0.0, 0.0, 1.0, 2.0),
                area: None,
                iscrowd: false,
                ignore,
                extra: Map::new(),
            });
        }
        let (pos, ign) = ds.boxes_of(7);
        assert_eq!((pos.len(), ign.len()), (2, 1));
        assert_eq!(ds.next_annotation_id(), 4);
    }
}
