//! Command-line options of every verb. The doc comments are the `--help` text.

use std::path::PathBuf;

use clap::{Args, Parser, Subcommand, ValueEnum};

#[derive(Parser, Debug)]
#[command(
    name = "railwatch",
    version,
    about = "Guardrail inspection of high-rise construction sites from drone footage",
    long_about = "railwatch finds guardrail posts, missing posts and unprotected slab edges in drone \
                  video or photos of a building under construction, floor by floor, after Li et al. \
                  (HOG post detector, floor-edge lines, spacing analysis).\n\n\
                  Exit codes: 0 all good; 1 some inputs failed (the rest were processed and the \
                  failures are listed at the end); 2 usage error.",
    after_help = "Start with `railwatch demo`: it renders a synthetic site, trains, inspects and writes a report."
)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
    /// Worker threads for parallel work (default: every core).
    #[arg(long, global = true, value_name = "N")]
    pub threads: Option<usize>,
    /// More log output (-v info, -vv debug); RAILWATCH_LOG overrides.
    #[arg(short, long, global = true, action = clap::ArgAction::Count)]
    pub verbose: u8,
    /// No progress bars and no messages, only errors and the results asked for.
    #[arg(short, long, global = true)]
    pub quiet: bool,
}

#[derive(Subcommand, Debug)]
pub enum Command {
    /// Render synthetic, labelled drone views (or a flight video) of buildings under construction.
    Synth(SynthArgs),
    /// Train the post detectors, the floor tolerance and the spacing model from COCO labels.
    Train(TrainArgs),
    /// Inspect images, folders, COCO files or flight videos: posts, missing posts, open edges.
    Detect(DetectArgs),
    /// Evaluate detections against ground truth, or a model stage by stage (the paper's table 7).
    Eval(EvalArgs),
    /// Find vanishing points and floor lines (slab edges) in images.
    Floors(FloorsArgs),
    /// Extract keyframes from a flight video (every 100th frame, skipping take-off and landing).
    Keyframes(KeyframesArgs),
    /// Convert labels between COCO, Pascal VOC, YOLO and CVAT.
    Convert(ConvertArgs),
    /// Run the whole pipeline on a built-in synthetic site and write a report.
    Demo(DemoArgs),
    /// Time every stage of the pipeline on real frames and report peak memory.
    Bench(BenchArgs),
}

#[derive(Args, Debug)]
pub struct BenchArgs {
    /// The model file to time.
    #[arg(
        long,
        value_name = "MODEL.json",
        default_value = "railwatch-model.json"
    )]
    pub model: PathBuf,
    /// Frames to time: a COCO file, image files or folders.
    #[arg(value_name = "INPUT", required = true)]
    pub inputs: Vec<PathBuf>,
    /// Use at most this many frames.
    #[arg(long, default_value_t = 10)]
    pub images: usize,
    /// Passes over each frame.
    #[arg(long, default_value_t = 3)]
    pub reps: usize,
    /// Leave out posts shorter than this many pixels: the pyramid levels only such posts
    /// fill, the largest and slowest, are not built; the other levels are the model's own.
    /// For footage flown close enough that every post is at least this tall it is faster
    /// at about the same accuracy; shorter posts are no longer found. Default: every height the
    /// model was trained on (logged with -v). Frames more than 1.25 times taller than the
    /// model's training frames are shrunk to their height before detection, and the
    /// pixels are then those of the shrunk frame. `railwatch eval --model M --data GT
    /// --by-height 0,25,30,40,1e9` shows the recall per height on labelled frames.
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub min_post_px: Option<f32>,
    /// Also inspect one frame upscaled to 3840x2160 and report the peak resident memory.
    #[arg(long)]
    pub memory_4k: bool,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Style of synthetic scenes.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StyleArg {
    /// Clear weather, frontal views, few distractors.
    Easy,
    /// The mix a real site survey sees.
    Default,
    /// Haze, blur, noise, oblique views, many distractors.
    Hard,
    /// Each scene default or hard, half and half: for training sets (a cascade trained on 30
    /// default + 30 hard scenes: strict F1 0.664 / 0.532 on unseen default / hard scenes, on 60
    /// default ones 0.674 / 0.517).
    Mixed,
}

