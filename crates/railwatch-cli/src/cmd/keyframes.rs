//! `railwatch keyframes`: sample a flight video into JPEG keyframes and an index.

use railwatch::core::Progress;
use railwatch::video::KeyframeConfig;

use crate::args::KeyframesArgs;
use crate::progress::Bars;
use crate::{usage, Outcome};

/// The keyframe sampling asked for on the command line, checked.
pub fn config(
    every: u64,
    every_seconds: Option<f64>,
    skip_start: f64,
    skip_end: f64,
) -> anyhow::Result<KeyframeConfig> {
    if every == 0 {
        usage!("--every must be at least 1");
    }
    if let Some(s) = every_seconds {
        if !(s > 0.0 && s.is_finite()) {
            usage!("--every-seconds must be positive, got {s}");
        }
    }
    let seconds_ok = |s: f64| s >= 0.0 && s.is_finite();
    if !seconds_ok(skip_start) || !seconds_ok(skip_end) {
        usage!("--skip-start and --skip-end must be non-negative seconds");
    }
    Ok(KeyframeConfig {
        every,
        every_seconds,
        skip_start_s: skip_start,
        skip_end_s: skip_end,
    })
}

pub fn run(a: KeyframesArgs, bars: &Bars) -> anyhow::Result<Outcome> {
    let cfg = config(a.every, a.every_seconds, a.skip_start, a.skip_end)?;
    super::check_out_dir(&a.out, std::slice::from_ref(&a.video), a.overwrite)?;
    let index = railwatch::video::write_keyframes(&a.video, &a.out, &cfg, bars)?;
    bars.message(&format!(
        "wrote {} keyframes of {} to {}",
        index.frames.len(),
        a.video.display(),
        a.out.display()
    ));
    if let Some(why) = &index.summary.stopped_early {
        eprintln!(
            "warning: {}: video read only partly: {why}",
            a.video.display()
        );
        return Ok(Outcome::PartialFailure);
    }
    Ok(Outcome::Ok)
}
