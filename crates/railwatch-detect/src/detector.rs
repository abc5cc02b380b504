//! The interface every sliding-window post detector implements.
//!
//! A detector scores windows of a [`FeaturePyramid`] it did not build, so
//! the pipeline can build one pyramid and run several detectors on it (they
//! must agree on [`HogParams`]; build the pyramid with the union of their
//! [`PyramidConfig`]s, see [`PyramidConfig::union`]). A detector uses the
//! levels it finds; levels outside its own range are its own business.

use std::cell::Cell;

use image::RgbImage;
use railwatch_core::{Detection, DetectorKind};

use crate::hog::HogParams;
use crate::nms::{nms, NmsConfig};
use crate::pyramid::{Banding, FeaturePyramid, LevelBuffers, PyramidConfig, PyramidLevel};

/// A trained sliding-window detector.
pub trait Detector: Send + Sync {
    /// Which detector this is (goes into every [`Detection`]).
    fn kind(&self) -> DetectorKind;

    /// The HOG parameters the detector's pyramid must be built with.
    fn hog(&self) -> &HogParams;

    /// The scales the detector was trained for.
    fn pyramid_config(&self) -> &PyramidConfig;

    /// Detections of `img` in image coordinates from its pyramid `pyr`:
    /// windows scoring at or above the stored operating threshold, after
    /// non-maximum suppression (and, for a detector with a second stage,
    /// rescored by it; see [`Self::finish`]). A pyramid built with other HOG
    /// parameters gives no detections.
    fn detect_pyramid(&self, img: &RgbImage, pyr: &FeaturePyramid) -> Vec<Detection>;

    /// Candidate windows of one level, before non-maximum suppression: those
    /// scoring at or above the operating threshold, or for a detector with a
    /// second stage at or above that stage's candidate threshold (none for a
    /// level the detector does not use or a grid of other HOG parameters).
    fn level_detections(&self, level: &PyramidLevel) -> Vec<Detection>;

    /// The detections of `img` from the candidates of all its levels:
    /// non-maximum suppression, then whatever second stage the detector has.
    fn finish(&self, img: &RgbImage, cands: Vec<Detection>) -> Vec<Detection> {
        let _ = img;
        nms(cands, self.nms_config())
    }

    /// Height in cells of the detector's (tallest) window.
    fn window_cells_h(&self) -> usize;

    /// The non-maximum suppression [`Self::detect_pyramid`] applies.
    fn nms_config(&self) -> &NmsConfig;

    /// The operating threshold: detections score at least this (on the
    /// second stage's scale when the detector has one).
    fn threshold(&self) -> f32;

    /// A copy of this detector operating at `threshold` instead, lower or
    /// higher than the stored one (early rejection fitted for a higher
    /// threshold is not used below it).
    fn with_threshold(&self, threshold: f32) -> Box<dyn Detector>;

    /// Detections of `img` with the detector's own pyramid, the same as
    /// [`Self::detect_pyramid`] on [`FeaturePyramid::build`]'s pyramid, but
    /// built one level at a time and each level dropped once scored, and a
    /// level whose blocks would take more than [`BAND_BLOCK_BYTES`] built
    /// and scored in bands of rows: peak memory is one band, not the whole
    /// pyramid (plus, with [`PyramidConfig::approx_levels`], the cell
    /// histograms the approximated levels are resampled from, which are
    /// built whole).
    ///
    /// The levels are built in memory kept by the calling thread from one
    /// call to the next (at most [`BAND_BLOCK_BYTES`] of blocks, the band's
    /// cell histograms and the largest resized image), since
    /// allocating it afresh costs a page fault per 4 KiB. Memory beyond
    /// [`KEEP_BYTES`] (a 4K frame's levels) is freed once the levels are
    /// scored, before [`Self::finish`], so that it does not add to what the
    /// second stage allocates. [`Self::detect_with`] lets the caller hold
    /// that memory instead.
    fn detect(&self, img: &RgbImage) -> Vec<Detection> {
        let cands = THREAD_BUFFERS.with(|cell| {
            // Taken out rather than borrowed: a nested call on this thread
            // (rayon work stealing) gets fresh buffers instead of a panic.
            let mut buffers = cell.take();
            let cands = self.candidates_with(img, &mut buffers);
            if buffers.bytes() <= KEEP_BYTES {
                cell.set(buffers);
            }
            cands
        });
        self.finish(img, cands)
    }

    /// [`Self::detect`] building the levels in the memory of `buffers`.
    fn detect_with(&self, img: &RgbImage, buffers: &mut LevelBuffers) -> Vec<Detection> {
        let cands = self.candidates_with(img, buffers);
        self.finish(img, cands)
    }

    /// The candidates of every level of the detector's pyramid of `img`
    /// ([`Self::level_detections`]), the levels built in the memory of
    /// `buffers`: what [`Self::finish`] turns into detections.
    fn candidates_with(&self, img: &RgbImage, buffers: &mut LevelBuffers) -> Vec<Detection> {
        self.candidates_banded(img, buffers, BAND_BLOCK_BYTES)
    }

    /// [`Self::candidates_with`], levels whose blocks take more than
    /// `max_block_bytes` built and scored in bands of rows (see [`Banding`]):
    /// the same candidates in the same order whatever the limit.
    fn candidates_banded(
        &self,
        img: &RgbImage,
        buffers: &mut LevelBuffers,
        max_block_bytes: usize,
    ) -> Vec<Detection> {
        let mut cands = Vec::new();
        let banding = Banding {
            max_block_bytes,
            window_cells_h: self.window_cells_h(),
        };
        FeaturePyramid::for_each_band_reusing(
            img,
            self.hog(),
            self.pyramid_config(),
            buffers,
            banding,
            |level| cands.extend(self.level_detections(level)),
        );
        cands
    }
}

/// Most bytes of blocks [`Detector::detect`] holds at once: larger levels
/// are built and scored in bands of rows (see [`Banding`]), with the same
/// candidates as whole levels. With the d1080 model (4-px cells, pyramid
/// up to 1.87x), the largest level of a 1080p frame holds 64 MB of blocks
/// and one of a 3840x2160 frame 259 MB; in bands of 32 MiB the peak
/// resident memory after a 3840x2160 frame fell from 436 to 261 MiB, and
/// the detector stage on 1080p frames was no slower (`railwatch bench
/// --memory-4k`).
pub const BAND_BLOCK_BYTES: usize = 32 << 20;

/// Most pyramid memory [`Detector::detect`] keeps per thread between calls.
pub const KEEP_BYTES: usize = 192 << 20;

thread_local! {
    /// The pyramid memory [`Detector::detect`] keeps per thread.
    static THREAD_BUFFERS: Cell<LevelBuffers> = Cell::new(LevelBuffers::default());
}