#[derive(Args, Debug)]
pub struct SynthArgs {
    /// Output folder: images/, train.json, test.json (or the video's folder with --video).
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Number of training images.
    #[arg(long, default_value_t = 40)]
    pub train: usize,
    /// Number of test images.
    #[arg(long, default_value_t = 10)]
    pub test: usize,
    /// Random seed: the same seed gives byte-identical output.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Image width in pixels.
    #[arg(long, default_value_t = 1920)]
    pub width: u32,
    /// Image height in pixels.
    #[arg(long, default_value_t = 1080)]
    pub height: u32,
    /// Scene style.
    #[arg(long, value_enum, default_value_t = StyleArg::Default)]
    pub style: StyleArg,
    /// How many floors each view frames, drawn between MIN and MAX (default: the style's,
    /// 3-8 for the default style): fewer floors is a closer flight or a narrower lens, with
    /// taller posts (at 1080p, `1.5,3` gave posts of median 90 px and up to 265 px, the
    /// default style's median is 42 px). Only the camera's distance changes; the scenes are
    /// otherwise those of the same seed.
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_range)]
    pub floors_in_view: Option<(f32, f32)>,
    /// Render a flight video around the building instead of still images (H.264 MP4), with a
    /// sidecar COCO file FLIGHT.json for its frames. Width/height default to 1280x720 here.
    #[arg(long, value_name = "FLIGHT.mp4")]
    pub video: Option<PathBuf>,
    /// Length of the flight video in seconds (take-off and landing included).
    #[arg(long, default_value_t = 60.0, requires = "video")]
    pub seconds: f64,
    /// Also write a contact sheet (thumbnails with their boxes) of the test set to this JPEG.
    #[arg(long, value_name = "FILE.jpg")]
    pub contact_sheet: Option<PathBuf>,
    /// Write into an existing non-empty output folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// The HOG features to train with.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum HogArg {
    /// Dalal and Triggs' blocks (the default).
    DalalTriggs,
    /// Felzenszwalb et al.'s 31-value cell features.
    Felzenszwalb,
}

impl From<HogArg> for railwatch::detect::hog::HogFeatures {
    fn from(a: HogArg) -> Self {
        match a {
            HogArg::DalalTriggs => railwatch::detect::hog::HogFeatures::DalalTriggs,
            HogArg::Felzenszwalb => railwatch::detect::hog::HogFeatures::Felzenszwalb,
        }
    }
}

/// Which detector to train or run.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum DetectorArg {
    /// The boosted HOG cascade (the paper's best detector).
    Cascade,
    /// The linear SVM on HOG windows.
    Svm,
    /// Both (training only: both go into one model file).
    Both,
}

