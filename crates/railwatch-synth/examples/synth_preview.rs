//! Renders a small data set and its contact sheet: `synth_preview OUT_DIR N [WIDTH HEIGHT SEED STYLE]`.
use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let a: Vec<String> = std::env::args().collect();
    let out = PathBuf::from(
        a.get(1)
            .cloned()
            .unwrap_or_else(|| "/tmp/synth-preview".into()),
    );
    let n: usize = a.get(2).and_then(|s| s.parse().ok()).unwrap_or(12);
    let mut cfg = railwatch_synth::SynthConfig::default();
    if let (Some(w), Some(h)) = (a.get(3), a.get(4)) {
        cfg.width = w.parse()?;
        cfg.height = h.parse()?;
    }
    if let Some(s) = a.get(5) {
        cfg.seed = s.parse()?;
    }
    if let Some(s) = a.get(6) {
        cfg.style = s.parse()?;
    }
    let t = std::time::Instant::now();
    let sum = railwatch_synth::write_dataset(&out, &cfg, n, 0, &railwatch_core::NoProgress)?;
    eprintln!("{:?} in {:.2?}", sum, t.elapsed());
    let text = std::fs::read_to_string(&sum.train_json)?;
    let mut ds: railwatch_core::Dataset = serde_json::from_str(&text)?;
    ds.root = out.clone();
    railwatch_synth::contact_sheet(&ds, n, &out.join("sheet.jpg"))?;
    Ok(())
}
