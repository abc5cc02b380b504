//! The interface every sliding-window post detector implements.
//!
//! A detector scores windows of a [`FeaturePyramid`] it did not build, so
//! the pipeline can build one pyramid and run several detectors on it (they
//! must agree on [`HogParams`]; build the pyramid with the union of their
//! [`PyramidConfig`]s, see [`PyramidConfig::union`]). A detector uses the
//! levels it finds; levels outside its own range are its own business.

use image::RgbImage;
use railwatch_core::{Detection, DetectorKind};

use crate::hog::HogParams;
use crate::pyramid::{FeaturePyramid, PyramidConfig};

/// A trained sliding-window detector.
pub trait Detector: Send + Sync {
    /// Which detector this is (goes into every [`Detection`]).
    fn kind(&self) -> DetectorKind;

    /// The HOG parameters the detector's pyramid must be built with.
    fn hog(&self) -> &HogParams;

    /// The scales the detector was trained for.
    fn pyramid_config(&self) -> &PyramidConfig;

    /// Detections in image coordinates: windows scoring at or above the
    /// stored operating threshold, after non-maximum suppression. A pyramid
    /// built with other HOG parameters gives no detections.
    fn detect_pyramid(&self, pyr: &FeaturePyramid) -> Vec<Detection>;

    /// Builds the detector's own pyramid of `img` and runs [`Self::detect_pyramid`].
    fn detect(&self, img: &RgbImage) -> Vec<Detection> {
        let pyr = FeaturePyramid::build(img, self.hog(), self.pyramid_config());
        self.detect_pyramid(&pyr)
    }
}