#[derive(Args, Debug)]
pub struct TrainArgs {
    /// Training labels (COCO JSON; VOC, YOLO and CVAT are converted on the fly).
    #[arg(long, value_name = "TRAIN.json")]
    pub data: PathBuf,
    /// Folder the image file names are relative to (default: the label file's folder).
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Which detector(s) to train.
    #[arg(long, value_enum, default_value_t = DetectorArg::Both)]
    pub detector: DetectorArg,
    /// Where to write the model file.
    #[arg(
        long,
        value_name = "MODEL.json",
        default_value = "railwatch-model.json"
    )]
    pub out: PathBuf,
    /// Cross-validation folds (by image) for the SVM's C and the operating thresholds.
    #[arg(long, default_value_t = 3)]
    pub folds: usize,
    /// Seed for sampling negatives and fold assignment.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Templates of the linear SVM's mixture: the posts are split by view (level rails,
    /// rails slanting either way on side facades) and each group gets its own template;
    /// 1 trains a single template (the paper's detector). With 3: +0.015 strict F1 when
    /// trained on 30 1080p scenes (1.1-1.4x the detector time), but -0.07 on the demo's 16
    /// small images: use it with large training sets and check the cross-validation F1
    /// that training prints
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub svm_components: usize,
    /// Pyramid levels per factor of two in scale, for both detectors: fewer levels are faster
    /// and place posts' heights more coarsely. Measured with 3 instead of 4, trained on 50
    /// mixed-style 1080p scenes, on 30 + 30 unseen ones: detector stages 1.3x faster (one
    /// thread), strict F1 cascade 0.689 -> 0.668 / 0.533 -> 0.544 (default / hard style), SVM
    /// 0.662 -> 0.666 / 0.513 -> 0.502
    #[arg(long, default_value_t = 4, value_name = "N", value_parser = clap::value_parser!(u8).range(1..=16))]
    pub scales_per_octave: u8,
    /// Train the detectors alone, without their second stage: boosted trees that rescore each
    /// detector's candidates from the post's contrast and colour against its surroundings, the
    /// rails and slab edge around it and its neighbours in the row (kept only when it beats
    /// the detector's own scores in cross-validation)
    #[arg(long)]
    pub no_second_stage: bool,
    /// Blurred, hazy and noisy copies of every labelled post added to the positives (blur up
    /// to 1 window pixel, haze up to half-way to a grey veil, noise up to 6 levels; each copy
    /// also shifted and mirrored at random), for footage hazier or softer than the training
    /// images. Measured with 2 copies, trained on 30 default-style 1080p scenes: the cascade's
    /// strict F1 on hard-style test scenes rose 0.470 -> 0.499 but fell 0.645 -> 0.612 on the
    /// default style; the SVM lost on both (0.622 -> 0.598, 0.463 -> 0.452). Off by default
    #[arg(long, default_value_t = 0, value_name = "N")]
    pub degraded_copies: usize,
    /// The cascade's second stage rescores every window that reaches the last N+1 of its stages,
    /// whether it passes them or not (more candidates, more work for the second stage). Measured on 30 + 30 unseen 1080p
    /// scenes, trained on 30: with 9 instead of 2, strict F1 rose 0.661 -> 0.666 / 0.487 ->
    /// 0.504 (default / hard style, seed 1) and 0.659 -> 0.669 / 0.503 -> 0.507 (seed 2),
    /// and the cascade's detector stage took 1.2x as long (more candidates to rescore)
    #[arg(long, default_value_t = 2, value_name = "N", value_parser = clap::value_parser!(u8).range(0..=15))]
    pub cascade_candidate_depth: u8,
    /// Fraction of the training images (every k-th) whose posts the cascade's stages are not
    /// fitted on: each stage's threshold is lowered until it also keeps its hit rate on those
    /// posts, so that it keeps the posts of scenes it has not seen. 0 (the default) fits and
    /// thresholds the stages on every image's posts. Measured with 0.2, strict F1 on 30 + 30
    /// unseen 1080p scenes (default / hard style): trained on 30 default-style scenes, 0.661 ->
    /// 0.653 / 0.487 -> 0.515 (seed 1) and 0.659 -> 0.670 / 0.503 -> 0.502 (seed 2); on 50
    /// mixed-style scenes 0.683 -> 0.673 / 0.535 -> 0.536. Higher precision, lower recall: the
    /// learners see fewer posts
    #[arg(long, default_value_t = 0.0, value_name = "F", value_parser = holdout_fraction)]
    pub cascade_stage_holdout: f64,
    /// Also give the cascade's stages block projections as features: per stage, Fisher's
    /// discriminant of each HOG block (and of pairs of blocks) of the window, after Zhu et
    /// al.'s linear classifiers on blocks. Measured on 50 mixed-style 1080p scenes (two draws),
    /// strict F1 on four unseen sets +0.004 on average (-0.002 to +0.011) for 2.2x the training
    /// time and 9.7x the cascade's window scoring, so it is off by default
    #[arg(long)]
    pub cascade_block_projections: bool,
    /// Focal length in pixels of the camera, when known (helps the vanishing points).
    #[arg(long, value_name = "F")]
    pub focal_px: Option<f32>,
    /// The HOG features of both detectors: dalal-triggs (9 unsigned orientations per cell,
    /// 2x2-cell blocks L2-Hys normalised, 36 values a block) or felzenszwalb (Felzenszwalb et
    /// al.'s 31 values per cell: 18 signed and 9 unsigned orientations, each cell normalised by
    /// the four 2x2-cell groups around it, and 4 texture values; the features of dlib's fhog).
    /// A Felzenszwalb window is one cell larger on every side, so that its features describe
    /// the cells a Dalal-Triggs window's blocks do. Measured with `--window-margin 0` against
    /// Dalal-Triggs with the same margin, 50 mixed-style 1080p scenes (three draws), strict F1
    /// on four unseen sets (default / hard style): cascade 0.690 / 0.562 -> 0.707 / 0.578, SVM
    /// 0.660 / 0.542 -> 0.683 / 0.553; but false posts on 75 real frames of finished facades
    /// rose (cascade 231 -> 410, SVM 242 -> 264) and the detector stages took about 1.5x as
    /// long, so it is not the default
    #[arg(long, value_enum, default_value_t = HogArg::DalalTriggs)]
    pub hog: HogArg,
    /// Cells of the post's surroundings added on every side of both detectors' windows, beyond
    /// the cell of context each already has (0 to 4). Default: 1 for the cascade (a 6 x 14-cell
    /// window around a 10-cell post), 0 for the SVM. Measured on 50 mixed-style 1080p scenes
    /// (three draws), 0 -> 1 cell, strict F1 on four unseen sets (default / hard style): cascade
    /// 0.690 / 0.562 -> 0.708 / 0.591, SVM 0.660 / 0.542 -> 0.665 / 0.556 (but more false posts
    /// on real frames of finished facades)
    #[arg(long, value_name = "CELLS", value_parser = clap::value_parser!(u8).range(0..=4))]
    pub window_margin: Option<u8>,
    /// Images (files or folders of JPEG/PNG) known to hold no unprotected edge, such as
    /// finished facades or fully guarded floors of your own sites: every edge the spacing
    /// stage would flag in them teaches the unprotected-edge classifier what is not a hazard.
    /// Synthetic training alone flags the ledges and sills of real finished buildings
    #[arg(long, value_name = "PATH", num_args = 1..)]
    pub enclosed_images: Vec<PathBuf>,
    /// Images (files or folders of JPEG/PNG) known to hold no guardrail post at all, such as
    /// finished facades, a site before work started, or frames of your own footage checked
    /// by hand: every window in them is a negative example for both detectors (their stages,
    /// hard negatives, thresholds and second stages). Synthetic training alone reports posts
    /// on real foliage, parapets and window frames. Measured with 55 real frames of finished
    /// facades added to 30 synthetic scenes: on 20 held-out real frames false posts fell 5 -> 1
    /// (cascade) and 22 -> 0 (SVM); strict F1 on 30 + 30 unseen synthetic scenes went cascade
    /// 0.647 -> 0.662 / 0.489 -> 0.490, SVM 0.662 -> 0.647 / 0.493 -> 0.454 (it keeps fewer
    /// windows)
    #[arg(long, value_name = "PATH", num_args = 1..)]
    pub negative_images: Vec<PathBuf>,
    /// Replace an existing model file.
    #[arg(long)]
    pub overwrite: bool,
}

