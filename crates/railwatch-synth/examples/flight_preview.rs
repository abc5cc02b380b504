//! Renders a flight video: `flight_preview OUT.mp4 [SECONDS]`.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(
        a.get(1)
            .cloned()
            .unwrap_or_else(|| "/tmp/flight.mp4".into()),
    );
    let mut cfg = railwatch_synth::FlightConfig::default();
    if let Some(s) = a.get(2) {
        cfg.duration_s = s.parse()?;
        cfg.climb_s = cfg.climb_s.min(cfg.duration_s / 3.0);
    }
    let t = std::time::Instant::now();
    let ds = railwatch_synth::render_flight(&out, &cfg, &railwatch_core::NoProgress)?;
    eprintln!(
        "{} frames, {} boxes in {:.2?}",
        ds.images.len(),
        ds.annotations.len(),
        t.elapsed()
    );
    railwatch_core::fsutil::write_json_atomic(&out.with_extension("json"), &ds)?;
    Ok(())
}
