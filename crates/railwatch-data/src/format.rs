//! The label formats railwatch reads and writes, and telling them apart.
//!
//! [`Format`] names a format. Detection of the format of a path and the
//! dispatching `load_any` / `save_as` are added alongside the readers.

use serde::{Deserialize, Serialize};

/// A label format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Format {
    /// One COCO detection JSON file (railwatch's own format).
    Coco,
    /// A folder of Pascal VOC XML files, one per image.
    Voc,
    /// A folder of YOLO `.txt` files plus `classes.txt`.
    Yolo,
    /// One CVAT "for images 1.1" XML file.
    Cvat,
}

impl std::fmt::Display for Format {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Format::Coco => "COCO",
            Format::Voc => "Pascal VOC",
            Format::Yolo => "YOLO",
            Format::Cvat => "CVAT",
        })
    }
}

/// How labels are read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LoadOptions {
    /// Folder the images are in, when it is not the format's usual place (the
    /// label file's folder for COCO and CVAT; `JPEGImages/` or the annotation
    /// folder for VOC; `images/` or the label folder for YOLO).
    pub images_dir: Option<std::path::PathBuf>,
    /// Check that every image file exists and has the labelled size.
    pub check_files: bool,
}

/// A data set as read, with what was repaired on the way.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub dataset: railwatch_core::Dataset,
    /// Repairs made while reading (boxes clipped to their image, shapes skipped, ...).
    pub warnings: Vec<crate::validate::Warning>,
}