/// The last pipeline stage to run.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum StagesArg {
    /// Sliding-window detector and non-maximum suppression only.
    Detector,
    /// Detector, then drop detections that do not stand on a floor line.
    Floors,
    /// Detector, floor filter, then spacing selection, missing posts and open edges.
    Spacing,
}

#[derive(Args, Debug)]
pub struct DetectArgs {
    /// Images, folders of images, COCO label files (image ids are kept) or flight videos.
    #[arg(value_name = "INPUT", required_unless_present = "data")]
    pub inputs: Vec<PathBuf>,
    /// A COCO file whose images to inspect (same as giving it as an INPUT).
    #[arg(long, value_name = "COCO.json")]
    pub data: Option<PathBuf>,
    /// The model file written by `railwatch train`.
    #[arg(
        long,
        value_name = "MODEL.json",
        default_value = "railwatch-model.json"
    )]
    pub model: PathBuf,
    /// Which detector of the model to run.
    #[arg(long, value_enum, default_value_t = DetectorArg::Cascade)]
    pub detector: DetectorArg,
    /// The last stage to run.
    #[arg(long, value_enum, default_value_t = StagesArg::Spacing)]
    pub stages: StagesArg,
    /// Output folder: detections.json, inspection.json, annotated/, report.html.
    #[arg(long, value_name = "OUT", default_value = "railwatch-out")]
    pub out: PathBuf,
    /// Report detections scoring at least this (default: the model's operating threshold).
    /// With the second stage `railwatch train` fits by default, scores are its log-odds (any
    /// finite number; 0 is even odds). Without one, cascade scores are stages passed plus a
    /// margin term, from 0 to the number of stages, and SVM scores are signed margins (any
    /// finite number). `detections.json` holds the scores on this scale.
    #[arg(long, value_name = "S", allow_negative_numbers = true)]
    pub score_threshold: Option<f32>,
    /// Leave out posts shorter than this many pixels: the pyramid levels only such posts
    /// fill, the largest and slowest, are not built; the other levels are the model's own.
    /// For footage flown close enough that every post is at least this tall it is faster
    /// at about the same accuracy; shorter posts are no longer found. Default: every height the
    /// model was trained on (logged with -v). Frames more than 1.25 times taller than the
    /// model's training frames are shrunk to their height before detection, and the
    /// pixels are then those of the shrunk frame. `railwatch eval --model M --data GT
    /// --by-height 0,25,30,40,1e9` shows the recall per height on labelled frames.
    #[arg(long, value_name = "PX", allow_negative_numbers = true)]
    pub min_post_px: Option<f32>,
    /// Focal length in pixels of the camera, when known.
    #[arg(long, value_name = "F")]
    pub focal_px: Option<f32>,
    /// Videos: keep every Nth frame.
    #[arg(long, default_value_t = 100, value_name = "N")]
    pub every: u64,
    /// Videos: keep one frame every S seconds instead of every Nth frame.
    #[arg(long, value_name = "S")]
    pub every_seconds: Option<f64>,
    /// Videos: skip the first S seconds (take-off).
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub skip_start: f64,
    /// Videos: skip the last S seconds (landing).
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub skip_end: f64,
    /// Do not write annotated images or the HTML report (faster).
    #[arg(long)]
    pub no_report: bool,
    /// Write into an existing output folder (files of a previous run are replaced).
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Args, Debug)]
pub struct EvalArgs {
    /// Ground truth (COCO JSON).
    #[arg(long, value_name = "GT.json")]
    pub data: PathBuf,
    /// Detections to score: a COCO results list (image_id, category_id, bbox, score).
    #[arg(long, value_name = "DETS.json", conflicts_with = "model")]
    pub detections: Option<PathBuf>,
    /// Instead of a detections file, run this model on the ground truth's images, stage by
    /// stage, for both detectors (the paper's table 7), and score missing posts and unprotected
    /// edges.
    #[arg(long, value_name = "MODEL.json")]
    pub model: Option<PathBuf>,
    /// With --model: leave out posts shorter than this many pixels: the pyramid levels only such posts
    /// fill, the largest and slowest, are not built; the other levels are the model's own.
    /// For footage flown close enough that every post is at least this tall it is faster
    /// at about the same accuracy; shorter posts are no longer found. Default: every height the
    /// model was trained on (logged with -v). Frames more than 1.25 times taller than the
    /// model's training frames are shrunk to their height before detection, and the
    /// pixels are then those of the shrunk frame. `railwatch eval --model M --data GT
    /// --by-height 0,25,30,40,1e9` shows the recall per height on labelled frames.
    #[arg(
        long,
        value_name = "PX",
        requires = "model",
        allow_negative_numbers = true
    )]
    pub min_post_px: Option<f32>,
    /// IoU a detection needs to match a ground-truth box (strict matching).
    #[arg(long, default_value_t = 0.5)]
    pub iou: f32,
    /// Folder the image file names are relative to (default: the label file's folder).
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Print one JSON object (or a list of rows with --model) instead of a table.
    #[arg(long)]
    pub json: bool,
    /// Also print the strict recall by ground-truth box height between these edges in
    /// pixels (comma-separated, increasing), e.g. 0,30,40,60,1e9: of the detections file,
    /// or with --model of every row (with --json, each row's `recall_by_height`).
    #[arg(long, value_name = "EDGES", value_delimiter = ',')]
    pub by_height: Option<Vec<f32>>,
}

