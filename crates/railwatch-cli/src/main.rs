//! The `railwatch` command: a thin clap front end over the `railwatch` library.
//!
//! Exit codes: 0 all good, 1 some inputs failed (the rest were processed and the
//! failures are listed at the end), 2 usage error or a verb that is not built yet.

use std::process::ExitCode;

use clap::{Parser, Subcommand};

#[derive(Parser, Debug)]
#[command(
    name = "railwatch",
    version,
    about = "Guardrail inspection of high-rise construction sites from drone footage",
    long_about = "railwatch finds guardrail posts, missing posts and unprotected slab edges in drone \
                  video or photos of a building under construction, floor by floor, after Li et al. \
                  (HOG post detector, floor-edge lines, spacing analysis)."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Render synthetic, labelled drone views of buildings under construction.
    Synth,
    /// Train the post detectors, the floor tolerance and the spacing model.
    Train,
    /// Inspect images, folders, COCO files or videos.
    Detect,
    /// Evaluate detections against ground truth.
    Eval,
    /// Find vanishing points and floor lines in images.
    Floors,
    /// Extract keyframes from a flight video.
    Keyframes,
    /// Convert labels between COCO, VOC, YOLO and CVAT.
    Convert,
    /// Run the whole pipeline on a built-in synthetic site.
    Demo,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    eprintln!("railwatch {:?}: not built yet", cli.command);
    ExitCode::from(2)
}
