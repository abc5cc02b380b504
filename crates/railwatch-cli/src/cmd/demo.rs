//! `railwatch demo`: render a synthetic site, train, inspect its flight video, report.

use railwatch::demo::{self, DemoConfig};

use crate::args::DemoArgs;
use crate::progress::Bars;
use crate::{usage, Outcome};

/// A file the demo leaves in its folder, so a rerun may replace what it made before.
const MARKER: &str = ".railwatch-demo";

pub fn run(a: DemoArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    if a.train < 4 {
        usage!("--train must be at least 4 images, got {}", a.train);
    }
    if !(a.seconds >= 25.0 && a.seconds <= 1800.0) {
        usage!(
            "--seconds must be in [25, 1800] (8 s take-off and 8 s landing are skipped), got {}",
            a.seconds
        );
    }
    let ours = a.out.join(MARKER).exists();
    super::check_out_dir(&a.out, &[], ours)?;
    railwatch::core::fsutil::write_atomic(&a.out.join(MARKER), b"made by railwatch demo\n")?;
    let started = std::time::Instant::now();
    let cfg = DemoConfig {
        seed: a.seed,
        train: a.train,
        flight_seconds: a.seconds,
        ..Default::default()
    };
    let out = demo::run(&a.out, &cfg, bars)?;
    println!();
    println!(
        "Test set ({} images), strict IoU 0.5 and the paper's loose matching:",
        cfg.test
    );
    super::eval::print_table(&out.table.rows);
    let s = &out.flight.summary;
    println!();
    println!(
        "Flight video: {} keyframes, {} posts, {} missing posts, {} unprotected edges.",
        s.images, s.posts, s.missing_posts, s.unprotected_edges
    );
    println!("Model:  {}", out.model.display());
    println!("Report: {}", out.report.display());
    println!("Done in {:.0} s.", started.elapsed().as_secs_f64());
    Ok(Outcome::Ok)
}