#[derive(Args, Debug)]
pub struct FloorsArgs {
    /// Images to analyse.
    #[arg(value_name = "IMAGE", required = true)]
    pub images: Vec<PathBuf>,
    /// Focal length in pixels, when known (otherwise a typical drone camera is assumed).
    #[arg(long, value_name = "F")]
    pub focal_px: Option<f32>,
    /// Print one JSON list, an entry per image.
    #[arg(long)]
    pub json: bool,
    /// Also write annotated images (segments coloured by vanishing point, floors) here.
    #[arg(long, value_name = "DIR")]
    pub out: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct KeyframesArgs {
    /// The flight video (H.264/H.265 in MP4 or MOV).
    #[arg(value_name = "VIDEO")]
    pub video: PathBuf,
    /// Output folder for the JPEG frames and keyframes.json.
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Keep every Nth frame.
    #[arg(long, default_value_t = 100, value_name = "N")]
    pub every: u64,
    /// Keep one frame every S seconds instead of every Nth frame.
    #[arg(long, value_name = "S")]
    pub every_seconds: Option<f64>,
    /// Skip the first S seconds (take-off).
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub skip_start: f64,
    /// Skip the last S seconds (landing).
    #[arg(long, default_value_t = 20.0, value_name = "S")]
    pub skip_end: f64,
    /// Write into an existing non-empty output folder.
    #[arg(long)]
    pub overwrite: bool,
}

/// A label format.
#[derive(ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum FormatArg {
    /// COCO detection JSON (the reference format).
    Coco,
    /// A folder of Pascal VOC XML files.
    Voc,
    /// A folder of YOLO .txt files with classes.txt.
    Yolo,
    /// CVAT "for images 1.1" XML.
    Cvat,
}

#[derive(Args, Debug)]
pub struct ConvertArgs {
    /// The labels to convert (a file or a folder; the format is detected).
    #[arg(value_name = "INPUT")]
    pub input: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    pub to: FormatArg,
    /// Output file (COCO, CVAT) or folder (VOC, YOLO).
    #[arg(long, value_name = "PATH")]
    pub out: PathBuf,
    /// The input format (default: detected); an input in another format is an error.
    #[arg(long, value_enum)]
    pub from: Option<FormatArg>,
    /// Folder the image file names are relative to (default: the input's folder).
    #[arg(long, value_name = "DIR")]
    pub images: Option<PathBuf>,
    /// Replace an existing output.
    #[arg(long)]
    pub overwrite: bool,
}

#[derive(Args, Debug)]
pub struct DemoArgs {
    /// Where to put everything the demo makes.
    #[arg(long, value_name = "DIR", default_value = "railwatch-demo")]
    pub out: PathBuf,
    /// Seed of the synthetic site.
    #[arg(long, default_value_t = 7)]
    pub seed: u64,
    /// Number of synthetic training images (1280x720).
    #[arg(long, default_value_t = 16)]
    pub train: usize,
    /// Length of the synthetic flight video in seconds (8 s take-off and 8 s landing included).
    #[arg(long, default_value_t = 40.0)]
    pub seconds: f64,
}

/// A fraction of training images to hold out: a number in [0, 0.9).
fn holdout_fraction(s: &str) -> Result<f64, String> {
    let f: f64 = s.parse().map_err(|_| format!("`{s}` is not a number"))?;
    if (0.0..0.9).contains(&f) {
        Ok(f)
    } else {
        Err(format!("{f} is outside [0, 0.9)"))
    }
}

/// A range of two numbers, `MIN,MAX` (the synthesiser checks the bounds).
fn parse_range(s: &str) -> Result<(f32, f32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("`{s}` is not MIN,MAX"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<f32>()
            .map_err(|_| format!("`{t}` is not a number"))
    };
    Ok((num(a)?, num(b)?))
}
